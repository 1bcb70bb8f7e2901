"""Host <-> LM629 bridge: payloads carried in codec DATA/ACK frames, and the bridge's logic.

The bridge microcontroller sits on the parallel host ports of 8 LM629s (axis 0..7 =
thrusters T1..T8) and on a 12-bit A/D with the 3 rate gyros. The host sends one
request per DATA frame; the bridge answers in the ACK payload (``hil/PROTOCOL.md``).
One control cycle is one round trip: :class:`SetVelocities` (all 8 axes) answered by
:class:`CycleStatus` (status, RDRV, position of every axis and the 3 A/D channels).

All integers are big-endian. Requests have ids 0x01..0x04, replies 0x81, 0x82, 0x84.

:class:`BridgeCore` is the bridge firmware as a pure state machine (no I/O, clock
passed in) over 8 :class:`~star_twin.hil.lm629.LM629Chip`; it stops every motor by
itself when no valid frame has come from the host for ``heartbeat_timeout``.
:class:`BridgeNode` wraps it with a codec :class:`~star_twin.hil.codec.Endpoint`:
bytes in, bytes out, for the bench emulator.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Callable, Sequence, Union

import numpy as np

from star_twin.config import THRUSTER_RPM_LIMIT
from star_twin.hil.codec import Endpoint, Event, PayloadError, PeerSync
from star_twin.hil.lm629 import (CLOCK_HZ, COUNTS_PER_REV, FAULT_BITS, POSITION_SPAN, Cmd,
                                 LM629Chip, LM629Host, Traj, Transaction, TransactionResult,
                                 join32, ltrj, rdrv_to_rpm, rpm_to_velocity_word, split32,
                                 status_events, to_s16, velocity_word_limit)
from star_twin.ports import N_THRUSTERS

N_AXES = N_THRUSTERS
N_ADC = 3
ADC_MAX = 4095

# request ids
MSG_TRANSACT = 0x01
MSG_SET_VELOCITIES = 0x02
MSG_READ_STATUS = 0x03
MSG_READ_ADC = 0x04
# reply ids
MSG_TRANSACT_REPLY = 0x81
MSG_CYCLE_STATUS = 0x82
MSG_ADC = 0x84

# CycleStatus.flags (bits 1 and 3 are reserved: 0)
FLAG_FAILSAFE = 0x01     # the watchdog stopped the motors since the last status reply
FLAG_CLAMPED = 0x04      # a velocity in this request was clamped to the limit

# AxisResult.result
RESULT_BUSY_TIMEOUT = 0x01
RESULT_CLAMPED = 0x02
RESULT_REFUSED = 0x04
RESULT_NO_AXIS = 0x08


# --------------------------------------------------------------------------- rate sensors

@dataclass(frozen=True)
class RateScale:
    """Rate-gyro A/D scaling: rate = (counts - zero_counts) * rad_s_per_count.

    Attributes
    ----------
    rad_s_per_count : float
        Scale, rad/s per count (default 1/1024: +-2 rad/s over the 12-bit range;
        *chosen*, calibrate per sensor).
    zero_counts : tuple of 3 float
        Count at zero rate for p, q, r (mid-scale 2048 by default).
    """

    rad_s_per_count: float = 1.0 / 1024.0
    zero_counts: tuple[float, float, float] = (2048.0, 2048.0, 2048.0)


def counts_to_rad_s(counts: Sequence[int], scale: RateScale = RateScale()) -> np.ndarray:
    """A/D counts (p, q, r), shape (3,) -> body rates, shape (3,), rad/s."""
    c = np.asarray(counts, dtype=float).reshape(N_ADC)
    return (c - np.asarray(scale.zero_counts)) * scale.rad_s_per_count


def rad_s_to_counts(pqr: Sequence[float], scale: RateScale = RateScale()) -> tuple[int, int, int]:
    """Body rates, shape (3,), rad/s -> A/D counts (rounded, clipped to 0..4095, NaN -> zero)."""
    r = np.nan_to_num(np.asarray(pqr, dtype=float).reshape(N_ADC), nan=0.0)
    c = np.rint(np.asarray(scale.zero_counts) + r / scale.rad_s_per_count)
    return tuple(int(x) for x in np.clip(c, 0, ADC_MAX))


# --------------------------------------------------------------------------- messages

@dataclass(frozen=True)
class AxisTransaction:
    """An LM629 transaction addressed to axis 0..7."""

    axis: int
    txn: Transaction


@dataclass(frozen=True)
class Transact:
    """Run LM629 transactions in order (any axes). Reply: :class:`TransactReply`."""

    items: tuple[AxisTransaction, ...]

    @classmethod
    def for_axis(cls, axis: int, txns: Sequence[Transaction]) -> "Transact":
        """All of ``txns`` (e.g. from :class:`LM629Host`) on one axis."""
        return cls(tuple(AxisTransaction(axis, t) for t in txns))

    @classmethod
    def for_all(cls, txns: Sequence[Transaction], n_axes: int = N_AXES) -> "Transact":
        """The same transactions on every axis, axis by axis."""
        return cls(tuple(AxisTransaction(a, t) for a in range(n_axes) for t in txns))


@dataclass(frozen=True)
class SetVelocities:
    """One control cycle's velocity commands. Reply: :class:`CycleStatus`.

    Attributes
    ----------
    words : tuple of 8 int
        Signed LM629 velocity words (counts/sample x 65536; sign = direction), one per
        axis; the bridge clamps each to the 3200 RPM word again.
    mask : int
        Bit i set = apply ``words[i]`` to axis i (others untouched).
    """

    words: tuple[int, ...]
    mask: int = 0xFF

    @classmethod
    def from_rpm(cls, rpm: Sequence[float] | np.ndarray, clock_hz: float = CLOCK_HZ,
                 counts_per_rev: int = COUNTS_PER_REV, rpm_limit: float = THRUSTER_RPM_LIMIT,
                 mask: int = 0xFF) -> "SetVelocities":
        """From shaft speeds, shape (8,), rev/min; clamped to +-min(rpm_limit, 3200), NaN -> 0."""
        r = np.asarray(rpm, dtype=float).reshape(-1)
        if r.shape != (N_AXES,):
            raise ValueError(f"need {N_AXES} speeds, got shape {np.shape(rpm)}")
        return cls(tuple(rpm_to_velocity_word(x, clock_hz, counts_per_rev, rpm_limit) for x in r), mask)


@dataclass(frozen=True)
class ReadStatus:
    """Read every axis and the A/D without commanding anything. Reply: :class:`CycleStatus`."""


@dataclass(frozen=True)
class ReadAdc:
    """Read the 3 rate-gyro channels. Reply: :class:`AdcReading`."""


@dataclass(frozen=True)
class AxisResult:
    """Result of one :class:`AxisTransaction`.

    Attributes
    ----------
    axis, cmd : int
        Echo of the request.
    result : int
        RESULT_* bits (0 = relayed as given).
    status : int
        LM629 status byte after the transaction.
    words : tuple of int
        Data words read.
    """

    axis: int
    cmd: int
    result: int
    status: int
    words: tuple[int, ...] = ()

    def as_result(self) -> TransactionResult:
        """The :class:`TransactionResult` the host driver's parsers take."""
        return TransactionResult(self.cmd, self.words, self.status)


