"""The bench emulator: STAR's serial devices behind pseudo-terminals, driven by the twin.

One bench loop (in this thread: :meth:`Bench.serve`, as ``star-twin bench`` runs it; in
a background thread: :meth:`Bench.start`; or in a process of its own:
:class:`BenchProcess`) emulates, in real time (``time.monotonic``):

- the **frame grabber** (:class:`GrabberNode`): renders the twin's camera (``SimCamera``)
  every control period, streams the scan strips of the table the host sent, and full
  frames on request;
- the **LM629 bridge** (``bridge_protocol.BridgeNode`` over ``BridgeCore`` with 8
  ``LM629Chip``) and its gyro A/D, fed from the twin's rate gyros (``SimRateSensor``);
- the **plant**: the twin, whose thrust comes from the emulated motors' real velocity
  (each chip's encoder velocity, :class:`ChipMotors` stands in for ``twin.motors``), or,
  with ``only="camera"`` (real bridge), from speeds the host feeds back
  (:class:`FeedMotors`, UDP datagrams of 8 big-endian float64 RPM).

Each device sits behind its own pty pair (``os.openpty``; the device side is put in raw
mode with ``tty.setraw``); the host opens the slave path as it would open
``/dev/ttyUSB0``. Bytes leave each device at its line rate (``throttle``: a UART does
not wait for a reader, so bytes the host does not take are lost), and every device
keeps its own clock (µs since the bench started).

The camera image is rendered by a helper process (:class:`RenderProcess`): MuJoCo's
pixel read-back holds the interpreter lock for the whole render, which in the bench's
own process would stall the emulated bridge for 10 ms per frame (100 ms and more on a
loaded machine). With ``realtime`` the bench loop runs at ``SCHED_RR`` priority
:data:`LOOP_PRIORITY` and the renderer at :data:`RENDER_PRIORITY`, below it.

Faults for tests and drills: :meth:`Bench.cut_link` closes a pty master (a pulled
cable: the bridge firmware keeps running, so its watchdog stops the motors) or, with
``silent=True``, stops moving bytes (a broken wire), :meth:`Bench.stall_camera` stops
the strips (the link stays up), :meth:`Bench.set_corruption` flips bytes in the pump
(:class:`Corruptor`).

Ground truth (:meth:`Bench.true_body_state`) is for logging only (``run_hil(truth=...)``).
"""
from __future__ import annotations

import errno
import json
import math
import os
import pickle
import select
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
import tty
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from star_twin.config import FlightConfig, clamp_rpm
from star_twin.errors import UserError
from star_twin.hil.bridge_protocol import BridgeCore, BridgeNode, RateScale, rad_s_to_counts
from star_twin.hil.codec import Endpoint, PayloadError
from star_twin.hil.grabber_protocol import (ALL_CHUNKS, FULL_CHUNK_BYTES, NEW_FRAME,
                                            FullFrameChunk, FullFrameRequest, FullFrameStatus,
                                            ScanTableAssembler, ScanTableChunk, StreamControl,
                                            decode_message, encode_message, full_frame_messages,
                                            strips_messages)
from star_twin.hil.lm629 import CLOCK_HZ, LM629Chip, LM629Host
from star_twin.hil.serial_devices import realtime_priority, restore_priority
from star_twin.ports import N_THRUSTERS

DEVICES = ("frame_grabber", "bridge")
#: Real-time priorities (SCHED_RR) of the bench loop (the host's loop uses the same,
#: ``serial_devices.realtime_priority`` default) and of the bench's render process.
LOOP_PRIORITY = 10
RENDER_PRIORITY = 5
#: Output a pty link holds for a host that does not read, s of line time (older is lost).
MAX_BACKLOG_S = 1.0
#: ``--only`` choices -> emulated device.
ONLY = {"camera": "frame_grabber", "bridge": "bridge"}


# --------------------------------------------------------------------------- faults

class Corruptor:
    """Flip bits in a byte stream (fault injection in the bench's pump).

    Parameters
    ----------
    rate : float
        0..1. ``mode="byte"``: each byte is corrupted with this probability
        (independently). ``mode="frame"``: one byte (at a random place) of every
        ``round(1 / rate)``-th frame is corrupted, frames being the runs of bytes
        between 0x00 delimiters: exactly ``rate`` of the frames, reproducibly.
    mode : str
        ``"byte"`` or ``"frame"``.
    seed : int
        Seeds the random source (which bytes, which bits).

    Attributes
    ----------
    corrupted : int
        Bytes changed so far.
    """

    def __init__(self, rate: float, mode: str = "byte", seed: int = 0) -> None:
        if not 0.0 <= float(rate) <= 1.0:
            raise ValueError(f"corruption rate must be in [0, 1], got {rate!r}")
        if mode not in ("byte", "frame"):
            raise ValueError(f"mode must be 'byte' or 'frame', got {mode!r}")
        self.rate, self.mode = float(rate), mode
        self.every = max(1, int(round(1.0 / self.rate))) if self.rate > 0 else 0
        self.rng = np.random.default_rng(seed)
        self.corrupted = 0
        self._frames = 0                       # frames seen (mode "frame")
        self._open = False                     # a frame started in an earlier chunk

    def __call__(self, data: bytes) -> bytes:
        if not data or self.rate <= 0.0:
            return data
        a = np.frombuffer(data, dtype=np.uint8).copy()
        if self.mode == "byte":
            hit = np.flatnonzero(self.rng.random(a.size) < self.rate)
        else:
            hit = []
            ends = np.flatnonzero(a == 0)
            start = 0
            for e in list(ends) + [a.size]:
                if e > start:                  # a (piece of a) frame: bytes start..e-1
                    if not self._open:
                        self._frames += 1
                        if self._frames % self.every == 0:
                            hit.append(start + int(self.rng.integers(e - start)))
                    self._open = e == a.size
                elif e < a.size:
                    self._open = False
                start = e + 1
            hit = np.array(hit, dtype=np.int64)
        if hit.size:
            a[hit] ^= self.rng.integers(1, 256, hit.size, dtype=np.uint8)
            self.corrupted += int(hit.size)
        return a.tobytes()


