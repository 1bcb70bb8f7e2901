"""One link protocol for every HIL device: COBS frames, CRC-16, seq/ack/retry, heartbeat.

Wire format (``hil/PROTOCOL.md`` has the byte tables)::

    body  = [type u8][seq u8][payload 0..MAX_PAYLOAD bytes][crc16 u16 big-endian]
    wire  = COBS(body) + 0x00

The CRC is CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0)
over ``type, seq, payload``. COBS guarantees no 0x00 inside a frame, so 0x00 is the
only delimiter and a receiver resynchronises at the next one after any garbage.

Everything here is pure: no I/O, no sleeping, no wall clock. Time is a float in
seconds passed in as ``now`` (monotonic on a bench, sim time in tests).

Errors: decoding bad bytes raises only :class:`LinkError` subclasses
(:class:`FramingError`, :class:`CrcError`, :class:`PayloadError`); the streaming
:class:`Decoder` never raises on bad bytes at all, it counts and drops bad frames.
"""
from __future__ import annotations

import binascii
import math
import struct
from collections import deque
from dataclasses import dataclass
from enum import IntEnum
from typing import Callable, Union

from cobs import cobs as _cobs

#: Largest payload a frame may carry, bytes.
MAX_PAYLOAD = 4096
#: Frame header (type, seq) plus CRC, bytes.
FRAME_OVERHEAD = 4
#: Frame delimiter on the wire.
DELIMITER = b"\x00"
#: Bits on the wire per byte (8N1: start + 8 data + stop).
BITS_PER_BYTE = 10
#: Standard serial rates, baud, ascending (termios rates up to 4 Mbaud).
STANDARD_BAUDS = (1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400, 460800,
                  921600, 1000000, 1500000, 2000000, 3000000, 4000000)


class LinkError(Exception):
    """Base of every error the link layer raises on bad input from the wire."""


class FramingError(LinkError):
    """A frame is not valid COBS, is too short or too long, or has an unknown type."""


class CrcError(LinkError):
    """A frame's CRC does not match its contents."""


class PayloadError(LinkError):
    """A frame is intact but its payload is not a valid message (used by the protocols)."""


class FrameType(IntEnum):
    """Frame types (first body byte)."""

    DATA = 0x01         # reliable request; the peer answers ACK (payload = reply) or NACK
    ACK = 0x02          # acknowledges DATA/SYNC ``seq``; payload = reply (may be empty)
    NACK = 0x03         # payload = [reason u8] + optional text (NackReason)
    HEARTBEAT = 0x04    # liveness only: sent after ``heartbeat_interval`` without sending
    STREAM = 0x05       # unreliable data (no ack, no retry): scan strips
    SYNC = 0x06         # reliable; "my DATA sequence restarts": the peer forgets its duplicate filter


class NackReason(IntEnum):
    """First payload byte of a NACK frame."""

    CORRUPT = 0x01      # the peer saw a corrupt frame; NACK seq = last DATA seq it accepted
    REJECTED = 0x02     # the peer decoded the DATA but refused its payload: resending will not help


@dataclass(frozen=True)
class LinkFrame:
    """One decoded frame (not the camera's ``ports.Frame``): type, seq 0..255, payload."""

    type: FrameType
    seq: int
    payload: bytes = b""


Bytes = Union[bytes, bytearray, memoryview]


# --------------------------------------------------------------------------- CRC, COBS

def crc16_ccitt_false(data: Bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0), 0..0xFFFF:
    ``crc16_ccitt_false(b"123456789") == 0x29B1``; pass a result as ``crc`` to continue."""
    return binascii.crc_hqx(bytes(data), crc)     # exactly this CRC (non-reflected 0x1021)


def cobs_encode(data: Bytes) -> bytes:
    """COBS (the ``cobs`` package): n bytes -> at most ``n + n // 254 + 1``, no 0x00, no delimiter."""
    return _cobs.encode(bytes(data))


