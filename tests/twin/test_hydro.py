"""The twin's Fossen hydrodynamics (star_twin/twin/hydro.py, the Twin's coupled solve).

- against an independent integration of the same equations (scipy solve_ivp on M, C(nu),
  D(nu), g(eta), written out here from Fossen 2011, not taken from star_twin.twin.hydro);
- 1-DOF against the analytic tanh solution;
- the pre-#23 plant bit-identical when the new terms are zero.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from star_twin.core.config import load_config
from star_twin.core.frames import R_WF
from star_twin.twin import hydro
from star_twin.twin.params import PLANTS, PlantParams, load_overrides
from star_twin.twin.plant import Disturbance, Twin

CFG = load_config()
DATA = Path(__file__).parent / "data"
REPO = Path(__file__).resolve().parents[2]
DRAG = load_overrides(PLANTS / "drag_dominated.toml")


def _fly_reference_run(params):
    """The run of tests/twin/data/legacy_plant_qpos_qvel.npy: 20 control periods of random
    thrust with a ramped corner weight; qpos (7) and qvel (6) after each period."""
    tw = Twin(CFG, params, seed=7)
    tw.set_disturbances([Disturbance(np.array([0.0, 0.0, 53.4]), np.array([0.457, 0.305, 0.343]),
                                     0.5, 1.5, 0.2)])
    rng = np.random.default_rng(11)
    out = []
    for _ in range(20):
        tw.motors.command(rng.normal(0, 1500, 8))
        tw.advance()
        out.append(np.concatenate([tw.data.qpos[:7], tw.data.qvel[:6]]))
    return np.array(out)


def test_drag_dominated_plant_is_the_old_default_bit_for_bit():
    """The array was written by the code before issue #23 with its default PlantParams()
    (mujoco 4.1.0, this repository's lock); config/plants/drag_dominated.toml flies it
    again exactly."""
    ref = np.load(DATA / "legacy_plant_qpos_qvel.npy")
    np.testing.assert_array_equal(_fly_reference_run(DRAG), ref)


def test_the_hydrodynamic_path_with_zero_new_terms_agrees_with_the_old_one():
    """The per-step Fossen solve, forced on with M_A = D_Q = current = 0 (and MuJoCo's
    Euler step it needs), flies the old plant's path: the two integrate the same
    equations (D_L implicit in both) and differ only by the implicit gyroscopic term
    of MuJoCo's implicitfast, O(dt). Without the new terms the old path runs (above)."""
    assert not DRAG.has_hydro()
    tw = Twin(CFG, DRAG)
    assert tw.model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    new = _fly_reference_run(replace(DRAG, current_fixed_mps=(0.0, 0.0, 1e-300)))
    old = _fly_reference_run(DRAG)
    assert np.abs(new[:, :7] - old[:, :7]).max() < 1e-6                 # position m, quaternion
    assert np.abs(new[:, 7:] - old[:, 7:]).max() < 1e-3 * np.abs(old[:, 7:]).max()   # velocity


def test_each_physics_step_solves_the_coupled_acceleration():
    """MuJoCo's step with the twin's generalised force gives exactly the acceleration the
    solve (M + J^T (M_A + dt D_L) J) qacc = f + J^T e promised (no previous-step acceleration)."""
    M_A = np.diag(PlantParams().added_mass_diag) + 20.0 * (np.eye(6, k=4) + np.eye(6, k=-4))
    tw = Twin(CFG, replace(PlantParams(), added_mass_matrix=tuple(map(tuple, M_A)),
                           current_fixed_mps=(0.1, -0.05, 0.02)))
    tw.motors.command(np.array([2500, -1800, 900, 2200, -2000, 1500, 800, -2400.0]))
    tw.advance(1.0)
    F, _ = tw.hydro_qfrc()
    # the numpy form of the solve, from MuJoCo's own state and forces and the plant's numbers
    m, d, p = tw.model, tw.data, tw.params
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    R = d.body(tw.lm.names.body).xmat.reshape(3, 3)
    J = hydro.qvel_jacobian(R)
    f = d.qfrc_smooth[:6] + d.qfrc_constraint[:6]          # hydro_qfrc left qfrc_applied zero
    e = hydro.explicit_wrench(M_A, p.drag(), np.array(p.drag_quadratic_diag), J @ d.qvel[:6],
                              hydro.current_twist_body(R, R_WF @ np.array(p.current_fixed_mps)))
    F_ref, qacc = hydro.added_mass_qfrc(M[:6, :6], p.drag(), m.opt.timestep, f, J, M_A, e)
    np.testing.assert_allclose(F, F_ref, rtol=0, atol=1e-10 * np.abs(F_ref).max())
    v0 = d.qvel[:6].copy()
    d.qfrc_applied[:6] = F
    mujoco.mj_step(m, d)
    np.testing.assert_allclose((d.qvel[:6] - v0) / m.opt.timestep, qacc,
                               rtol=1e-9, atol=1e-12 * np.abs(qacc).max())


def _random_rotation(rng) -> np.ndarray:
    q = rng.normal(size=4)
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, q / np.linalg.norm(q))
    return R.reshape(3, 3)


