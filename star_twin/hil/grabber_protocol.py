"""Host <-> frame grabber: the scan table once, then the scan strips of every frame.

The host sends the scan table once (reliable DATA; form ARITH: every strip an
arithmetic run of flat indices, ``start u32, step i32``); the grabber then streams
``image.reshape(-1)[flat_index]``, shape (N, L), with a frame counter and a time stamp
as STREAM frames, ``strips_per_message`` strips per STRIPS message (0: the whole
frame); the host marks the strips of lost messages missing (``Frame.strips_valid``).
Byte tables: ``hil/PROTOCOL.md`` sec. 8; integers are big-endian.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from star_twin.hil.link import MAX_PAYLOAD, Codec, PayloadError, max_wire_size
from star_twin.core.ports import Frame

MSG_SCAN_TABLE = 0x10
MSG_STREAM_CONTROL = 0x11
MSG_TABLE_STATUS = 0x90
MSG_STRIPS = 0x20
FORM_ARITH = 0

_TABLE_LAYOUT = "HBHHHHHH"                   # after the id: table_id, form, cols, rows, n, l, first, count
_STRIPS_LAYOUT = "HIQHHH"                    # after the id: table_id, counter, t_us, n, l, first
_TABLE_HDR_SIZE = struct.calcsize(">B" + _TABLE_LAYOUT)
_STRIPS_HDR_SIZE = struct.calcsize(">B" + _STRIPS_LAYOUT)
_PAIR = struct.Struct(">Ii")                 # start, step of one ARITH strip
#: Largest N * L a STRIPS message can carry.
MAX_STRIP_PIXELS = MAX_PAYLOAD - _STRIPS_HDR_SIZE


@dataclass(frozen=True)
class ScanTableChunk:
    """Strips ``first .. first+count-1`` of scan table ``table_id`` (host -> grabber, DATA):
    ``cols, rows`` of the image, px; ``n, l``: the whole table's shape; ``data``:
    (start0, step0, start1, step1, ...) for ``count`` strips."""

    table_id: int
    form: int
    cols: int
    rows: int
    n: int
    l: int
    first: int
    data: tuple[int, ...]

    @property
    def count(self) -> int:
        """Strips in this chunk."""
        return len(self.data) // 2

    def indices(self) -> np.ndarray:
        """This chunk's flat indices, shape (count, l), int64."""
        d = np.asarray(self.data, dtype=np.int64).reshape(-1, 2)
        return d[:, :1] + d[:, 1:] * np.arange(self.l, dtype=np.int64)[None, :]


@dataclass(frozen=True)
class StreamControl:
    """Start/stop strip streaming (host -> grabber, DATA; ACK empty): every
    ``divisor``-th video frame (1..255), ``strips_per_message`` per STRIPS (0: all)."""

    enable: bool = True
    divisor: int = 1
    strips_per_message: int = 0


@dataclass(frozen=True)
class TableStatus:
    """ACK reply to a ScanTableChunk: strips of ``table_id`` held so far, complete or not."""

    table_id: int
    received: int
    complete: bool


@dataclass(frozen=True)
class Strips:
    """Strips ``first .. first + count - 1`` of one frame (grabber -> host, STREAM):
    ``counter`` (u32, wraps); ``t_us``: exposure time, grabber clock, µs (u64); ``n, l``:
    the frame's strip array shape; ``pixels``: ``count * l`` uint8, strip-major."""

    table_id: int
    counter: int
    t_us: int
    n: int
    l: int
    first: int
    pixels: bytes

    @property
    def count(self) -> int:
        """Strips carried."""
        return len(self.pixels) // self.l

    @property
    def array(self) -> np.ndarray:
        """The strips carried, shape (count, L), uint8 (read-only view)."""
        return np.frombuffer(self.pixels, dtype=np.uint8).reshape(self.count, self.l)


