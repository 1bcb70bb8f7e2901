"""Emulator: the frame grabber's firmware at byte level (no I/O; the clock is passed in)."""
from __future__ import annotations

from collections import deque

import numpy as np

from star_twin.hil.grabber_protocol import (ALL_CHUNKS, FULL_CHUNK_BYTES, NEW_FRAME, FullFrameChunk,
                                            FullFrameRequest, FullFrameStatus, ScanTableAssembler,
                                            ScanTableChunk, StreamControl, decode_message, encode_message,
                                            full_frame_messages, strips_messages)
from star_twin.hil.link import Endpoint, PayloadError

class GrabberNode:
    """The frame grabber's firmware at byte level (no I/O; the clock is passed in).

    Inputs: bytes from the host (:meth:`receive`), time (:meth:`poll`), video frames
    (:meth:`capture`). Outputs: bytes for the host (:meth:`take_output`), and one
    full-frame chunk at a time when the line is idle (:meth:`next_bulk`), so the
    STRIPS stream is never queued behind a 3-second full frame.

    Requests (``hil/PROTOCOL.md`` sec. 8): SCAN_TABLE (ACK: TABLE_STATUS),
    STREAM_CONTROL (ACK empty), FULL_REQUEST (ACK: FULL_STATUS; chunks follow as
    STREAM frames). Anything else is NACKed REJECTED.

    Parameters
    ----------
    image_shape : (int, int)
        (rows, cols), px.
    chunk_bytes : int
        Full-frame chunk size, bytes.
    **endpoint_kwargs
        For the link :class:`Endpoint` (``sync_on_start`` False: the grabber answers).

    Attributes
    ----------
    counter : int
        Video frame counter (u32).
    stalled : bool
        When set, no strips and no full frames are sent (the link stays up).
    strips_sent : int
    """

    def __init__(self, image_shape: tuple[int, int] = (480, 640), chunk_bytes: int = FULL_CHUNK_BYTES,
                 **endpoint_kwargs) -> None:
        self.image_shape = (int(image_shape[0]), int(image_shape[1]))
        self.chunk_bytes = int(chunk_bytes)
        endpoint_kwargs.setdefault("sync_on_start", False)
        self.endpoint = Endpoint(self._handle, **endpoint_kwargs)
        self.table = ScanTableAssembler()
        self.streaming = False
        self.divisor = 1
        self.strips_per_message = 0
        self.counter = 0
        self.stalled = False
        self.strips_sent = 0
        self._want_full = False
        self._held: tuple[int, int, np.ndarray] | None = None     # counter, t_us, image
        self._bulk: deque[FullFrameChunk] = deque()

    @property
    def n_chunks(self) -> int:
        """Chunks in one full frame."""
        return -(-self.image_shape[0] * self.image_shape[1] // self.chunk_bytes)

    @property
    def wants_image(self) -> bool:
        """A frame is needed at the next capture (strips streaming or a full frame asked for)."""
        return not self.stalled and ((self.streaming and self.table.complete) or self._want_full)

    def _handle(self, payload: bytes, now: float) -> bytes:
        msg = decode_message(payload)
        if isinstance(msg, ScanTableChunk):
            if (msg.rows, msg.cols) != self.image_shape:
                raise PayloadError(f"scan table for {msg.cols}x{msg.rows}; this grabber is "
                                   f"{self.image_shape[1]}x{self.image_shape[0]}")
            return encode_message(self.table.add(msg))
        if isinstance(msg, StreamControl):
            self.streaming, self.divisor = bool(msg.enable), int(msg.divisor)
            self.strips_per_message = int(msg.strips_per_message)
            return b""
        if isinstance(msg, FullFrameRequest):
            if msg.counter == NEW_FRAME:
                self._want_full = True
                return encode_message(FullFrameStatus((self.counter + 1) & 0xFFFFFFFF, self.n_chunks,
                                                      self.chunk_bytes))
            if self._held is None or self._held[0] != msg.counter:
                raise PayloadError(f"frame {msg.counter} is no longer held")
            c, t_us, img = self._held
            self._bulk.extend(full_frame_messages(img, c, t_us, self.chunk_bytes, msg.first, msg.n_chunks))
            return encode_message(FullFrameStatus(c, self.n_chunks, self.chunk_bytes))
        raise PayloadError(f"the frame grabber does not take {type(msg).__name__}")

    def receive(self, data: bytes, now: float) -> list:
        """Bytes from the host at ``now``, s."""
        return self.endpoint.receive(data, now)

    def poll(self, now: float) -> list:
        """Heartbeats and timers at ``now``, s."""
        return self.endpoint.poll(now)

    def capture(self, image: np.ndarray | None, t_us: int, now: float) -> None:
        """One video frame: count it, stream its strips, hold it if a full frame is wanted.

        Parameters
        ----------
        image : np.ndarray or None
            Shape (rows, cols) uint8, or None when :attr:`wants_image` was False.
        t_us : int
            Exposure time on the grabber's clock, µs.
        now : float
            Caller's clock, s.
        """
        self.counter = (self.counter + 1) & 0xFFFFFFFF
        if self.stalled or image is None:
            return
        if self._want_full:
            self._want_full = False
            self._held = (self.counter, int(t_us), image.copy())
            self._bulk.clear()
            self._bulk.extend(full_frame_messages(image, self.counter, t_us, self.chunk_bytes, 0, ALL_CHUNKS))
        if self.streaming and self.table.complete and self.counter % self.divisor == 0:
            for msg in strips_messages(image, self.table.table, self.counter, int(t_us), self.table.table_id,
                                       self.strips_per_message):
                self.endpoint.send_stream(encode_message(msg), now)
            self.strips_sent += 1

    def next_bulk(self, now: float) -> bool:
        """Queue the next full-frame chunk on the endpoint; False when none is left."""
        if not self._bulk or self.stalled:
            return False
        self.endpoint.send_stream(encode_message(self._bulk.popleft()), now)
        return True

    def take_output(self) -> bytes:
        """Bytes for the host."""
        return self.endpoint.take_output()