@pytest.mark.parametrize("full", [False, True], ids=["diagonal M_A and D_L", "full M_A and D_L, current"])
def test_the_factorised_solve_equals_the_coupled_solve_it_stands_for(full):
    """FossenSolve (what every physics step applies) gives added_mass_qfrc of
    explicit_wrench, the numpy form of the equation, at 500 random states: any
    orientation, body speeds to 1 m/s and 1 rad/s, MuJoCo forces to 500 N."""
    rng = np.random.default_rng(5)
    p = PlantParams()
    M_A, D_L = p.added_mass(), p.drag()
    current = np.zeros(3)
    if full:
        X = rng.normal(0, 15.0, (6, 6))
        M_A, D_L = M_A + (X + X.T), D_L + 0.3 * (X + X.T)
        current = np.array([0.1, -0.05, 0.02])
    D_Q = np.array(p.drag_quadratic_diag) + rng.uniform(0, 50, 6)
    tw = Twin(CFG)
    M_b = tw._mass_matrix_body()
    dt = tw.model.opt.timestep
    solve = hydro.FossenSolve(M_b, M_A, D_L, D_Q, dt, current)
    for _ in range(500):
        R = _random_rotation(rng)
        J = hydro.qvel_jacobian(R)
        qvel = np.concatenate([rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3)])
        f = rng.uniform(-500, 500, 6)
        nu = J @ qvel
        e = hydro.explicit_wrench(M_A, D_L, D_Q, nu, hydro.current_twist_body(R, current))
        F_ref, _ = hydro.added_mass_qfrc(J.T @ M_b @ J, D_L, dt, f, J, M_A, e)
        F = np.array(solve.qfrc(R.reshape(-1), qvel, f))
        np.testing.assert_allclose(F, F_ref, rtol=0, atol=1e-10 * np.abs(F_ref).max())


def test_mujocos_free_joint_mass_matrix_is_a_constant_in_body_axes():
    """The factorisation's premise: J M J^T is the same at any orientation (M_RB about
    the body origin), STAR and the BlueROV2 Heavy alike."""
    rng = np.random.default_rng(2)
    for cfg in (CFG, load_config(REPO / "config" / "bluerov2_flight.toml", REPO / "vehicles" / "bluerov2_heavy.toml")):
        tw = Twin(cfg)
        M0 = tw._mass_matrix_body()
        for _ in range(5):
            tw.set_body_state(np.concatenate([rng.uniform(-0.5, 0.5, 3), rng.uniform(-1, 1, 3)]))
            np.testing.assert_allclose(tw._mass_matrix_body(), M0, rtol=0, atol=1e-10 * np.abs(M0).max())


# ---------------------------------------------------------------- independent check
def _S(a):
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def _coriolis(M, nu):
    """C(nu) of a symmetric 6x6 inertia written out (Fossen 2011: the Coriolis matrix of a symmetric inertia, ch. 3 and 6)."""
    a1 = M[:3, :3] @ nu[:3] + M[:3, 3:] @ nu[3:]
    a2 = M[3:, :3] @ nu[:3] + M[3:, 3:] @ nu[3:]
    return np.block([[np.zeros((3, 3)), -_S(a1)], [-_S(a1), -_S(a2)]])