# --------------------------------------------------------------------------- pty wire

class PtyLink:
    """One pty pair: the device side of a serial cable.

    The host opens :attr:`path` (the slave). The bench reads and writes the master,
    non-blocking. Output goes out at ``baud / 10`` bytes per second when ``throttle``
    is set; bytes the pty cannot take (the host is slow to read) wait, up to
    :data:`MAX_BACKLOG_S` of line time, so a clean link never loses a byte.

    Parameters
    ----------
    name : str
        ``"frame_grabber"`` or ``"bridge"``.
    baud : int
        Line rate, baud.
    throttle : bool
        Pace the output at the line rate.
    """

    def __init__(self, name: str, baud: int, throttle: bool = True) -> None:
        self.name = name
        self.baud = int(baud)
        self.throttle = bool(throttle)
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)                 # device side raw: no echo, no line discipline
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        self.out = bytearray()
        self.rx_fault: Corruptor | None = None
        self.tx_fault: Corruptor | None = None
        self.cut = False
        self.t_cut: float | None = None
        self.bytes_in = self.bytes_out = self.bytes_dropped = 0
        self._budget = 0.0
        self._t_last: float | None = None

    @property
    def bytes_per_s(self) -> float:
        """Line rate in bytes per second (8N1: 10 bits per byte)."""
        return self.baud / 10.0

    def read(self) -> bytes:
        """Bytes from the host (corrupted if a fault is set); empty when none or cut."""
        if self.cut:
            return b""
        try:
            data = os.read(self.master, 65536)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError as err:
            if err.errno == errno.EIO:         # no slave open at the moment
                return b""
            raise
        self.bytes_in += len(data)
        return self.rx_fault(data) if self.rx_fault else data

    def queue(self, data: bytes) -> None:
        """Bytes the device sends (corrupted if a fault is set)."""
        if data and not self.cut:
            self.out += self.tx_fault(data) if self.tx_fault else data

    @property
    def idle(self) -> bool:
        """Nothing waiting to go out."""
        return not self.out

    def pump(self, now: float) -> None:
        """Write what the line rate allows since the last call."""
        if self.cut:
            self.out.clear()
            return
        if self._t_last is None:
            self._t_last = now
        if self.throttle:
            self._budget = min(self._budget + (now - self._t_last) * self.bytes_per_s,
                               max(64.0, 0.02 * self.bytes_per_s))
            n = min(len(self.out), int(self._budget))
        else:
            n = len(self.out)
        self._t_last = now
        if n <= 0:
            return
        try:
            k = os.write(self.master, bytes(self.out[:n]))
        except (BlockingIOError, InterruptedError):
            k = 0
        except OSError as err:
            if err.errno != errno.EIO:
                raise
            k = 0
        if self.throttle:
            self._budget -= k
        del self.out[:k]
        self.bytes_out += k
        # Bytes the pty cannot take yet (the host has not read its buffer) wait here, as
        # in a USB adapter's and the kernel's buffers: a clean link loses nothing. Only
        # a host that reads nothing for MAX_BACKLOG_S of line time loses the oldest.
        excess = len(self.out) - int(MAX_BACKLOG_S * self.bytes_per_s)
        if excess > 0:
            del self.out[:excess]
            self.bytes_dropped += excess

    def mute(self, now: float | None = None) -> None:
        """Move no more bytes either way, ports left open (a broken wire)."""
        if not self.cut:
            self.cut = True
            self.t_cut = time.monotonic() if now is None else now

    def close(self, now: float | None = None) -> None:
        """Close both ends (pulls the cable: the host sees a hang-up)."""
        if not self.cut:
            self.cut = True
            self.t_cut = time.monotonic() if now is None else now
        for fd in (self.master, self.slave):
            if fd >= 0:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self.master = self.slave = -1


# --------------------------------------------------------------------------- frame grabber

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
        For the codec :class:`Endpoint` (``sync_on_start`` False: the grabber answers).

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


# --------------------------------------------------------------------------- motors

class ChipMotors:
    """Stands in for ``twin.motors``: thrust from the emulated LM629 motors' real velocity.

    Each ``advance`` reads every chip's encoder velocity (``LM629Chip.velocity_rpm``,
    the last 16 samples = 4 ms) into :attr:`rpm` and returns thrust = k rpm |rpm|.

    Parameters
    ----------
    chips : list of LM629Chip
        One per thruster, shape (8,).
    thrust_coeff : float
        k, N/rpm^2 (the twin's ``MotorBank.k``).
    """

    def __init__(self, chips: list[LM629Chip], thrust_coeff: float) -> None:
        self.chips = chips
        self.k = float(thrust_coeff)
        self.rpm = np.zeros(len(chips))
        self.cmd = np.zeros(len(chips))

    def command(self, rpm_cmd) -> None:        # the chips are commanded over the link
        """Unused: the host commands the chips over the bridge link."""

    def stop(self) -> None:
        """Unused (see :meth:`command`)."""

    def advance(self, dt: float) -> np.ndarray:
        """Mean thrust over the next ``dt`` s, shape (8,), N."""
        self.rpm = np.array([c.velocity_rpm() for c in self.chips])
        return self.k * self.rpm * np.abs(self.rpm)