def cobs_decode(data: Bytes) -> bytes:
    """Invert :func:`cobs_encode`; FramingError on empty input, a 0x00, or a code byte past the end."""
    if not data:
        raise FramingError("empty COBS block")
    try:
        return _cobs.decode(bytes(data))
    except _cobs.DecodeError as err:
        raise FramingError(f"bad COBS block: {err}") from None


def max_cobs_size(n: int) -> int:
    """Largest COBS encoding of ``n`` bytes, bytes (delimiter not included)."""
    return n + n // 254 + 1


def max_wire_size(payload_len: int) -> int:
    """Most bytes a frame of ``payload_len`` payload bytes takes on the wire (header, CRC,
    COBS overhead and the 0x00 delimiter included)."""
    return max_cobs_size(payload_len + FRAME_OVERHEAD) + 1


# --------------------------------------------------------------------------- frames

_TYPES = frozenset(int(t) for t in FrameType)


def encode_frame(ftype: int, seq: int, payload: Bytes = b"") -> bytes:
    """``COBS([type][seq mod 256][payload][crc hi][crc lo]) + b"\\x00"``; ValueError for an
    unknown type or a payload longer than :data:`MAX_PAYLOAD`."""
    if int(ftype) not in _TYPES:
        raise ValueError(f"unknown frame type {ftype!r}")
    payload = bytes(payload)
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes exceeds MAX_PAYLOAD = {MAX_PAYLOAD}")
    head = bytes((int(ftype), seq & 0xFF)) + payload
    crc = crc16_ccitt_false(head)
    return cobs_encode(head + bytes((crc >> 8, crc & 0xFF))) + DELIMITER


def decode_frame(encoded: Bytes, max_payload: int = MAX_PAYLOAD) -> LinkFrame:
    """Decode one frame from its COBS bytes (no delimiter). FramingError: bad COBS, shorter
    than 4 bytes, payload too long, or unknown type; CrcError: CRC mismatch."""
    body = cobs_decode(encoded)
    if len(body) < FRAME_OVERHEAD:
        raise FramingError(f"frame of {len(body)} bytes is shorter than {FRAME_OVERHEAD}")
    if len(body) - FRAME_OVERHEAD > max_payload:
        raise FramingError(f"payload of {len(body) - FRAME_OVERHEAD} bytes exceeds {max_payload}")
    got = (body[-2] << 8) | body[-1]
    want = crc16_ccitt_false(body[:-2])
    if got != want:
        raise CrcError(f"CRC 0x{got:04X} != 0x{want:04X}")
    if body[0] not in _TYPES:
        raise FramingError(f"unknown frame type 0x{body[0]:02X}")
    return LinkFrame(FrameType(body[0]), body[1], bytes(body[2:-2]))


class Decoder:
    """Streaming frame decoder: bytes in, good frames out, bad frames counted and dropped.

    Feed it whatever the port delivers, in any chunking. Bytes up to a 0x00 form a
    frame candidate; a bad candidate is counted (``crc_errors`` or ``framing_errors``)
    and dropped, so the decoder resynchronises at the next delimiter. A run of more
    than ``max_cobs_size(max_payload + 4)`` bytes without a delimiter is an overrun: it
    is dropped up to the next delimiter (counted in ``framing_errors`` and ``overruns``).
    Empty candidates (``00 00``) are idle fill and are ignored. Counters since
    construction: ``frames, crc_errors, framing_errors, overruns``; ``last_error`` is
    the most recent error, for diagnostics.
    """

    def __init__(self, max_payload: int = MAX_PAYLOAD) -> None:
        self.max_payload = max_payload
        self._limit = max_cobs_size(max_payload + FRAME_OVERHEAD)
        self._buf = bytearray()
        self._discarding = False
        self.frames = 0
        self.crc_errors = 0
        self.framing_errors = 0
        self.overruns = 0
        self.last_error: LinkError | None = None

    @property
    def errors(self) -> int:
        """All bad frames counted so far (CRC + framing, overruns included)."""
        return self.crc_errors + self.framing_errors

    @property
    def buffered(self) -> int:
        """Bytes held waiting for a delimiter."""
        return len(self._buf)

    def feed(self, data: Bytes) -> list[LinkFrame]:
        """Consume bytes; return the frames they complete, oldest first.

        Never raises on bad bytes (a ``TypeError`` only for a non-bytes argument).
        """
        if not isinstance(data, (bytes, bytearray)):
            data = bytes(memoryview(data))
        *ended, tail = bytes(data).split(DELIMITER)
        out: list[LinkFrame] = []
        for part in ended:
            if self._discarding:               # the end of an overrun: dropped, counted already
                self._discarding = False
            elif len(self._buf) + len(part) > self._limit:
                self._overrun()
            elif self._buf or part:
                self._candidate(bytes(self._buf + part), out)
            self._buf.clear()
        if not self._discarding:
            self._buf += tail
            if len(self._buf) > self._limit:
                self._overrun()
                self._buf.clear()
                self._discarding = True
        return out

    def _overrun(self) -> None:
        self.overruns += 1
        self.framing_errors += 1
        self.last_error = FramingError(f"no delimiter within {self._limit} bytes (overrun)")

    def _candidate(self, chunk: bytes, out: list[LinkFrame]) -> None:
        try:
            out.append(decode_frame(chunk, self.max_payload))
            self.frames += 1
        except CrcError as err:
            self.crc_errors += 1
            self.last_error = err
        except LinkError as err:
            self.framing_errors += 1
            self.last_error = err