@dataclass(frozen=True)
class StripsFrame:
    """One frame's strips as the host assembled them: ``strips`` shape (N, L) uint8
    (zeros where a strip did not arrive), ``valid`` shape (N,) bool."""

    counter: int
    t_us: int
    strips: np.ndarray
    valid: np.ndarray

    def to_frame(self, t: float, order: np.ndarray | None = None) -> Frame:
        """``ports.Frame`` with strips set; ``t`` = time stamp on the caller's clock, s;
        ``order`` (shape (N,)): the frame's strip i is row ``order[i]`` here."""
        u = slice(None) if order is None else order
        return Frame(t=t, strips=self.strips[u], counter=self.counter,
                     strips_valid=None if self.valid.all() else self.valid[u].copy())


# --------------------------------------------------------------------------- builders

def scan_table_messages(flat_index: np.ndarray, image_shape: tuple[int, int] = (480, 640),
                        table_id: int = 0, max_payload: int = MAX_PAYLOAD) -> list[ScanTableChunk]:
    """Cut a scan table, flat pixel indices shape (N, L) int in [0, rows * cols), into
    SCAN_TABLE messages of at most ``max_payload`` bytes; ``image_shape`` = (rows, cols).
    ValueError: wrong shape, out of the image, too large, or a strip not arithmetic."""
    idx = np.asarray(flat_index)
    if idx.ndim != 2 or idx.shape[0] < 1 or idx.shape[1] < 1:
        raise ValueError(f"flat_index must have shape (N, L), got {idx.shape}")
    if not np.issubdtype(idx.dtype, np.integer):
        raise ValueError(f"flat_index must be integer, got {idx.dtype}")
    idx = idx.astype(np.int64)
    rows, cols = (int(v) for v in image_shape)
    n, l = idx.shape
    if idx.min() < 0 or idx.max() >= rows * cols:
        raise ValueError(f"flat_index values must lie in [0, {rows * cols}) for a {cols}x{rows} image")
    if n * l > MAX_STRIP_PIXELS:
        raise ValueError(f"N * L = {n * l} exceeds {MAX_STRIP_PIXELS}, the most one STRIPS message carries")
    if max(n, l, cols, rows) > 0xFFFF:
        raise ValueError("N, L, rows and cols must fit in 16 bits")
    start = idx[:, 0]
    step = idx[:, 1] - start if l > 1 else np.zeros(n, dtype=np.int64)
    if not np.array_equal(start[:, None] + step[:, None] * np.arange(l), idx) or np.any(np.abs(step) >= 2 ** 31):
        raise ValueError("every strip must be an arithmetic run of flat indices (start, step)")
    k = (max_payload - _TABLE_HDR_SIZE) // _PAIR.size
    if k < 1:
        raise ValueError(f"one strip ({_PAIR.size} bytes) does not fit a {max_payload}-byte payload")
    ar = np.stack([start, step], axis=1)
    return [ScanTableChunk(table_id & 0xFFFF, FORM_ARITH, cols, rows, n, l, first,
                           tuple(int(v) for v in ar[first:first + k].reshape(-1))) for first in range(0, n, k)]


class ScanTableAssembler:
    """Collect SCAN_TABLE chunks into the full table (grabber side); a chunk of another
    ``table_id`` or shape starts a new table. ``table``: shape (N, L) int64 once complete."""

    def __init__(self) -> None:
        self.key: tuple | None = None              # table_id, (n, l), (rows, cols)
        self._idx: np.ndarray | None = None
        self._have: np.ndarray | None = None

    @property
    def table_id(self) -> int | None:
        return None if self.key is None else self.key[0]

    @property
    def received(self) -> int:
        return 0 if self._have is None else int(self._have.sum())

    @property
    def complete(self) -> bool:
        return self._have is not None and bool(self._have.all())

    @property
    def table(self) -> np.ndarray | None:
        return self._idx.copy() if self.complete else None

    def add(self, chunk: ScanTableChunk) -> TableStatus:
        """Store a chunk; returns the TableStatus to send back as the ACK reply."""
        key = (chunk.table_id, (chunk.n, chunk.l), (chunk.rows, chunk.cols))
        if self.key != key:
            self.key = key
            self._idx = np.zeros((chunk.n, chunk.l), dtype=np.int64)
            self._have = np.zeros(chunk.n, dtype=bool)
        part = chunk.indices()
        self._idx[chunk.first:chunk.first + len(part)] = part
        self._have[chunk.first:chunk.first + len(part)] = True
        return TableStatus(chunk.table_id, self.received, self.complete)