class FeedMotors:
    """Stands in for ``twin.motors`` when the bridge is real: speeds fed back by the host.

    Parameters
    ----------
    thrust_coeff : float
        k, N/rpm^2.
    stale_s : float
        Speeds older than this are taken as zero, s (the host stopped feeding).
    """

    def __init__(self, thrust_coeff: float, stale_s: float = 0.5) -> None:
        self.k = float(thrust_coeff)
        self.stale_s = float(stale_s)
        self.rpm = np.zeros(N_THRUSTERS)
        self.cmd = np.zeros(N_THRUSTERS)
        self._fed = np.zeros(N_THRUSTERS)
        self._t_fed = -math.inf

    def feed(self, rpm, now: float) -> None:
        """Speeds the real thrusters reached, shape (8,), rev/min, at ``now`` (monotonic, s)."""
        self._fed = clamp_rpm(np.asarray(rpm, float).reshape(N_THRUSTERS))   # NaN -> 0, +-3200
        self._t_fed = now

    def command(self, rpm_cmd) -> None:
        """Unused."""

    def stop(self) -> None:
        """Unused."""

    def advance(self, dt: float) -> np.ndarray:
        """Thrust from the newest fed speeds, shape (8,), N."""
        fresh = time.monotonic() - self._t_fed <= self.stale_s
        self.rpm = self._fed.copy() if fresh else np.zeros(N_THRUSTERS)
        return self.k * self.rpm * np.abs(self.rpm)


# --------------------------------------------------------------------------- renderer

def _send(stream, obj) -> None:
    pickle.dump(obj, stream, protocol=pickle.HIGHEST_PROTOCOL)
    stream.flush()


def render_child_main() -> int:
    """Render process (``python -m star_twin.hil.bench --render-child``).

    Reads pickled messages on stdin: first ``(cfg, params, seed)``, then
    ``("render", qpos, qvel, time, t_us)`` or ``("quit",)``; answers on stdout with
    ``("ready",)``, ``("done", t_us, render_s, pixels)`` or ``("error", text)``.
    """
    import mujoco

    from star_twin.twin.devices import SimCamera
    from star_twin.twin.plant import Twin

    inp, out = sys.stdin.buffer, sys.stdout.buffer
    if os.environ.get("STAR_TWIN_RENDER_RT") == "1":
        realtime_priority(RENDER_PRIORITY)     # above other work, below the bench loop
    else:
        _time_shared()                         # not the real-time policy of the bench loop
    try:
        cfg, params, seed = pickle.load(inp)
        view = Twin(cfg, params, seed=seed)
        cam = SimCamera(view)
        for _ in range(2):                     # warm up: the first renders compile shaders
            cam.render_gray()
    except BaseException as err:              # noqa: BLE001 - reported to the parent
        _send(out, ("error", f"{type(err).__name__}: {err}"))
        return 1
    _send(out, ("ready",))
    try:
        while True:
            msg = pickle.load(inp)
            if msg[0] == "quit":
                break
            _, qpos, qvel, t_sim, t_us = msg
            view.data.qpos[:] = qpos
            view.data.qvel[:] = qvel
            view.data.time = t_sim
            mujoco.mj_forward(view.model, view.data)
            t0 = time.perf_counter()
            img = cam.render_gray()
            _send(out, ("done", t_us, time.perf_counter() - t0, img.tobytes()))
    except (EOFError, OSError, KeyboardInterrupt, pickle.UnpicklingError):
        pass
    finally:
        cam.close()
    return 0


