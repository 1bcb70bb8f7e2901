"""Thruster motor models (pure numpy).

Closed loop (thesis app. B): the LM629 velocity loop makes shaft speed follow the
command as a fast first-order lag; the command is clamped to the RPM limit.
Open loop (sec. 4.3.2): PWM duty drives the motor with stiction: a motor at rest
needs ``pwm_breakaway`` of full command to start, a running motor stops below
``pwm_deadband``, and speed follows (duty - deadband) sluggishly. As on STAR, any
command above 1 % is raised to the breakaway level so that the propeller turns;
the resulting thrust quantum is what makes the vehicle limit-cycle.

Thrust follows each thruster's curve in the vehicle file (quadratic k rpm |rpm| per
direction, or a table; star_twin.core.vehicle.Vehicle.thrust_of), scaled by ``thrust_gain``.
"""
from __future__ import annotations

import numpy as np

from typing import Callable

from star_twin.core.config import THRUSTER_RPM_LIMIT, clamp_rpm


class MotorBank:
    """N thruster motors.

    Parameters
    ----------
    rpm_limit : float or array_like
        Command limit, rev/min (<= 3200), or one per motor, shape (n,).
    thrust_of : callable
        Shaft speeds (n,) rev/min -> thrusts (n,) N (the vehicle's curves).
    mode : str or sequence of str
        ``"closed_loop"`` or ``"open_loop"`` for every motor, or one of them per motor
        (length n): e.g. sec. 4.3.2's test, open loop except the two Z motors.
    tau_s : float or array_like
        Closed-loop time constant, s, or one per motor, shape (n,).
    pwm_tau_s, pwm_deadband, pwm_breakaway : float
        Open-loop parameters (see module doc).
    """

    def __init__(self, rpm_limit, thrust_of: Callable[[np.ndarray], np.ndarray], mode, tau_s,
                 pwm_tau_s: float, pwm_deadband: float, pwm_breakaway: float, n: int):
        self.limit = np.minimum(np.broadcast_to(np.asarray(rpm_limit, float), (n,)), THRUSTER_RPM_LIMIT)
        self.thrust_of = thrust_of
        modes = [mode] * n if isinstance(mode, str) else list(mode)
        if len(modes) != n or any(m not in ("closed_loop", "open_loop") for m in modes):
            raise ValueError(f"mode: expected 'closed_loop' or 'open_loop', or {n} of them; got {mode!r}")
        self.modes = tuple(modes)
        self.open = np.array([m == "open_loop" for m in modes])
        self.mode = modes[0] if len(set(modes)) == 1 else "mixed"
        self.tau = tau_s
        self.pwm_tau = pwm_tau_s
        self.deadband = pwm_deadband
        self.breakaway = pwm_breakaway
        self.rpm = np.zeros(n)
        self.cmd = np.zeros(n)
        self._any_open = bool(self.open.any())
        # the time constant each motor follows (fixed by its mode), and exp(-dt / tau) per dt
        self._tau = np.where(self.open, self.pwm_tau, self.tau)
        self._decay: dict[float, tuple[np.ndarray, np.ndarray]] = {}

    def command(self, rpm_cmd) -> None:
        """Set the commanded speed (closed loop) or duty x limit (open loop), rev/min."""
        self.cmd = clamp_rpm(rpm_cmd, self.limit)

    def stop(self) -> None:
        self.cmd = np.zeros_like(self.cmd)

    def _target(self) -> np.ndarray:
        """Speed each motor heads for, shape (n,), rev/min (its time constant: ``_tau``)."""
        duty = self.cmd / self.limit
        # the thesis's fix for stiction: any nonzero command is raised to the breakaway level
        a = np.where(np.abs(duty) > 0.01, np.maximum(np.abs(duty), self.breakaway), 0.0)
        running = np.abs(self.rpm) > 1.0
        engaged = np.where(running, a > self.deadband, a >= self.breakaway)
        pwm = np.where(engaged, np.sign(duty) * self.limit * (a - self.deadband) / (1 - self.deadband), 0.0)
        return np.where(self.open, pwm, self.cmd)

    def advance(self, dt: float) -> np.ndarray:
        """Advance dt seconds; return the mean thrust over the interval, shape (n,), N.

        The thrust is evaluated at the interval's midpoint speed of the exact
        first-order response.
        """
        target = self._target() if self._any_open else self.cmd
        decay = self._decay.get(dt)
        if decay is None:
            decay = self._decay[dt] = (np.exp(-0.5 * dt / self._tau), np.exp(-dt / self._tau))
        mid = target + (self.rpm - target) * decay[0]
        self.rpm = target + (self.rpm - target) * decay[1]
        if self._any_open:
            # an open-loop motor without drive stops (stiction) once it is nearly still
            stopped = self.open & (target == 0.0) & (np.abs(self.rpm) < 1.0)
            self.rpm = np.where(stopped, 0.0, self.rpm)
        return self.thrust_of(mid)
