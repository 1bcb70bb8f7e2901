"""Host-side HIL adapters: the flight ports (:mod:`star_twin.ports`) over pyserial.

- :class:`SerialFrameGrabber` is a :class:`~star_twin.ports.Camera`: it sends the scan
  table once (``grabber_protocol.scan_table_messages``), then turns the STRIPS stream
  into ``Frame.strips``; :meth:`SerialFrameGrabber.grab_full` asks for a full frame.
- :class:`SerialBridge` talks to the LM629 bridge and gives two ports:
  ``.thrusters`` (:class:`~star_twin.ports.Thrusters`: one SET_VELOCITIES per cycle,
  clamped by the ``lm629`` helpers) and ``.rates`` (:class:`~star_twin.ports.RateSensor`:
  the gyro A/D channels).

Threads and blocking. Each port has one background I/O thread (:class:`SerialLink`)
that reads the port, drives the codec :class:`~star_twin.hil.codec.Endpoint` (retries,
heartbeats every 50 ms, the 250 ms link timeout) and writes its output, so the link
stays alive while the control loop sleeps. The port calls only exchange data with
that thread:

==============================  =========================================================
call                            blocks for
==============================  =========================================================
``SerialFrameGrabber.grab``     until a frame newer than the last one returned, at most
                                ``grab_timeout_s`` (default 0.6 control period + one
                                frame's line time) and never past ``give_up_at`` (set
                                by the control loop)
``SerialFrameGrabber.grab_full``  the full-frame transfer (3.4 s at 921,600 baud alone,
                                about 9 s beside the 10 Hz strips)
``SerialBridge.rates.read``     one READ_ADC round trip (28 bytes: 2.4 ms at 115,200 baud),
                                at most ``reply_wait_s``
``SerialBridge.thrusters.*``    never, except ``read`` when its newest status is older
                                than 3 control periods and no command went out in that
                                time (no loop running): one or two READ_STATUS round
                                trips, ~25 ms, at most 0.5 s when replies are late
==============================  =========================================================

Safety (``hil/PROTOCOL.md`` sec. 5):

- Every RPM goes through ``SetVelocities.from_rpm`` (``lm629.rpm_to_velocity_word``):
  clamped to +-min(cfg.rpm_limit, 3200) RPM, NaN -> 0, +-inf -> +-limit. No code path
  here builds a velocity word any other way.
- On ``LinkLost`` (no valid frame for 250 ms, no request answered for 1 s, or the
  port itself failing, e.g. a USB adapter pulled out or a pty closed) the thruster
  adapter *trips*: it commands zero at once (sent even
  though the link may be down: the bridge's own 250 ms watchdog covers the case where
  it does not arrive), reports ``"link lost"`` in every ``ThrusterState.faults`` while
  tripped, and turns every later ``command_rpm`` into zero until :meth:`SerialBridge.rearm`
  (the operator's re-enable) after the link is back. A velocity command that fails
  all its tries (a noisy line) is counted (``stats.failed_commands``) and sent again
  unless a newer one is waiting: speeds are absolute, so a repeat is harmless.
- A grabber that sends no frame within ``grab_timeout_s`` makes :meth:`grab` return a
  frame with the last counter and time stamp and black strips (all 0): the flight code
  sees a stale frame with no edge, declares the target lost and resets the thrusters
  (sec. 3.4). A frame is never handed out twice.

Statistics: ``.stats`` of each adapter is a :class:`LinkCounters` (CRC errors, framing
errors, retries, lost stream frames, grab timeouts, ...).

Ports are opened with ``serial.Serial(port, baud, timeout=0, exclusive=True)``. A
device that cannot take the exclusive lock because the call is unsupported (some
pseudo-terminals and platforms) is opened without it; a port already locked by
another process is an error.
"""
from __future__ import annotations

import errno
import os
import select
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import serial

from star_twin.config import THRUSTER_RPM_LIMIT, FlightConfig
from star_twin.errors import UserError
from star_twin.hil.bridge_protocol import (FLAG_FAILSAFE, AdcReading, CycleStatus, RateScale, ReadAdc, ReadStatus,
                                           SetVelocities, Transact, TransactReply, counts_to_rad_s,
                                           decode_reply, encode_request, rpm_between)
from star_twin.hil.codec import (STANDARD_BAUDS, Endpoint, Event, Failed, LinkError, LinkLost,
                                 LinkUp, PayloadError, Reply, Streamed, max_wire_size, wire_time_s)
from star_twin.hil.grabber_protocol import (FullFrameAssembler, FullFrameChunk, FullFrameRequest,
                                            FullFrameStatus, StreamControl, Strips, StripsAssembler,
                                            StripsFrame, TableStatus, decode_message, encode_message,
                                            interleaved_order, scan_table_messages, strips_frame_bytes)
from star_twin.hil.lm629 import CLOCK_HZ, COUNTS_PER_REV, LM629Host, velocity_word_to_rpm
from star_twin.ports import N_THRUSTERS, Frame, Rates, ThrusterState

#: Default line rates, baud (``hil/PROTOCOL.md`` sec. 9: the recommended rates at 10 Hz).
DEFAULT_GRABBER_BAUD = 921_600
DEFAULT_BRIDGE_BAUD = 115_200
#: Fault string the thruster adapter reports while tripped by a lost link.
LINK_LOST = "link lost"
#: ``SerialThrusters.read`` asks for a fresh status when the newest is this many periods old.
#: Longest wait for each READ_STATUS reply when ``thrusters.read`` refreshes outside a
#: running loop, s (the codec's 4 tries of 50 ms, and a margin for a stalled machine).
REFRESH_WAIT_S = 0.25
#: Strips per STRIPS message the host asks for (``hil/PROTOCOL.md`` sec. 9).
DEFAULT_STRIPS_PER_MESSAGE = 1
STALE_PERIODS = 3.0
#: Largest SCAN_TABLE payload the host sends, bytes (8 strips in ARITH form): small
#: messages, each retried on its own, get a table through 1 % of bytes corrupted.
TABLE_MESSAGE_BYTES = 80
#: A strips frame in progress has lost its last messages when it is this much later
#: than its line time and has received nothing for TAIL_QUIET_S, s (the I/O thread
#: ticks every 5 ms).
TAIL_LATE_S = 0.015
TAIL_QUIET_S = 0.010


class PortOpenError(UserError):
    """A serial port could not be opened (missing, busy, or not a serial device)."""


class DeviceTimeout(UserError):
    """A device did not answer during set-up (wrong port, wrong baud, or not powered)."""


class DeviceError(RuntimeError):
    """A device answered, but refused or garbled a set-up request."""


# --------------------------------------------------------------------------- priority

