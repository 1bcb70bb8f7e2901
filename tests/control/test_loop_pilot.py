"""ControlLoop's manual flight (sec. 4.1): the pilot drives the thrusters only while
vision control is off (lost), never while calibrating, engaged or after a fault."""
import numpy as np

from star_twin.core.config import load_config
from star_twin.control.gains import load_gains
from star_twin.control.loop import ControlLoop
from star_twin.core.ports import Frame, Rates, ThrusterState
from star_twin.session.runner import make_flight_computer
from star_twin.twin.synth import render_target


class Cam:
    def __init__(self, image):
        self.image, self.t, self.n = image, 0.0, 0

    def set_scan_table(self, flat_index):
        pass

    def grab(self):
        self.n += 1
        self.t += 0.1
        return Frame(t=self.t, image=self.image, counter=self.n)


class Gyro:
    def read(self):
        return Rates(t=0.0, pqr=np.zeros(3))


class Thrusters:
    def __init__(self):
        self.calls, self.faults = [], ()

    def command_rpm(self, rpm):
        self.calls.append(("rpm", np.asarray(rpm, float)))

    def stop(self):
        self.calls.append(("stop", None))

    def read(self):
        return ThrusterState(t=0.0, rpm=np.zeros(8), faults=self.faults)


def _loop(image, pilot):
    cfg = load_config()
    fc = make_flight_computer(cfg, load_gains())
    th = Thrusters()
    return ControlLoop(fc, Cam(image), Gyro(), th, lambda t: np.zeros(6), pilot=pilot), th, fc


def test_pilot_flies_while_lost_not_while_calibrating():
    blank = np.full((480, 640), 20, np.uint8)                      # no target: never locked
    wrench = np.array([0.0, -60.0, 0.0, 0.0, 0.0, 0.0])
    loop, th, fc = _loop(blank, lambda t: wrench)
    for k in range(20):
        loop.step(0.1 * k)
    modes = [c[0] for c in th.calls]
    assert modes[:10] == ["stop"] * 10                             # calibrating (1 s): hands off
    assert all(m == "rpm" for m in modes[11:])                     # lost: the pilot's wrench
    np.testing.assert_allclose(th.calls[-1][1], fc.mixer.mix(wrench)[1])
    # a fault stops the pilot too
    th.faults = ("link lost",)
    loop.step(2.0)
    loop.step(2.1)
    assert th.calls[-1][0] == "stop"


def test_engaged_vision_has_authority_and_no_pilot_means_stop():
    img = render_target(load_config())
    loop, th, fc = _loop(img, lambda t: np.array([100.0, 0, 0, 0, 0, 0]))
    for k in range(20):
        loop.step(0.1 * k)
    assert fc.mode == "engaged"
    assert np.allclose(th.calls[-1][1], fc.mixer.mix(np.zeros(6))[1], atol=200.0)   # not the pilot's 100 N
    assert not np.allclose(th.calls[-1][1], fc.mixer.mix(np.array([100.0, 0, 0, 0, 0, 0]))[1])
    loop2, th2, _ = _loop(np.full((480, 640), 20, np.uint8), None)
    for k in range(15):
        loop2.step(0.1 * k)
    assert all(c[0] == "stop" for c in th2.calls)