@dataclass(frozen=True)
class TransactReply:
    """Results of a :class:`Transact`, in request order."""

    results: tuple[AxisResult, ...]


@dataclass(frozen=True)
class CycleStatus:
    """Every axis and the A/D, sampled by the bridge at ``t_us``.

    Attributes
    ----------
    t_us : int
        Bridge clock, us since boot (u64).
    flags : int
        FLAG_* bits.
    status : tuple of 8 int
        LM629 status bytes.
    rdrv : tuple of 8 int
        Real velocity, signed integer counts/sample (RDRV).
    position : tuple of 8 int
        Real position, counts (RDRP), in [-2**30, 2**30).
    adc : tuple of 3 int
        Rate-gyro counts p, q, r, 0..4095.
    """

    t_us: int
    flags: int
    status: tuple[int, ...]
    rdrv: tuple[int, ...]
    position: tuple[int, ...]
    adc: tuple[int, ...]

    def rpm_rdrv(self, clock_hz: float = CLOCK_HZ, counts_per_rev: int = COUNTS_PER_REV) -> np.ndarray:
        """Speeds from RDRV, shape (8,), rev/min (one-sample resolution: 117 RPM)."""
        return np.array([rdrv_to_rpm(v, clock_hz, counts_per_rev) for v in self.rdrv])

    def rates(self, scale: RateScale = RateScale()) -> np.ndarray:
        """Body rates (p, q, r), shape (3,), rad/s."""
        return counts_to_rad_s(self.adc, scale)

    def faults(self) -> tuple[str, ...]:
        """Fault strings for ``ThrusterState.faults`` (e.g. ``"T3: excessive position error"``)."""
        out = []
        for i, s in enumerate(self.status):
            for name in status_events(s & FAULT_BITS):
                out.append(f"T{i + 1}: {name}")
        if self.flags & FLAG_FAILSAFE:
            out.append("bridge: failsafe stop (no heartbeat)")
        return tuple(out)


