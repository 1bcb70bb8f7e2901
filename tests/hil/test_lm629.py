"""LM629: scaling, the RPM clamp, command encoding, status decoding, host driver, emulator."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from star_twin.core.config import THRUSTER_RPM_LIMIT, load_config
from star_twin.core.config import clamp_rpm
from star_twin.hil.emu_lm629 import NOT_EMULATED, LM629Chip, MotorModel
from star_twin.hil.lm629 import (Cmd, LM629Host, Status, Traj,
                                 Transaction, accel_word, join32, lfil,
                                 lfil_control_word, ltrj, rdrv_to_rpm,
                                 rpm_to_velocity_word,
                                 sample_period_s, split32, status_events,
                                 TransactionResult, to_s16,
                                 velocity_word_limit, velocity_word_to_rpm)

PROPS = settings(max_examples=300, deadline=None, database=None)
any_number = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                       st.integers(-10 ** 400, 10 ** 400),
                       st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324]))
W3200 = velocity_word_limit()


# --------------------------------------------------------------------------- scaling

def test_sample_period_and_datasheet_numbers():
    assert sample_period_s(8e6) == pytest.approx(256e-6)
    assert rpm_to_velocity_word(3200) / 65536 == pytest.approx(27.3, abs=0.01)   # counts/sample
    assert W3200 == math.floor(3200 / 60 * 2000 * 256e-6 * 65536) == 1_789_569
    assert rdrv_to_rpm(1) == pytest.approx(60 / (2000 * 256e-6))        # 117.19 RPM per count


def test_rpm_word_round_trip_and_sign():
    for rpm in (-3200, -1000, -1, 0, 0.5, 1, 999.9, 1000, 3199):
        w = rpm_to_velocity_word(rpm)
        assert velocity_word_to_rpm(w) == pytest.approx(rpm, abs=2e-3)  # one word = 0.0018 RPM
        assert np.sign(w) == np.sign(rpm)
    assert rpm_to_velocity_word(-1000) == -rpm_to_velocity_word(1000)


def test_clamp_handles_nan_inf_and_limits():
    assert clamp_rpm(math.nan) == 0.0
    assert clamp_rpm(math.inf) == THRUSTER_RPM_LIMIT
    assert clamp_rpm(-math.inf) == -THRUSTER_RPM_LIMIT
    assert clamp_rpm(10 ** 400) == THRUSTER_RPM_LIMIT
    assert clamp_rpm(5000, rpm_limit=1e9) == THRUSTER_RPM_LIMIT        # never above the hard limit
    assert clamp_rpm(5000, rpm_limit=1000) == 1000
    with pytest.raises(ValueError):
        clamp_rpm(1.0, rpm_limit=math.nan)


@PROPS
@given(any_number)
def test_no_rpm_gives_a_word_above_the_3200_rpm_word(rpm):
    w = rpm_to_velocity_word(rpm)
    assert abs(w) <= W3200
    assert abs(velocity_word_to_rpm(w)) <= THRUSTER_RPM_LIMIT
    if isinstance(rpm, float) and math.isnan(rpm):
        assert w == 0
    try:
        x = float(rpm)
    except OverflowError:
        x = math.inf if rpm > 0 else -math.inf
    words = [rpm_to_velocity_word(v) for v in np.full(8, x)]   # via a float array too
    assert np.all(np.abs(words) <= W3200)


@PROPS
@given(any_number, st.sampled_from([4e6, 6e6, 8e6]), st.sampled_from([500, 2000, 4096]))
def test_clamp_holds_at_every_clock_and_resolution(rpm, clock, cpr):
    w = rpm_to_velocity_word(rpm, clock, cpr)
    assert abs(velocity_word_to_rpm(w, clock, cpr)) <= THRUSTER_RPM_LIMIT


def _ltrj_velocity(txns: list[Transaction]) -> tuple[int, int]:
    """(control word, velocity word) of the LTRJ in a host sequence."""
    (t,) = [t for t in txns if t.cmd == Cmd.LTRJ]
    ctrl = t.write[0]
    k = 3 if ctrl & Traj.LOAD_ACCEL else 1
    return ctrl, join32(t.write[k], t.write[k + 1], signed=False)


@PROPS
@given(any_number, st.one_of(st.none(), st.floats(1.0, 1e12)))
def test_host_driver_never_commands_above_3200_rpm(rpm, limit):
    host = LM629Host() if limit is None else LM629Host(rpm_limit=limit)
    txns = host.set_velocity(rpm)
    ctrl, v = _ltrj_velocity(txns)
    assert v <= W3200
    assert v <= velocity_word_limit(rpm_limit=min(limit or THRUSTER_RPM_LIMIT, THRUSTER_RPM_LIMIT))
    assert ctrl & Traj.VELOCITY_MODE and ctrl & Traj.LOAD_VELOCITY
    assert [t.cmd for t in txns] == [Cmd.LTRJ, Cmd.STT]


def test_host_from_config_uses_the_configured_limit():
    cfg = load_config().with_changes(rpm_limit=2000.0)
    host = LM629Host(rpm_limit=cfg.rpm_limit)
    _, v = _ltrj_velocity(host.set_velocity(1e6))
    assert velocity_word_to_rpm(v) == pytest.approx(2000, abs=0.01)


def test_ltrj_caps_raw_velocity_words():
    t = ltrj(forward=True, velocity=0x3FFFFFFF)
    assert join32(t.write[1], t.write[2], signed=False) == W3200
    with pytest.raises(ValueError):
        ltrj(velocity=-5)


# --------------------------------------------------------------------------- encoding

def test_lfil_control_word_and_data_order():
    assert lfil_control_word(ds=3, kp=True, ki=True, kd=True, il=True) == 0x030F
    t = lfil(kp=30, ki=0, kd=100, il=0, ds=3)
    assert (t.cmd, t.write) == (Cmd.LFIL, (0x030F, 30, 0, 100, 0))
    t = lfil(kp=30, kd=100)
    assert t.write == (0x000A, 30, 100)                       # bits 3 (kp) and 1 (kd)
    assert lfil(il=7).write == (0x0001, 7)
    with pytest.raises(ValueError):
        lfil(kp=0x8000)


def test_ltrj_control_word_bits_and_word_order():
    host = LM629Host()
    w = rpm_to_velocity_word(1000)
    fwd, rev = host.set_velocity(1000)[0], host.set_velocity(-1000)[0]
    assert fwd.write == (0x1808, *split32(w))                 # forward | velocity mode | load v
    assert rev.write == (0x0808, *split32(w))
    assert host.stop("off")[0].write == (0x0900,)
    assert host.stop("abrupt")[0].write == (0x0A00,)
    assert host.stop("smooth")[0].write == (0x0C00,)
    t = ltrj(velocity_mode=False, accel=0x00010002, velocity=3, position=-3,
             rel_accel=True, rel_velocity=True, rel_position=True)
    assert t.write == (0x003F, 0x0001, 0x0002, 0x0000, 0x0003, 0xFFFF, 0xFFFD)


def test_transaction_validates_word_counts():
    with pytest.raises(ValueError):
        Transaction(Cmd.LTRJ, (int(Traj.LOAD_VELOCITY), 0))           # velocity needs 2 words
    with pytest.raises(ValueError):
        Transaction(Cmd.RDRP, read=1)
    with pytest.raises(ValueError):
        Transaction(0x42)
    with pytest.raises(ValueError):
        Transaction(Cmd.LPEI, (0x10000,))
    assert Transaction(Cmd.LFIL, (0x0008, 30)).write == (8, 30)


def test_status_decoding_names_every_bit():
    assert status_events(0x85) == ("motor off", "trajectory complete", "busy")
    assert status_events(0xFF) == ("motor off", "breakpoint reached", "excessive position error",
                                   "wraparound", "index pulse", "trajectory complete",
                                   "command error", "busy")
    assert status_events(0) == ()
    assert Status(0x22) == Status.POSITION_ERROR | Status.COMMAND_ERROR


def test_words_helpers():
    assert split32(-2) == (0xFFFF, 0xFFFE) and join32(0xFFFF, 0xFFFE) == -2
    assert join32(0xFFFF, 0xFFFE, signed=False) == 0xFFFFFFFE
    assert accel_word(50_000) == round(50_000 / 60 * 2000 * 256e-6 ** 2 * 65536)
    with pytest.raises(ValueError):
        accel_word(math.nan)


def test_initialise_sequence():
    seq = LM629Host().initialise(error_limit=2000)
    # datasheet p. 12: RESET, then RSTI; no RSTI after the configuration (it would clear,
    # unseen, a command error the configuration latched)
    assert [t.cmd for t in seq] == [Cmd.RESET, Cmd.RSTI, Cmd.LFIL, Cmd.UDF, Cmd.LPEI, Cmd.LTRJ]
    assert seq[2].write == (0x000F, 30, 0, 100, 0)            # thesis app. B: kp 30, kd 100


def test_initialise_status_checks_on_the_emulated_chip():
    host, chip = LM629Host(), LM629Chip()
    res = chip.run(host.initialise())
    assert res[0].status in (0x84, 0xC4) and res[1].status in (0x80, 0xC0)
    assert host.check_initialise(res) == []


def test_initialise_checks_catch_a_bad_reset_and_a_latched_command_error():
    host = LM629Host()
    chip = LM629Chip()
    res = chip.run(host.initialise())
    bad_reset = [TransactionResult(Cmd.RESET, (), 0x85)] + res[1:]          # still busy
    assert "after RESET" in host.check_initialise(bad_reset)[0]
    bad_rsti = res[:1] + [TransactionResult(Cmd.RSTI, (), 0x84)] + res[2:]  # flags not cleared
    assert "after RSTI" in host.check_initialise(bad_rsti)[0]
    # a command error during the configuration stays latched and is reported
    seq = host.initialise()
    seq[2] = Transaction(Cmd.LFIL, (0x0008, 0x8000))          # kp out of range: command error
    problems = host.check_initialise(LM629Chip().run(seq))
    assert problems == ["command error after LFIL (status 0x82)"]


def test_filter_output_wraps_to_16_bits_like_the_chip():
    """kp e keeps its bottom 16 bits: with kp = 30 an error past 1,092 counts reverses
    the drive (datasheet); the saturating variant (wrap16=False) does not."""
    for wrap, sign in ((True, -1), (False, 1)):
        chip = LM629Chip(wrap16=wrap)
        chip.run(LM629Host().initialise(kd=0))
        chip.motor_off = False
        chip.p_des_fx = 1100 << 16                             # 1,100 counts ahead
        chip.step(chip.T)
        assert np.sign(chip.drive) == sign, (wrap, chip.drive)
    chip = LM629Chip()
    chip.run(LM629Host().initialise(kd=0))
    chip.motor_off = False
    chip.p_des_fx = 1000 << 16                                 # below the wrap: full forward drive
    chip.step(chip.T)
    assert chip.drive > 0.9


def test_integral_term_is_the_24_bit_sum_shifted_8_times_ki_limited_to_il():
    chip = LM629Chip()
    chip.run(LM629Host().initialise(kp=0, ki=2, kd=0, il=100))
    chip.motor_off = False
    chip.p_des_fx = 10 << 16
    chip.angle = 0.0
    chip._omega_max = 0.0                                      # shaft held: e stays 10
    s0 = chip._samples
    for _ in range(30):
        chip.step(chip.T)
    n = chip._samples - s0
    assert n >= 29 and chip.i_sum == 10 * n and chip.i_term == 2 * ((10 * n) >> 8)
    for _ in range(2000):
        chip.step(chip.T)
    assert chip.i_term == 100                                  # limited to il


# --------------------------------------------------------------------------- emulator

def ready_chip(**kw) -> tuple[LM629Chip, LM629Host]:
    chip, host = LM629Chip(**kw), LM629Host()
    chip.run(host.initialise())
    return chip, host


def test_reset_state_and_busy():
    chip = LM629Chip()
    chip.write_command(Cmd.RESET)
    assert chip.read_status() & Status.BUSY
    assert chip.read_status() & Status.MOTOR_OFF
    chip.write_command(Cmd.STT)                               # ignored while busy, no error
    assert chip.ignored_writes == 1
    assert not chip.read_status() & Status.COMMAND_ERROR
    chip.step(1.6e-3)
    assert chip.read_status() == Status.MOTOR_OFF | Status.TRAJECTORY_COMPLETE


def test_filter_takes_effect_on_udf():
    chip = LM629Chip()
    chip.step(2e-3)
    chip.transact(lfil(kp=30, ki=0, kd=100, il=0, ds=2))
    assert (chip.kp, chip.kd) == (0, 0)
    chip.transact(Transaction(Cmd.UDF))
    assert (chip.kp, chip.ki, chip.kd, chip.il, chip.ds) == (30, 0, 100, 0, 2)


def test_reaches_1000_rpm_within_0p1_s_with_thesis_gains():
    chip, host = ready_chip()
    chip.run(host.set_velocity(1000))
    t0 = chip.time_s
    chip.step(0.1)
    speeds = []
    for _ in range(200):                                      # 0.1 .. 0.3 s after the command
        chip.step(0.001)
        speeds.append(chip.shaft_rpm)
    assert chip.time_s - t0 == pytest.approx(0.3)
    assert np.all(np.abs(np.array(speeds) - 1000) < 50)       # within 5 % and staying there
    assert chip.velocity_rpm() == pytest.approx(1000, abs=25)
    (rdrv,) = chip.run([Transaction(Cmd.RDRV, read=1)])
    assert rdrv_to_rpm(to_s16(rdrv.words[0])) in (pytest.approx(rdrv_to_rpm(8)), pytest.approx(rdrv_to_rpm(9)))
    assert chip.velocity_mode and chip.forward and not chip.read_status() & Status.MOTOR_OFF


def test_reverse_and_readback():
    chip, host = ready_chip()
    chip.run(host.set_velocity(-2000))
    chip.step(0.3)
    assert chip.shaft_rpm == pytest.approx(-2000, rel=0.03)
    (pos,) = chip.run([Transaction(Cmd.RDRP, read=2)])
    assert join32(*pos.words) == chip.position < -10_000
    assert not chip.forward


def test_quantised_encoder_position_is_integer_counts():
    chip, host = ready_chip()
    chip.run(host.set_velocity(600))
    chip.step(0.5)
    (pos,) = chip.run([Transaction(Cmd.RDRP, read=2)])
    revs = join32(*pos.words) / 2000
    assert isinstance(chip.position, int)
    # 600 RPM = 10 rev/s; after the 12 ms ramp and the servo lag the shaft is a few
    # revolutions behind the ideal 5 rev, never ahead
    assert 4.5 < revs < 5.0


def test_stops():
    chip, host = ready_chip()
    chip.run(host.set_velocity(1500))
    chip.step(0.2)
    chip.run(host.clear_interrupts())
    chip.run(host.stop("abrupt"))
    chip.step(0.3)
    assert abs(chip.shaft_rpm) < 20
    st_ = chip.read_status()
    assert st_ & Status.TRAJECTORY_COMPLETE and not st_ & Status.MOTOR_OFF   # servo holds
    chip.run(host.set_velocity(1500))
    chip.step(0.2)
    chip.run(host.stop("off"))
    assert chip.read_status() & Status.MOTOR_OFF and chip.drive == 0.0
    chip.step(0.1)
    assert abs(chip.shaft_rpm) < 1                            # coasts down with tau = 10 ms


def test_smooth_stop_decelerates_at_the_loaded_rate():
    chip, host = ready_chip()
    chip.run(host.set_velocity(3000))
    chip.step(0.3)
    chip.run(host.stop("smooth"))
    chip.step(0.03)                                           # 50,000 rpm/s: 60 ms to zero
    assert 800 < chip.shaft_rpm < 2400
    chip.step(0.3)
    assert abs(chip.shaft_rpm) < 20 and chip.read_status() & Status.TRAJECTORY_COMPLETE


def test_no_acceleration_loaded_means_no_motion():
    chip = LM629Chip()
    chip.step(2e-3)
    host = LM629Host()
    chip.run(host.set_filter() + host.set_velocity(1000))
    chip.step(0.2)
    assert abs(chip.shaft_rpm) < 1 and chip.v_des == 0


def test_acceleration_change_during_motion_is_a_command_error():
    chip, host = ready_chip()
    chip.run(host.set_velocity(1000))
    chip.step(0.1)
    chip.run(host.set_acceleration(10_000) + host.set_velocity(2000))
    assert chip.read_status() & Status.COMMAND_ERROR
    chip.step(0.2)
    assert chip.shaft_rpm == pytest.approx(1000, rel=0.05)    # STT ignored


@pytest.mark.parametrize("action", ["unknown", "write", "read", "unfinished", "range"])
def test_command_errors(action):
    chip, host = ready_chip()

    def port(op, *args):                                      # poll busy first, like a firmware
        chip.wait_ready()
        return op(*args)

    if action == "unknown":
        port(chip.write_command, 0x42)
    elif action == "write":
        port(chip.write_data, 1)
    elif action == "read":
        assert port(chip.read_data) == 0
    elif action == "unfinished":
        port(chip.write_command, Cmd.LFIL)
        port(chip.write_data, 0x0008)                         # announces kp, then ...
        port(chip.write_command, Cmd.UDF)
    else:
        port(chip.write_command, Cmd.LPEI)
        port(chip.write_data, 0x9000)
    assert chip.read_status() & Status.COMMAND_ERROR
    chip.run(host.clear_interrupts())
    assert not chip.read_status() & Status.COMMAND_ERROR


def test_busy_after_every_command_byte_and_word_and_writes_while_busy_are_lost():
    chip, host = ready_chip()
    chip.wait_ready()
    chip.write_command(Cmd.LPEI)
    assert chip.read_status() & Status.BUSY
    chip.write_data(100)                                      # too early: ignored, no error
    assert chip.ignored_writes == 1 and not chip.read_status() & Status.COMMAND_ERROR
    chip.step(chip.command_busy_s)
    assert not chip.read_status() & Status.BUSY
    chip.write_data(100)
    assert chip.error_limit == 100
    t0 = chip.time_s
    chip.transact(lfil(kp=1, ki=2, kd=3, il=4))               # transact polls busy itself:
    # before the command byte (LPEI's word is still busy), before each of 5 words (one
    # busy per byte pair: it rises after the word's second byte), and before the status
    assert chip.time_s - t0 == pytest.approx(7 * chip.command_busy_s)
    chip.transact(Transaction(Cmd.UDF))
    assert (chip.kp, chip.ki, chip.kd, chip.il) == (1, 2, 3, 4) and chip.ignored_writes == 1


def test_excessive_position_error_flag_and_stop_on_error():
    weak = MotorModel(no_load_rpm=1000.0, tau_s=0.01)
    chip, host = ready_chip(motor=weak, position_error_limit=2000)
    chip.run(host.set_velocity(3000))                         # more than the motor can do
    chip.step(0.5)
    st_ = chip.read_status()
    assert st_ & Status.POSITION_ERROR and not st_ & Status.MOTOR_OFF
    chip, host = ready_chip(motor=weak)
    chip.run(host.set_position_error_limit(2000, stop_on_error=True) + host.set_velocity(3000))
    chip.step(0.5)
    assert chip.read_status() & Status.POSITION_ERROR and chip.read_status() & Status.MOTOR_OFF
    assert status_events(chip.read_status())[:1] == ("motor off",)


@pytest.mark.parametrize("cmd", sorted(NOT_EMULATED))
def test_commands_not_emulated_are_command_errors(cmd):
    """Index capture, breakpoints, DFH, port size, masks and the other read-backs are not
    modelled (velocity-mode PD never uses them): the emulator says so, it does not fake them."""
    chip, host = ready_chip()
    chip.wait_ready()
    chip.write_command(cmd)
    assert chip.read_status() & Status.COMMAND_ERROR


def test_wraparound_flag():
    chip, host = ready_chip()
    chip.angle += 2 ** 30 - 40                                # shaft sits just below +2**30
    chip.omega = 1e5                                          # and spins, motor off (coasting)
    chip.step(0.01)
    assert chip.read_status() & Status.WRAPAROUND
    assert chip.position < -2 ** 30 + 1000


def test_desired_velocity_readback_is_clamped_end_to_end():
    chip, host = ready_chip()
    chip.run(host.set_velocity(1e9))
    chip.step(0.3)
    (dv,) = chip.run([Transaction(Cmd.RDDV, read=2)])
    assert join32(*dv.words) == W3200
    assert chip.shaft_rpm == pytest.approx(3200, rel=0.03)
