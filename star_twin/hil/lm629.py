"""National Semiconductor LM629 motion controller: command set, scaling, host driver, emulator.

STAR drives each thruster with an LM629 in velocity mode (thesis app. B: PD filter
kp = 30, kd = 100; 500-line encoder = 2000 counts/rev; limit 3200 RPM underwater).

- Encoding helpers build :class:`Transaction` objects: one command byte, the 16-bit
  data words written after it, and how many words to read back. RDSTAT is not a
  command (it is a hardware status-port read); it has the pseudo code 0xFF here.
- :class:`LM629Host` produces the transactions for one axis; it is transport-agnostic
  (the bridge protocol carries them over serial).
- :class:`LM629Chip` is a behavioural emulator of the chip plus a first-order motor,
  for the bench: it accepts the same port operations and transactions.

Scaling (datasheet): sample period T = 2048 / f_clk (256 us at 8 MHz); velocity words
are counts/sample x 65536, acceleration words counts/sample^2 x 65536. Every path
here that turns an RPM into a velocity word clamps |rpm| <= THRUSTER_RPM_LIMIT
(NaN -> 0), and :func:`ltrj` caps any velocity word at the 3200 RPM word.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from enum import IntEnum, IntFlag
from typing import Iterable, Sequence

import numpy as np

from star_twin.config import THRUSTER_RPM_LIMIT, FlightConfig
from star_twin.config import clamp_rpm

#: LM629 clock, Hz: *assumed* 8 MHz (256 us sample period). The thesis does not state
#: it; a 6 MHz chip runs the same velocity words at 0.75x the speed. It is a setting
#: (``star-twin bench --lm629-clock``, ``star-twin hil --lm629-clock``): use your boards'.
CLOCK_HZ = 8e6
COUNTS_PER_REV = 2000
#: Largest velocity or acceleration word the chip accepts.
MAX_TRAJ_WORD = 0x3FFFFFFF
#: Position registers span [-2**30, 2**30).
POSITION_SPAN = 1 << 30


class Cmd(IntEnum):
    """LM629 command bytes (RDSTAT is a pseudo code: a status-port read, no byte written)."""

    RESET = 0x00
    STT = 0x01
    DFH = 0x02
    SIP = 0x03
    UDF = 0x04
    PORT8 = 0x05
    PORT12 = 0x06
    RDDV = 0x07
    RDDP = 0x08
    RDIP = 0x09
    RDRP = 0x0A
    RDRV = 0x0B
    RDSIGS = 0x0C
    RDSUM = 0x0D
    LPES = 0x1A
    LPEI = 0x1B
    MSKI = 0x1C
    RSTI = 0x1D
    LFIL = 0x1E
    LTRJ = 0x1F
    SBPA = 0x20
    SBPR = 0x21
    RDSTAT = 0xFF


#: Data words written after fixed-length commands (LFIL, LTRJ depend on their control word).
WRITE_WORDS = {Cmd.RESET: 0, Cmd.STT: 0, Cmd.DFH: 0, Cmd.SIP: 0, Cmd.UDF: 0, Cmd.PORT8: 0,
               Cmd.PORT12: 0, Cmd.LPES: 1, Cmd.LPEI: 1, Cmd.MSKI: 1, Cmd.RSTI: 1,
               Cmd.SBPA: 2, Cmd.SBPR: 2}
#: Data words read after the read commands.
READ_WORDS = {Cmd.RDDV: 2, Cmd.RDDP: 2, Cmd.RDIP: 2, Cmd.RDRP: 2, Cmd.RDRV: 1,
              Cmd.RDSIGS: 1, Cmd.RDSUM: 1}


class Status(IntFlag):
    """Status byte (RDSTAT)."""

    BUSY = 0x01
    COMMAND_ERROR = 0x02
    TRAJECTORY_COMPLETE = 0x04
    INDEX = 0x08
    WRAPAROUND = 0x10
    POSITION_ERROR = 0x20
    BREAKPOINT = 0x40
    MOTOR_OFF = 0x80


#: Commands the emulator (:class:`LM629Chip`) does not model: velocity-mode PD with the
#: thesis gains never uses them; writing one is a command error there.
NOT_EMULATED = frozenset({Cmd.DFH, Cmd.SIP, Cmd.PORT8, Cmd.PORT12, Cmd.MSKI, Cmd.SBPA, Cmd.SBPR,
                          Cmd.RDSIGS, Cmd.RDSUM, Cmd.RDDP, Cmd.RDIP})
#: Status bytes a chip may show after RESET and then after RSTI (datasheet SNVS781 p. 12).
RESET_STATUS = (0x84, 0xC4)
RSTI_STATUS = (0x80, 0xC0)
#: Event names of the status bits, bit 7 first.
STATUS_EVENTS = ((Status.MOTOR_OFF, "motor off"), (Status.BREAKPOINT, "breakpoint reached"),
                 (Status.POSITION_ERROR, "excessive position error"),
                 (Status.WRAPAROUND, "wraparound"), (Status.INDEX, "index pulse"),
                 (Status.TRAJECTORY_COMPLETE, "trajectory complete"),
                 (Status.COMMAND_ERROR, "command error"), (Status.BUSY, "busy"))
#: Status bits that are faults worth reporting to the flight code.
FAULT_BITS = Status.POSITION_ERROR | Status.COMMAND_ERROR | Status.WRAPAROUND


class Traj(IntFlag):
    """LTRJ trajectory control word bits."""

    REL_POSITION = 1 << 0
    LOAD_POSITION = 1 << 1
    REL_VELOCITY = 1 << 2
    LOAD_VELOCITY = 1 << 3
    REL_ACCEL = 1 << 4
    LOAD_ACCEL = 1 << 5
    MOTOR_OFF = 1 << 8
    STOP_ABRUPTLY = 1 << 9
    STOP_SMOOTHLY = 1 << 10
    VELOCITY_MODE = 1 << 11
    FORWARD = 1 << 12


class Filt(IntFlag):
    """LFIL filter control word, low byte (the high byte is the derivative interval ds)."""

    LOAD_IL = 1 << 0
    LOAD_KD = 1 << 1
    LOAD_KI = 1 << 2
    LOAD_KP = 1 << 3


def status_events(byte: int) -> tuple[str, ...]:
    """Status byte -> names of the set bits, bit 7 first (e.g. ``("motor off", ...)``)."""
    return tuple(name for bit, name in STATUS_EVENTS if byte & bit)


# --------------------------------------------------------------------------- words

def split32(value: int) -> tuple[int, int]:
    """32-bit value (signed or unsigned) -> (high word, low word), two's complement."""
    v = int(value) & 0xFFFFFFFF
    return (v >> 16, v & 0xFFFF)