@dataclass(frozen=True)
class AdcReading:
    """Rate-gyro counts p, q, r (0..4095) at bridge time ``t_us``."""

    t_us: int
    counts: tuple[int, int, int]


BridgeRequest = Union[Transact, SetVelocities, ReadStatus, ReadAdc]
BridgeReply = Union[TransactReply, CycleStatus, AdcReading]


def rpm_between(prev: CycleStatus, cur: CycleStatus,
                counts_per_rev: int = COUNTS_PER_REV) -> np.ndarray:
    """Mean speeds between two status replies from the positions, shape (8,), rev/min.

    Far finer than RDRV (0.1 s at 1000 RPM = 3333 counts). Handles the +-2**30 wrap.
    """
    dt = (cur.t_us - prev.t_us) * 1e-6
    if dt <= 0:
        raise ValueError("status replies must be in time order")
    span = 2 * POSITION_SPAN
    d = np.array([((b - a + POSITION_SPAN) % span) - POSITION_SPAN
                  for a, b in zip(prev.position, cur.position)], dtype=float)
    return d / counts_per_rev / dt * 60.0


# --------------------------------------------------------------------------- encode / decode

_AXIS = struct.Struct(">Bhi")
_ADC = struct.Struct(">3H")


def encode_request(req: BridgeRequest) -> bytes:
    """Request dataclass -> DATA payload bytes.

    Raises
    ------
    ValueError
        Fields out of range (axis, word sizes, mask, stop mode).
    """
    if isinstance(req, Transact):
        if not 0 < len(req.items) <= 255:
            raise ValueError(f"a Transact holds 1..255 transactions, got {len(req.items)}")
        out = bytearray((MSG_TRANSACT, len(req.items)))
        for it in req.items:
            if not 0 <= it.axis < N_AXES:
                raise ValueError(f"axis {it.axis} outside 0..{N_AXES - 1}")
            t = it.txn
            out += bytes((it.axis, int(t.cmd), len(t.write), t.read))
            out += struct.pack(f">{len(t.write)}H", *t.write)
        return bytes(out)
    if isinstance(req, SetVelocities):
        if len(req.words) != N_AXES:
            raise ValueError(f"need {N_AXES} velocity words, got {len(req.words)}")
        if not 0 <= req.mask <= 0xFF:
            raise ValueError(f"mask {req.mask} is not 8-bit")
        return struct.pack(f">BB{N_AXES}i", MSG_SET_VELOCITIES, req.mask, *req.words)
    for cls, mid in ((ReadStatus, MSG_READ_STATUS), (ReadAdc, MSG_READ_ADC)):
        if isinstance(req, cls):
            return bytes((mid,))
    raise TypeError(f"not a bridge request: {req!r}")