class RenderProcess:
    """The bench camera's renderer in a process of its own.

    MuJoCo's pixel read-back holds the interpreter lock for the whole render (10 ms
    alone, far more on a loaded machine), so rendering in the bench's process would stall
    the emulated bridge. The bench sends the twin's state at each exposure to a child
    process (``python -m star_twin.hil.bench --render-child``, at normal priority) and
    reads the image back through a pipe.

    Parameters
    ----------
    cfg : FlightConfig
    params : PlantParams or None
        The twin's parameters (video gain, offset, noise...).
    seed : int
        Seed of the render twin (video noise).
    timeout_s : float
        Longest wait for the renderer to start, s.
    realtime : bool
        Render at real-time priority ``RENDER_PRIORITY`` (below the bench loop's), so
        that other work on the machine does not delay frames.
    """

    def __init__(self, cfg: FlightConfig, params=None, seed: int = 0, timeout_s: float = 60.0,
                 realtime: bool = False) -> None:
        cols, rows = cfg.resolution_px
        self.shape = (rows, cols)
        self.busy = False
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join([str(Path(__file__).resolve().parents[2])]
                                            + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
        env["STAR_TWIN_RENDER_RT"] = "1" if realtime else "0"
        self._proc = subprocess.Popen([sys.executable, "-m", "star_twin.hil.bench", "--render-child"],
                                      stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env)
        _send(self._proc.stdin, (cfg, params, int(seed)))
        ready, _, _ = select.select([self._proc.stdout], [], [], timeout_s)
        msg = pickle.load(self._proc.stdout) if ready else ("error", f"not ready within {timeout_s:g} s")
        if msg[0] != "ready":
            self.close()
            raise RuntimeError(f"bench renderer failed: {msg[1]}")

    def expose(self, data, t_us: int) -> bool:
        """Render the state in ``data`` (an ``MjData``), stamped ``t_us``; False if busy."""
        if self.busy:
            return False
        _send(self._proc.stdin, ("render", data.qpos.copy(), data.qvel.copy(), float(data.time), int(t_us)))
        self.busy = True
        return True

    def poll(self):
        """``(image (rows, cols) uint8, t_us, render time s)`` once a render is done, else None."""
        if not self.busy:
            return None
        ready, _, _ = select.select([self._proc.stdout], [], [], 0)
        if not ready:
            return None
        try:
            msg = pickle.load(self._proc.stdout)
        except (EOFError, pickle.UnpicklingError) as err:
            raise RuntimeError(f"bench renderer died ({err})") from None
        if msg[0] != "done":
            raise RuntimeError(f"bench renderer failed: {msg[1:]}")
        self.busy = False
        image = np.frombuffer(msg[3], dtype=np.uint8).reshape(self.shape).copy()
        return image, msg[1], msg[2]

    def close(self) -> None:
        """Stop the render process."""
        try:
            _send(self._proc.stdin, ("quit",))
            self._proc.stdin.close()
        except (OSError, ValueError):
            pass
        try:
            self._proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait(timeout=2.0)
        if self._proc.stdout:
            self._proc.stdout.close()


def _time_shared() -> None:
    """Normal (time-shared) scheduling for the calling thread, even when it was started by
    a real-time one."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (AttributeError, PermissionError, OSError):
        pass


# --------------------------------------------------------------------------- bench

@dataclass(frozen=True)
class BenchSnapshot:
    """The bench's state at one instant (for tests and drills).

    Attributes
    ----------
    t : float
        Monotonic time, s.
    twin_time : float
        Twin (bench) clock, s since the bench started.
    true_body_state : np.ndarray
        Shape (6,), m and rad.
    shaft_rpm : np.ndarray
        Each emulated motor's true shaft speed, shape (8,), rev/min (zeros without a bridge).
    target_words : np.ndarray
        Each chip's commanded velocity word, shape (8,), counts/sample x 65536.
    motor_off : np.ndarray
        Shape (8,), bool.
    failsafe_trips : int
        Times the bridge watchdog stopped the motors.
    strips_sent, frame_counter : int
    cut : dict of str to float or None
        Monotonic time each link was cut.
    """

    t: float
    twin_time: float
    true_body_state: np.ndarray
    shaft_rpm: np.ndarray
    target_words: np.ndarray
    motor_off: np.ndarray
    failsafe_trips: int
    strips_sent: int
    frame_counter: int
    cut: dict


class Bench:
    """The bench emulator (see the module docstring).

    Parameters
    ----------
    cfg : FlightConfig
        Flight configuration (camera, thrusters, control period).
    scenario : Scenario, optional
        Twin parameters, seed, initial offset and disturbances (timed on the bench
        clock, which starts with the bench).
    only : str, optional
        ``"camera"`` (emulate the frame grabber only; the bridge is real and the host
        feeds back its speeds) or ``"bridge"`` (emulate the bridge only).
    grabber_baud, bridge_baud : int
        Line rates the output is paced at, baud.
    throttle : bool
        Pace output at the line rates.
    ports_file : path, optional
        Where to write ``{"frame_grabber": PATH, "bridge": PATH}`` once ready (a
        device that is not emulated, a real one, is null; with ``only="camera"``
        also ``"rpm_feed": "127.0.0.1:PORT"``).
    rate_scale : RateScale
        Gyro A/D scale of the emulated bridge.
    tick_s : float
        Longest idle wait of the bench loop, s (it wakes on incoming bytes too).
    realtime : bool
        Run the bench loop at real-time priority (``serial_devices.realtime_priority``),
        so that a loaded machine does not delay frames and replies.
    clock_hz : float
        Clock of the emulated LM629s, Hz (``lm629.CLOCK_HZ``: 8 MHz, assumed).
    truth_file : path, optional
        Where to publish the twin's true state (:class:`TruthWriter`, a side channel
        for logging only; default: next to the ports file, ``<ports file>.truth``,
        named in it as ``"truth"``).
    """

    def __init__(self, cfg: FlightConfig, scenario=None, *, only: str | None = None,
                 grabber_baud: int = 921_600, bridge_baud: int = 115_200, throttle: bool = True,
                 ports_file: str | Path | None = None, rate_scale: RateScale = RateScale(),
                 tick_s: float = 0.002, realtime: bool = False, clock_hz: float = CLOCK_HZ,
                 truth_file: str | Path | None = None) -> None:
        self.clock_hz = float(clock_hz)
        if only is not None and only not in ONLY:
            raise UserError(f"--only {only!r}: allowed: {', '.join(ONLY)}")
        self.cfg = cfg
        self.scenario = scenario
        self.emulate = {ONLY[only]} if only else set(DEVICES)
        self.only = only
        self.grabber_baud, self.bridge_baud = int(grabber_baud), int(bridge_baud)
        self.throttle = throttle
        self.ports_file = Path(ports_file) if ports_file else None
        self.rate_scale = rate_scale
        self.tick_s = float(tick_s)
        self.realtime = bool(realtime)
        self.priority = "normal"
        self.links: dict[str, PtyLink] = {}
        self.grabber: GrabberNode | None = None
        self.bridge: BridgeNode | None = None
        self.twin = None
        self.error: BaseException | None = None
        self.t0: float | None = None
        self._lock = threading.Lock()
        self._pending: list[Callable[[], None]] = []
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._thread: threading.Thread | None = None
        self._snap: BenchSnapshot | None = None
        self._feed_sock: socket.socket | None = None
        self.feed_address: str | None = None
        self.frames_rendered = 0
        self.frames_dropped = 0                # video frames the renderer could not keep up with
        self.render_s: deque[float] = deque(maxlen=1000)
        #: Wall time of each bench loop iteration (its wait included), s: a long one is a
        #: stall of the emulated devices.
        self.loop_gap_s: deque[float] = deque(maxlen=20000)
        self._renderer: RenderProcess | None = None
        #: ``on_ready(bench)``, called in the bench thread once the ports are ready.
        self.on_ready: Callable[["Bench"], None] | None = None
        self.truth_file = Path(truth_file) if truth_file else (
            self.ports_file.with_name(self.ports_file.name + ".truth") if self.ports_file else None)
        self._truth: TruthWriter | None = None
        self._ports_written = False

    # ---- life cycle
    @property
    def ports(self) -> dict:
        """``{"frame_grabber": PATH or None, "bridge": PATH or None}`` (+ ``rpm_feed``)."""
        d = {k: (self.links[k].path if k in self.links else None) for k in DEVICES}
        if self._truth is not None:
            d["truth"] = str(self.truth_file)
        if self.feed_address:
            d["rpm_feed"] = self.feed_address
        return d

    def start(self, timeout_s: float = 30.0) -> "Bench":
        """Run the bench in a background thread; return once the ports are ready.

        Raises
        ------
        Exception
            Whatever stopped the set-up (no OpenGL, ...).
        """
        self._thread = threading.Thread(target=self._main, name="bench", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout_s) and self.error is None:
            self.stop()
            raise TimeoutError(f"bench not ready within {timeout_s:g} s")
        if self.error is not None:
            raise self.error
        return self

    def serve(self, install_signals: bool = True) -> int:
        """Run the bench in this thread until :meth:`stop`, SIGINT or SIGTERM.

        Returns
        -------
        int
            0 after a clean stop (motors stopped, ports closed).
        """
        old = {}
        if install_signals:
            for sig in (signal.SIGINT, signal.SIGTERM):
                old[sig] = signal.signal(sig, lambda *_: self._stop.set())
        try:
            self._main()
        finally:
            for sig, h in old.items():
                signal.signal(sig, h)
        if self.error is not None:
            raise self.error
        return 0

    def stop(self) -> None:
        """Stop the bench: motors off, ports closed, ports file removed."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)

    def __enter__(self) -> "Bench":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ---- thread-safe controls
    def _later(self, fn: Callable[[], None]) -> None:
        with self._lock:
            self._pending.append(fn)

    def cut_link(self, device: str, silent: bool = False) -> None:
        """Cut a device's cable; the device itself keeps running (the bridge's watchdog too).

        Parameters
        ----------
        device : str
            ``"frame_grabber"`` or ``"bridge"``.
        silent : bool
            False: close the pty master (the host's port reports a hang-up at once,
            like a USB adapter pulled out). True: keep the pty open but move no more
            bytes either way (a broken wire: only the 250 ms link timeout tells).
        """
        if device not in self.links:
            raise ValueError(f"no emulated link {device!r}; have {sorted(self.links)}")
        link = self.links[device]
        self._later(link.mute if silent else link.close)

    def set_body_state(self, x_b) -> None:
        """Put the twin at a body state, shape (6,), m and rad, at rest (set-up and drills)."""
        x = np.asarray(x_b, float).reshape(6)
        self._later(lambda: self.twin.set_body_state(x))

    def stall_camera(self, stalled: bool = True) -> None:
        """Stop (or resume) the frame grabber's strips and full frames; the link stays up."""
        def f():
            if self.grabber:
                self.grabber.stalled = bool(stalled)
        self._later(f)

    def set_corruption(self, rate: float, mode: str = "byte", devices=DEVICES, seed: int = 0,
                       directions=("rx", "tx")) -> None:
        """Corrupt bytes on the given links (both directions by default); rate 0 clears it."""
        def f():
            for k, d in enumerate(devices):
                link = self.links.get(d)
                if link is None:
                    continue
                for j, dr in enumerate(("rx", "tx")):
                    c = Corruptor(rate, mode, seed + 2 * k + j) if rate > 0 and dr in directions else None
                    setattr(link, f"{dr}_fault", c)
        Corruptor(rate, mode)                  # validate now, in the caller's thread
        self._later(f)

    def corrupted_bytes(self) -> int:
        """Bytes changed by the fault injection so far."""
        return sum(c.corrupted for link in self.links.values() for c in (link.rx_fault, link.tx_fault) if c)

    def feed_rpm(self, rpm) -> None:
        """With ``only="camera"``: the real thrusters' speeds, shape (8,), rev/min."""
        m = self.twin.motors if self.twin is not None else None
        if isinstance(m, FeedMotors):
            m.feed(rpm, time.monotonic())

    def snapshot(self) -> BenchSnapshot:
        """The latest state (updated every loop iteration)."""
        if self._snap is None:
            raise RuntimeError("bench not running")
        return self._snap

    def true_body_state(self) -> np.ndarray:
        """The twin's true body state now, shape (6,), m and rad (ground truth: logging only)."""
        return self.snapshot().true_body_state.copy()

    # ---- the loop
    def _expose(self, t_us: int) -> bool:
        """Start rendering the twin's state now; False if the renderer is still busy."""
        return self._renderer.expose(self.twin.data, t_us)

    def _setup(self) -> None:
        from star_twin.twin.devices import SimRateSensor
        from star_twin.twin.plant import Disturbance, Twin

        sc = self.scenario
        twin = Twin(self.cfg, sc.params if sc else None, seed=sc.seed if sc else 0)
        twin.reset(sc.initial_body_offset if sc else None)
        if sc:
            twin.disturbances = [Disturbance(np.array(d["force_fixed_n"]), np.array(d["point_body_m"]),
                                             d["t_start"], d["t_end"]) for d in sc.disturbances]
        self.twin = twin
        k = twin.motors.k
        cols, rows = self.cfg.resolution_px
        if "frame_grabber" in self.emulate:
            # The camera renders a copy of the twin in a process of its own, so that the
            # bridge keeps answering while a frame renders (MuJoCo's pixel read-back
            # holds the interpreter lock for the whole render).
            self._renderer = RenderProcess(self.cfg, sc.params if sc else None, sc.seed if sc else 0,
                                           realtime=self.realtime)
            self.grabber = GrabberNode((rows, cols))
            self.links["frame_grabber"] = PtyLink("frame_grabber", self.grabber_baud, self.throttle)
        self.t0 = time.monotonic()
        if "bridge" in self.emulate:
            gyro = SimRateSensor(twin)
            scale = self.rate_scale
            core = BridgeCore([LM629Chip(self.clock_hz) for _ in range(N_THRUSTERS)], t0=self.t0,
                              adc=lambda now: rad_s_to_counts(gyro.read().pqr, scale),
                              clock_hz=self.clock_hz)
            self.bridge = BridgeNode(core)
            self.links["bridge"] = PtyLink("bridge", self.bridge_baud, self.throttle)
            twin.motors = ChipMotors(core.chips, k)
        else:
            twin.motors = FeedMotors(k)
            self._feed_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._feed_sock.bind(("127.0.0.1", 0))
            self._feed_sock.setblocking(False)
            self.feed_address = "%s:%d" % self._feed_sock.getsockname()
        self._next_frame = self.cfg.period_s
        if self.truth_file:
            self._truth = TruthWriter(self.truth_file)
        self._update_snapshot(self.t0)
        if self.ports_file:
            write_ports_file(self.ports_file, self.ports)
            self._ports_written = True

    def _main(self) -> None:
        token = None
        if self.realtime:
            self.priority, token = realtime_priority(LOOP_PRIORITY)
        try:
            self._setup()
        except BaseException as err:          # noqa: BLE001 - reported to start()/serve()
            self.error = err
            self._ready.set()
            self._shutdown()
            return
        self._ready.set()
        try:
            if self.on_ready is not None:
                self.on_ready(self)
            t_prev = time.monotonic()
            while not self._stop.is_set():
                self._iterate()
                t = time.monotonic()
                self.loop_gap_s.append(t - t_prev)
                t_prev = t
        except BaseException as err:          # noqa: BLE001
            self.error = err
        finally:
            self._shutdown()
            restore_priority(token)

    def _iterate(self) -> None:
        with self._lock:
            pending, self._pending = self._pending, []
        for fn in pending:
            fn()
        now = time.monotonic()
        g, b = self.grabber, self.bridge
        lg, lb = self.links.get("frame_grabber"), self.links.get("bridge")
        if g is not None:
            data = lg.read()
            if data:
                g.receive(data, now)
            g.poll(now)
        if b is not None:
            data = lb.read()
            if data:
                b.receive(data, now)
            b.poll(now)                         # chips to now; watchdog even with the cable cut
        self._read_feed(now)
        twin = self.twin
        dt = twin.params.physics_dt
        target = now - self.t0
        n = int(math.floor((target - twin.time) / dt + 1e-9))
        for _ in range(max(0, n)):
            twin.advance(dt)
        if g is not None and twin.time + 1e-9 >= self._next_frame:
            t_us = int(round(twin.time * 1e6))
            if not g.wants_image:
                g.capture(None, t_us, now)
            elif not self._expose(t_us):
                self.frames_dropped += 1
                g.capture(None, t_us, now)     # the frame happened; nothing to send
            P = self.cfg.period_s
            self._next_frame += P
            if self._next_frame <= twin.time:  # fell behind: next frame on the grid
                self._next_frame = (math.floor(twin.time / P + 1e-9) + 1) * P
        if g is not None:
            done = self._renderer.poll()
            if done is not None:
                image, t_us, render_s = done
                self.render_s.append(render_s)
                self.frames_rendered += 1
                g.capture(image, t_us, time.monotonic())
        now = time.monotonic()
        if g is not None:
            lg.queue(g.take_output())
            if lg.idle and g.next_bulk(now):
                lg.queue(g.take_output())
            lg.pump(now)
        if b is not None:
            lb.queue(b.take_output())
            lb.pump(now)
        self._update_snapshot(now)
        fds = [link.master for link in self.links.values() if not link.cut]
        if self._feed_sock is not None:
            fds.append(self._feed_sock.fileno())
        wait = self.tick_s
        if any(not link.idle for link in self.links.values()):
            wait = min(wait, 0.001)            # pacing the output
        if fds:
            try:
                select.select(fds, [], [], wait)
            except (OSError, ValueError):
                time.sleep(wait)
        else:
            time.sleep(wait)

    def _read_feed(self, now: float) -> None:
        s = self._feed_sock
        if s is None:
            return
        while True:
            try:
                data = s.recv(256)
            except (BlockingIOError, InterruptedError):
                return
            if len(data) == 8 * N_THRUSTERS:
                self.twin.motors.feed(struct.unpack(">8d", data), now)

    def _update_snapshot(self, now: float) -> None:
        chips = self.bridge.core.chips if self.bridge else []
        if self._snap is None or self._snap.twin_time != self.twin.time:
            x = self.twin.true_body_state()
        else:
            x = self._snap.true_body_state
        if self._truth is not None and (self._snap is None or self._snap.twin_time != self.twin.time):
            self._truth.write(self.twin.time, x)

        self._snap = BenchSnapshot(
            t=now, twin_time=self.twin.time, true_body_state=x,
            shaft_rpm=np.array([c.shaft_rpm for c in chips]) if chips else np.zeros(N_THRUSTERS),
            target_words=np.array([c.v_target for c in chips]) if chips else np.zeros(N_THRUSTERS),
            motor_off=np.array([c.motor_off for c in chips]) if chips else np.ones(N_THRUSTERS, bool),
            failsafe_trips=self.bridge.core.failsafe_trips if self.bridge else 0,
            strips_sent=self.grabber.strips_sent if self.grabber else 0,
            frame_counter=self.grabber.counter if self.grabber else 0,
            cut={k: link.t_cut for k, link in self.links.items()})

    def _shutdown(self) -> None:
        if self.bridge is not None:            # motors stop
            host = LM629Host()
            for c in self.bridge.core.chips:
                if c is not None:
                    c.run(host.stop("off"))
        for link in self.links.values():
            link.close()
        if self._feed_sock is not None:
            self._feed_sock.close()
        if self._renderer is not None:
            self._renderer.close()
        if self._truth is not None:
            self._truth.close()
        if self.ports_file and self._ports_written:
            try:
                self.ports_file.unlink()
            except OSError:
                pass