def join32(hi: int, lo: int, signed: bool = True) -> int:
    """(high word, low word) -> 32-bit int (two's complement when ``signed``)."""
    v = ((hi & 0xFFFF) << 16) | (lo & 0xFFFF)
    return v - (1 << 32) if signed and v & 0x80000000 else v


def to_s16(word: int) -> int:
    """16-bit word -> signed int."""
    w = word & 0xFFFF
    return w - 0x10000 if w & 0x8000 else w


# --------------------------------------------------------------------------- scaling

def sample_period_s(clock_hz: float = CLOCK_HZ) -> float:
    """LM629 sample period T = 2048 / f_clk, s (256 us at 8 MHz)."""
    if not (math.isfinite(clock_hz) and clock_hz > 0):
        raise ValueError(f"clock_hz must be a positive frequency, got {clock_hz!r}")
    return 2048.0 / clock_hz


def _word_per_rpm(clock_hz: float, counts_per_rev: int) -> float:
    if counts_per_rev <= 0:
        raise ValueError(f"counts_per_rev must be positive, got {counts_per_rev!r}")
    # rev/min -> counts/sample: rpm / 60 * counts_per_rev * T; word = counts/sample * 65536
    return counts_per_rev * sample_period_s(clock_hz) / 60.0 * 65536.0


def rpm_to_counts_per_sample(rpm: float, clock_hz: float = CLOCK_HZ,
                             counts_per_rev: int = COUNTS_PER_REV) -> float:
    """Shaft speed -> encoder counts per sample period (3200 RPM -> 27.3 at 8 MHz)."""
    return rpm * _word_per_rpm(clock_hz, counts_per_rev) / 65536.0


def _limit(rpm_limit: float) -> float:
    if not rpm_limit > 0:
        raise ValueError(f"rpm_limit must be positive, got {rpm_limit!r}")
    return min(float(rpm_limit), THRUSTER_RPM_LIMIT)




def velocity_word_limit(clock_hz: float = CLOCK_HZ, counts_per_rev: int = COUNTS_PER_REV,
                        rpm_limit: float = THRUSTER_RPM_LIMIT) -> int:
    """Largest velocity word allowed: floor of the limit speed's word (1,789,569 at 3200 RPM)."""
    return int(math.floor(_limit(rpm_limit) * _word_per_rpm(clock_hz, counts_per_rev)))


def rpm_to_velocity_word(rpm: float, clock_hz: float = CLOCK_HZ,
                         counts_per_rev: int = COUNTS_PER_REV,
                         rpm_limit: float = THRUSTER_RPM_LIMIT) -> int:
    """Shaft speed -> signed LM629 velocity word (counts/sample x 65536), clamped.

    Parameters
    ----------
    rpm : float
        Signed speed, rev/min; clamped to +-min(rpm_limit, 3200), NaN -> 0.
    clock_hz : float
        LM629 clock, Hz.
    counts_per_rev : int
        Encoder counts per revolution (4 x lines).
    rpm_limit : float
        Extra, lower limit (never above ``THRUSTER_RPM_LIMIT``).

    Returns
    -------
    int
        Signed word; ``abs(word) <= velocity_word_limit(...)``. The sign is the
        direction (LTRJ carries the magnitude and the forward bit).
    """
    wmax = velocity_word_limit(clock_hz, counts_per_rev, rpm_limit)
    w = int(round(float(clamp_rpm(rpm, rpm_limit)) * _word_per_rpm(clock_hz, counts_per_rev)))
    return max(-wmax, min(wmax, w))


def velocity_word_to_rpm(word: int, clock_hz: float = CLOCK_HZ,
                         counts_per_rev: int = COUNTS_PER_REV) -> float:
    """Signed velocity word (counts/sample x 65536) -> rev/min."""
    return word / _word_per_rpm(clock_hz, counts_per_rev)


def rdrv_to_rpm(counts_per_sample: int, clock_hz: float = CLOCK_HZ,
                counts_per_rev: int = COUNTS_PER_REV) -> float:
    """RDRV reading (signed integer counts/sample) -> rev/min (117.2 RPM per count at 8 MHz)."""
    return velocity_word_to_rpm(counts_per_sample * 65536, clock_hz, counts_per_rev)


