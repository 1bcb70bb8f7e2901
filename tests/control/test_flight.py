"""The flight computer's modes: calibrate the gyro bias, engage, lose the target."""
import numpy as np
import pytest

from star_twin.core.config import load_config
from star_twin.control.gains import load_gains
from star_twin.core.ports import Frame, Rates
from star_twin.session.runner import make_flight_computer
from star_twin.twin.synth import render_target


def test_bias_then_engage_then_lost_resets_thrusters():
    cfg = load_config()
    fc = make_flight_computer(cfg, load_gains())
    img = render_target(cfg, [0.003, 0.0, 0.0, 0.0, 0.0, 0.0])
    blank = np.zeros_like(img)
    bias = np.array([0.01, -0.02, 0.005])
    t = 0.0
    modes = []
    for k in range(30):
        frame = Frame(t, image=blank if 20 <= k < 23 else img)
        out = fc.step(frame, Rates(t, bias.copy()), np.zeros(6))
        modes.append(out.mode)
        if out.mode != "engaged":
            assert np.all(out.rpm == 0)
        t += cfg.period_s
    np.testing.assert_allclose(fc.bias, bias)
    assert modes[0] == "calibrating" and "engaged" in modes
    assert modes[20] == "lost" and modes[22] == "lost"
    assert modes[23] == "lost" and modes[25] == "engaged"   # three locked frames to re-engage
    # engaged with a camera x offset of 3 mm (body y): the y thrust pushes back
    assert out.wrench[1] < 0


def _engaged_computer():
    cfg = load_config()
    fc = make_flight_computer(cfg, load_gains())
    img = render_target(cfg, [0.003, 0.0, 0.0, 0.0, 0.0, 0.0])
    t = 0.0
    for k in range(20):
        out = fc.step(Frame(t, image=img, counter=k + 1), Rates(t, np.zeros(3)), np.zeros(6))
        t += cfg.period_s
    assert out.mode == "engaged"
    return fc, img, t, 21


def test_a_stale_frame_stops_the_thrusters():
    fc, img, t, n = _engaged_computer()
    out = fc.step(Frame(t - 0.1, image=img, counter=n - 1), Rates(t, np.zeros(3)), np.zeros(6))
    assert out.mode == "lost" and np.all(out.rpm == 0)
    assert any("stale frame" in e for e in out.events)


def test_a_thruster_fault_stops_the_thrusters():
    fc, img, t, n = _engaged_computer()
    out = fc.step(Frame(t, image=img, counter=n), Rates(t, np.zeros(3)), np.zeros(6), ("link lost",))
    assert out.mode == "lost" and np.all(out.rpm == 0)
    assert any("thruster fault: link lost" in e for e in out.events)


def test_a_step_change_gives_no_rate_kick():
    """Eq. 3.3 uses gyro rates only: a reference step changes the torque by Kp * step."""
    fc, img, t, n = _engaged_computer()
    g = load_gains()
    a = fc.step(Frame(t, image=img, counter=n), Rates(t, np.zeros(3)), np.zeros(6))
    b = fc.step(Frame(t + 0.1, image=img, counter=n + 1), Rates(t, np.zeros(3)),
                np.array([0, 0, 0, 0.01, 0, 0]))
    assert b.wrench[3] - a.wrench[3] == pytest.approx(g.Kp_a[0] * 0.01, rel=1e-6)


def test_control_loop_stops_thrusters_when_a_device_raises():
    from star_twin.control.loop import ControlLoop
    from star_twin.twin.devices import SimCamera, SimRateSensor, SimThrusters
    from star_twin.twin.plant import Twin

    cfg = load_config()
    tw = Twin(cfg)
    thr = SimThrusters(tw)

    class BrokenGyro(SimRateSensor):
        def read(self):
            if tw.time > 2.0:
                raise OSError("A/D read failed")
            return super().read()

    loop = ControlLoop(make_flight_computer(cfg, load_gains()), SimCamera(tw), BrokenGyro(tw), thr,
                       lambda t: np.array([0, 0.01, 0, 0, 0, 0]))
    with pytest.raises(OSError):
        while True:
            loop.step(tw.time)
            tw.advance()
    assert np.all(tw.motors.cmd == 0) and not tw.pending_rpm
