"""The port contract: what every Camera, RateSensor and Thrusters adapter must do.

The twin's devices (tests/contracts/test_sim_ports.py) and the HIL serial adapters run
these same checks.
"""
import time

import numpy as np

from star_twin.core.config import THRUSTER_RPM_LIMIT
from star_twin.core.ports import Camera, Frame, Rates, RateSensor, ThrusterState, Thrusters


def check_camera(cam, flat_index: np.ndarray, deadline_s: float = 5.0) -> int:
    """A camera gives a frame of the target, then a newer one on a later grab: each waited
    for with a deadline, never the same frame passed off as new. Returns the stale frames
    seen while waiting (a real-time device may have none ready when asked; the adapter
    must say so). The camera must be looking at the target (its strips not all black)."""
    assert isinstance(cam, Camera)
    cam.set_scan_table(flat_index)
    end = time.monotonic() + deadline_s
    f = cam.grab()
    assert isinstance(f, Frame)
    assert f.strips is not None and f.strips.shape == flat_index.shape and f.strips.dtype == np.uint8
    stale = 0
    while not f.strips.any():                       # none yet (a stale frame: black strips, time now)
        stale += 1
        assert time.monotonic() < end, f"no frame within {deadline_s} s ({stale} stale)"
        f = cam.grab()
    while True:
        g = cam.grab()
        assert g.strips.shape == flat_index.shape
        if g.counter > f.counter:                   # a newer frame
            assert g.t >= f.t
            return stale
        # a stale frame: the last counter and time stamp again, black strips
        assert g.counter == f.counter and g.t == f.t and not g.strips.any(), (g.counter, f.counter)
        stale += 1
        assert time.monotonic() < end, f"no newer frame within {deadline_s} s ({stale} stale)"


def check_rate_sensor(rs) -> None:
    assert isinstance(rs, RateSensor)
    r = rs.read()
    assert isinstance(r, Rates) and r.pqr.shape == (3,) and np.all(np.isfinite(r.pqr))


def check_thrusters(th, settle) -> None:
    """``settle()`` lets the devices run long enough for the speeds to follow."""
    assert isinstance(th, Thrusters)
    th.command_rpm(np.array([1000.0, -1000.0, 500.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
    settle()
    s = th.read()
    assert isinstance(s, ThrusterState) and s.rpm.shape == (8,)
    assert s.rpm[0] > 500 and s.rpm[1] < -500
    th.command_rpm(np.full(8, 1e9))                 # far past the limit
    settle()
    assert np.all(np.abs(th.read().rpm) <= THRUSTER_RPM_LIMIT + 1e-6)
    th.command_rpm(np.full(8, np.nan))              # garbage: no motion
    settle()
    th.stop()
    settle()
    assert np.all(np.abs(th.read().rpm) < 50.0)