def accel_word(rpm_per_s: float, clock_hz: float = CLOCK_HZ,
               counts_per_rev: int = COUNTS_PER_REV) -> int:
    """Acceleration -> LM629 acceleration word (counts/sample^2 x 65536), at least 1.

    Raises
    ------
    ValueError
        Non-positive or non-finite acceleration.
    """
    if not (math.isfinite(rpm_per_s) and rpm_per_s > 0):
        raise ValueError(f"acceleration must be a positive finite rpm/s, got {rpm_per_s!r}")
    T = sample_period_s(clock_hz)
    w = rpm_per_s / 60.0 * counts_per_rev * T * T * 65536.0
    return int(max(1, min(MAX_TRAJ_WORD, round(w))))


# --------------------------------------------------------------------------- transactions

@dataclass(frozen=True)
class Transaction:
    """One host-port exchange with an LM629.

    Attributes
    ----------
    cmd : int
        Command byte (:class:`Cmd`); ``Cmd.RDSTAT`` = read the status port only.
    write : tuple of int
        16-bit data words written after the command, in order (32-bit values high word
        first).
    read : int
        Data words read after the command (the status byte is always read afterwards).

    Raises
    ------
    ValueError
        Unknown command, word out of 0..0xFFFF, or word counts that do not match the
        command (for LFIL and LTRJ, the count their control word implies).
    """

    cmd: int
    write: tuple[int, ...] = ()
    read: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "write", tuple(int(w) for w in self.write))
        try:
            cmd = Cmd(self.cmd)
        except ValueError:
            raise ValueError(f"unknown LM629 command 0x{self.cmd:02X}") from None
        for w in self.write:
            if not 0 <= w <= 0xFFFF:
                raise ValueError(f"data word {w} is not 16-bit")
        n_w = expected_write_words(cmd, self.write[0] if self.write else None)
        if n_w != len(self.write):
            raise ValueError(f"{cmd.name} takes {n_w} data words, got {len(self.write)}")
        if self.read != READ_WORDS.get(cmd, 0):
            raise ValueError(f"{cmd.name} reads {READ_WORDS.get(cmd, 0)} words, got {self.read}")


@dataclass(frozen=True)
class TransactionResult:
    """What came back from a :class:`Transaction`.

    Attributes
    ----------
    cmd : int
        The command byte.
    words : tuple of int
        Data words read (16-bit, high word first for 32-bit values).
    status : int
        Status byte read after the transaction.
    """

    cmd: int
    words: tuple[int, ...]
    status: int


def ltrj_data_words(control: int) -> int:
    """Data words an LTRJ control word announces (besides itself): 2 per loaded value."""
    c = int(control)
    return 2 * sum(bool(c & b) for b in (Traj.LOAD_ACCEL, Traj.LOAD_VELOCITY, Traj.LOAD_POSITION))


def lfil_data_words(control: int) -> int:
    """Data words an LFIL control word announces (besides itself): one per loaded gain."""
    return bin(int(control) & 0x0F).count("1")


def expected_write_words(cmd: int, first_word: int | None = None) -> int:
    """Total data words ``cmd`` takes; LFIL/LTRJ need their control word (``first_word``).

    For LFIL/LTRJ without a control word the answer is 1 (the control word itself).
    """
    c = Cmd(cmd)
    if c == Cmd.LFIL:
        return 1 + (lfil_data_words(first_word) if first_word is not None else 0)
    if c == Cmd.LTRJ:
        return 1 + (ltrj_data_words(first_word) if first_word is not None else 0)
    return WRITE_WORDS.get(c, 0)


def lfil_control_word(ds: int = 0, kp: bool = False, ki: bool = False, kd: bool = False,
                      il: bool = False) -> int:
    """LFIL control word: high byte = derivative sampling interval, bits 3..0 load kp, ki, kd, il."""
    if not 0 <= ds <= 0xFF:
        raise ValueError(f"derivative sampling interval ds must be 0..255, got {ds}")
    return (ds << 8) | (Filt.LOAD_KP * kp) | (Filt.LOAD_KI * ki) | (Filt.LOAD_KD * kd) | (Filt.LOAD_IL * il)


def lfil(kp: int | None = None, ki: int | None = None, kd: int | None = None,
         il: int | None = None, ds: int = 0) -> Transaction:
    """LFIL transaction loading the given gains (0..0x7FFF each), in the order kp, ki, kd, il.

    The derivative term is sampled every ``(ds + 1)`` sample periods. UDF applies it.
    """
    vals = [v for v in (kp, ki, kd, il) if v is not None]
    for v in vals:
        if not 0 <= int(v) <= 0x7FFF:
            raise ValueError(f"filter coefficient {v} is outside 0..0x7FFF")
    ctrl = lfil_control_word(ds, kp is not None, ki is not None, kd is not None, il is not None)
    return Transaction(Cmd.LFIL, (ctrl, *[int(v) for v in vals]))


