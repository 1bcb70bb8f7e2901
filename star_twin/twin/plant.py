"""The twin's plant: STAR in the pool, stepped in lockstep with the control period.

Physics in Fossen's form (star_twin.twin.hydro, docs/twin.md). MuJoCo integrates the
rigid body (M_RB, C_RB), gravity cancelled by buoyancy through ``gravcomp``, the linear
body-frame damping D_L as affine actuators and the thrust on the thruster sites. The
twin adds the added mass M_A with its Coriolis C_A, the quadratic damping and the
current as a generalised force solved with each physics step's acceleration, and the
motor model, balance errors and disturbances as wrenches. Ground truth (:meth:`Twin.true_body_state`) is for logging and metrics
only; it never enters the flight code.
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from star_twin.core.config import FlightConfig
from star_twin.core.frames import R_WF, R_nb_from_angles, angles_from_R_nb
from star_twin.twin import hydro
from star_twin.twin.model import LoadedModel, load_model
from star_twin.twin.motor import MotorBank
from star_twin.twin.params import PlantParams

G = 9.81


def motor_update_steps(n_steps: int, steps_per_period: int, motor_substeps: int) -> list[int]:
    """Physics steps between motor-model updates over ``n_steps`` steps (what
    :meth:`Twin.advance` does; the replay model of ``compare --fit`` uses the same grid).

    Returns
    -------
    list of int
        Chunk lengths in physics steps, summing to ``n_steps``.
    """
    chunk = max(1, steps_per_period // max(1, motor_substeps))
    out, done = [], 0
    while done < n_steps:
        out.append(min(chunk, n_steps - done))
        done += out[-1]
    return out


def make_motors(cfg: FlightConfig, params: PlantParams) -> MotorBank:
    """The twin's thruster motors for a configuration and plant (thrust_gain included)."""
    p, v = params, cfg.vehicle
    gain = p.thrust_gain
    return MotorBank(v.rpm_limits, lambda rpm: v.thrust_of(rpm, gain), p.thruster_modes(v.n_thrusters),
                     p.motor_taus(v), p.pwm_tau_s, p.pwm_deadband, p.pwm_breakaway, n=v.n_thrusters)


def apply_due_commands(pending: list, motors, t: float) -> None:
    """Command ``motors`` with every pending (time of effect, rpm) due at time ``t`` (s)."""
    while pending and pending[0][0] <= t + 1e-9:
        motors.command(pending.pop(0)[1])


@dataclass(frozen=True)
class Disturbance:
    """A force on the vehicle at a body-fixed point.

    Attributes
    ----------
    force_fixed_n : np.ndarray
        Force in the fixed (pool) frame, Z down, shape (3,), N; e.g. 12 lb of weight is
        (0, 0, 53.4).
    point_body_m : np.ndarray
        Point of application, body frame, shape (3,), m.
    t_start, t_end : float
        Active for t_start <= t < t_end, s (an impulse is a short interval).
    ramp_s : float
        The force grows linearly to its full value over this long from t_start, s
        (0: a step; e.g. weights let go of by a diver's hand).
    """

    force_fixed_n: np.ndarray
    point_body_m: np.ndarray
    t_start: float = 0.0
    t_end: float = float("inf")
    ramp_s: float = 0.0

    def scale(self, t: float) -> float:
        """Fraction of the force acting at time t, 0..1."""
        if not self.t_start <= t < self.t_end:
            return 0.0
        return 1.0 if self.ramp_s <= 0 else min(1.0, (t - self.t_start) / self.ramp_s)

    @classmethod
    def from_spec(cls, d: dict) -> Disturbance:
        """From a scenario's ``[[disturbance]]`` table (:mod:`star_twin.session.scenario`)."""
        return cls(np.array(d["force_fixed_n"], float), np.array(d["point_body_m"], float),
                   d["t_start"], d["t_end"], d.get("ramp_s", 0.0))


def known_force_body(segments, t: float) -> np.ndarray:
    """The known-force segments acting at time t (scenario ``[[known_force]]``), body
    frame through the CoM, shape (3,), N: ``force_n`` along ``axis`` over
    [t_start_s, t_end_s)."""
    f = np.zeros(3)
    for d in segments:
        if d["t_start_s"] <= t < d["t_end_s"]:
            f["xyz".index(d["axis"])] += d["force_n"]
    return f


