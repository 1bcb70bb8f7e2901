"""Host: serial ports, their I/O threads and real-time scheduling, for the HIL adapters.

The adapters (the flight ports of :mod:`star_twin.core.ports` over pyserial) are:

- :class:`~star_twin.hil.host_grabber.SerialFrameGrabber`, a :class:`~star_twin.core.ports.Camera`: it sends the scan
  table once (``grabber_protocol.scan_table_messages``), then turns the STRIPS stream
  into ``Frame.strips``; :meth:`SerialFrameGrabber.grab_full` asks for a full frame.
- :class:`~star_twin.hil.host_bridge.SerialBridge` talks to the LM629 bridge and gives two ports:
  ``.thrusters`` (:class:`~star_twin.core.ports.Thrusters`: one SET_VELOCITIES per cycle,
  clamped by the ``lm629`` helpers) and ``.rates`` (:class:`~star_twin.core.ports.RateSensor`:
  the gyro A/D channels).

Threads and blocking. Each port has one background I/O thread (:class:`SerialLink`)
that reads the port, drives the link :class:`~star_twin.hil.link.Endpoint` (retries,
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
- On ``LinkLost`` (no valid frame for 250 ms, whatever is buffered, checked also
  before every thruster command, so a host that was itself stalled trips on waking; no
  request answered for 1 s; or the port itself failing, e.g. a USB adapter pulled out
  or a pty closed), and on a bridge status with its failsafe flag, the thruster
  adapter *trips*: it commands zero at once (sent even
  though the link may be down: the bridge's own 250 ms watchdog covers the case where
  it does not arrive), reports ``"link lost"`` in every ``ThrusterState.faults`` while
  tripped, and turns every later ``command_rpm`` into zero until :meth:`SerialBridge.rearm`
  (the operator's explicit re-arm) after the link is back. A velocity command that fails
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
from dataclasses import dataclass
from typing import Callable

import serial

from star_twin.core.errors import UserError
from star_twin.hil.link import STANDARD_BAUDS, Endpoint, Event, LinkLost

#: Default line rates, baud (``hil/PROTOCOL.md`` sec. 9: the recommended rates at 10 Hz).
DEFAULT_GRABBER_BAUD = 921_600
DEFAULT_BRIDGE_BAUD = 115_200
#: Fault string the thruster adapter reports while tripped by a lost link.
LINK_LOST = "link lost"
#: ``SerialThrusters.read`` asks for a fresh status when the newest is this many periods old.
#: Longest wait for each READ_STATUS reply when ``thrusters.read`` refreshes outside a
#: running loop, s (the link's 4 tries of 50 ms, and a margin for a stalled machine).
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
    """Validate a line rate: one of :data:`link.STANDARD_BAUDS`.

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
    """Counters of one host-side link (link counters plus the adapter's own).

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
    """One serial port, one link :class:`Endpoint` and a background I/O thread.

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
        Passed to :class:`~star_twin.hil.link.Endpoint` (host side: ``sync_on_start`` True).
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


#: A set-up request to a device that is heard (valid frames arrive) but whose requests
#: keep failing (a noisy line) is retried for up to this many times its timeout.
SETUP_NOISY_FACTOR = 5.0


def _setup_left(link: "SerialLink", t0: float, timeout: float) -> float:
    """Time left for a set-up request first sent at ``t0``, s: ``timeout`` for a silent
    device, up to ``SETUP_NOISY_FACTOR * timeout`` while valid frames still arrive."""
    now = time.monotonic()
    heard = link.ep.link_up and link.ep.last_rx_time is not None and now - link.ep.last_rx_time < 0.5
    return t0 + (SETUP_NOISY_FACTOR * timeout if heard else timeout) - now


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