def realtime_priority(priority: int = 10) -> tuple[str, object]:
    """Raise the calling thread's scheduling priority for a real-time loop.

    Tries ``SCHED_RR`` at ``priority`` (Linux, needs CAP_SYS_NICE), then nice -10;
    keeps the normal priority when neither is permitted. Threads created afterwards
    by this thread inherit it.

    Returns
    -------
    (str, object)
        What was obtained (``"SCHED_RR"``, ``"nice -10"`` or ``"normal"``) and a token
        for :func:`restore_priority`.
    """
    try:
        old = (os.sched_getscheduler(0), os.sched_getparam(0))
        os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(int(priority)))
        return "SCHED_RR", ("sched", old)
    except (AttributeError, PermissionError, OSError):
        pass
    try:
        tid = threading.get_native_id()
        old = os.getpriority(os.PRIO_PROCESS, tid)
        os.setpriority(os.PRIO_PROCESS, tid, min(old, -10))
        return "nice -10", ("nice", old)
    except (AttributeError, PermissionError, OSError):
        return "normal", None


def restore_priority(token) -> None:
    """Undo :func:`realtime_priority` for the calling thread (best effort)."""
    try:
        if token and token[0] == "sched":
            policy, param = token[1]
            os.sched_setscheduler(0, policy, param)
        elif token and token[0] == "nice":
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), token[1])
    except (AttributeError, PermissionError, OSError):
        pass


# --------------------------------------------------------------------------- ports

def check_baud(baud: int, what: str = "baud") -> int:
    """Validate a line rate: one of :data:`codec.STANDARD_BAUDS`.

    Raises
    ------
    UserError
        Not a standard rate.
    """
    try:
        b = int(baud)
    except (TypeError, ValueError):
        raise UserError(f"{what} {baud!r}: not an integer; allowed: "
                        f"{', '.join(map(str, STANDARD_BAUDS))}") from None
    if b not in STANDARD_BAUDS:
        raise UserError(f"{what} {baud}: not a standard rate; allowed: {', '.join(map(str, STANDARD_BAUDS))}")
    return b


def open_port(port: str, baud: int) -> serial.Serial:
    """Open a serial port raw, non-blocking reads, exclusively where supported.

    Parameters
    ----------
    port : str
        Device path (``/dev/ttyUSB0``, a pty slave such as ``/dev/pts/3``) or a
        pyserial URL (``loop://``).
    baud : int
        Line rate, baud (a standard rate).

    Returns
    -------
    serial.Serial
        Open port, 8N1, ``timeout=0`` (reads return what is there), writes bounded
        by a 0.2 s write timeout.

    Raises
    ------
    PortOpenError
        The port does not exist, is locked by another process, or is not a tty.
    """
    kw = dict(baudrate=int(baud), timeout=0, write_timeout=0.2)
    try:
        return serial.serial_for_url(port, exclusive=True, **kw) if "://" in port \
            else serial.Serial(port, exclusive=True, **kw)
    except (ValueError, NotImplementedError, TypeError) as err:
        unsupported = err                   # exclusive not supported by this port type
    except serial.SerialException as err:
        code = getattr(err, "errno", None)
        if code in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES) and "lock" in str(err).lower():
            raise PortOpenError(f"{port}: in use by another process (exclusive lock held)") from None
        if code in (errno.EINVAL, errno.ENOTTY, errno.EOPNOTSUPP, errno.ENOLCK) and "lock" in str(err).lower():
            unsupported = err
        else:
            raise PortOpenError(f"{port}: cannot open: {err}") from None
    try:                                    # the lock itself is unsupported: open unlocked
        return serial.serial_for_url(port, **kw) if "://" in port else serial.Serial(port, **kw)
    except (serial.SerialException, ValueError, OSError) as err:
        raise PortOpenError(f"{port}: cannot open: {err} (exclusive lock unsupported: {unsupported})") from None


@dataclass
class LinkCounters:
    """Counters of one host-side link (codec counters plus the adapter's own).

    Attributes
    ----------
    crc_errors, framing_errors : int
        Bad frames dropped by the decoder.
    retries, timeouts : int
        Request retransmissions and ACK timeouts.
    stream_lost : int
        STREAM frames lost (by sequence gaps).
    links_lost : int
        LinkLost events (timeouts, exhausted retries, port failures).
    grab_timeouts : int
        Frame-grabber only: grabs that got no new frame in time (black frame given).
    rate_timeouts : int
        Bridge only: A/D reads that got no reply in time (last rates given).
    partial_frames, strips_missing : int
        Frame-grabber only: frames handed out with strips missing (their messages were
        lost), and how many strips that was in all.
    failed_commands : int
        Bridge only: velocity commands that were not acknowledged after every retry
        (the next command replaces them; see :class:`SerialBridge`).
    bad_replies : int
        Replies that did not decode.
    write_errors : int
        Port writes that failed or timed out.
    """

    crc_errors: int = 0
    framing_errors: int = 0
    retries: int = 0
    timeouts: int = 0
    stream_lost: int = 0
    links_lost: int = 0
    grab_timeouts: int = 0
    rate_timeouts: int = 0
    partial_frames: int = 0
    strips_missing: int = 0
    failed_commands: int = 0
    bad_replies: int = 0
    write_errors: int = 0

    def as_dict(self) -> dict:
        return dict(self.__dict__)


