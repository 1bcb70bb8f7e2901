"""Emulator: the bench camera's renderer, in a process of its own.

MuJoCo's pixel read-back holds the interpreter lock for the whole render, so the bench
renders in a child process (``python -m star_twin.hil.emu_render``) and reads the image
back through a pipe.
"""
from __future__ import annotations

import os
import pickle
import select
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from star_twin.config import FlightConfig
from star_twin.hil.host_link import realtime_priority

#: Real-time priority (SCHED_RR) of the render process: below the bench loop's.
RENDER_PRIORITY = 5

def _send(stream, obj) -> None:
    pickle.dump(obj, stream, protocol=pickle.HIGHEST_PROTOCOL)
    stream.flush()


def render_child_main() -> int:
    """Render process (``python -m star_twin.hil.emu_render``).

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
    process (``python -m star_twin.hil.emu_render``, at normal priority) and
    reads the image back through a pipe. ``params``, ``seed``: the twin's parameters
    (video gain, offset, noise...) and the render twin's seed (video noise);
    ``timeout_s``: longest wait for the renderer to start, s; ``realtime``: render at
    ``RENDER_PRIORITY`` (below the bench loop's), so that other work does not delay frames.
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
        self._proc = subprocess.Popen([sys.executable, "-m", "star_twin.hil.emu_render"],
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




if __name__ == "__main__":
    sys.exit(render_child_main())
