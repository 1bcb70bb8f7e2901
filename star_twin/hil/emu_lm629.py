"""Emulator: a behavioural LM629 (chip, motor and encoder) for the bench.

The chip's side of ``lm629`` (command set, words and scaling live there): the same port
operations and :class:`~star_twin.hil.lm629.Transaction` objects a bridge firmware
uses, a first-order motor and a 2000-count encoder, with the chip's filter arithmetic.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Iterable

from star_twin.hil.lm629 import (CLOCK_HZ, COUNTS_PER_REV, MAX_TRAJ_WORD, POSITION_SPAN, READ_WORDS, Cmd,
                                 Filt, Status, Traj, Transaction, TransactionResult, expected_write_words,
                                 join32, sample_period_s, split32, to_s16)

#: Commands the emulator (:class:`LM629Chip`) does not model: velocity-mode PD with the
#: thesis gains never uses them; writing one is a command error there.
NOT_EMULATED = frozenset({Cmd.DFH, Cmd.SIP, Cmd.PORT8, Cmd.PORT12, Cmd.MSKI, Cmd.SBPA, Cmd.SBPR,
                          Cmd.RDSIGS, Cmd.RDSUM, Cmd.RDDP, Cmd.RDIP})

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