def take_strips(image: np.ndarray, flat_index: np.ndarray) -> np.ndarray:
    """Pixels along the scans: ``image.reshape(-1)[flat_index]``, shape (N, L), uint8."""
    return np.asarray(image, dtype=np.uint8).reshape(-1)[flat_index]


def interleaved_order(n: int) -> np.ndarray:
    """A permutation of 0..n-1 in which every prefix samples the whole range evenly
    (golden-ratio sequence), shape (n,): the host's table order, so that a frame cut
    short still covers every edge of the target."""
    phi = (5 ** 0.5 - 1) / 2
    return np.argsort((np.arange(n) * phi) % 1.0, kind="stable")


def strips_frame_bytes(n: int, l: int, per_message: int = 1) -> int:
    """Bytes on the wire (COBS, CRC, delimiters; worst case) of one frame's STRIPS
    messages: N strips of L pixels, ``per_message`` strips each (0: all in one)."""
    per = n if per_message <= 0 else min(int(per_message), n)
    full, rest = divmod(n, per)
    return full * max_wire_size(_STRIPS_HDR_SIZE + per * l) + (max_wire_size(_STRIPS_HDR_SIZE + rest * l) if rest else 0)


def strips_messages(image: np.ndarray, flat_index: np.ndarray, counter: int, t_us: int,
                    table_id: int = 0, per_message: int = 0) -> list[Strips]:
    """Grabber side: the STRIPS messages for one image, shape (rows, cols) uint8, in
    strip order, ``per_message`` strips each (0: all in one)."""
    s = take_strips(image, flat_index)
    n, l = s.shape
    step = n if per_message <= 0 else int(per_message)
    return [Strips(table_id & 0xFFFF, counter & 0xFFFFFFFF, int(t_us), n, l, k, s[k:k + step].tobytes())
            for k in range(0, n, step)]


class StripsAssembler:
    """Host side: STRIPS messages of table ``table_id``, shape (n, l) -> :class:`StripsFrame`.

    A frame is done when all its strips are in, when its last strip arrives (the
    grabber sends them in order), or when a message of a newer frame does; :meth:`flush`
    hands it out as it is. Messages of another table or shape, of a frame already done,
    or out of range are ignored.
    """

    def __init__(self, table_id: int, n: int, l: int) -> None:
        self.table_id, self.n, self.l = int(table_id), int(n), int(l)
        self._cur: tuple[int, int, np.ndarray, np.ndarray] | None = None   # counter, t_us, strips, valid
        self._done: int | None = None                                       # counter of the last frame out

    def add(self, msg: Strips) -> list[StripsFrame]:
        """Take one message; the frames it completed (0, 1 or 2), oldest first."""
        if (msg.table_id, msg.n, msg.l) != (self.table_id, self.n, self.l) or msg.first + msg.count > self.n \
                or len(msg.pixels) % self.l or msg.counter == self._done:
            return []
        out = []
        if self._cur is not None and self._cur[0] != msg.counter:
            out.append(self.flush())
        if self._cur is None:
            self._cur = (msg.counter, msg.t_us, np.zeros((self.n, self.l), np.uint8), np.zeros(self.n, bool))
        _, _, strips, valid = self._cur
        strips[msg.first:msg.first + msg.count] = msg.array
        valid[msg.first:msg.first + msg.count] = True
        if valid.all() or msg.first + msg.count == self.n:
            out.append(self.flush())
        return out

    @property
    def in_progress(self) -> bool:
        """Some of a frame has arrived, and it is not done."""
        return self._cur is not None

    @property
    def counter(self) -> int | None:
        """Counter of the frame in progress (None when there is none)."""
        return None if self._cur is None else self._cur[0]

    def flush(self) -> StripsFrame | None:
        """The frame in progress, with what has arrived of it; None when there is none."""
        if self._cur is None:
            return None
        c, t_us, strips, valid = self._cur
        self._cur, self._done = None, c
        return StripsFrame(c, t_us, strips, valid)