def _reference(p: PlantParams, hold_t, thrust, t_eval, x0_w, q0_w, cfg=CFG, rtol=1e-9):
    """solve_ivp on M nu_r' + C_RB(nu_r) nu_r + C_A(nu_r) nu_r + D(nu_r) nu_r + g(eta) = tau.

    State: CoM position (3) and orientation quaternion (4, w first) in the MuJoCo world,
    body twist nu (6). Thrust held per motor update (the twin's zero-order hold).
    ``thrust[k]`` (N,) N acts from ``hold_t[k]`` on (``cfg``'s N thrusters). Returns the
    CoM path (K, 3) at ``t_eval``.
    """
    m = p.mass_kg + p.added_mass_kg
    I_g = np.add(p.inertia_kgm2, p.added_inertia_kgm2)
    M_RB = np.diag([m, m, m, *I_g])
    M_A = p.added_mass()
    M = M_RB + M_A
    D_L, D_Q = p.drag(), np.array(p.drag_quadratic_diag)
    v_c_w = R_WF @ np.array(p.current_fixed_mps)
    pos = np.array(cfg.thruster_positions_body_m)
    ax = np.array(cfg.thruster_axes_body)
    B = np.vstack([ax.T, np.cross(pos, ax).T])            # body wrench = B @ thrust
    r_b = np.array(p.cob_offset_body_m)
    W = p.mass_kg * 9.81

    def rhs(t, y):
        q = y[3:7] / np.linalg.norm(y[3:7])
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, q)
        R = R.reshape(3, 3)
        nu = y[7:]
        nu_c = np.concatenate([R.T @ v_c_w, np.zeros(3)])
        nu_r = nu - nu_c
        k = min(np.searchsorted(hold_t, t, side="right") - 1, len(thrust) - 1)
        up_b = R.T @ np.array([0.0, 0.0, 1.0])            # world up in body axes
        g = -np.concatenate([up_b * p.buoyancy_offset_n, np.cross(r_b, up_b * (W + p.buoyancy_offset_n))])
        tau = B @ thrust[max(k, 0)]
        C_RB = np.block([[m * _S(nu_r[3:]), np.zeros((3, 3))], [np.zeros((3, 3)), -_S(I_g * nu_r[3:])]])
        D = D_L + np.diag(D_Q * np.abs(nu_r))
        nu_r_dot = np.linalg.solve(M, tau - C_RB @ nu_r - _coriolis(M_A, nu_r) @ nu_r - D @ nu_r - g)
        nu_c_dot = np.concatenate([-np.cross(nu[3:], nu_c[:3]), np.zeros(3)])
        w = nu[3:]
        q_dot = 0.5 * np.array([-q[1:] @ w, *(q[0] * w + np.cross(q[1:], w))])
        return np.concatenate([R @ nu[:3], q_dot, nu_r_dot + nu_c_dot])

    y0 = np.concatenate([x0_w, q0_w, np.zeros(6)])
    sol = solve_ivp(rhs, (0.0, t_eval[-1]), y0, t_eval=t_eval, rtol=rtol, atol=rtol * 1e-2, max_step=0.025)
    return sol.y[:3].T


PROFILES = {
    # surge with a little sway and yaw: the Munk moment turns it
    "surge_yaw": (PlantParams(), [1500, 1500, 1600, 1400, 600, 600, 0, 0], None),
    # every thruster, a full symmetric M_A with surge-pitch and sway-yaw coupling, a current,
    # and buoyancy above the CoM (restoring moment)
    "coupled": (replace(PlantParams(), current_fixed_mps=(0.08, -0.05, 0.03), cob_offset_body_m=(0.01, 0.0, -0.02),
                        added_mass_matrix=tuple(map(tuple, np.diag(PlantParams().added_mass_diag)
                                                    + 15.0 * (np.eye(6, k=4) + np.eye(6, k=-4))))),
                [2400, -1200, 800, 2000, -1500, 1800, 900, -700], None),
    # commands reversed half-way, with the isotropic added mass folded into MuJoCo too
    "reversal": (replace(PlantParams(), added_mass_kg=40.0, added_inertia_kgm2=(2.0, 3.0, 4.0)),
                 [2000, 2000, 1000, 1000, -1500, 1500, 1200, 1200], 5.0),
}