class TruthWriter:
    """The bench's ground truth on a side channel: a small memory-mapped file.

    Layout: 8 float64 = ``[seq, twin_time_s, x, y, z, roll, pitch, yaw]`` (m, rad, body
    state). ``seq`` is odd while a write is in progress (a seqlock): the reader retries.
    It is for logging (``true_*`` columns) only; no flight code reads it.

    Parameters
    ----------
    path : path
        File to create (replaced if it exists).
    """

    def __init__(self, path: str | Path) -> None:
        import mmap

        self.path = Path(path)
        with open(self.path, "wb") as f:
            f.write(bytes(8 * 8))
        self._f = open(self.path, "r+b")
        self._mm = mmap.mmap(self._f.fileno(), 64)
        self._a = np.frombuffer(self._mm, dtype=np.float64)
        self._seq = 0

    def write(self, t: float, x_b: np.ndarray) -> None:
        """Publish the twin time ``t`` (s) and true body state ``x_b``, shape (6,)."""
        self._a[0] = self._seq + 1
        self._a[1] = t
        self._a[2:8] = x_b
        self._seq += 2
        self._a[0] = self._seq

    def close(self) -> None:
        """Unmap and remove the file."""
        del self._a
        self._mm.close()
        self._f.close()
        try:
            self.path.unlink()
        except OSError:
            pass


