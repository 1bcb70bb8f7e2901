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
from dataclasses import dataclass
from enum import IntEnum, IntFlag
from typing import Sequence

from star_twin.core.config import THRUSTER_RPM_LIMIT, clamp_rpm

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