def _cross_check(cfg, p, rpm, flip_at, duration=10.0, min_travel=1.0, rtol=1e-9):
    """Fly the twin with constant commands (reversed at ``flip_at``) and the independent
    integration beside it (solve_ivp at ``rtol``); position within 1 % of the distance
    travelled, all the way."""
    tw = Twin(cfg, p)
    x0, R0 = tw.pose_world()
    q0 = tw.data.qpos[3:7].copy()
    rpm = np.array(rpm, float)
    tw.motors.command(rpm)
    dt_m = cfg.period_s / p.motor_substeps
    ts, thrust, path = [], [], []
    while tw.time < duration - 1e-9:
        if flip_at is not None and abs(tw.time - flip_at) < 1e-9:
            tw.motors.command(-rpm)
        ts.append(tw.time)
        tw.advance(dt_m)
        thrust.append(tw.last_thrust)
        path.append(tw.pose_world()[0])
    ts, path = np.array(ts), np.array(path)
    ref = _reference(p, ts, np.array(thrust), ts + dt_m, x0, q0, cfg, rtol)
    travelled = np.sum(np.linalg.norm(np.diff(np.vstack([x0, path]), axis=0), axis=1))
    assert travelled > min_travel                            # it went somewhere
    err = np.linalg.norm(path - ref, axis=1)
    assert err[-1] < 0.01 * travelled, (err[-1], travelled)
    assert err.max() < 0.01 * travelled, (err.max(), travelled)


@pytest.mark.parametrize("name", sorted(PROFILES))
def test_twin_follows_an_independent_integration_of_fossens_equations(name):
    """Position after 10 s within 1 % of the distance travelled."""
    _cross_check(CFG, *PROFILES[name])


# The BlueROV2s (vehicles/*.toml): their own M_RB, M_A, D_L, D_Q, CoB (restoring moment)
# and T200 table curves, N = 8 and N = 6; every thruster turning, a reversal at 3 s.
VEHICLE_PROFILES = {
    "bluerov2_heavy": [2500, -1800, 2200, -3000, 1500, -1200, 2800, 900],
    "bluerov2": [2600, -2000, 1800, -2900, 2200, -1500],
}


@pytest.mark.parametrize("name", sorted(VEHICLE_PROFILES))
def test_bluerov2_twins_follow_an_independent_integration_of_fossens_equations(name):
    """The same cross-check for another vehicle file: 6 s, within 1 % of the way travelled.

    With the twin's motors and balance wrench updated every physics step (``motor_substeps =
    20``, as the BlueROV2 scenarios fly): the light BlueROV2 rights itself at 2.8 rad/s, and
    the default 25 ms hold of its righting moment puts it 1.3 % off (measured: 9.7 cm of 7.2 m).
    The reference at rtol 1e-6 (its thrust changes every 5 ms): the same 0.67 % as at 1e-7, in
    4 s instead of 30.
    """
    cfg = load_config(REPO / "config" / "bluerov2_flight.toml", REPO / "vehicles" / f"{name}.toml")
    assert cfg.n_thrusters == len(VEHICLE_PROFILES[name])
    _cross_check(cfg, PlantParams.of(cfg.vehicle, motor_substeps=20), VEHICLE_PROFILES[name], 3.0,
                 duration=6.0, min_travel=0.5, rtol=1e-6)


def test_one_dof_surge_follows_the_tanh_solution():
    """m_eff v' = F - d_q v abs(v) from rest: v = V tanh(t / tau), x = (m_eff / d_q) ln cosh(t / tau),
    V = sqrt(F / d_q), tau = m_eff / sqrt(F d_q); within 1 % over 10 s. A steady 200 N
    along the pool's X through the CoM, no linear damping (the thrusters idle)."""
    p = replace(PlantParams(), drag_diag=(0.0,) * 6)
    F, d_q = 200.0, p.drag_quadratic_diag[0]
    m_eff = p.mass_kg + p.added_mass_diag[0]
    V, tau = np.sqrt(F / d_q), m_eff / np.sqrt(F * d_q)
    tw = Twin(CFG, p)
    tw.set_disturbances([Disturbance(np.array([F, 0.0, 0.0]), np.zeros(3))])
    t, v, x = [], [], []
    for _ in range(100):
        tw.advance()
        t.append(tw.time)
        v.append(tw.body_twist()[0])
        x.append(tw.true_body_state()[0])
    t = np.array(t)
    np.testing.assert_allclose(v, V * np.tanh(t / tau), rtol=0.01)
    # position from 1 s on: the semi-implicit Euler step leads by a dt t / 2 (5 % of x at 0.1 s)
    x_exact = m_eff / d_q * np.log(np.cosh(t / tau))
    np.testing.assert_allclose(np.array(x)[t >= 1.0], x_exact[t >= 1.0], rtol=0.01)
    assert v[-1] > 0.95 * V                                # it reached the quadratic regime