class TruthReader:
    """Read a :class:`TruthWriter` file (another process's bench): never waits for it.

    Raises
    ------
    UserError
        The file is missing or not a bench truth file.
    """

    def __init__(self, path: str | Path) -> None:
        import mmap

        p = Path(path)
        try:
            if not p.is_file() or p.stat().st_size != 64:
                raise OSError("not a 64-byte bench truth file")
            with open(p, "rb") as f:
                self._mm = mmap.mmap(f.fileno(), 64, access=mmap.ACCESS_READ)
        except OSError as err:
            raise UserError(f"--truth {p}: {getattr(err, 'strerror', None) or err} (the bench's ports file "
                            f"names it as \"truth\")") from None
        self._a = np.frombuffer(self._mm, dtype=np.float64)
        self._last = (float("nan"), np.full(6, np.nan))

    def read(self) -> tuple[float, np.ndarray]:
        """``(twin time s, true body state (6,) m and rad)``; NaN before the first write."""
        for _ in range(100):
            s1 = self._a[0]
            v = self._a[1:8].copy()
            if s1 == self._a[0] and int(s1) % 2 == 0:
                if s1 > 0:
                    self._last = (float(v[0]), v[1:])
                return self._last
        return self._last


def check_ports_file(path: str | Path) -> Path:
    """Check that a bench may write its ports file at ``path``.

    A file left by a bench that was killed (SIGKILL: no clean-up) is stale and is
    overwritten; a file whose ``pid`` is a bench still running is not.

    Raises
    ------
    UserError
        ``path`` is a folder, its folder is missing or not writable, or a running bench
        owns it.
    """
    p = Path(path)
    if p.is_dir():
        raise UserError(f"--ports-file {p}: is a folder; allowed: a file path (e.g. ports.json)")
    if not p.parent.is_dir():
        raise UserError(f"--ports-file {p}: folder {p.parent} does not exist or is not writable")
    try:
        old = json.loads(p.read_text()) if p.is_file() else None
    except (OSError, ValueError):
        old = None                              # unreadable or not JSON: not a live bench's
    pid = old.get("pid") if isinstance(old, dict) else None
    if isinstance(pid, int) and pid != os.getpid() and _is_bench(pid):
        raise UserError(f"--ports-file {p}: in use by a running bench (pid {pid}); stop it or "
                        f"choose another file")
    import tempfile

    try:                                        # can a file be made there at all?
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
        os.close(fd)
        os.unlink(tmp)
    except OSError as err:
        raise UserError(f"--ports-file {p}: cannot write it ({err.strerror or err})") from None
    return p