class Codec:
    """Table-driven message payloads (the protocols' messages): an id byte, a fixed
    big-endian ``struct`` layout, and for some messages a variable tail (the rest of the
    payload). :meth:`add` registers a dataclass with ``to(msg) -> (values, tail bytes)``
    and ``make(values, tail) -> msg``, which raises PayloadError on inconsistent fields."""

    def __init__(self, what: str) -> None:
        self.what = what
        self._ids: dict[int, tuple] = {}
        self._types: dict[type, tuple] = {}

    def add(self, mid: int, cls: type, layout: str, to: Callable, make: Callable, tail: bool = False) -> int:
        """Register message ``cls`` under id ``mid``; returns its fixed size, bytes."""
        st = struct.Struct(">B" + layout)
        self._ids[mid], self._types[cls] = (st, make, tail), (mid, st, to)
        return st.size

    def encode(self, msg) -> bytes:
        """Message -> payload (ValueError: a field out of range, or longer than MAX_PAYLOAD)."""
        if type(msg) not in self._types:
            raise TypeError(f"not a {self.what}: {msg!r}")
        mid, st, to = self._types[type(msg)]
        values, tail = to(msg)
        try:
            out = st.pack(mid, *values) + tail
        except struct.error as err:
            raise ValueError(f"{type(msg).__name__} fields out of range: {err}") from None
        if len(out) > MAX_PAYLOAD:
            raise ValueError(f"message of {len(out)} bytes exceeds MAX_PAYLOAD = {MAX_PAYLOAD}")
        return out

    def decode(self, payload: Bytes):
        """Payload -> message (PayloadError: empty, unknown id, wrong length, bad fields)."""
        p = bytes(payload)
        if not p or p[0] not in self._ids:
            raise PayloadError(f"unknown {self.what} id 0x{p[0]:02X}" if p else f"empty {self.what}")
        st, make, tail = self._ids[p[0]]
        if len(p) < st.size or (len(p) > st.size and not tail):
            raise PayloadError(f"{self.what} 0x{p[0]:02X} must be {st.size} bytes{' or more' * tail}, got {len(p)}")
        return make(st.unpack_from(p)[1:], p[st.size:])


# --------------------------------------------------------------------------- endpoint events

@dataclass(frozen=True)
class Reply:
    """The peer acknowledged our request ``token`` (what :meth:`Endpoint.send` returned,
    sent with ``seq``); ``payload`` is its reply; ``rtt_s`` from the first transmission
    to the ACK, s; ``tries`` transmissions (1 = no retry)."""

    token: int
    seq: int
    request: bytes
    payload: bytes
    rtt_s: float
    tries: int