def ltrj_control_word(*, forward: bool = False, velocity_mode: bool = False,
                      stop: str | None = None, load_accel: bool = False, rel_accel: bool = False,
                      load_velocity: bool = False, rel_velocity: bool = False,
                      load_position: bool = False, rel_position: bool = False) -> int:
    """LTRJ control word from named bits; ``stop`` is None, "smooth", "abrupt" or "off"."""
    stops = {None: 0, "smooth": Traj.STOP_SMOOTHLY, "abrupt": Traj.STOP_ABRUPTLY, "off": Traj.MOTOR_OFF}
    if stop not in stops:
        raise ValueError(f"stop must be one of {list(stops)}, got {stop!r}")
    w = int(stops[stop])
    for flag, bit in ((forward, Traj.FORWARD), (velocity_mode, Traj.VELOCITY_MODE),
                      (load_accel, Traj.LOAD_ACCEL), (rel_accel, Traj.REL_ACCEL),
                      (load_velocity, Traj.LOAD_VELOCITY), (rel_velocity, Traj.REL_VELOCITY),
                      (load_position, Traj.LOAD_POSITION), (rel_position, Traj.REL_POSITION)):
        if flag:
            w |= int(bit)
    return w


def ltrj(*, forward: bool = False, velocity_mode: bool = True, stop: str | None = None,
         accel: int | None = None, velocity: int | None = None, position: int | None = None,
         rel_accel: bool = False, rel_velocity: bool = False, rel_position: bool = False,
         velocity_cap: int | None = None) -> Transaction:
    """LTRJ transaction: control word, then acceleration, velocity, position (32-bit, high word first).

    Parameters
    ----------
    forward, velocity_mode : bool
        Direction (velocity mode only) and mode bits.
    stop : str, optional
        "smooth", "abrupt" or "off" (motor off); takes effect at STT.
    accel, velocity : int, optional
        Words (counts/sample^2 x 65536, counts/sample x 65536), 0..0x3FFFFFFF.
        ``velocity`` is a magnitude; it is capped at ``velocity_cap`` (default: the
        3200 RPM word at 8 MHz, 2000 counts/rev).
    position : int, optional
        Signed position, counts, in [-2**30, 2**30).
    """
    cap = velocity_word_limit() if velocity_cap is None else min(int(velocity_cap), MAX_TRAJ_WORD)
    ctrl = ltrj_control_word(forward=forward, velocity_mode=velocity_mode, stop=stop,
                             load_accel=accel is not None, rel_accel=rel_accel,
                             load_velocity=velocity is not None, rel_velocity=rel_velocity,
                             load_position=position is not None, rel_position=rel_position)
    words: list[int] = [ctrl]
    if accel is not None:
        if not 0 <= int(accel) <= MAX_TRAJ_WORD:
            raise ValueError(f"acceleration word {accel} outside 0..0x3FFFFFFF")
        words += split32(accel)
    if velocity is not None:
        if int(velocity) < 0:
            raise ValueError("velocity word is a magnitude; give the sign with forward=")
        words += split32(min(int(velocity), cap))
    if position is not None:
        if not -POSITION_SPAN <= int(position) < POSITION_SPAN:
            raise ValueError(f"position {position} outside [-2**30, 2**30)")
        words += split32(position)
    return Transaction(Cmd.LTRJ, tuple(words))


# --------------------------------------------------------------------------- host driver