def _is_bench(pid: int) -> bool:
    """Whether process ``pid`` runs and looks like a bench (its command line says so)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return True                             # alive, command line unknown: assume it is
    return b"bench" in cmd


def write_ports_file(path: str | Path, ports: dict) -> None:
    """Write ``ports`` (plus this process's ``pid``) to ``path`` atomically.

    The JSON goes to a temporary file in the same folder, which then replaces ``path``
    in one step (a reader never sees half a file; a stale file is overwritten); the
    temporary file is removed whatever fails.

    Raises
    ------
    UserError
        See :func:`check_ports_file`, or the write itself failed (one line naming the
        file and the reason).
    """
    import tempfile

    p = check_ports_file(path)
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
        with os.fdopen(fd, "w") as f:
            f.write(json.dumps({**ports, "pid": os.getpid()}, indent=2) + "\n")
        os.replace(tmp, p)
        tmp = None
    except OSError as err:
        raise UserError(f"--ports-file {p}: cannot write it ({err.strerror or err})") from None
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass


def send_rpm_feed(sock: socket.socket, address: str, rpm) -> None:
    """Host side of the speed feed (``only="camera"``): one datagram of 8 float64 RPM.

    Parameters
    ----------
    sock : socket.socket
        A UDP socket.
    address : str
        ``"HOST:PORT"`` from the bench's ports file (``rpm_feed``).
    rpm : array_like
        Shape (8,), rev/min.
    """
    host, port = address.rsplit(":", 1)
    r = np.nan_to_num(np.asarray(rpm, float).reshape(N_THRUSTERS), nan=0.0)
    try:
        sock.sendto(struct.pack(">8d", *r), (host, int(port)))
    except OSError:
        pass


# --------------------------------------------------------------------------- bench in a process

def _bench_child(cfg, scenario, kwargs: dict, conn) -> None:
    """Child process of :class:`BenchProcess`: a :class:`Bench` plus a command pipe."""
    kwargs.setdefault("realtime", True)
    bench = Bench(cfg, scenario, **kwargs)
    try:
        bench.start()
    except BaseException as err:              # noqa: BLE001 - reported to the parent
        conn.send(("error", f"{type(err).__name__}: {err}"))
        return
    conn.send(("ready", bench.ports))
    try:
        while True:
            if not conn.poll(0.05):
                if bench.error is not None:
                    conn.send(("error", f"{type(bench.error).__name__}: {bench.error}"))
                    return
                continue
            cmd, *args = conn.recv()
            if cmd == "stop":
                break
            if cmd == "snapshot":
                conn.send(("snapshot", bench.snapshot()))
            elif cmd == "cut":
                bench.cut_link(*args[:1], **args[1])
                conn.send(("ok", None))
            elif cmd == "body":
                bench.set_body_state(*args)
                conn.send(("ok", None))
            elif cmd == "stall":
                bench.stall_camera(*args)
                conn.send(("ok", None))
            elif cmd == "corrupt":
                bench.set_corruption(*args[0], **args[1])
                conn.send(("ok", None))
            elif cmd == "stats":
                conn.send(("stats", {"corrupted": bench.corrupted_bytes(),
                                     "render_s": list(bench.render_s),
                                     "loop_gap_s": list(bench.loop_gap_s),
                                     "frames_dropped": bench.frames_dropped,
                                     "links": {k: {"bytes_in": v.bytes_in, "bytes_out": v.bytes_out,
                                                   "bytes_dropped": v.bytes_dropped}
                                               for k, v in bench.links.items()}}))
    except (EOFError, OSError):
        pass
    finally:
        bench.stop()
        try:
            conn.send(("stopped", None))
        except (OSError, EOFError):
            pass


class BenchProcess:
    """A :class:`Bench` in its own process (its own interpreter lock), driven from here.

    This is the bench as a user runs it (``star-twin bench`` in one terminal, ``star-twin
    hil`` in another), with the ground truth read back from its truth file
    (:class:`TruthReader`) so that a test can log ``true_*`` columns. Same controls as
    :class:`Bench`.

    Parameters
    ----------
    cfg, scenario, **kwargs
        As for :class:`Bench`.
    """

    def __init__(self, cfg: FlightConfig, scenario=None, **kwargs) -> None:
        import multiprocessing as mp

        import tempfile

        self._ctx = mp.get_context("spawn")
        if not kwargs.get("truth_file") and not kwargs.get("ports_file"):
            self._tmp = tempfile.TemporaryDirectory(prefix="star-twin-bench-")
            kwargs["truth_file"] = Path(self._tmp.name) / "truth"
        self._truth: TruthReader | None = None
        self._conn, child = self._ctx.Pipe()
        # not daemonic: the bench starts its own render process (stop() ends both)
        self._proc = self._ctx.Process(target=_bench_child, name="bench",
                                       args=(cfg, scenario, kwargs, child))
        self._child_conn = child
        self._lock = threading.Lock()
        self.ports: dict = {}

    def start(self, timeout_s: float = 60.0) -> "BenchProcess":
        """Start the process; return once its ports are ready.

        Raises
        ------
        RuntimeError
            The bench failed to start (the child's error text).
        """
        self._proc.start()
        if not self._conn.poll(timeout_s):
            self.stop()
            raise TimeoutError(f"bench process not ready within {timeout_s:g} s")
        kind, val = self._conn.recv()
        if kind != "ready":
            self.stop()
            raise RuntimeError(f"bench process failed: {val}")
        self.ports = val
        return self

    def _call(self, *msg, timeout_s: float = 5.0):
        with self._lock:
            self._conn.send(msg)
            if not self._conn.poll(timeout_s):
                raise TimeoutError(f"bench process did not answer {msg[0]!r}")
            kind, val = self._conn.recv()
        if kind == "error":
            raise RuntimeError(f"bench process failed: {val}")
        return val

    def true_body_state(self) -> np.ndarray:
        """The twin's true body state, shape (6,), m and rad (ground truth: logging only).

        Never waits for the bench: it reads the slot the bench published last (the bench
        writes the other one).
        """
        if self._truth is None:
            self._truth = TruthReader(self.ports["truth"])
        return self._truth.read()[1]

    def snapshot(self) -> BenchSnapshot:
        """The bench's latest :class:`BenchSnapshot`."""
        return self._call("snapshot")

    def cut_link(self, device: str, silent: bool = False) -> None:
        """See :meth:`Bench.cut_link`."""
        self._call("cut", device, {"silent": silent})

    def set_body_state(self, x_b) -> None:
        """See :meth:`Bench.set_body_state`."""
        self._call("body", np.asarray(x_b, float).tolist())

    def stall_camera(self, stalled: bool = True) -> None:
        """See :meth:`Bench.stall_camera`."""
        self._call("stall", stalled)

    def set_corruption(self, rate: float, mode: str = "byte", **kw) -> None:
        """See :meth:`Bench.set_corruption`."""
        self._call("corrupt", (rate, mode), kw)

    def stats(self) -> dict:
        """Corrupted bytes, render times (s) and byte counters of the links."""
        return self._call("stats")

    def stop(self) -> None:
        """Stop the bench (motors off, ports closed) and the process."""
        if self._proc.is_alive():
            try:
                with self._lock:
                    self._conn.send(("stop",))
            except (OSError, EOFError):
                pass
            self._proc.join(timeout=10.0)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(timeout=5.0)

    def __enter__(self) -> "BenchProcess":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


if __name__ == "__main__":
    if sys.argv[1:2] == ["--render-child"]:
        sys.exit(render_child_main())
    sys.exit("usage: star-twin bench (this module's own entry point is the bench's render process)")