@dataclass(frozen=True)
class Failed:
    """Request ``token`` was not delivered (retries exhausted, rejected, or flushed: seq None).

    ``rejected``: the peer refused it (sending it again would not help).
    """

    token: int
    seq: int | None
    request: bytes
    reason: str
    rejected: bool = False


@dataclass(frozen=True)
class Received:
    """A new (non-duplicate) DATA payload from the peer (only when no handler is set)."""

    seq: int
    payload: bytes


@dataclass(frozen=True)
class Streamed:
    """A STREAM payload from the peer; ``lost`` = STREAM frames skipped before it."""

    seq: int
    payload: bytes
    lost: int


@dataclass(frozen=True)
class PeerSync:
    """The peer announced a restart of its DATA sequence (it rebooted or reopened)."""

    seq: int


@dataclass(frozen=True)
class LinkUp:
    """A valid frame arrived while the link was down (or for the first time)."""

    t: float


@dataclass(frozen=True)
class LinkLost:
    """The link went down: no valid frame within ``link_timeout``, or retries exhausted."""

    t: float
    reason: str


Event = Union[Reply, Failed, Received, Streamed, PeerSync, LinkUp, LinkLost]
#: ``handler(payload, now) -> reply payload``; raise :class:`PayloadError` to NACK it.
Handler = Callable[[bytes, float], bytes]


@dataclass
class LinkStats:
    """Counters of one endpoint (the decoder's are in ``Endpoint.decoder``)."""

    tx_frames: int = 0
    rx_frames: int = 0
    retries: int = 0
    timeouts: int = 0
    duplicates: int = 0
    stale_acks: int = 0
    nacks_sent: int = 0
    nacks_received: int = 0
    stream_lost: int = 0
    links_lost: int = 0


@dataclass
class _Pending:
    token: int
    ftype: FrameType
    payload: bytes
    seq: int = 0
    wire: bytes = b""
    first_sent: float = 0.0
    deadline: float = 0.0
    tries: int = 0


