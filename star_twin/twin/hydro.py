"""Hydrodynamics in Fossen's form, as pure functions on arrays.

Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control* (2011), ch. 6-8:

    M_RB nu_dot + C_RB(nu) nu + M_A nu_r_dot + C_A(nu_r) nu_r + D(nu_r) nu_r + g(eta) = tau

with nu = (u, v, w, p, q, r) the body-frame twist about the CoM, nu_r = nu - nu_c the twist
relative to a current that is constant in the pool frame (nu_c = (R^T v_c, 0)), and
D(nu_r) = D_L + D_Q diag(abs(nu_r)). MuJoCo integrates the rigid body (M_RB, C_RB), the
linear damping D_L (affine actuators) and the restoring forces (gravcomp plus the twin's
balance wrench); :func:`added_mass_qfrc` gives the generalised force MuJoCo must add so
that its (Euler) step solves the coupled equation with M_A exactly and D_L implicitly
(docs/twin.md).

MuJoCo's free joint: qvel = (linear velocity of the body origin, world frame; angular
velocity, body frame), so nu = J qvel with J = blockdiag(R^T, I) and a body wrench w acts
as the generalised force J^T w.
"""
from __future__ import annotations

import numpy as np


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for two 3-vectors, shape (3,) (np.cross costs ten times more on one pair)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def added_mass_coriolis_force(M_A: np.ndarray, nu_r: np.ndarray) -> np.ndarray:
    """C_A(nu_r) nu_r, shape (6,): the added mass's Coriolis and centripetal force.

    With a = M_A nu_r = (a1, a2), C_A = [[0, -S(a1)], [-S(a1), -S(a2)]], so
    C_A nu_r = (omega x a1, v x a1 + omega x a2). The moment v x a1 is the Munk moment
    (a slender body turns broadside).

    Parameters
    ----------
    M_A : np.ndarray
        Added mass, symmetric, shape (6, 6), kg, kg m, kg m^2.
    nu_r : np.ndarray
        Body twist relative to the water, shape (6,), m/s and rad/s.

    Returns
    -------
    np.ndarray
        (force N, moment N m), body axes, shape (6,).
    """
    a = M_A @ nu_r
    v, w = nu_r[:3], nu_r[3:]
    # Fossen (2011) ch. 6, C_A from M_A (Coriolis matrix of a symmetric inertia)
    return np.concatenate([cross(w, a[:3]), cross(v, a[:3]) + cross(w, a[3:])])


def current_twist_body(R_wb: np.ndarray, current_w: np.ndarray) -> np.ndarray:
    """nu_c = (R^T v_c, 0), shape (6,): a current constant in the pool, in body axes.

    Parameters
    ----------
    R_wb : np.ndarray
        Body orientation in the MuJoCo world, shape (3, 3).
    current_w : np.ndarray
        Current velocity, world frame, shape (3,), m/s.
    """
    return np.concatenate([R_wb.T @ current_w, np.zeros(3)])


def explicit_wrench(M_A: np.ndarray, D_L: np.ndarray, D_Q: np.ndarray, nu: np.ndarray,
                    nu_c: np.ndarray) -> np.ndarray:
    """The hydrodynamic body wrench MuJoCo does not apply, less the term -M_A J qacc.

    MuJoCo applies -D_L nu; Fossen's damping is -D(nu_r) nu_r. With nu_dot = J qacc -
    (omega x v, 0) and nu_c_dot = -(omega x v_c, 0), nu_r_dot = J qacc - (omega x v_r, 0),
    so the rest of -M_A nu_r_dot is +M_A (omega x v_r, 0).

    Parameters
    ----------
    M_A, D_L : np.ndarray
        Added mass (kg, kg m, kg m^2) and linear damping (N s/m, N m s/rad), (6, 6).
    D_Q : np.ndarray
        Quadratic damping per axis, (6,), N s^2/m^2 and N m s^2/rad^2.
    nu, nu_c : np.ndarray
        Body twist and the current's twist in body axes (:func:`current_twist_body`),
        (6,), m/s and rad/s.

    Returns
    -------
    np.ndarray
        (force N, torque N m), body axes, about the CoM, shape (6,).
    """
    nu_r = nu - nu_c
    # Fossen (2011) ch. 6: D(nu_r) nu_r = D_L nu_r + D_Q diag(abs(nu_r)) nu_r
    w_x_vr = np.concatenate([cross(nu[3:], nu_r[:3]), np.zeros(3)])
    return (M_A @ w_x_vr - added_mass_coriolis_force(M_A, nu_r)
            - D_Q * np.abs(nu_r) * nu_r + D_L @ nu_c)


def qvel_jacobian(R_wb: np.ndarray) -> np.ndarray:
    """J with nu = J qvel for MuJoCo's free joint, blockdiag(R^T, I), shape (6, 6)."""
    J = np.zeros((6, 6))
    J[:3, :3] = R_wb.T
    J[3, 3] = J[4, 4] = J[5, 5] = 1.0
    return J


def added_mass_qfrc(M: np.ndarray, D_L: np.ndarray, dt: float, f: np.ndarray, J: np.ndarray,
                    M_A: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The generalised force that makes MuJoCo's Euler step solve the equation with added mass.

    MuJoCo's Euler step solves M qacc = f + F, then qvel += dt qacc. Fossen's
    hydrodynamic force J^T (e - M_A J qacc) depends on this step's acceleration, and the
    linear damping is stiff in the drag-dominated plant. One solve
    (M + J^T (M_A + dt D_L) J) qacc = f + J^T e gives the acceleration with M_A exact and
    D_L implicit (as MuJoCo's implicitfast treats it); F = M qacc - f makes MuJoCo take
    it. As stable as a heavier rigid body; no previous-step acceleration is used.

    Parameters
    ----------
    M : np.ndarray
        MuJoCo's mass matrix of the free joint (M_RB in qvel coordinates), (6, 6).
    D_L : np.ndarray
        Linear damping, body axes, (6, 6) (MuJoCo's actuators apply -J^T D_L nu in f).
    dt : float
        Physics step, s.
    f : np.ndarray
        MuJoCo's own generalised force this step (thrust, D_L, bias, applied wrenches), (6,).
    J : np.ndarray
        :func:`qvel_jacobian`, (6, 6).
    M_A : np.ndarray
        Added mass, body axes, (6, 6).
    e : np.ndarray
        :func:`explicit_wrench`, (6,).

    Returns
    -------
    F, qacc : np.ndarray
        The generalised force to apply (6,) and the acceleration it gives (6,).
    """
    qacc = np.linalg.solve(M + J.T @ (M_A + dt * D_L) @ J, f + J.T @ e)
    return M @ qacc - f, qacc