def decode_request(payload: bytes) -> BridgeRequest:
    """DATA payload bytes -> request dataclass.

    Raises
    ------
    PayloadError
        Unknown id, wrong length, or invalid contents.
    """
    p = bytes(payload)
    if not p:
        raise PayloadError("empty bridge request")
    mid = p[0]
    if mid == MSG_TRANSACT:
        if len(p) < 2 or p[1] == 0:
            raise PayloadError("TRANSACT without transactions")
        n, i, items = p[1], 2, []
        for _ in range(n):
            if i + 4 > len(p):
                raise PayloadError("TRANSACT truncated")
            axis, cmd, nw, nr = p[i:i + 4]
            i += 4
            if i + 2 * nw > len(p):
                raise PayloadError("TRANSACT data words truncated")
            words = struct.unpack_from(f">{nw}H", p, i)
            i += 2 * nw
            if axis >= N_AXES:
                raise PayloadError(f"axis {axis} outside 0..{N_AXES - 1}")
            try:
                items.append(AxisTransaction(axis, Transaction(cmd, words, nr)))
            except ValueError as err:
                raise PayloadError(f"bad transaction for axis {axis}: {err}") from None
        if i != len(p):
            raise PayloadError(f"TRANSACT has {len(p) - i} trailing bytes")
        return Transact(tuple(items))
    if mid == MSG_SET_VELOCITIES:
        if len(p) != 2 + 4 * N_AXES:
            raise PayloadError(f"SET_VELOCITIES must be {2 + 4 * N_AXES} bytes, got {len(p)}")
        vals = struct.unpack(f">BB{N_AXES}i", p)
        return SetVelocities(tuple(vals[2:]), vals[1])
    simple = {MSG_READ_STATUS: ReadStatus, MSG_READ_ADC: ReadAdc}
    if mid in simple:
        if len(p) != 1:
            raise PayloadError(f"request 0x{mid:02X} takes no data, got {len(p) - 1} bytes")
        return simple[mid]()
    raise PayloadError(f"unknown bridge request id 0x{mid:02X}")


def encode_reply(rep: BridgeReply) -> bytes:
    """Reply dataclass -> ACK payload bytes."""
    if isinstance(rep, TransactReply):
        out = bytearray((MSG_TRANSACT_REPLY, len(rep.results)))
        for r in rep.results:
            out += bytes((r.axis, int(r.cmd), r.result, r.status, len(r.words)))
            out += struct.pack(f">{len(r.words)}H", *r.words)
        return bytes(out)
    if isinstance(rep, CycleStatus):
        if not (len(rep.status) == len(rep.rdrv) == len(rep.position) == N_AXES and len(rep.adc) == N_ADC):
            raise ValueError("CycleStatus needs 8 status, rdrv, position and 3 adc values")
        out = bytearray(struct.pack(">BQB", MSG_CYCLE_STATUS, rep.t_us, rep.flags))
        for s, v, x in zip(rep.status, rep.rdrv, rep.position):
            out += _AXIS.pack(s, max(-0x8000, min(0x7FFF, v)), x)
        out += _ADC.pack(*rep.adc)
        return bytes(out)
    if isinstance(rep, AdcReading):
        return struct.pack(">BQ3H", MSG_ADC, rep.t_us, *rep.counts)
    raise TypeError(f"not a bridge reply: {rep!r}")


CYCLE_STATUS_SIZE = 1 + 8 + 1 + N_AXES * _AXIS.size + _ADC.size