class LM629Host:
    """Host-side driver for one LM629 axis: builds transactions, parses replies.

    Transport-agnostic: each method returns the list of :class:`Transaction` to run
    in order (over the bridge protocol, or on an :class:`LM629Chip` directly).

    Parameters
    ----------
    clock_hz : float
        LM629 clock, Hz (8 MHz: T = 256 us).
    counts_per_rev : int
        Encoder counts per revolution (500 lines x 4 = 2000).
    rpm_limit : float
        Speed limit, rev/min; never above ``THRUSTER_RPM_LIMIT`` whatever is given.
    """

    def __init__(self, clock_hz: float = CLOCK_HZ, counts_per_rev: int = COUNTS_PER_REV,
                 rpm_limit: float = THRUSTER_RPM_LIMIT) -> None:
        self.clock_hz = float(clock_hz)
        self.counts_per_rev = int(counts_per_rev)
        self.rpm_limit = _limit(rpm_limit)
        self.max_velocity_word = velocity_word_limit(self.clock_hz, self.counts_per_rev, self.rpm_limit)

    @property
    def sample_period_s(self) -> float:
        """T = 2048 / f_clk, s."""
        return sample_period_s(self.clock_hz)

    def velocity_word(self, rpm: float) -> int:
        """Clamped signed velocity word for ``rpm`` (see :func:`rpm_to_velocity_word`)."""
        return rpm_to_velocity_word(rpm, self.clock_hz, self.counts_per_rev, self.rpm_limit)

    def reset(self) -> list[Transaction]:
        """RESET: all registers to defaults, motor off (the chip is busy ~1.5 ms after)."""
        return [Transaction(Cmd.RESET)]

    def set_filter(self, kp: int = 30, ki: int = 0, kd: int = 100, il: int = 0,
                   ds: int = 0) -> list[Transaction]:
        """LFIL (all four coefficients) + UDF (apply). Defaults: thesis app. B gains."""
        return [lfil(kp, ki, kd, il, ds), Transaction(Cmd.UDF)]

    def set_acceleration(self, rpm_per_s: float = 50_000.0) -> list[Transaction]:
        """Load the velocity-mode acceleration (only while stopped: the chip refuses an
        STT after an acceleration change during motion)."""
        a = accel_word(rpm_per_s, self.clock_hz, self.counts_per_rev)
        return [ltrj(velocity_mode=True, accel=a, velocity_cap=self.max_velocity_word)]

    def set_position_error_limit(self, counts: int, stop_on_error: bool = False) -> list[Transaction]:
        """LPEI (flag only) or LPES (flag and motor off) at ``counts`` (0..0x7FFF)."""
        if not 0 <= counts <= 0x7FFF:
            raise ValueError(f"position error limit {counts} outside 0..0x7FFF")
        return [Transaction(Cmd.LPES if stop_on_error else Cmd.LPEI, (int(counts),))]

    def initialise(self, kp: int = 30, ki: int = 0, kd: int = 100, il: int = 0, ds: int = 0,
                   accel_rpm_s: float = 50_000.0, error_limit: int | None = None,
                   stop_on_error: bool = False) -> list[Transaction]:
        """Power-up sequence (datasheet SNVS781 p. 12): RESET, RSTI (clear the reset's
        flags), then filter (+UDF), optional error limit, acceleration. The motor stays
        off until the first :meth:`set_velocity`. Check the results with
        :meth:`check_initialise`: no RSTI comes after the configuration, so a command
        error it caused stays latched and is seen."""
        seq = self.reset() + self.clear_interrupts() + self.set_filter(kp, ki, kd, il, ds)
        if error_limit is not None:
            seq += self.set_position_error_limit(error_limit, stop_on_error)
        return seq + self.set_acceleration(accel_rpm_s)

    @staticmethod
    def check_initialise(results: Sequence[TransactionResult]) -> list[str]:
        """Problems in the results of :meth:`initialise`, in order (empty: all good).

        After RESET the status must read 0x84 or 0xC4 (motor off, trajectory complete,
        breakpoint either way; read once the reset's 1.5 ms busy time is over); after
        RSTI 0x80 or 0xC0; after every configuration command no command error.
        """
        out = []
        if not results or results[0].cmd != Cmd.RESET:
            return ["no RESET result"]
        if results[0].status not in RESET_STATUS:
            out.append(f"status 0x{results[0].status:02X} after RESET (want 0x84 or 0xC4)")
        if len(results) < 2 or results[1].cmd != Cmd.RSTI:
            return out + ["no RSTI result"]
        if results[1].status not in RSTI_STATUS:
            out.append(f"status 0x{results[1].status:02X} after RSTI (want 0x80 or 0xC0)")
        for r in results[2:]:
            if r.status & Status.COMMAND_ERROR:
                out.append(f"command error after {Cmd(r.cmd).name} (status 0x{r.status:02X})")
                break
        return out

    def set_velocity(self, rpm: float) -> list[Transaction]:
        """LTRJ (velocity mode, load velocity, forward bit = sign) + STT. Clamped; NaN -> 0."""
        w = self.velocity_word(rpm)
        return [ltrj(forward=w >= 0, velocity_mode=True, velocity=abs(w),
                     velocity_cap=self.max_velocity_word), Transaction(Cmd.STT)]

    def stop(self, mode: str = "off") -> list[Transaction]:
        """LTRJ stop + STT. ``mode``: "off" (motor off, coast), "abrupt" or "smooth"."""
        return [ltrj(velocity_mode=True, stop=mode), Transaction(Cmd.STT)]

    def clear_interrupts(self, keep: int = 0) -> list[Transaction]:
        """RSTI: clear the status flags whose bit is 0 in ``keep``."""
        return [Transaction(Cmd.RSTI, (int(keep) & 0xFFFF,))]

# --------------------------------------------------------------------------- emulator

@dataclass(frozen=True)
class MotorModel:
    """First-order DC motor + propeller seen through the H-bridge (emulator choice).

    d(omega)/dt = (duty * omega_max - omega) / tau, omega in counts/s.

    Attributes
    ----------
    no_load_rpm : float
        Steady speed at full PWM duty in water, rev/min (above the 3200 limit, so the
        limit is reachable).
    tau_s : float
        Mechanical time constant, s.
    """

    no_load_rpm: float = 3600.0
    tau_s: float = 0.01