class SerialLink:
    """One serial port, one codec :class:`Endpoint` and a background I/O thread.

    The thread wakes on incoming bytes or every ``tick_s``, feeds the endpoint
    (``receive``, ``poll``), writes its output and hands the events to ``on_events``
    (called in the I/O thread with :attr:`cond` held). Callers in other threads send
    requests with :meth:`send` and wait on :attr:`cond`.

    Parameters
    ----------
    port : str
        Device path or pyserial URL.
    baud : int
        Line rate, baud (also gives the endpoint's wire-time allowance).
    name : str
        For thread names and messages.
    on_events : callable
        ``on_events(events, now)``; ``now`` is ``time.monotonic()``, s.
    tick_s : float
        Longest sleep of the I/O thread, s (it also wakes on every incoming byte).
    realtime : bool
        Run the I/O thread at real-time priority (:func:`realtime_priority`).
    **endpoint_kwargs
        Passed to :class:`~star_twin.hil.codec.Endpoint` (host side: ``sync_on_start`` True).
    """

    def __init__(self, port: str, baud: int, name: str, on_events: Callable[[list, float], None],
                 tick_s: float = 0.005, realtime: bool = False, **endpoint_kwargs) -> None:
        self.port_name = port
        self.name = name
        self.baud = int(baud)
        self.ser = open_port(port, self.baud)
        self.ep = Endpoint(baud=self.baud, **endpoint_kwargs)
        self.cond = threading.Condition(threading.RLock())
        self.on_events = on_events
        self.tick_s = float(tick_s)
        self.realtime = bool(realtime)
        self.port_ok = True
        self.port_error: str | None = None
        self.write_errors = 0
        self._stop = False
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        with self.cond:
            self._flush()                  # the endpoint's lone 0x00 first
        self._thread = threading.Thread(target=self._run, name=f"hil-{name}", daemon=True)
        self._thread.start()

    # ---- calls from any thread
    def send(self, payload: bytes) -> int:
        """Queue a reliable request now; returns its token (see ``Endpoint.send``)."""
        with self.cond:
            tok = self.ep.send(payload, time.monotonic())
            self._flush()
            return tok

    def unread(self) -> int:
        """Bytes received by the port that the I/O thread has not read yet (0 on error)."""
        try:
            return int(self.ser.in_waiting) if self.port_ok else 0
        except (serial.SerialException, OSError, TypeError):
            return 0

    def wait(self, predicate: Callable[[], bool], timeout: float) -> bool:
        """Wait (``cond`` held by the caller or not) until ``predicate()`` or timeout, s."""
        with self.cond:
            return self.cond.wait_for(predicate, timeout=max(0.0, timeout))

    def close(self) -> None:
        """Stop the I/O thread (after one last flush) and close the port."""
        if self._stop:
            return
        with self.cond:
            self._flush()
        self._stop = True
        try:
            os.write(self._wake_w, b"x")
        except OSError:
            pass
        self._thread.join(timeout=1.0)
        try:
            self.ser.close()
        except Exception:                  # noqa: BLE001 - closing a dead port
            pass
        for fd in (self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass

    # ---- internals (cond held)
    def _flush(self) -> None:
        out = self.ep.take_output()
        if not out or not self.port_ok:
            return
        try:
            n = self.ser.write(out)
            if n is not None and n < len(out):
                self.write_errors += 1
        except serial.SerialTimeoutException:
            self.write_errors += 1         # peer not reading: the link timers will tell
        except (serial.SerialException, OSError) as err:
            self._port_failed(err)

    def _port_failed(self, err: Exception) -> None:
        if not self.port_ok:
            return
        self.port_ok = False
        self.port_error = f"{self.port_name}: {err}"
        self.on_events([LinkLost(time.monotonic(), f"port failed: {err}")], time.monotonic())
        self.cond.notify_all()

    def _run(self) -> None:
        if self.realtime:
            realtime_priority()
        fd = self.ser.fileno() if hasattr(self.ser, "fileno") else None
        while not self._stop:
            data = b""
            try:
                if self.port_ok and fd is not None:
                    ready, _, _ = select.select([fd, self._wake_r], [], [], self.tick_s)
                    if self._wake_r in ready:
                        try:
                            os.read(self._wake_r, 64)
                        except OSError:
                            pass
                    if fd in ready:
                        data = self.ser.read(max(1, self.ser.in_waiting))
                elif self.port_ok:
                    time.sleep(self.tick_s)
                    data = self.ser.read(self.ser.in_waiting or 0)
                else:
                    time.sleep(self.tick_s)
            except (serial.SerialException, OSError, TypeError) as err:
                if self._stop:
                    break
                with self.cond:
                    self._port_failed(err)
                continue
            if self._stop:
                break
            now = time.monotonic()
            with self.cond:
                events: list[Event] = self.ep.receive(data, now) if data else []
                events += self.ep.poll(now)
                self._flush()
                if events:
                    self.on_events(events, now)
                self._flush()
                self.cond.notify_all()

    def counters(self, into: LinkCounters) -> LinkCounters:
        """Copy the endpoint's counters into ``into`` (cond held or not)."""
        s = self.ep.stats
        into.crc_errors = self.ep.decoder.crc_errors
        into.framing_errors = self.ep.decoder.framing_errors
        into.retries = s.retries
        into.timeouts = s.timeouts
        into.stream_lost = s.stream_lost
        into.write_errors = self.write_errors
        return into


class _Clock:
    """Maps a device clock (us, u64) to the host's monotonic clock (s).

    offset = min over samples of (host receive time - frame wire time - device time):
    the sample with the least extra delay wins; a device clock that jumps back (reboot)
    resets it. What the device does between sampling and sending (a grabber's read-out)
    is not known to the host and stays in the offset.
    """

    def __init__(self) -> None:
        self.offset: float | None = None
        self._last_us: int | None = None

    def update(self, t_us: int, rx_host: float, wire_s: float = 0.0) -> None:
        """One sample: device time ``t_us`` (µs) received at ``rx_host`` (s) after a
        frame that took ``wire_s`` on the line (the known part of the delay), s."""
        if self._last_us is not None and t_us < self._last_us:
            self.offset = None
        self._last_us = t_us
        o = rx_host - wire_s - t_us * 1e-6
        self.offset = o if self.offset is None else min(self.offset, o)

    def host(self, t_us: int, fallback: float) -> float:
        return fallback if self.offset is None else t_us * 1e-6 + self.offset


# --------------------------------------------------------------------------- frame grabber

class SerialFrameGrabber:
    """The frame grabber behind a serial port (a :class:`~star_twin.ports.Camera`).

    Parameters
    ----------
    port : str
        Serial device (or pty slave path).
    baud : int
        Line rate, baud (921,600 recommended at 10 Hz; sec. 9 of ``hil/PROTOCOL.md``).
    image_shape : (int, int)
        (rows, cols) of the grabber's image, px.
    period_s : float
        Control period, s; sets the default ``grab_timeout_s``.
    grab_timeout_s : float, optional
        Longest wait in :meth:`grab` for a new frame, s (default ``0.6 * period_s`` plus
        the line time of one strips frame, so that a grab at any phase gets a whole one).
    setup_timeout_s : float
        Longest wait for each set-up reply (scan table, stream control), s.
    divisor : int
        Send strips every ``divisor``-th video frame (1: the grabber's video rate is
        the control rate).
    strips_per_message : int
        Strips per STRIPS message (0: a whole frame in one). The default 1 costs 64 %
        more bytes than one message per frame, but a corrupted message then loses one
        strip, not the frame: at 1 % of bytes corrupted about half the strips of every
        frame arrive, against none (``hil/PROTOCOL.md`` sec. 9).
    realtime : bool
        Run the I/O thread at real-time priority.

    Attributes
    ----------
    stats : LinkCounters
        Live counters.
    last_arrival : float or None
        Host monotonic time the newest STRIPS frame was decoded, s.
    """

    def __init__(self, port: str, baud: int = DEFAULT_GRABBER_BAUD, *,
                 image_shape: tuple[int, int] = (480, 640), period_s: float = 0.1,
                 grab_timeout_s: float | None = None, setup_timeout_s: float = 2.0,
                 divisor: int = 1, strips_per_message: int = DEFAULT_STRIPS_PER_MESSAGE,
                 realtime: bool = False) -> None:
        self.baud = check_baud(baud, f"{port}: frame-grabber baud")
        self.strips_per_message = int(strips_per_message)
        self.image_shape = (int(image_shape[0]), int(image_shape[1]))
        self.period_s = float(period_s)
        self._grab_timeout_given = grab_timeout_s
        self.grab_timeout_s = 0.6 * self.period_s if grab_timeout_s is None else float(grab_timeout_s)
        #: Monotonic time by which :meth:`grab` must return whatever the timeout, s (the
        #: control loop sets it each step, so that a late start does not make a late step).
        self.give_up_at: float | None = None
        #: How long the last :meth:`grab` waited, s.
        self.last_wait_s = 0.0
        self.setup_timeout_s = float(setup_timeout_s)
        self.divisor = int(divisor)
        self.stats = LinkCounters()
        self.clock = _Clock()
        self.link_lost = False
        self.lost_reason: str | None = None
        self.t_lost: float | None = None
        self.last_arrival: float | None = None
        self._table_id = 0
        self._shape: tuple[int, int] | None = None
        self._asm: StripsAssembler | None = None
        self._order: np.ndarray | None = None     # wire position -> caller's strip index
        self._unorder: np.ndarray | None = None   # caller's strip index -> wire position
        self._frame_wire_s = 0.0
        self._first_part_rx = self._last_part_rx = 0.0
        self._newest: tuple[StripsFrame, float] | None = None
        self._returned: int | None = None        # counter of the last frame handed out
        self._last_counter = 0
        self._last_t: float | None = None
        self._replies: dict[int, Reply | Failed] = {}
        self._full: FullFrameAssembler | None = None
        self._full_counter: int | None = None
        self._full_image: np.ndarray | None = None
        self._full_last_rx = 0.0
        self.link = SerialLink(port, self.baud, "frame-grabber", self._on_events, realtime=realtime)

    # ---- I/O thread
    def _on_events(self, events: list, now: float) -> None:
        for ev in events:
            if isinstance(ev, Streamed):
                try:
                    msg = decode_message(ev.payload)
                except PayloadError:
                    self.stats.bad_replies += 1
                    continue
                if isinstance(msg, Strips):
                    if self._asm is not None and msg.table_id == self._table_id and (msg.n, msg.l) == self._shape:
                        self.clock.update(msg.t_us, now,
                                          wire_time_s(max_wire_size(len(ev.payload)), self.baud))
                        if self._asm.counter != msg.counter:
                            self._first_part_rx = now
                        self._last_part_rx = now
                        for f in self._asm.add(msg):
                            self._take(f, now)
                elif isinstance(msg, FullFrameChunk) and self._full is not None \
                        and self._full_counter is not None and self._is_full_frame(msg.counter):
                    self._full_last_rx = now
                    try:
                        img = self._full.add(msg)
                    except PayloadError:
                        self.stats.bad_replies += 1
                        continue
                    if img is not None:
                        self.clock.update(self._full.t_us, now)
                        self._full_image = img
            elif isinstance(ev, (Reply, Failed)):
                self._replies[ev.token] = ev
            elif isinstance(ev, LinkLost):
                if self.t_lost is None:
                    self.t_lost = now          # the first loss (a run stops on it)
                self.link_lost = True
                self.lost_reason = ev.reason
                self.stats.links_lost += 1
            elif isinstance(ev, LinkUp):
                self.link_lost = False

    def _tail_lost(self) -> bool:
        """The frame in progress has lost its last messages: it is done as it is (cond
        held). That is when it is overdue (its first message came more than its line
        time + TAIL_LATE_S ago), nothing of it has come for TAIL_QUIET_S, and no bytes
        wait unread in the port. A frame still arriving is never cut short: if it
        misses this grab, the next one takes it whole."""
        if self._asm is None or not self._asm.in_progress:
            return False
        now = time.monotonic()
        if now - self._first_part_rx < self.frame_wire_s() + TAIL_LATE_S or now - self._last_part_rx < TAIL_QUIET_S:
            return False
        if self.link.unread():
            return False                       # bytes wait in the port: our reader is late, not the line
        self._take(self._asm.flush(), self._last_part_rx)
        return True

    def _is_full_frame(self, counter: int) -> bool:
        """Whether a FULL_CHUNK with this counter belongs to the frame asked for (cond
        held). The grabber promises the next frame's counter; if that video frame is
        dropped (its renderer busy), a later one carries the image: the first chunk
        within 16 frames of the promise fixes the counter."""
        if self._full.counter is None and 0 <= (counter - self._full_counter) % 2**32 < 16:
            self._full_counter = counter
        return counter == self._full_counter

    def _take(self, f: StripsFrame, now: float) -> None:
        """A finished frame becomes the newest (cond held)."""
        self._newest = (f, now)
        self.last_arrival = now

    # ---- helpers
    def _request(self, msg, timeout: float, what: str):
        """Send a set-up request and wait for its reply message (decoded).

        A request that fails all its tries (a noisy line) is sent again until
        ``timeout`` s have passed: set-up requests are idempotent.
        """
        end = time.monotonic() + timeout
        why = "no answer"
        while True:
            left = end - time.monotonic()
            if left <= 0:
                raise DeviceTimeout(f"frame grabber on {self.link.port_name} did not answer {what} within "
                                    f"{timeout:g} s ({why}; wrong port or baud, or not powered?)")
            try:
                tok = self.link.send(encode_message(msg))
            except LinkError as err:
                raise DeviceError(f"frame grabber on {self.link.port_name}: {what}: {err}") from None
            got = self.link.wait(lambda: tok in self._replies, left)
            with self.link.cond:
                ev = self._replies.pop(tok, None)
            if not got or ev is None:
                continue
            if isinstance(ev, Failed):
                if ev.reason.startswith("rejected"):
                    raise DeviceError(f"frame grabber on {self.link.port_name} refused {what} ({ev.reason})")
                why = ev.reason
                continue
            break
        if not ev.payload:
            return None
        try:
            return decode_message(ev.payload)
        except PayloadError as err:
            raise DeviceError(f"frame grabber on {self.link.port_name}: bad reply to {what}: {err}") from None

    # ---- Camera port
    def set_scan_table(self, flat_index: np.ndarray) -> None:
        """Send the scan table (once; ARITH form when possible) and start the strips stream.

        Parameters
        ----------
        flat_index : np.ndarray
            Row-major flat pixel indices, shape (N, L), int.

        Raises
        ------
        DeviceTimeout
            No answer within ``setup_timeout_s`` per message.
        DeviceError
            The grabber refused the table or did not report it complete.
        """
        idx = np.asarray(flat_index)
        with self.link.cond:
            self._table_id = (self._table_id + 1) & 0xFFFF
            self._shape = (int(idx.shape[0]), int(idx.shape[1])) if idx.ndim == 2 else None
            self._asm = StripsAssembler(self._table_id, *self._shape) if self._shape else None
            self._newest = None
            self._returned = None
        # the table goes out interleaved (frames cut short still cover the whole target);
        # frames are put back in the caller's order in grab()
        self._order = interleaved_order(idx.shape[0]) if idx.ndim == 2 else None
        self._unorder = np.argsort(self._order) if self._order is not None else None
        self._frame_wire_s = wire_time_s(strips_frame_bytes(*self._shape, self.strips_per_message),
                                         self.baud) if self._shape else 0.0
        msgs = scan_table_messages(idx[self._order] if self._order is not None else idx, self.image_shape,
                                   table_id=self._table_id, max_payload=TABLE_MESSAGE_BYTES)
        status = None
        for m in msgs:
            status = self._request(m, self.setup_timeout_s, "SCAN_TABLE")
        if not isinstance(status, TableStatus) or not status.complete or status.table_id != self._table_id:
            raise DeviceError(f"frame grabber on {self.link.port_name}: scan table not accepted ({status})")
        if self._grab_timeout_given is None:
            self.grab_timeout_s = 0.6 * self.period_s + self.frame_wire_s()
        self._request(StreamControl(True, self.divisor, self.strips_per_message), self.setup_timeout_s,
                      "STREAM_CONTROL")

    def grab(self) -> Frame:
        """The newest strips frame not yet returned.

        Waits at most ``grab_timeout_s`` for one, and never past :attr:`give_up_at`
        when that is set. A frame is done when its last strip arrives, or when nothing
        more of it comes while it is overdue (its last messages were lost:
        :meth:`_tail_lost`). Strips whose messages were lost are zeros, marked in
        ``Frame.strips_valid`` (counted in ``stats.partial_frames``,
        ``stats.strips_missing``). Without any frame (grabber stalled or link down) it
        returns a frame that repeats the last counter and time stamp, with black strips,
        shape (N, L) zeros: the flight code sees a stale frame (and no edge), declares the target
        lost and resets the thrusters (counted in ``stats.grab_timeouts``).

        Returns
        -------
        Frame
            ``strips`` set, shape (N, L) uint8; ``t`` = exposure time on the host's
            monotonic clock, s.
        """
        if self._shape is None:
            raise RuntimeError("set_scan_table() first")
        fresh = lambda: self._newest is not None and self._newest[0].counter != self._returned  # noqa: E731
        wait = self.grab_timeout_s
        if self.give_up_at is not None:
            wait = min(wait, self.give_up_at - time.monotonic())
        t_call = time.monotonic()
        end = t_call + max(0.0, wait)
        while not self.link.wait(lambda: fresh() or self._tail_lost(), min(max(0.0, end - time.monotonic()),
                                                                          TAIL_QUIET_S)):
            if time.monotonic() >= end:
                break
        self.last_wait_s = time.monotonic() - t_call
        with self.link.cond:
            if fresh():
                msg, rx = self._newest
                if not msg.valid.all():
                    self.stats.partial_frames += 1
                    self.stats.strips_missing += int((~msg.valid).sum())
                self._returned = msg.counter
                self._last_counter = msg.counter
                frame = msg.to_frame(self.clock.host(msg.t_us, rx), self._unorder)   # caller's order
                self._last_t = frame.t
                return frame
            self.stats.grab_timeouts += 1
            # Nothing new: the last frame's counter and time stamp (a flight computer that
            # checks them sees a stale frame) and black strips (one that does not sees no
            # edge): either way the target is lost and the thrusters are reset.
            return Frame(t=self._last_t if self._last_t is not None else time.monotonic(),
                         strips=np.zeros(self._shape, np.uint8), counter=self._last_counter)

    def grab_full(self, timeout_s: float | None = None) -> Frame:
        """Capture and fetch a full frame (set-up and display), re-asking for lost chunks.

        Parameters
        ----------
        timeout_s : float, optional
            Give up after this long, s (default: twice the frame's wire time on the
            share of the line the strips leave free, + 2 s).

        Returns
        -------
        Frame
            ``image`` set, shape (rows, cols) uint8; ``t`` = exposure time (host clock), s.

        Raises
        ------
        DeviceTimeout
            The frame did not arrive complete in time.
        """
        with self.link.cond:
            self._full = FullFrameAssembler()
            self._full_image = None
            self._full_counter = None
        st = self._request(FullFrameRequest(), self.setup_timeout_s, "FULL_REQUEST")
        if not isinstance(st, FullFrameStatus):
            raise DeviceError(f"frame grabber on {self.link.port_name}: bad FULL_STATUS {st}")
        with self.link.cond:
            self._full_counter = st.counter
            self._full_last_rx = time.monotonic()
        wire = wire_time_s(st.n_chunks * max_wire_size(st.chunk_bytes + 25), self.baud) / (1.0 - self._strips_share())
        t_end = time.monotonic() + (2 * wire + 2.0 if timeout_s is None else timeout_s)
        quiet = 0.3 + 4 * wire_time_s(max_wire_size(st.chunk_bytes + 25), self.baud)
        try:
            while True:
                left = t_end - time.monotonic()
                if left <= 0:
                    missing = len(self._full.missing()) if self._full else st.n_chunks
                    raise DeviceTimeout(f"frame grabber on {self.link.port_name}: full frame {st.counter} "
                                        f"incomplete after the timeout ({missing} of {st.n_chunks} chunks missing)")
                if self.link.wait(lambda: self._full_image is not None, min(left, 0.05)):
                    with self.link.cond:
                        img, asm = self._full_image, self._full
                    return asm.to_frame(img, self.clock.host(asm.t_us, time.monotonic()))
                with self.link.cond:
                    idle = time.monotonic() - self._full_last_rx
                    counter = self._full_counter
                    missing = self._full.missing() if self._full.counter == counter else list(range(st.n_chunks))
                if idle > quiet:                 # chunks lost: ask again for the missing runs
                    for first, n in _runs(missing):
                        self._request(FullFrameRequest(counter, first, n), self.setup_timeout_s,
                                      "FULL_REQUEST (resend)")
                    with self.link.cond:
                        self._full_last_rx = time.monotonic()
        finally:
            with self.link.cond:
                self._full = None
                self._full_counter = None

    def frame_wire_s(self) -> float:
        """Line time of one strips frame (all its STRIPS messages), s; 0 before a scan table."""
        return self._frame_wire_s

    def _strips_share(self) -> float:
        """Fraction of the line the strips stream takes, at most 0.9."""
        return min(0.9, self.frame_wire_s() / (self.period_s * self.divisor))

    def close(self) -> None:
        """Stop streaming (best effort) and close the port."""
        if self.link.port_ok and not self.link_lost:
            try:
                self.link.send(encode_message(StreamControl(False, 1)))
                time.sleep(0.01)
            except LinkError:
                pass
        self.link.close()

    def counters(self) -> LinkCounters:
        """A snapshot of :attr:`stats` with the codec counters filled in."""
        with self.link.cond:
            return LinkCounters(**self.link.counters(self.stats).as_dict())


def _runs(idx: Sequence[int]) -> list[tuple[int, int]]:
    """Sorted indices -> (first, count) of each contiguous run."""
    out: list[tuple[int, int]] = []
    for i in idx:
        if out and out[-1][0] + out[-1][1] == i:
            out[-1] = (out[-1][0], out[-1][1] + 1)
        else:
            out.append((i, 1))
    return out


# --------------------------------------------------------------------------- LM629 bridge

class SerialBridge:
    """The LM629 bridge behind a serial port: ``.thrusters`` and ``.rates``.

    On construction it initialises the 8 axes, one TRANSACT each (``LM629Host.initialise``:
    RESET, RSTI, filter kp 30 / kd 100, acceleration; motors stay off; the status bytes
    checked), and reads a first status.

    Parameters
    ----------
    port : str
        Serial device (or pty slave path).
    baud : int
        Line rate, baud (115,200 recommended at 10 Hz).
    cfg : FlightConfig
        For ``rpm_limit`` (<= 3200 RPM) and ``period_s``.
    rate_scale : RateScale
        Gyro A/D calibration.
    initialise : bool
        Send the LM629 start-up sequence.
    accel_rpm_s : float
        Velocity-mode acceleration loaded at start-up, rpm/s.
    setup_timeout_s : float
        Longest wait for the start-up replies, s.
    reply_wait_s : float, optional
        Longest wait for a READ_ADC / READ_STATUS reply in a port call, s (default:
        twice the exchange's wire time + 4 ms).
    clock_hz, counts_per_rev : float, int
        LM629 clock and encoder resolution.
    realtime : bool
        Run the I/O thread at real-time priority.

    Attributes
    ----------
    thrusters : SerialThrusters
    rates : SerialRateSensor
    stats : LinkCounters
    tripped : bool
        A lost link stopped the thrusters; commands stay zero until :meth:`rearm`.
    commanded_rpm : np.ndarray
        Speeds of the last velocity command sent, shape (8,), rev/min (after clamping).
    """

    def __init__(self, port: str, baud: int = DEFAULT_BRIDGE_BAUD, cfg: FlightConfig | None = None, *,
                 rate_scale: RateScale = RateScale(), initialise: bool = True,
                 accel_rpm_s: float = 50_000.0, setup_timeout_s: float = 2.0,
                 reply_wait_s: float | None = None, clock_hz: float = CLOCK_HZ,
                 counts_per_rev: int = COUNTS_PER_REV, realtime: bool = False) -> None:
        if cfg is None:
            from star_twin.config import load_config
            cfg = load_config()
        self.cfg = cfg
        self.baud = check_baud(baud, f"{port}: bridge baud")
        self.rate_scale = rate_scale
        self.clock_hz = float(clock_hz)
        self.counts_per_rev = int(counts_per_rev)
        self.rpm_limit = min(float(cfg.rpm_limit), THRUSTER_RPM_LIMIT)
        self.host = LM629Host(self.clock_hz, self.counts_per_rev, self.rpm_limit)
        self.period_s = float(cfg.period_s)
        exch = wire_time_s(max_wire_size(1) + max_wire_size(72), self.baud)
        self.reply_wait_s = 2 * exch + 0.004 if reply_wait_s is None else float(reply_wait_s)
        self.setup_timeout_s = float(setup_timeout_s)
        self.stats = LinkCounters()
        self.clock = _Clock()
        self.tripped = False
        self.lost_reason: str | None = None
        self.t_tripped: float | None = None
        self.link_up = False
        self.commanded_rpm = np.zeros(N_THRUSTERS)
        self._replies: dict[int, Reply | Failed] = {}
        self._waiting: set[int] = set()        # tokens a caller waits on (others are not kept)
        self._vel_token: int | None = None
        self._vel_next: SetVelocities | None = None
        self._vel_last: SetVelocities | None = None
        self._t_command = -float("inf")        # when _command last ran, monotonic s
        self._status: deque[tuple[CycleStatus, float]] = deque(maxlen=64)
        self._prev_fault_set: frozenset[str] = frozenset()
        self._faults: list[str] = []
        self._adc: tuple[tuple[int, int, int], float, int] | None = None   # counts, host t, token
        self.link = SerialLink(port, self.baud, "bridge", self._on_events, realtime=realtime)
        self.thrusters = SerialThrusters(self)
        self.rates = SerialRateSensor(self)
        try:
            if initialise:
                self._start_up(accel_rpm_s)
            self._request(ReadStatus(), self.setup_timeout_s, "READ_STATUS")
        except BaseException:
            self.link.close()
            raise

    def _start_up(self, accel_rpm_s: float) -> None:
        """Initialise the 8 LM629s, one TRANSACT per axis (about 80 bytes each way, so
        that it gets through a noisy line; each is retried on its own), and check each
        chip's status bytes (``LM629Host.check_initialise``).

        Raises
        ------
        DeviceTimeout
            An axis's TRANSACT not answered within ``setup_timeout_s``.
        DeviceError
            A chip failed its reset checks, or latched a command error.
        """
        seq = self.host.initialise(accel_rpm_s=accel_rpm_s)
        for axis in range(N_THRUSTERS):
            rep = self._request(Transact.for_axis(axis, seq), self.setup_timeout_s,
                                f"the LM629 start-up TRANSACT of T{axis + 1}")
            if not isinstance(rep, TransactReply) or len(rep.results) != len(seq):
                raise DeviceError(f"bridge on {self.link.port_name}: unexpected reply to the start-up "
                                  f"TRANSACT of T{axis + 1}: {rep}")
            if any(r.result for r in rep.results):
                raise DeviceError(f"bridge on {self.link.port_name}: T{axis + 1}: start-up transaction "
                                  f"not run (result bits {[r.result for r in rep.results]})")
            problems = self.host.check_initialise([r.as_result() for r in rep.results])
            if problems:
                raise DeviceError(f"bridge on {self.link.port_name}: T{axis + 1} LM629 start-up: "
                                  f"{'; '.join(problems)}")

    # ---- I/O thread (cond held)
    def _on_events(self, events: list, now: float) -> None:
        resend = False
        for ev in events:
            if isinstance(ev, Reply):
                if ev.token in self._waiting:
                    self._replies[ev.token] = ev
                try:
                    rep = decode_reply(ev.payload)
                except PayloadError:
                    self.stats.bad_replies += 1
                    rep = None
                if isinstance(rep, CycleStatus):
                    self._take_status(rep, now, wire_time_s(max_wire_size(len(ev.payload)), self.baud))
                elif isinstance(rep, AdcReading):
                    self.clock.update(rep.t_us, now, wire_time_s(max_wire_size(len(ev.payload)), self.baud))
                    self._adc = (rep.counts, self.clock.host(rep.t_us, now), ev.token)
                if ev.token == self._vel_token:
                    self._vel_token = None
                    self._send_next_velocity()
            elif isinstance(ev, Failed):
                if ev.token in self._waiting:
                    self._replies[ev.token] = ev
                if ev.token == self._vel_token:
                    self._vel_token = None
                    if ev.reason.startswith("rejected"):
                        # the bridge refuses it: sending it again would not help
                        self._faults.append(f"bridge: velocity command rejected ({ev.reason})")
                    elif ev.seq is not None:                 # all tries failed (not flushed)
                        self.stats.failed_commands += 1
                        resend = True
            elif isinstance(ev, LinkLost):
                self.link_up = False
                self.stats.links_lost += 1
                self._trip(ev.reason, now)
            elif isinstance(ev, LinkUp):
                self.link_up = True
        # After the whole batch, so that a LinkLost in it (trip: zero) wins over the
        # re-send of a command that failed all its tries (speeds are absolute, a repeat
        # is harmless); a newer command waiting goes instead.
        if self._vel_token is None:
            if resend and self._vel_next is None and not self.tripped and self.link_up and self.link.port_ok:
                self._vel_next = self._vel_last
            self._send_next_velocity()

    def _take_status(self, st: CycleStatus, now: float, wire_s: float) -> None:
        if self._status and st.t_us <= self._status[-1][0].t_us:
            self._status.clear()               # bridge rebooted (clock went back)
        self.clock.update(st.t_us, now, wire_s)
        self._status.append((st, now))
        # Axis faults are latched status bits: report each when it appears, not on every
        # status; bridge flags (failsafe, e-stop) are reported whenever they are set.
        now_faults = st.faults()
        self._faults += [f for f in now_faults if not f.startswith("T") or f not in self._prev_fault_set]
        self._prev_fault_set = frozenset(f for f in now_faults if f.startswith("T"))
        if st.flags & FLAG_FAILSAFE:
            # the bridge's watchdog stopped the motors: the host did not keep the link
            # alive, so it trips too; motors run again only after rearm()
            self._trip("bridge failsafe: its watchdog stopped the motors (no host frame within "
                       "its heartbeat timeout)", now)

    def _trip(self, reason: str, now: float) -> None:
        """Lost link: command zero now and refuse commands until :meth:`rearm` (cond held)."""
        first = not self.tripped
        if first:
            self.tripped = True
            self.lost_reason = reason
            self.t_tripped = now
            self._faults.append(LINK_LOST)
        if first or self.link.port_ok:
            self._command(np.zeros(N_THRUSTERS))

    def _send_next_velocity(self) -> None:
        req, self._vel_next = self._vel_next, None
        if req is not None:
            self._send_velocity(req)

    def _send_velocity(self, req: SetVelocities) -> None:
        try:
            self._vel_token = self.link.ep.send(encode_request(req), time.monotonic())
            self.link._flush()
        except LinkError:
            self._vel_next = req               # queue full: keep only the newest

    def _command(self, rpm) -> None:
        """Latest-wins velocity command (cond held).

        First the link timer: after a stall of this process (the I/O thread not run for
        longer than the link timeout) the link counts as lost before anything is sent,
        whatever frames wait unread in the port, so a frozen host trips instead of
        re-commanding motors that the bridge's watchdog has stopped.
        """
        now = time.monotonic()
        gap = self.link.ep.check_gap(now)
        if gap:
            self._on_events(gap, now)          # trips: zero from here on
        if self.tripped:
            rpm = np.zeros(N_THRUSTERS)        # on a lost link the adapter itself stops
        req = SetVelocities.from_rpm(rpm, self.clock_hz, self.counts_per_rev, self.rpm_limit)
        self._vel_last = req
        self._t_command = time.monotonic()
        self.commanded_rpm = np.array([velocity_word_to_rpm(w, self.clock_hz, self.counts_per_rev)
                                       for w in req.words])
        if self._vel_token is None:
            self._send_velocity(req)
        else:
            self._vel_next = req               # one in flight: send the newest when it is answered

    # ---- helpers
    def _ask(self, req) -> int | None:
        """Send a request whose reply a caller will wait for; None if it cannot be sent."""
        with self.link.cond:
            try:
                tok = self.link.ep.send(encode_request(req), time.monotonic())
            except LinkError:
                return None
            self._waiting.add(tok)
            self.link._flush()
            return tok

    def _await(self, tok: int, timeout: float) -> Reply | Failed | None:
        """Wait for the answer to ``tok``; None on timeout (a late answer is then dropped)."""
        self.link.wait(lambda: tok in self._replies, timeout)
        with self.link.cond:
            self._waiting.discard(tok)
            return self._replies.pop(tok, None)

    def _request(self, req, timeout: float, what: str):
        """Send a set-up request until it is answered (a request that fails all its
        tries on a noisy line is sent again: set-up requests are idempotent), at most
        ``timeout`` s in all; the decoded reply."""
        end = time.monotonic() + timeout
        why = "no answer"
        while True:
            left = end - time.monotonic()
            if left <= 0:
                raise DeviceTimeout(f"bridge on {self.link.port_name} did not answer {what} within "
                                    f"{timeout:g} s ({why}; wrong port or baud, or not powered?)")
            tok = self._ask(req)
            if tok is None:
                raise DeviceError(f"bridge on {self.link.port_name}: {what}: send queue full")
            ev = self._await(tok, left)
            if isinstance(ev, Failed):
                if ev.reason.startswith("rejected"):
                    raise DeviceError(f"bridge on {self.link.port_name} refused {what} ({ev.reason})")
                why = ev.reason
                continue
            if ev is not None:
                break
        try:
            return decode_reply(ev.payload)
        except PayloadError as err:
            raise DeviceError(f"bridge on {self.link.port_name}: bad reply to {what}: {err}") from None

    def _window(self) -> float | None:
        """Span of the speed window available now (newest status and one >= 10 ms older), s."""
        cur = self._status[-1][0]
        for old, _ in reversed(self._status):
            if cur.t_us - old.t_us >= 10_000:
                return (cur.t_us - old.t_us) * 1e-6
        return None

    def _rpm_now(self) -> tuple[np.ndarray, float]:
        """Speeds from the newest status and one >= 10 ms older, shape (8,) rpm; host time, s.

        The position difference over the window is timed by the bridge clock, which is
        not aligned with the chips' 256 µs samples: +-1 sample of jitter, +-0.26 % over
        0.1 s. A reading past the hard limit by less than 5 % is that jitter and is
        clipped to the limit (the chips cannot be commanded faster); a larger one is
        reported as an overspeed fault and passed through.
        """
        cur, rx = self._status[-1]
        t = self.clock.host(cur.t_us, rx)
        rpm = None
        for old, _ in reversed(self._status):
            if cur.t_us - old.t_us >= 10_000:
                rpm = rpm_between(old, cur, self.counts_per_rev)
                break
        if rpm is None:
            rpm = cur.rpm_rdrv(self.clock_hz, self.counts_per_rev)
        lim = THRUSTER_RPM_LIMIT
        over = np.abs(rpm) > 1.05 * lim
        for i in np.flatnonzero(over):
            self._faults.append(f"T{i + 1}: overspeed ({rpm[i]:.0f} rpm)")
        return np.where(over, rpm, np.clip(rpm, -lim, lim)), t

    def _refresh(self) -> None:
        """Fresh speeds outside the loop: READ_STATUS, and a second one 20 ms later when
        the window to the previous status would exceed three periods (blocks ~25 ms;
        with late replies up to 2 x REFRESH_WAIT_S: no loop is waiting, and a status
        given up on too soon would report speeds from before the last command)."""
        for k in range(2):
            tok = self._ask(ReadStatus())
            if tok is None or self._await(tok, REFRESH_WAIT_S) is None:
                return
            with self.link.cond:
                w = self._window()
            if w is not None and w <= STALE_PERIODS * self.period_s:
                return
            if k == 0:
                time.sleep(0.02)

    def rearm(self) -> None:
        """The operator's re-enable after a lost link: commands are honoured again.

        Raises
        ------
        DeviceError
            The link is still down.
        """
        with self.link.cond:
            if not self.link_up or not self.link.port_ok:
                raise DeviceError(f"bridge on {self.link.port_name}: link still down ({self.lost_reason})")
            self.tripped = False

    def counters(self) -> LinkCounters:
        """A snapshot of :attr:`stats` with the codec counters filled in."""
        with self.link.cond:
            return LinkCounters(**self.link.counters(self.stats).as_dict())

    def close(self) -> None:
        """Command zero, give it a moment to go out, close the port."""
        with self.link.cond:
            if self.link.port_ok:
                self._command(np.zeros(N_THRUSTERS))
        if self.link.port_ok:
            self.link.wait(lambda: self._vel_token is None, self.reply_wait_s + 0.05)
        self.link.close()


class SerialThrusters:
    """The 8 thrusters through the bridge (a :class:`~star_twin.ports.Thrusters`).

    ``command_rpm`` sends one SET_VELOCITIES (34 bytes) without waiting; if the
    previous one is still in flight, only the newest command is kept and sent when it
    is answered. ``read`` returns the newest CYCLE_STATUS (in the control loop: the
    reply to the previous cycle's command) without waiting, unless it is older than
    :data:`STALE_PERIODS` control periods and no command went out in that time (no
    loop running), when it asks for a fresh one (READ_STATUS). In a running loop a
    stale status (its replies lost on a noisy line) is returned as it is: its ``t``
    says how old it is.
    """

    def __init__(self, bridge: SerialBridge) -> None:
        self.bridge = bridge

    def command_rpm(self, rpm: np.ndarray) -> None:
        """Command shaft speeds, shape (8,), rev/min; clamped to +-min(rpm_limit, 3200), NaN -> 0.

        While the adapter is tripped (lost link) this commands zero.
        """
        r = np.asarray(rpm, dtype=float).reshape(-1)
        if r.shape != (N_THRUSTERS,):
            raise ValueError(f"need {N_THRUSTERS} speeds, got shape {np.shape(rpm)}")
        b = self.bridge
        with b.link.cond:
            b._command(r)

    def stop(self) -> None:
        """Command every thruster to zero now (sent even if the link is down)."""
        b = self.bridge
        with b.link.cond:
            b._command(np.zeros(N_THRUSTERS))

    def read(self) -> ThrusterState:
        """Speeds reached and fault events since the last read.

        Returns
        -------
        ThrusterState
            ``rpm``, shape (8,), rev/min: mean speed between the newest status and
            one at least 10 ms older (encoder positions; in the control loop, over the
            last period); ``t``: when the bridge sampled it, host clock, s; ``faults``
            includes ``"link lost"`` while tripped.
        """
        b = self.bridge
        now = time.monotonic()
        with b.link.cond:
            stale = not b._status or now - b._status[-1][1] > STALE_PERIODS * b.period_s
            # In a running loop (commands flowing) the next command's reply brings a fresh
            # status; a noisy line that lost a few is no reason to block the loop.
            commanding = now - b._t_command < STALE_PERIODS * b.period_s
        if stale and not commanding and not b.tripped and b.link.port_ok:
            b._refresh()
        with b.link.cond:
            if b._status:
                rpm, t = b._rpm_now()
            else:
                rpm, t = np.zeros(N_THRUSTERS), now
            faults = list(b._faults)
            b._faults.clear()
            if b.tripped and LINK_LOST not in faults:
                faults.append(LINK_LOST)
            return ThrusterState(t=t, rpm=rpm, faults=tuple(faults))


class SerialRateSensor:
    """The 3 rate gyros on the bridge's A/D (a :class:`~star_twin.ports.RateSensor`).

    ``read`` does one READ_ADC round trip (at most ``reply_wait_s``); without an
    answer it returns the newest rates it has (zeros before the first), counted in
    ``stats.rate_timeouts``.
    """

    def __init__(self, bridge: SerialBridge) -> None:
        self.bridge = bridge
        #: How long the last :meth:`read` took, s.
        self.last_wait_s = 0.0

    def read(self) -> Rates:
        """Body rates (p, q, r), shape (3,), rad/s, scaled by ``bridge.rate_scale``.

        ``t`` is when the bridge sampled the A/D, host clock, s.
        """
        b = self.bridge
        t_call = time.monotonic()
        tok = b._ask(ReadAdc()) if b.link.port_ok else None
        if tok is None or b._await(tok, b.reply_wait_s) is None:
            b.stats.rate_timeouts += 1
        self.last_wait_s = time.monotonic() - t_call
        with b.link.cond:
            if b._adc is None:
                return Rates(t=time.monotonic(), pqr=np.zeros(3))
            counts, t, _ = b._adc
            return Rates(t=t, pqr=counts_to_rad_s(counts, b.rate_scale))