def decode_reply(payload: bytes) -> BridgeReply:
    """ACK payload bytes -> reply dataclass.

    Raises
    ------
    PayloadError
        Unknown id, wrong length, or A/D counts above 4095.
    """
    p = bytes(payload)
    if not p:
        raise PayloadError("empty bridge reply")
    mid = p[0]
    if mid == MSG_TRANSACT_REPLY:
        if len(p) < 2:
            raise PayloadError("TRANSACT_REPLY truncated")
        n, i, res = p[1], 2, []
        for _ in range(n):
            if i + 5 > len(p):
                raise PayloadError("TRANSACT_REPLY truncated")
            axis, cmd, result, status, nr = p[i:i + 5]
            i += 5
            if i + 2 * nr > len(p):
                raise PayloadError("TRANSACT_REPLY words truncated")
            res.append(AxisResult(axis, cmd, result, status, struct.unpack_from(f">{nr}H", p, i)))
            i += 2 * nr
        if i != len(p):
            raise PayloadError(f"TRANSACT_REPLY has {len(p) - i} trailing bytes")
        return TransactReply(tuple(res))
    if mid == MSG_CYCLE_STATUS:
        if len(p) != CYCLE_STATUS_SIZE:
            raise PayloadError(f"CYCLE_STATUS must be {CYCLE_STATUS_SIZE} bytes, got {len(p)}")
        t_us, flags = struct.unpack_from(">QB", p, 1)
        axes = [_AXIS.unpack_from(p, 10 + k * _AXIS.size) for k in range(N_AXES)]
        adc = _ADC.unpack_from(p, 10 + N_AXES * _AXIS.size)
        _check_adc(adc)
        return CycleStatus(t_us, flags, tuple(a[0] for a in axes), tuple(a[1] for a in axes),
                           tuple(a[2] for a in axes), tuple(adc))
    if mid == MSG_ADC:
        if len(p) != 15:
            raise PayloadError(f"ADC reply must be 15 bytes, got {len(p)}")
        _, t_us, *counts = struct.unpack(">BQ3H", p)
        _check_adc(counts)
        return AdcReading(t_us, tuple(counts))
    raise PayloadError(f"unknown bridge reply id 0x{mid:02X}")


def _check_adc(counts: Sequence[int]) -> None:
    if any(c > ADC_MAX for c in counts):
        raise PayloadError(f"A/D counts {tuple(counts)} exceed the 12-bit range")


# --------------------------------------------------------------------------- bridge firmware