class Endpoint:
    """Sans-I/O link endpoint: reliable requests, replies, streams, heartbeats, link loss.

    Both ends of a link run one (create it when the port is opened: its first output
    is a lone 0x00 that flushes any partial frame out of the peer's decoder). Drive it
    with three calls and move the bytes yourself::

        events = ep.receive(port.read(), now)   # bytes from the peer
        events += ep.poll(now)                  # timeouts, retries, heartbeats
        port.write(ep.take_output())            # bytes for the peer

    Reliable requests are stop-and-wait: one DATA frame outstanding, the rest queued
    FIFO. The peer answers with an ACK whose payload is the reply (so a request and its
    answer are one round trip). A request that is not acknowledged within
    ``ack_timeout`` (+ its own wire time when ``baud`` is given) is sent again, at most
    ``max_retries`` times; then it fails (:class:`Failed`) and the next one goes. On a
    noisy line that is the occasional unlucky request, not a dead link. DATA sequence
    numbers count mod 256. A receiver that gets a DATA frame with the seq it accepted
    last (a retransmission after a lost ACK) answers with the same cached ACK without
    running the handler again, so every request takes effect at most once.

    The link is up from the first valid frame and lost when no valid frame arrives
    for ``link_timeout``, or when requests have been outstanding for
    ``request_timeout`` without a single answer, counted from the first unanswered
    one until a poll finds nothing asked (every queued request then gets a
    :class:`Failed`; the one in flight keeps its retries). Each side sends a
    HEARTBEAT whenever it has sent nothing for ``heartbeat_interval``, so an idle but
    healthy link never times out. ``link_up``
    means "frames from the peer arrive": after a one-way failure (our frames lost,
    the peer's heartbeats still arriving) the unanswered requests report
    :class:`LinkLost` and the next valid frame :class:`LinkUp`; a host treats every
    LinkLost as "stop the thrusters".

    Parameters (times in s): ``handler(payload, now) -> bytes`` answers incoming DATA
    (the ACK payload; raising :class:`PayloadError` sends NACK(REJECTED); without a
    handler DATA is ACKed empty and surfaces as :class:`Received`); ``max_retries``
    retransmissions after the first try (3: 4 tries); ``ack_timeout`` before a resend;
    ``link_timeout`` (0.25) without a valid frame = link lost; ``request_timeout``
    (1.0) with requests outstanding and no answer at all = link lost (at 1 % of bytes
    corrupted a 120-byte exchange fails 4 tries in a row about a quarter of the time,
    20 in a row about once in 1,400); ``heartbeat_interval`` without sending = send a
    HEARTBEAT; ``baud``: when given, each ACK deadline also allows for the request's
    wire time at ``BITS_PER_BYTE`` bits per byte; ``max_queue`` requests may wait
    behind the outstanding one (more raises LinkError); ``sync_on_start`` queues a SYNC
    (retried like a request) before the first request: for the side that may restart,
    the host.
    """

    def __init__(self, handler: Handler | None = None, *, max_retries: int = 3,
                 ack_timeout: float = 0.05, link_timeout: float = 0.25,
                 request_timeout: float = 1.0,
                 heartbeat_interval: float = 0.05, baud: float | None = None,
                 max_queue: int = 16, sync_on_start: bool = True) -> None:
        if max_retries < 0:
            raise ValueError("max_retries must be >= 0")
        for name, v in (("ack_timeout", ack_timeout), ("link_timeout", link_timeout),
                        ("request_timeout", request_timeout), ("heartbeat_interval", heartbeat_interval)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number of seconds, got {v!r}")
        self.handler = handler
        self.max_retries = int(max_retries)
        self.ack_timeout = float(ack_timeout)
        self.link_timeout = float(link_timeout)
        self.request_timeout = float(request_timeout)
        self.heartbeat_interval = float(heartbeat_interval)
        self.baud = baud
        self.max_queue = max_queue
        self.decoder = Decoder()
        self.stats = LinkStats()
        self.link_up = False
        self.last_rx_time: float | None = None
        self.last_tx_time: float | None = None
        self._out = bytearray(DELIMITER)   # a lone 0x00 first: ends any partial frame at the peer
        self._queue: deque[_Pending] = deque()
        self._pending: _Pending | None = None
        self._unanswered_since: float | None = None   # requests out, none answered since then
        self._next_token = 0
        self._tx_seq = 0
        self._stream_seq = 0
        self._hb_seq = 0
        self._rx_last_seq: int | None = None
        self._rx_last_answer = b""
        self._rx_stream_seq: int | None = None
        self._sync_needed = sync_on_start

    # ---- sending
    def send(self, payload: Bytes, now: float) -> int:
        """Queue a reliable request; returns a token that its Reply/Failed will carry.
        ValueError: payload longer than :data:`MAX_PAYLOAD`; LinkError: queue full."""
        payload = bytes(payload)
        if len(payload) > MAX_PAYLOAD:
            raise ValueError(f"payload of {len(payload)} bytes exceeds MAX_PAYLOAD = {MAX_PAYLOAD}")
        if self._sync_needed:
            self._sync_needed = False
            self._enqueue(FrameType.SYNC, b"")
        if len(self._queue) >= self.max_queue:
            raise LinkError(f"send queue full ({self.max_queue} requests waiting)")
        token = self._enqueue(FrameType.DATA, payload)
        self._pump(now)
        return token

    def send_stream(self, payload: Bytes, now: float) -> None:
        """Send an unreliable STREAM frame now (no ack, no retry)."""
        self._emit(encode_frame(FrameType.STREAM, self._stream_seq, payload), now)
        self._stream_seq = (self._stream_seq + 1) & 0xFF

    def take_output(self) -> bytes:
        """Return and clear the bytes waiting to be written to the port."""
        out = bytes(self._out)
        self._out.clear()
        return out

    @property
    def busy(self) -> bool:
        """True while a request is outstanding or queued."""
        return self._pending is not None or bool(self._queue)

    @property
    def queued(self) -> int:
        """Requests waiting behind the outstanding one."""
        return len(self._queue)

    # ---- receiving
    def receive(self, data: Bytes, now: float) -> list[Event]:
        """Consume bytes from the peer; return the events they cause."""
        events: list[Event] = []
        # A gap longer than link_timeout is a lost link, whatever is buffered: after a
        # stall (a frozen host), frames read now may be old, and must not refresh the
        # timer as if the peer had been heard all along (the next frame brings LinkUp).
        self._check_gap(now, events)
        before = self.decoder.errors
        frames = self.decoder.feed(data)
        for fr in frames:
            self.stats.rx_frames += 1
            if not self.link_up:
                self.link_up = True
                events.append(LinkUp(now))
            self.last_rx_time = now
            self._dispatch(fr, now, events)
        if self.decoder.errors > before:
            self._nack_corrupt(now)
        return events

    def poll(self, now: float) -> list[Event]:
        """Handle retransmission timeouts, link timeout and heartbeats at time ``now``."""
        events: list[Event] = []
        if self._pending is None and not self._queue:
            self._unanswered_since = None      # nothing asked any more: not a starving link
        p = self._pending
        if p is not None and now >= p.deadline:
            self.stats.timeouts += 1
            self._retry_or_fail(now, events, "no ACK")
        self._check_gap(now, events)
        if self._unanswered_since is not None and now - self._unanswered_since > self.request_timeout:
            self._lose(now, f"no request answered for {now - self._unanswered_since:.3f} s "
                            f"(request_timeout {self.request_timeout:g} s)", events)
        self._pump(now)
        if self.last_tx_time is None or now - self.last_tx_time >= self.heartbeat_interval - 1e-9:
            self._emit(encode_frame(FrameType.HEARTBEAT, self._hb_seq), now)
            self._hb_seq = (self._hb_seq + 1) & 0xFF
        return events

    def check_gap(self, now: float) -> list[Event]:
        """``[LinkLost]`` if no valid frame came for ``link_timeout`` before ``now``, else ``[]``.

        For a caller about to act on the link (a thruster command) from another thread
        than the one reading the port: after a stall it must not act first.
        """
        events: list[Event] = []
        self._check_gap(now, events)
        return events

    # ---- internals
    def _check_gap(self, now: float, events: list[Event]) -> None:
        if self.link_up and self.last_rx_time is not None and now - self.last_rx_time > self.link_timeout:
            self._lose(now, f"no valid frame for {now - self.last_rx_time:.3f} s "
                            f"(link_timeout {self.link_timeout:g} s)", events)

    def _enqueue(self, ftype: FrameType, payload: bytes) -> int:
        token = self._next_token
        self._next_token += 1
        self._queue.append(_Pending(token, ftype, payload))
        return token

    def _emit(self, wire: bytes, now: float) -> None:
        self._out += wire
        self.last_tx_time = now
        self.stats.tx_frames += 1

    def _deadline(self, now: float, wire: bytes) -> float:
        extra = len(wire) * BITS_PER_BYTE / self.baud if self.baud else 0.0
        return now + self.ack_timeout + extra

    def _pump(self, now: float) -> None:
        if self._pending is not None or not self._queue:
            return
        p = self._queue.popleft()
        p.seq = self._tx_seq
        self._tx_seq = (self._tx_seq + 1) & 0xFF
        p.wire = encode_frame(p.ftype, p.seq, p.payload)
        p.first_sent = now
        p.tries = 1
        p.deadline = self._deadline(now, p.wire)
        self._pending = p
        if self._unanswered_since is None:
            self._unanswered_since = now
        self._emit(p.wire, now)

    def _retry_or_fail(self, now: float, events: list[Event], why: str) -> None:
        p = self._pending
        assert p is not None
        if p.tries <= self.max_retries:
            p.tries += 1
            self.stats.retries += 1
            p.deadline = self._deadline(now, p.wire)
            self._emit(p.wire, now)
            return
        self._pending = None
        events.append(Failed(p.token, p.seq, p.payload,
                             f"{why} after {p.tries} tries (max_retries {self.max_retries})"))
        self._pump(now)

    def _lose(self, now: float, reason: str, events: list[Event]) -> None:
        self._unanswered_since = None
        while self._queue:
            q = self._queue.popleft()
            events.append(Failed(q.token, None, q.payload, f"flushed: link lost ({reason})"))
        if self.link_up:
            self.link_up = False
            self.stats.links_lost += 1
            events.append(LinkLost(now, reason))

    def _nack_corrupt(self, now: float) -> None:
        last_ok = self._rx_last_seq is not None
        seq = self._rx_last_seq if last_ok else 0
        self._emit(encode_frame(FrameType.NACK, seq, bytes((NackReason.CORRUPT, int(last_ok)))), now)
        self.stats.nacks_sent += 1

    def _dispatch(self, fr: LinkFrame, now: float, events: list[Event]) -> None:
        t = fr.type
        if t in (FrameType.DATA, FrameType.SYNC):
            if fr.seq == self._rx_last_seq:
                self.stats.duplicates += 1
                self._emit(self._rx_last_answer, now)
                return
            self._rx_last_seq = fr.seq
            if t == FrameType.SYNC:
                self._rx_stream_seq = None
                answer = encode_frame(FrameType.ACK, fr.seq)
                events.append(PeerSync(fr.seq))
            elif self.handler is None:
                answer = encode_frame(FrameType.ACK, fr.seq)
                events.append(Received(fr.seq, fr.payload))
            else:
                try:
                    reply = self.handler(fr.payload, now)
                    answer = encode_frame(FrameType.ACK, fr.seq, reply)
                except PayloadError as err:
                    text = str(err).encode("utf-8", "replace")[:64]
                    answer = encode_frame(FrameType.NACK, fr.seq, bytes((NackReason.REJECTED,)) + text)
                    self.stats.nacks_sent += 1
            self._rx_last_answer = answer
            self._emit(answer, now)
        elif t == FrameType.ACK:
            p = self._pending
            if p is None or fr.seq != p.seq:
                self.stats.stale_acks += 1
                return
            self._pending = None
            self._unanswered_since = None      # the peer answers
            if p.ftype == FrameType.DATA:
                events.append(Reply(p.token, p.seq, p.payload, fr.payload, now - p.first_sent, p.tries))
            self._pump(now)
        elif t == FrameType.NACK:
            self.stats.nacks_received += 1
            p = self._pending
            reason = fr.payload[0] if fr.payload else 0
            if p is None:
                return
            if reason == NackReason.REJECTED and fr.seq == p.seq:
                self._pending = None
                self._unanswered_since = None  # refused, but answered
                text = fr.payload[1:].decode("utf-8", "replace")
                events.append(Failed(p.token, p.seq, p.payload, f"rejected by peer: {text}", rejected=True))
                self._pump(now)
            elif reason == NackReason.CORRUPT:
                peer_has_it = len(fr.payload) > 1 and fr.payload[1] == 1 and fr.seq == p.seq
                if not peer_has_it:
                    self._retry_or_fail(now, events, "NACK corrupt")
        elif t == FrameType.STREAM:
            lost = 0 if self._rx_stream_seq is None else (fr.seq - self._rx_stream_seq - 1) & 0xFF
            self._rx_stream_seq = fr.seq
            self.stats.stream_lost += lost
            events.append(Streamed(fr.seq, fr.payload, lost))
        # HEARTBEAT: liveness only, already recorded in last_rx_time.


# --------------------------------------------------------------------------- link budget

def wire_time_s(n_bytes: int, baud: float, bits_per_byte: int = BITS_PER_BYTE) -> float:
    """Time ``n_bytes`` take on a serial line, s."""
    return n_bytes * bits_per_byte / baud


def lowest_standard_baud(bits_per_second: float) -> int:
    """Smallest entry of :data:`STANDARD_BAUDS` >= ``bits_per_second`` (ValueError if none)."""
    for b in STANDARD_BAUDS:
        if b >= bits_per_second:
            return b
    raise ValueError(f"{bits_per_second:.0f} bit/s exceeds every standard rate")