# --------------------------------------------------------------------------- encode / decode

def _table_values(m: ScanTableChunk):
    if m.form != FORM_ARITH:
        raise ValueError(f"scan-table form {m.form}: only ARITH (0) exists")
    pairs = b"".join(_PAIR.pack(*m.data[i:i + 2]) for i in range(0, len(m.data), 2))
    return (m.table_id, m.form, m.cols, m.rows, m.n, m.l, m.first, m.count), pairs


def _table(v: tuple, tail: bytes) -> ScanTableChunk:
    tid, form, cols, rows, n, l, first, count = v
    if form != FORM_ARITH or n == 0 or l == 0 or count == 0 or first + count > n:
        raise PayloadError("SCAN_TABLE needs form 0 (ARITH), nonzero n, l, count and "
                           f"first + count <= n (got {first} + {count} > {n})")
    if len(tail) != _PAIR.size * count:
        raise PayloadError(f"SCAN_TABLE of {count} strips needs {_PAIR.size * count} bytes of pairs, got {len(tail)}")
    chunk = ScanTableChunk(tid, form, cols, rows, n, l, first, tuple(x for pair in _PAIR.iter_unpack(tail) for x in pair))
    idx = chunk.indices()
    if idx.min() < 0 or idx.max() >= rows * cols:
        raise PayloadError(f"SCAN_TABLE indices outside the {cols}x{rows} image")
    return chunk


def _stream_values(m: StreamControl):
    if not 1 <= m.divisor <= 255 or not 0 <= m.strips_per_message <= 0xFFFF:
        raise ValueError(f"divisor must be 1..255 and strips_per_message 0..65535, got {m}")
    return (int(bool(m.enable)), m.divisor, m.strips_per_message), b""


def _stream(v: tuple, _: bytes) -> StreamControl:
    if not 1 <= v[1] <= 255 or v[0] > 1:
        raise PayloadError("STREAM_CONTROL needs enable 0/1 and divisor 1..255")
    return StreamControl(bool(v[0]), v[1], v[2])


def _strips_fit(n: int, l: int, first: int, pix: bytes, error=PayloadError) -> None:
    if l == 0 or not pix or len(pix) % l or first + len(pix) // l > n:
        raise error(f"STRIPS of {len(pix)} pixels from strip {first} do not fit a {n}x{l} strip array")


def _strips_values(m: Strips):
    _strips_fit(m.n, m.l, m.first, m.pixels, ValueError)
    return (m.table_id, m.counter, m.t_us, m.n, m.l, m.first), m.pixels


def _strips(v: tuple, pix: bytes) -> Strips:
    _strips_fit(*v[3:6], pix)
    return Strips(*v, pix)


_CODEC = Codec("grabber message")
_CODEC.add(MSG_SCAN_TABLE, ScanTableChunk, _TABLE_LAYOUT, _table_values, _table, tail=True)
_CODEC.add(MSG_STREAM_CONTROL, StreamControl, "BBH", _stream_values, _stream)
_CODEC.add(MSG_TABLE_STATUS, TableStatus, "HHB", lambda m: ((m.table_id, m.received, int(m.complete)), b""),
           lambda v, _: TableStatus(v[0], v[1], bool(v[2])))
_CODEC.add(MSG_STRIPS, Strips, _STRIPS_LAYOUT, _strips_values, _strips, tail=True)

#: Message dataclass -> payload bytes (ValueError: a field out of range, or too long).
encode_message = _CODEC.encode
#: Payload bytes -> message dataclass (PayloadError: unknown id, wrong length or inconsistent fields).
decode_message = _CODEC.decode