class LM629Chip:
    """Behavioural LM629 + motor + 2000-count encoder, for the bench emulator.

    Port operations (what a bridge microcontroller does on the chip's parallel port):
    :meth:`write_command`, :meth:`write_data`, :meth:`read_data`, :meth:`read_status`;
    :meth:`transact` runs one :class:`Transaction` with them. Time only moves in
    :meth:`step`.

    Model, per sample period T = 2048/f_clk:

    1. Profile (velocity mode): the desired velocity ramps to the commanded one at the
       loaded acceleration (zero acceleration: it never changes, as on the chip) and
       the desired position integrates it (1/65536-count fixed point).
    2. Filter: e = desired - real position (clipped to 16 bits);
       u = kp e + kd (e(n') - e(n'-1)) + ki (S >> 8) (limited to +-il), where S is
       the 24-bit sum of e and n' is sampled every ds + 1 periods; u keeps its bottom
       16 bits (it wraps, as on the chip: ``wrap16``) and its top 8 bits (sign +
       7-bit magnitude) set the PWM duty in steps of 1/128.
    3. Motor: :class:`MotorModel`, integrated exactly over T; the encoder position is
       the integer part of the shaft angle in counts.

    Status bits:

    - busy: for ``reset_busy_s`` after RESET and ``command_busy_s`` after every other
      byte written. Writes while busy are ignored (counted in ``ignored_writes``) and
      reads return the stale port value, as on the chip; :meth:`transact` polls busy
      like a firmware.
    - command error: unknown or not emulated command, data written or read when none is due, a command
      left unfinished by the next one, a value out of range, STT after an acceleration
      change during motion, or a position-mode STT (position mode is not emulated).
    - trajectory complete: a stop has completed or the motor was switched off.
    - motor off: after RESET, a motor-off stop, or an excessive error under LPES.
    - excessive position error: |e| above the LPEI/LPES limit (or
      ``position_error_limit``).
    - wraparound: the position register passed +-2**30.

    Not emulated (:data:`NOT_EMULATED`, a command error here): index capture (SIP,
    RDIP), breakpoints (SBPA, SBPR), DFH, PORT8/PORT12, MSKI, RDSIGS, RDSUM, RDDP, and
    position mode; the index and breakpoint status bits stay 0.

    Parameters
    ----------
    clock_hz : float
        Chip clock, Hz.
    counts_per_rev : int
        Encoder counts per revolution.
    motor : MotorModel, optional
        Motor parameters.
    position_error_limit : int, optional
        Excessive-position-error threshold before any LPEI/LPES, counts.
    velocity_window : int
        Samples averaged by :meth:`velocity_rpm`.
    reset_busy_s, command_busy_s : float
        Busy time after RESET and after the command byte or the second byte of a data
        word, s (*chosen*: 1.5 ms, 20 us).
    wrap16 : bool
        Filter output wraps to 16 bits as on the chip (default); False saturates it.
    """

    def __init__(self, clock_hz: float = CLOCK_HZ, counts_per_rev: int = COUNTS_PER_REV,
                 motor: MotorModel | None = None, position_error_limit: int | None = None,
                 velocity_window: int = 16, reset_busy_s: float = 1.5e-3,
                 command_busy_s: float = 20e-6, wrap16: bool = True) -> None:
        self.wrap16 = bool(wrap16)
        self.clock_hz = float(clock_hz)
        self.counts_per_rev = int(counts_per_rev)
        self.T = sample_period_s(self.clock_hz)
        self.motor = motor or MotorModel()
        self._initial_error_limit = position_error_limit
        self.reset_busy_s = reset_busy_s
        self.command_busy_s = command_busy_s
        self._omega_max = self.motor.no_load_rpm / 60.0 * self.counts_per_rev  # counts/s
        self._a = math.exp(-self.T / self.motor.tau_s)
        self.time_s = 0.0
        self._samples = 0
        self.angle = 0.0          # shaft angle since power-up, counts (float)
        self.omega = 0.0          # shaft speed, counts/s
        self.ignored_writes = 0
        self._hist: deque[int] = deque(maxlen=max(1, int(velocity_window)) + 1)
        self._hw_reset()
        self._busy_until = 0.0

    # ---- state
    def _hw_reset(self) -> None:
        self._home = math.floor(self.angle)
        self.p = 0                      # real position, counts (unwrapped, from home)
        self.p_des_fx = 0               # desired position x 65536
        self.v_des = 0                  # desired velocity word (signed)
        self.v_target = 0               # commanded velocity word (signed)
        self._v_mag = 0                 # loaded velocity magnitude word
        self.accel = 0                  # active acceleration word
        self.kp = self.ki = self.kd = self.il = 0
        self.ds = 0
        self._filt_pending = (0, 0, 0, 0, 0)
        self._traj_ctrl = 0
        self._traj_pending: dict[str, int] = {}
        self._accel_loaded = False
        self.motor_off = True
        self.velocity_mode = False
        self.forward = False
        self.on_target = True
        self._stopping = False
        self.flags = int(Status.TRAJECTORY_COMPLETE)
        self.error_limit = self._initial_error_limit
        self.stop_on_error = False
        self._e_prev_d = 0
        self._d_term = 0
        self.i_sum = 0
        self.i_term = 0
        self.drive = 0.0
        self.rdrv = 0
        self._cmd: Cmd | None = None
        self._want_words = 0
        self._words: list[int] = []
        self._reads: deque[int] = deque()
        self._port = 0
        self._hist.clear()
        self._hist.append(self.p)

    @property
    def busy(self) -> bool:
        """True while the chip ignores the host port."""
        return self.time_s < self._busy_until - 1e-12

    @property
    def busy_remaining_s(self) -> float:
        """Time until the busy bit clears, s."""
        return max(0.0, self._busy_until - self.time_s)

    @property
    def status(self) -> int:
        """Status byte (what RDSTAT returns)."""
        s = self.flags & 0x7E
        if self.motor_off:
            s |= Status.MOTOR_OFF
        if self.busy:
            s |= Status.BUSY
        return int(s)

    @property
    def position(self) -> int:
        """Real position register, counts, wrapped to [-2**30, 2**30)."""
        return _wrap(self.p)

    @property
    def shaft_rpm(self) -> float:
        """True shaft speed of the motor model, rev/min (ground truth, not a chip register)."""
        return self.omega / self.counts_per_rev * 60.0

    def velocity_rpm(self) -> float:
        """Encoder velocity over the last ``velocity_window`` samples, rev/min.

        This is what the host can measure (RDRV itself gives one sample: 117 RPM steps).
        """
        n = len(self._hist) - 1
        if n <= 0:
            return 0.0
        cps = (self._hist[-1] - self._hist[0]) / n
        return cps / self.counts_per_rev / self.T * 60.0

    # ---- host port
    def read_status(self) -> int:
        """RDSTAT: the status byte (allowed at any time, busy or not)."""
        return self.status

    def write_command(self, cmd: int) -> None:
        """Write a byte to the command port."""
        if self.busy:
            self.ignored_writes += 1
            return
        if self._cmd is not None and self._want_words:
            self._error()                      # previous command left unfinished
        self._cmd, self._want_words, self._words = None, 0, []
        self._reads.clear()
        try:
            c = Cmd(cmd)
        except ValueError:
            self._error()
            return
        if c == Cmd.RDSTAT or c in NOT_EMULATED:
            self._error()                      # not a command byte, or not emulated
            return
        self._busy_until = self.time_s + (self.reset_busy_s if c == Cmd.RESET else self.command_busy_s)
        if c in READ_WORDS:
            self._reads.extend(self._read_register(c))
        elif expected_write_words(c) == 0:
            self._execute(c, [])
        else:
            self._cmd, self._want_words = c, expected_write_words(c)

    def write_data(self, word: int) -> None:
        """Write a 16-bit word to the data port."""
        if self.busy:
            self.ignored_writes += 1
            return
        if self._cmd is None or self._want_words == 0:
            self._error()
            return
        self._busy_until = self.time_s + self.command_busy_s
        self._words.append(int(word) & 0xFFFF)
        if len(self._words) == 1 and self._cmd in (Cmd.LFIL, Cmd.LTRJ):
            self._want_words = expected_write_words(self._cmd, self._words[0])
        if len(self._words) >= self._want_words:
            c, words = self._cmd, self._words
            self._cmd, self._want_words, self._words = None, 0, []
            self._execute(c, words)

    def read_data(self) -> int:
        """Read a 16-bit word from the data port."""
        if self.busy:
            return self._port
        if not self._reads:
            self._error()
            return 0
        self._port = self._reads.popleft()
        return self._port

    def wait_ready(self) -> None:
        """Let time pass until the busy bit clears (a firmware polling RDSTAT)."""
        if self.busy:
            self.step(self.busy_remaining_s)

    def transact(self, txn: Transaction) -> TransactionResult:
        """Run one transaction as a bridge firmware does: wait for not-busy before the
        command byte and before every data word (the chip raises busy after the command
        byte and after the second byte of each word: the handshake is per byte pair),
        then, once busy is clear, read the status byte.

        Time advances by the busy waits (``command_busy_s`` per command byte and word,
        and ``reset_busy_s`` after RESET: the status after a RESET is the one the
        start-up checks, 0x84 or 0xC4).
        """
        if txn.cmd == Cmd.RDSTAT:
            return TransactionResult(txn.cmd, (), self.read_status())
        self.wait_ready()
        self.write_command(txn.cmd)
        for w in txn.write:
            self.wait_ready()
            self.write_data(w)
        words = []
        for _ in range(txn.read):
            self.wait_ready()
            words.append(self.read_data())
        self.wait_ready()
        return TransactionResult(txn.cmd, tuple(words), self.read_status())

    def run(self, txns: Iterable[Transaction]) -> list[TransactionResult]:
        """Run transactions in order with :meth:`transact`; returns their results."""
        return [self.transact(t) for t in txns]

    # ---- command execution
    def _error(self) -> None:
        self.flags |= Status.COMMAND_ERROR

    def _read_register(self, c: Cmd) -> list[int]:
        if c == Cmd.RDRV:
            return [self.rdrv & 0xFFFF]
        if c == Cmd.RDDV:
            return list(split32(self.v_des))
        return list(split32(self.position))   # RDRP

    def _execute(self, c: Cmd, w: list[int]) -> None:
        if c == Cmd.RESET:
            self._hw_reset()
        elif c == Cmd.STT:
            self._stt()
        elif c == Cmd.UDF:
            self.ds, self.kp, self.ki, self.kd, self.il = self._filt_pending
        elif c in (Cmd.LPEI, Cmd.LPES):
            if w[0] > 0x7FFF:
                self._error()
                return
            self.error_limit, self.stop_on_error = w[0], c == Cmd.LPES
        elif c == Cmd.RSTI:
            self.flags &= w[0] | ~0x7E
        elif c == Cmd.LFIL:
            self._lfil(w)
        elif c == Cmd.LTRJ:
            self._ltrj(w)

    def _lfil(self, w: list[int]) -> None:
        ctrl, vals = w[0], list(w[1:])
        ds, kp, ki, kd, il = self._filt_pending
        for bit in (Filt.LOAD_KP, Filt.LOAD_KI, Filt.LOAD_KD, Filt.LOAD_IL):
            if ctrl & bit:
                v = vals.pop(0)
                if v > 0x7FFF:
                    self._error()
                    return
                if bit == Filt.LOAD_KP:
                    kp = v
                elif bit == Filt.LOAD_KI:
                    ki = v
                elif bit == Filt.LOAD_KD:
                    kd = v
                else:
                    il = v
        self._filt_pending = (ctrl >> 8, kp, ki, kd, il)

    def _ltrj(self, w: list[int]) -> None:
        ctrl = w[0]
        vals = [join32(w[i], w[i + 1], signed=False) for i in range(1, len(w), 2)]
        pend: dict[str, int] = {}
        for bit, rel, name in ((Traj.LOAD_ACCEL, Traj.REL_ACCEL, "accel"),
                               (Traj.LOAD_VELOCITY, Traj.REL_VELOCITY, "velocity"),
                               (Traj.LOAD_POSITION, Traj.REL_POSITION, "position")):
            if ctrl & bit:
                v = vals.pop(0)
                if name == "position":
                    v = join32(*split32(v))
                    if not -POSITION_SPAN <= v < POSITION_SPAN:
                        self._error()
                        return
                elif v > MAX_TRAJ_WORD:
                    self._error()
                    return
                pend[name] = v
                pend[name + "_rel"] = int(bool(ctrl & rel))
        self._traj_ctrl = ctrl
        self._traj_pending.update(pend)
        if "accel" in pend:
            self._accel_loaded = True

    def _stt(self) -> None:
        ctrl = self._traj_ctrl
        moving = not self.motor_off and not self.on_target
        if self._accel_loaded and moving:
            self._error()                      # acceleration changed during motion
            return
        if not (ctrl & (Traj.MOTOR_OFF | Traj.STOP_ABRUPTLY | Traj.STOP_SMOOTHLY)) \
                and not ctrl & Traj.VELOCITY_MODE:
            self._error()                      # position mode: not emulated
            return
        pend, self._traj_pending = self._traj_pending, {}
        if "accel" in pend:
            self.accel = self.accel + pend["accel"] if pend["accel_rel"] else pend["accel"]
            self.accel = max(0, min(MAX_TRAJ_WORD, self.accel))
        self._accel_loaded = False
        if "velocity" in pend:
            mag = pend["velocity"]
            if pend["velocity_rel"]:
                mag = self._v_mag + mag
            self._v_mag = min(mag, MAX_TRAJ_WORD)
        self.velocity_mode = bool(ctrl & Traj.VELOCITY_MODE)
        self.on_target = False
        if ctrl & Traj.MOTOR_OFF:
            self._motor_off()
            return
        if ctrl & Traj.STOP_ABRUPTLY:
            self.v_target = self.v_des = 0
            self._stopping = True
            return
        if ctrl & Traj.STOP_SMOOTHLY:
            self.v_target = 0
            self._stopping = True
            return
        self.forward = bool(ctrl & Traj.FORWARD)
        mag = self._v_mag
        if self.motor_off:
            self.p_des_fx = self.p << 16
            self.v_des = 0
        self.motor_off = False
        self._stopping = False
        self.v_target = mag if self.forward else -mag

    def _motor_off(self) -> None:
        was_on = not self.motor_off
        self.motor_off = True
        self.drive = 0.0
        self.v_target = self.v_des = 0
        self._stopping = False
        self.on_target = True
        if was_on:
            self.flags |= Status.TRAJECTORY_COMPLETE

    # ---- time
    def step(self, dt: float) -> None:
        """Advance time by ``dt`` seconds (runs every sample period that falls due)."""
        if not (math.isfinite(dt) and dt >= 0):
            raise ValueError(f"dt must be a finite non-negative time, got {dt!r}")
        self.time_s += dt
        due = int(math.floor(self.time_s / self.T + 1e-9))
        for _ in range(due - self._samples):
            self._sample()
        self._samples = max(self._samples, due)

    def _sample(self) -> None:
        # 1. profile generator
        if self.motor_off:
            self.p_des_fx = self.p << 16
        else:
            if self.v_des != self.v_target and self.accel > 0:
                if self.v_des < self.v_target:
                    self.v_des = min(self.v_des + self.accel, self.v_target)
                else:
                    self.v_des = max(self.v_des - self.accel, self.v_target)
            self.p_des_fx += self.v_des
            if self._stopping and self.v_des == 0:
                self._stopping = False
                self.on_target = True
                self.flags |= Status.TRAJECTORY_COMPLETE
        # 2. PID filter
        e = (self.p_des_fx >> 16) - self.p
        if self.error_limit is not None and abs(e) > self.error_limit:
            self.flags |= Status.POSITION_ERROR
            if self.stop_on_error and not self.motor_off:
                self._motor_off()
        e = max(-0x8000, min(0x7FFF, e))
        if self._samples % (self.ds + 1) == 0:
            self._d_term = e - self._e_prev_d
            self._e_prev_d = e
        if self.motor_off:
            self.i_sum = 0
            self.i_term = 0
            self.drive = 0.0
        else:
            # The chip's arithmetic (datasheet SNVS781 p. 19-20): the integration sum is
            # 24 bits; the integral term is ki * (sum >> 8), limited to +-il; the filter
            # output keeps only the bottom 16 bits of kp e + kd de + integral, so it wraps
            # (with kp = 30 past |e| = 1,092 counts the drive reverses: integrator and
            # error wind-up are the host's to avoid). wrap16=False saturates instead.
            self.i_sum = max(-(1 << 23), min((1 << 23) - 1, self.i_sum + e))
            self.i_term = max(-self.il, min(self.il, self.ki * (self.i_sum >> 8)))
            u = self.kp * e + self.kd * self._d_term + self.i_term
            u = to_s16(u) if self.wrap16 else max(-0x8000, min(0x7FFF, u))
            mag = min(abs(u) >> 8, 127)        # top 8 bits: sign + 7-bit PWM magnitude
            self.drive = math.copysign(mag / 128.0, u) if mag else 0.0
        # 3. motor, exact over one period
        w_inf = self.drive * self._omega_max
        d0 = self.omega - w_inf
        self.angle += w_inf * self.T + d0 * self.motor.tau_s * (1.0 - self._a)
        self.omega = w_inf + d0 * self._a
        old_p = self.p
        self.p = math.floor(self.angle) - self._home
        self.rdrv = self.p - old_p
        if (old_p + POSITION_SPAN) >> 31 != (self.p + POSITION_SPAN) >> 31:
            self.flags |= Status.WRAPAROUND
        self._hist.append(self.p)
        self._samples += 1


def _wrap(p: int) -> int:
    return ((p + POSITION_SPAN) % (2 * POSITION_SPAN)) - POSITION_SPAN