class BridgeCore:
    """The bridge firmware as a pure state machine over 8 emulated LM629s.

    Inputs: decoded requests (:meth:`handle`) or payloads (:meth:`handle_payload`),
    host liveness (:meth:`heartbeat`: any valid frame from the host) and time
    (:meth:`tick`). Outputs: replies. No I/O; ``now`` is the caller's clock, s.

    Failsafe: when no heartbeat arrived for ``heartbeat_timeout`` (after the first
    one), every motor is switched off (LTRJ motor-off + STT) at exactly
    ``last_heartbeat + heartbeat_timeout`` on the chips' time line. The motors stay off
    until the host commands them again; the next status reply carries FLAG_FAILSAFE.

    Safety: every velocity the bridge relays is clamped to the 3200 RPM word
    (``SetVelocities`` and the velocity word of any LTRJ in a ``Transact``), and LTRJ
    with relative velocity is refused.

    Parameters
    ----------
    chips : sequence of LM629Chip, optional
        One per axis (8 fresh chips by default). ``None`` entries are unfitted axes.
    heartbeat_timeout : float
        Watchdog time, s.
    adc : callable, optional
        ``adc(now) -> (p, q, r)`` counts 0..4095 (default: zero rate, mid-scale).
    clock_hz, counts_per_rev : float, int
        LM629 clock and encoder resolution (for the velocity clamp).
    busy_timeout_s : float
        Longest busy-wait on a chip before a transaction is given up, s.
    t0 : float
        Caller's time at which the chips' clocks read 0, s.
    """

    def __init__(self, chips: Sequence[LM629Chip | None] | None = None, *,
                 heartbeat_timeout: float = 0.25,
                 adc: Callable[[float], Sequence[int]] | None = None,
                 clock_hz: float = CLOCK_HZ, counts_per_rev: int = COUNTS_PER_REV,
                 busy_timeout_s: float = 0.01, t0: float = 0.0) -> None:
        self.chips: list[LM629Chip | None] = list(chips) if chips is not None else \
            [LM629Chip(clock_hz, counts_per_rev) for _ in range(N_AXES)]
        if len(self.chips) != N_AXES:
            raise ValueError(f"need {N_AXES} chips (None for an unfitted axis), got {len(self.chips)}")
        if not (math.isfinite(heartbeat_timeout) and heartbeat_timeout > 0):
            raise ValueError(f"heartbeat_timeout must be positive, got {heartbeat_timeout!r}")
        self.heartbeat_timeout = float(heartbeat_timeout)
        self.adc = adc or (lambda now: (2048, 2048, 2048))
        self.velocity_limit_word = velocity_word_limit(clock_hz, counts_per_rev)
        self.busy_timeout_s = busy_timeout_s
        self.t0 = float(t0)
        self.now = float(t0)
        self.last_heartbeat: float | None = None
        self.failsafe_active = False
        self.failsafe_trips = 0
        self._report_failsafe = False
        self._host = LM629Host(clock_hz, counts_per_rev)

    # ---- time and liveness
    def heartbeat(self, now: float) -> None:
        """The host is alive at ``now`` (call for every valid frame from the host).

        The frame arrived at or before ``now``; the watchdog is not checked first: a
        firmware never stalls, so a frame that waited in the bench's buffer while the
        emulator was late came in time (the watchdog runs from :meth:`tick`, which the
        emulator calls every millisecond or two while no bytes come).
        """
        self._advance(now)
        self.last_heartbeat = now
        self.failsafe_active = False

    def new_session(self) -> None:
        """The host restarted its link (SYNC): a failsafe of the previous session is not
        reported to the new one (its start-up resets every chip anyway)."""
        self._report_failsafe = False

    def tick(self, now: float) -> None:
        """Advance the chips to ``now``; trip the failsafe if the heartbeat is overdue."""
        if self.last_heartbeat is not None and not self.failsafe_active:
            deadline = self.last_heartbeat + self.heartbeat_timeout
            if now > deadline:
                self._advance(deadline)
                self._stop_all("off")
                self.failsafe_active = True
                self.failsafe_trips += 1
                self._report_failsafe = True
        self._advance(now)

    def _advance(self, now: float) -> None:
        self.now = max(self.now, now)
        target = self.now - self.t0
        for c in self.chips:
            if c is not None and target > c.time_s:
                c.step(target - c.time_s)

    @property
    def t_us(self) -> int:
        """Bridge clock, us since ``t0``."""
        return int(round((self.now - self.t0) * 1e6)) & 0xFFFFFFFFFFFFFFFF

    # ---- requests
    def handle_payload(self, payload: bytes, now: float) -> bytes:
        """Decode, handle and encode: the codec ``Endpoint`` handler (raises PayloadError)."""
        return encode_reply(self.handle(decode_request(payload), now))

    def handle(self, req: BridgeRequest, now: float) -> BridgeReply:
        """Handle one request at ``now`` (also counts as a heartbeat)."""
        self.heartbeat(now)
        if isinstance(req, SetVelocities):
            return self._cycle_status(self._set_velocities(req))
        if isinstance(req, ReadStatus):
            return self._cycle_status(0)
        if isinstance(req, Transact):
            return TransactReply(tuple(self._relay(it) for it in req.items))
        if isinstance(req, ReadAdc):
            return AdcReading(self.t_us, self._adc())
        raise TypeError(f"not a bridge request: {req!r}")

    def _adc(self) -> tuple[int, int, int]:
        c = tuple(int(x) for x in self.adc(self.now))
        if len(c) != N_ADC or any(not 0 <= x <= ADC_MAX for x in c):
            raise ValueError(f"adc source gave {c}; need 3 counts in 0..{ADC_MAX}")
        return c

    def _flags(self, extra: int) -> int:
        f = extra | (FLAG_FAILSAFE if self._report_failsafe else 0)
        self._report_failsafe = False
        return f

    def _set_velocities(self, req: SetVelocities) -> int:
        extra = 0
        for axis, w in enumerate(req.words):
            if not req.mask & (1 << axis) or self.chips[axis] is None:
                continue
            wc = max(-self.velocity_limit_word, min(self.velocity_limit_word, int(w)))
            if wc != w:
                extra |= FLAG_CLAMPED
            txns = [ltrj(forward=wc >= 0, velocity_mode=True, velocity=abs(wc),
                         velocity_cap=self.velocity_limit_word), Transaction(Cmd.STT)]
            for t in txns:
                self._run(self.chips[axis], t)
        return extra

    def _cycle_status(self, extra: int) -> CycleStatus:
        st, rv, pos = [], [], []
        for c in self.chips:
            if c is None:
                st.append(0)
                rv.append(0)
                pos.append(0)
                continue
            rdrv = self._run(c, Transaction(Cmd.RDRV, read=1))
            rdrp = self._run(c, Transaction(Cmd.RDRP, read=2))
            rv.append(to_s16(rdrv.words[0]) if rdrv is not None else 0)
            pos.append(join32(*rdrp.words) if rdrp is not None else 0)
            st.append(c.read_status())
        return CycleStatus(self.t_us, self._flags(extra), tuple(st), tuple(rv), tuple(pos), self._adc())

    def _relay(self, it: AxisTransaction) -> AxisResult:
        chip = self.chips[it.axis]
        t = it.txn
        if chip is None:
            return AxisResult(it.axis, t.cmd, RESULT_NO_AXIS, 0)
        result = 0
        if t.cmd == Cmd.LTRJ:
            ctrl = t.write[0]
            if ctrl & Traj.LOAD_VELOCITY and ctrl & Traj.REL_VELOCITY:
                return AxisResult(it.axis, t.cmd, RESULT_REFUSED, chip.read_status())
            if ctrl & Traj.LOAD_VELOCITY:
                k = 3 if ctrl & Traj.LOAD_ACCEL else 1
                v = join32(t.write[k], t.write[k + 1], signed=False)
                if v > self.velocity_limit_word:
                    words = list(t.write)
                    words[k:k + 2] = split32(self.velocity_limit_word)
                    t = Transaction(t.cmd, tuple(words), t.read)
                    result |= RESULT_CLAMPED
        r = self._run(chip, t)
        if r is None:
            return AxisResult(it.axis, t.cmd, result | RESULT_BUSY_TIMEOUT, chip.read_status())
        return AxisResult(it.axis, t.cmd, result, r.status, r.words)

    def _run(self, chip: LM629Chip, t: Transaction) -> TransactionResult | None:
        if chip.busy_remaining_s > self.busy_timeout_s:
            return None                        # give up rather than stall the link
        return chip.transact(t)                # busy-waits byte by byte, like the firmware

    def _stop_all(self, mode: str) -> None:
        for c in self.chips:
            if c is not None:
                for t in self._host.stop(mode):
                    self._run(c, t)


