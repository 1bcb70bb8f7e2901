"""The control loop over the ports: grab, read, decide, command.

The same :class:`ControlLoop` flies the twin in lockstep and the HIL rig against the
wall clock; only the devices behind the ports differ.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from star_twin.control.flight import FlightComputer, StepOutput
from star_twin.core.events import Mode
from star_twin.core.ports import Camera, Frame, RateSensor, Thrusters, ThrusterState


@dataclass(frozen=True)
class LoopRecord:
    """One period: the reference, what the flight computer decided, what came back."""

    t: float
    ref: np.ndarray
    out: StepOutput
    thrusters: ThrusterState
    frame: Frame


class ControlLoop:
    """Binds a flight computer to a camera, rate sensor and thrusters.

    Parameters
    ----------
    fc : FlightComputer
    camera : Camera
    rates : RateSensor
    thrusters : Thrusters
    reference : callable
        t (s) -> reference body state, shape (6,).
    pilot : callable, optional
        t (s) -> the pilot's manual body wrench [Fx, Fy, Fz, tau_roll, tau_pitch, tau_yaw]
        (N, N m), or None for no input. Manual flight (sec. 4.1: the vehicle is flown
        close to the nominal state, then vision control engages): it drives the
        thrusters through the mixer only while vision control is not engaged and not
        calibrating, and never after a thruster fault; engaged, vision has authority.
    """

    def __init__(self, fc: FlightComputer, camera: Camera, rates: RateSensor,
                 thrusters: Thrusters, reference, pilot=None):
        self.fc = fc
        self.pilot = pilot
        self.camera = camera
        self.rates = rates
        self.thrusters = thrusters
        self.reference = reference
        self._faults: tuple = ()
        if fc.scan_table is not None:                  # fixed scans: the strips are enough
            camera.set_scan_table(fc.scan_table)

    def step(self, t: float) -> LoopRecord:
        """Run one control period at time t (s, the caller's clock).

        Any exception on the way stops the thrusters before it propagates.
        """
        try:
            frame = self.camera.grab()
            rates = self.rates.read()
            ref = self.reference(t)
            out = self.fc.step(frame, rates, ref, self._faults)
            manual = (self.pilot(t) if self.pilot is not None and out.mode is Mode.LOST
                      and not self._faults else None)
            if out.mode is Mode.ENGAGED:
                self.thrusters.command_rpm(out.rpm)
            elif manual is not None and np.any(np.asarray(manual, float) != 0.0):
                self.thrusters.command_rpm(self.fc.mixer.mix(manual)[1])   # flown by hand
            else:
                self.thrusters.stop()      # lost, stale, faulted or calibrating: thrusters reset
            state = self.thrusters.read()
        except BaseException:
            self.stop()
            raise
        self._faults = tuple(state.faults)
        if self._faults:
            self.thrusters.stop()          # do not wait for the next period
        return LoopRecord(t, ref, out, state, frame)

    def stop(self) -> None:
        """Safe state: every thruster to zero (best effort: a dead link may refuse)."""
        try:
            self.thrusters.stop()
        except Exception:  # noqa: BLE001 - the caller's exception matters more
            pass