def steady_wrench_body(params: PlantParams, R_fb: np.ndarray) -> np.ndarray:
    """The plant's steady wrench on the body: balance error and residual force.

    ``gravcomp`` cancels the weight at the CoM; what is left is the buoyancy offset (up),
    the torque of the buoyancy acting at the centre of buoyancy, and
    ``residual_force_fixed_n`` through the CoM.

    Parameters
    ----------
    params : PlantParams
    R_fb : np.ndarray
        Body orientation in the fixed frame (Z down), shape (3, 3).

    Returns
    -------
    np.ndarray
        (force N, torque about the CoM N m) in body axes, shape (6,).
    """
    up_b = R_fb.T @ np.array([0.0, 0.0, -1.0])
    buoyancy = params.mass_kg * G + params.buoyancy_offset_n
    f = up_b * params.buoyancy_offset_n + R_fb.T @ np.asarray(params.residual_force_fixed_n, float)
    tau = np.cross(np.asarray(params.cob_offset_body_m, float), up_b * buoyancy)
    return np.concatenate([f, tau])


class Twin:
    """STAR's plant.

    Parameters
    ----------
    cfg : FlightConfig
    params : PlantParams, optional
    seed : int
        Seeds every random source of the twin (gyros, video noise).
    scene : path, optional
        MJCF scene file (default: the vehicle's scene, star_twin.twin.model.load_model).
    """

    def __init__(self, cfg: FlightConfig, params: PlantParams | None = None, seed: int = 0,
                 scene=None):
        self.cfg = cfg
        self.params = params or PlantParams.of(cfg.vehicle)
        self.lm: LoadedModel = load_model(cfg, self.params, scene)
        self.model = self.lm.model
        self.data = mujoco.MjData(self.model)
        self.rng = np.random.default_rng(seed)
        p = self.params
        self.motors = make_motors(cfg, p)
        self.disturbances: list[Disturbance] = []
        self.known_forces: list[dict] = []
        self.steps_per_period = int(round(cfg.period_s / p.physics_dt))
        nm = self.lm.names
        self._thrust_adr = np.array([self.model.actuator(a).id for a in nm.thrust_actuators])
        self._body = self.data.body(nm.body)          # named views into data (stable for its life)
        self._joint = self.data.joint(nm.joint)
        self._dof = int(self.model.joint(nm.joint).dofadr[0])
        self._gyro = self.data.sensor(nm.gyro)
        self._last_thrust = np.zeros(cfg.n_thrusters)
        self.pending_rpm: list[tuple[float, np.ndarray]] = []   # (time of effect, rpm) in order
        self._balance_error = self.params.has_steady_wrench()
        self._hydro = self.params.has_hydro()
        self._M = np.zeros((self.model.nv, self.model.nv))
        # views into data for the per-step solve (MjData's arrays live as long as it does)
        self._xmat, self._qvel = self._body.xmat, self._joint.qvel
        self._qfrc_applied = self._joint.qfrc_applied
        self._qfrc_smooth, self._qfrc_constraint = self._joint.qfrc_smooth, self._joint.qfrc_constraint
        self.reset()
        self._fossen = hydro.FossenSolve(
            self._mass_matrix_body(), p.added_mass(), p.drag(), np.array(p.drag_quadratic_diag, float),
            self.model.opt.timestep, R_WF @ np.asarray(p.current_fixed_mps, float)) if self._hydro else None

    @classmethod
    def for_scenario(cls, scenario, cfg: FlightConfig) -> Twin:
        """The twin a scenario flies: its plant, seed, start offset, disturbances, occluder.

        ``scenario`` is a :class:`star_twin.session.scenario.Scenario` (read for its
        ``params``, ``seed``, ``initial_body_offset``, ``disturbances``, ``occluder``).
        The one place a scenario becomes a twin: the sim runs and the HIL bench both use it.
        """
        twin = cls(cfg, scenario.params, seed=scenario.seed)
        twin.reset(scenario.initial_body_offset)
        twin.set_occluder_path(scenario.occluder)
        twin.set_disturbances(scenario.disturbances)
        twin.known_forces = list(getattr(scenario, "known_forces", []))
        return twin

    def drive_motors_from(self, motors) -> None:
        """Take the thrust from ``motors`` instead of the twin's own motor model.

        ``motors`` has ``advance(t) -> thrust (N,) N``, ``command(rpm)``, ``stop()`` and
        ``rpm`` (N,) rev/min, like :class:`star_twin.twin.motor.MotorBank`: the bench's
        emulated LM629 motors, whose speed the chips' own loops set.
        """
        self.motors = motors

    def thrust_of(self, rpm) -> np.ndarray:
        """The twin's propellers' thrust at speeds ``rpm``, shape (N,) rev/min -> (N,) N
        (the vehicle's curves, ``thrust_gain`` included)."""
        return self.cfg.vehicle.thrust_of(rpm, self.params.thrust_gain)

    # ------------------------------------------------------------------ state
    @property
    def time(self) -> float:
        return float(self.data.time)

    def reset(self, body_offset=None) -> None:
        """Place the vehicle at rest at nominal + ``body_offset`` (body state, (6,))."""
        mujoco.mj_resetData(self.model, self.data)
        self.set_body_state(np.zeros(6) if body_offset is None else body_offset)
        self.motors.stop()
        self.motors.rpm[:] = 0.0
        self.pending_rpm = []

    def set_body_state(self, x_b) -> None:
        """Put the vehicle at a body state (m, rad) relative to nominal, at rest."""
        x_b = np.asarray(x_b, float)
        R = self.lm.R_nom_w @ R_nb_from_angles(*x_b[3:])
        p = self.lm.p_nom_w + self.lm.R_nom_w @ x_b[:3]
        q = np.empty(4)
        mujoco.mju_mat2Quat(q, R.reshape(-1))
        self._joint.qpos[:3] = p
        self._joint.qpos[3:7] = q
        self._joint.qvel[:] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def physics_state(self) -> dict:
        """A copy of the MuJoCo state a renderer needs: ``qpos``, ``qvel``, ``mocap_pos``,
        ``mocap_quat`` (the occluder) and ``time`` (s); for :meth:`set_physics_state`."""
        d = self.data
        return {"qpos": d.qpos.copy(), "qvel": d.qvel.copy(), "mocap_pos": d.mocap_pos.copy(),
                "mocap_quat": d.mocap_quat.copy(), "time": float(d.time)}

    def set_physics_state(self, state: dict) -> None:
        """Take another twin's :meth:`physics_state` (same model), and update the kinematics."""
        d = self.data
        d.qpos[:], d.qvel[:] = state["qpos"], state["qvel"]
        d.mocap_pos[:], d.mocap_quat[:] = state["mocap_pos"], state["mocap_quat"]
        d.time = state["time"]
        mujoco.mj_forward(self.model, d)

    def pose_world(self) -> tuple[np.ndarray, np.ndarray]:
        """Body origin (3,) m and orientation (3, 3) in the MuJoCo world."""
        return self._body.xpos.copy(), self._body.xmat.reshape(3, 3).copy()

    def nominal_world(self) -> tuple[np.ndarray, np.ndarray]:
        """The nominal body pose in the MuJoCo world: origin (3,) m, orientation (3, 3)."""
        return self.lm.p_nom_w.copy(), self.lm.R_nom_w.copy()

    @property
    def last_thrust(self) -> np.ndarray:
        """Thrust the motors gave in the last physics sub-step, shape (N,), N."""
        return self._last_thrust.copy()

    def set_disturbances(self, specs) -> None:
        """External forces from now on: :class:`Disturbance` objects or scenario tables (dicts)."""
        self.disturbances = [d if isinstance(d, Disturbance) else Disturbance.from_spec(d) for d in specs]

    def true_body_state(self) -> np.ndarray:
        """Ground truth [x, y, z, roll, pitch, yaw] relative to nominal, (6,), m and rad."""
        p, R = self.pose_world()
        R_nom = self.lm.R_nom_w
        return np.concatenate([R_nom.T @ (p - self.lm.p_nom_w), angles_from_R_nb(R_nom.T @ R)])

    def body_twist(self) -> np.ndarray:
        """Body-frame velocity (u, v, w, p, q, r), shape (6,), m/s and rad/s."""
        qv = self._joint.qvel
        _, R = self.pose_world()
        return np.concatenate([R.T @ qv[:3], qv[3:]])   # free joint: angular part in body axes

    def true_rates(self) -> np.ndarray:
        """Body rates (p, q, r) from the MuJoCo gyro sensor, (3,), rad/s."""
        return self._gyro.data.copy()

    # ------------------------------------------------------------------ stepping
    def _external_wrench(self) -> np.ndarray:
        """Balance errors and disturbances at this instant, world frame (force, torque about CoM)."""
        t = self.time
        _, R = self.pose_world()
        w_b = steady_wrench_body(self.params, R_WF @ R)
        f, tau = R @ w_b[:3], R @ w_b[3:]
        if any(self.params.tether_stiffness_n_per_m):
            f += self.tether_force_world()
        for d in self.disturbances:
            k = d.scale(t)
            if k > 0:
                fw = k * (R_WF @ np.asarray(d.force_fixed_n, float))
                f += fw
                tau += np.cross(R @ np.asarray(d.point_body_m, float), fw)
        f += R @ known_force_body(self.known_forces, t)
        return np.concatenate([f, tau])

    def tether_force_world(self) -> np.ndarray:
        """The tether spring's pull through the CoM, world frame, (3,) N: -k_i x_i per
        nominal axis (``tether_stiffness_n_per_m``), back to the nominal position."""
        p, _ = self.pose_world()
        x_n = self.lm.R_nom_w.T @ (p - self.lm.p_nom_w)
        return self.lm.R_nom_w @ (-np.asarray(self.params.tether_stiffness_n_per_m, float) * x_n)

    def schedule_rpm(self, rpm: np.ndarray, t_effect: float) -> None:
        """Command the motors from time ``t_effect`` on (s; now or later)."""
        self.pending_rpm.append((t_effect, np.asarray(rpm, float)))

    def _apply_due(self) -> None:
        apply_due_commands(self.pending_rpm, self.motors, self.time)

    def advance(self, duration: float | None = None) -> None:
        """Step physics for ``duration`` (default one control period) in lockstep.

        The motor model, due motor commands and external wrenches update
        ``motor_substeps`` times per control period; MuJoCo steps at ``physics_dt``
        in between.
        """
        periods = 1.0 if duration is None else duration / self.cfg.period_s
        n_steps = int(round(periods * self.steps_per_period))
        dt = self.params.physics_dt
        self._place_occluder(self.time + n_steps * dt)
        for k in motor_update_steps(n_steps, self.steps_per_period, self.params.motor_substeps):
            self._apply_due()
            thrust = self.motors.advance(k * dt)
            self._last_thrust = thrust
            self.data.ctrl[self._thrust_adr] = thrust
            if self.disturbances or self.known_forces or self._balance_error:
                self._body.xfrc_applied[:] = self._external_wrench()
            if self._hydro:
                for _ in range(k):
                    self._hydro_step()
            else:
                mujoco.mj_step(self.model, self.data, nstep=k)

    def _mass_matrix_body(self) -> np.ndarray:
        """MuJoCo's free-joint mass matrix in body axes, J M J^T, (6, 6) (a constant of the
        rigid body: M_RB about the body origin)."""
        mujoco.mj_fullM(self.model, self.data, self._M)
        v = self._dof
        _, R = self.pose_world()
        J = hydro.qvel_jacobian(R)
        return J @ self._M[v:v + 6, v:v + 6] @ J.T

    def _fossen_force(self) -> tuple[tuple, np.ndarray]:
        """The twin's force F (6 floats) and MuJoCo's own generalised force f (6,) at this
        state (thrust, D_L, bias, applied wrenches; no solve of the twin's): positions
        and velocities evaluated (``mj_step1``), not advanced; ``qfrc_applied`` left zero."""
        m, d = self.model, self.data
        mujoco.mj_step1(m, d)
        self._qfrc_applied[:] = 0.0
        mujoco.mj_fwdActuation(m, d)
        mujoco.mj_fwdAcceleration(m, d)
        mujoco.mj_fwdConstraint(m, d)
        f = self._qfrc_smooth + self._qfrc_constraint
        return self._fossen.qfrc(self._xmat, self._qvel, f), f

    def hydro_qfrc(self) -> tuple[np.ndarray, np.ndarray]:
        """The hydrodynamic generalised force for the next physics step, and its qacc.

        Evaluates MuJoCo's own forces at this state (thrust, D_L, bias, applied wrenches,
        nothing of the twin's previous solve), then :func:`hydro.added_mass_qfrc` in its
        factorised form (:class:`hydro.FossenSolve`, what each physics step applies). A
        plant with these terms steps with MuJoCo's Euler integrator
        (:func:`star_twin.twin.model.apply_params`), whose step is M qacc = f + F.

        Like :func:`mujoco.mj_forward` it evaluates the state (``mj_step1``) without
        advancing it; ``qfrc_applied`` is left zero. Only a plant with these terms has the
        solve (:meth:`PlantParams.has_hydro`).

        Returns
        -------
        F, qacc : np.ndarray
            Free-joint generalised force (6,) and the acceleration it gives (6,).
        """
        if self._fossen is None:
            raise ValueError("hydro_qfrc: this plant has no Fossen terms (M_A, D_Q, current all zero)")
        F, f = self._fossen_force()
        F = np.array(F)
        mujoco.mj_fullM(self.model, self.data, self._M)
        v = self._dof
        return F, np.linalg.solve(self._M[v:v + 6, v:v + 6], f + F)

    def _hydro_step(self) -> None:
        """One physics step of the full Fossen model: MuJoCo's step split around the solve
        (mj_step1: positions and velocities; the twin's force; mj_step2: accelerations and
        the Euler update), so the state is evaluated once."""
        self._qfrc_applied[:] = self._fossen_force()[0]
        mujoco.mj_step2(self.model, self.data)

    #: where the occluder waits when the scenario has none, world frame, m (far out of view)
    OCCLUDER_PARKED_W = np.array([0.0, 0.0, 20.0])

    def set_occluder_path(self, path: np.ndarray) -> None:
        """Move the occluder along ``path`` from now on (the scene's ``occluder`` body).

        Parameters
        ----------
        path : np.ndarray
            Knots (t, y, z), shape (K, 3), s and m: the bar's offset across the target
            (y to the target's right as the camera sees it, z down, thesis fixed frame),
            ``OCCLUDER_GAP_M`` in front of the target's outer squares; linear in
            between, held after. An empty path parks it out of view.
        """
        self._occluder_path = np.asarray(path, float).reshape(-1, 3)
        self._place_occluder(kinematics=True)

    #: distance of the occluder in front of the target's outer squares, m
    OCCLUDER_GAP_M = 0.4

    def _place_occluder(self, t: float | None = None, kinematics: bool = False) -> None:
        """Put the occluder where its path is at time ``t`` (default: now).

        ``advance`` places it for the end of the period before stepping, so the camera,
        which sees the kinematics of the last physics step, shows it there; outside
        ``advance`` (set-up, a still render) ``kinematics`` recomputes them at once.
        """
        path = getattr(self, "_occluder_path", None)
        if not self.lm.occluder or path is None:
            return
        bid = int(self.model.body("occluder").mocapid[0])
        if len(path) == 0:
            self.data.mocap_pos[bid] = self.OCCLUDER_PARKED_W
        else:
            t = self.time if t is None else t
            y, z = np.interp(t, path[:, 0], path[:, 1]), np.interp(t, path[:, 0], path[:, 2])
            target_w = self.model.body(self.lm.names.target).pos
            # the thesis fixed frame (Y right, Z down) in the world (R_WF): world -Y, -Z
            self.data.mocap_pos[bid] = target_w + np.array([-self.OCCLUDER_GAP_M, -y, -z])
        if kinematics:
            mujoco.mj_kinematics(self.model, self.data)

    def warnings(self) -> dict[str, int]:
        """MuJoCo warnings raised so far: name -> count (empty when clean)."""
        out = {}
        for i, w in enumerate(self.data.warning):
            if w.number:
                out[mujoco.mjtWarning(i).name] = int(w.number)
        return out