class BridgeNode:
    """A whole bridge at byte level: codec :class:`Endpoint` + :class:`BridgeCore`.

    For the bench emulator: write what the host sent into :meth:`receive`, call
    :meth:`poll` regularly (1 kHz is plenty), send :meth:`take_output` to the host.

    Parameters
    ----------
    core : BridgeCore, optional
        The firmware state (a default one with 8 chips).
    **endpoint_kwargs
        Passed to :class:`Endpoint` (``sync_on_start`` is False: the bridge only answers).
    """

    def __init__(self, core: BridgeCore | None = None, **endpoint_kwargs) -> None:
        self.core = core or BridgeCore()
        endpoint_kwargs.setdefault("sync_on_start", False)
        self.endpoint = Endpoint(self.core.handle_payload, **endpoint_kwargs)

    def receive(self, data: bytes, now: float) -> list[Event]:
        """Bytes from the host at ``now``; returns the endpoint's events."""
        n = self.endpoint.stats.rx_frames
        events = self.endpoint.receive(data, now)
        if self.endpoint.stats.rx_frames > n:
            self.core.heartbeat(now)
        else:
            self.core.tick(now)
        if any(isinstance(ev, PeerSync) for ev in events):
            self.core.new_session()
        return events

    def poll(self, now: float) -> list[Event]:
        """Advance the bridge to ``now`` (chips, watchdog, heartbeats, retries)."""
        self.core.tick(now)
        return self.endpoint.poll(now)

    def take_output(self) -> bytes:
        """Bytes for the host."""
        return self.endpoint.take_output()
