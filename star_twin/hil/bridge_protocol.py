"""Protocol: host <-> LM629 bridge payloads, carried in link DATA/ACK frames.

The bridge microcontroller sits on the parallel host ports of 8 LM629s (axis 0..7 =
thrusters T1..T8) and on a 12-bit A/D with the 3 rate gyros. The host sends one
request per DATA frame; the bridge answers in the ACK payload (``hil/PROTOCOL.md``).
One control cycle is one round trip: :class:`SetVelocities` (all 8 axes) answered by
:class:`CycleStatus` (status, RDRV, position of every axis and the 3 A/D channels).

All integers are big-endian. Requests have ids 0x01..0x04, replies 0x81, 0x82, 0x84.

The bridge's firmware that answers them is emulated in :mod:`star_twin.hil.emu_bridge`.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Sequence, Union

import numpy as np

from star_twin.core.config import THRUSTER_RPM_LIMIT
from star_twin.hil.link import PayloadError
from star_twin.hil.lm629 import (CLOCK_HZ, COUNTS_PER_REV, FAULT_BITS, POSITION_SPAN, Transaction,
                                 TransactionResult, rdrv_to_rpm, rpm_to_velocity_word, status_events)
from star_twin.core.ports import N_THRUSTERS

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
