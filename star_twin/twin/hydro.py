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

:class:`FossenSolve` is :func:`added_mass_qfrc` of :func:`explicit_wrench` factorised once
per plant (in body axes MuJoCo's mass matrix is a constant), the form the twin steps with;
tests/twin/test_hydro.py holds the two equal.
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


class FossenSolve:
    """:func:`added_mass_qfrc` of :func:`explicit_wrench`, factorised once for a plant.

    In body axes MuJoCo's free-joint mass matrix is a constant, M = J^T M_b J (J
    orthogonal, J^-1 = J^T), so the coupled solve's matrix is J^T K J with the constant
    K = M_b + M_A + dt D_L, and

        F = M qacc - f = J^T [(P - I) J f + P e],   P = M_b K^-1.

    Everything constant is folded into one (6, 18) matrix ``H`` acting on
    z = (J f, omega x v_r, C_A(nu_r) nu_r + D_Q |nu_r| nu_r, R^T v_c); a step is the
    rotation into body axes, the products of :func:`explicit_wrench` on floats, one
    matrix-vector product and the rotation back: about a tenth of the numpy form's calls.

    Parameters
    ----------
    M_b : np.ndarray
        MuJoCo's free-joint mass matrix in body axes, J M J^T, (6, 6).
    M_A, D_L : np.ndarray
        Added mass and linear damping, body axes, (6, 6).
    D_Q : np.ndarray
        Quadratic damping per axis, (6,).
    dt : float
        Physics step, s.
    current_w : np.ndarray
        Current, world frame, (3,), m/s.
    """

    def __init__(self, M_b, M_A, D_L, D_Q, dt: float, current_w):
        M_A, D_L = np.asarray(M_A, float), np.asarray(D_L, float)
        K = np.asarray(M_b, float) + M_A + dt * D_L
        P = np.linalg.solve(K.T, np.asarray(M_b, float).T).T        # M_b K^-1
        # z -> h: (P - I) J f + P [M_A (omega x v_r, 0) - (C_A + D_Q) + D_L (R^T v_c, 0)]
        self.H = np.hstack([P - np.eye(6), P @ M_A[:, :3], -P, P @ D_L[:, :3]])
        diag = np.diag(M_A)
        self._M_A_diag = tuple(diag.tolist()) if np.array_equal(M_A, np.diag(diag)) else None
        self._M_A = M_A
        self._D_Q = tuple(np.asarray(D_Q, float).tolist())
        self._current = tuple(np.asarray(current_w, float).tolist())

    def qfrc(self, xmat, qvel, f) -> tuple:
        """The generalised force of :func:`added_mass_qfrc` at this state, 6 floats.

        Parameters
        ----------
        xmat : np.ndarray
            Body orientation R in the world, row-major, (9,).
        qvel : np.ndarray
            Free-joint velocity (world linear m/s, body angular rad/s), (6,).
        f : np.ndarray
            MuJoCo's own generalised force this step, (6,).
        """
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = xmat.tolist()
        vx, vy, vz, p, q, r = qvel.tolist()
        fx, fy, fz, f4, f5, f6 = f.tolist()
        cx, cy, cz = self._current
        ux, uy, uz = vx - cx, vy - cy, vz - cz
        # nu_r = (R^T (v - v_c), omega), J f, R^T v_c
        bx, by, bz = r00 * ux + r10 * uy + r20 * uz, r01 * ux + r11 * uy + r21 * uz, r02 * ux + r12 * uy + r22 * uz
        gx, gy, gz = r00 * fx + r10 * fy + r20 * fz, r01 * fx + r11 * fy + r21 * fz, r02 * fx + r12 * fy + r22 * fz
        kx, ky, kz = r00 * cx + r10 * cy + r20 * cz, r01 * cx + r11 * cy + r21 * cz, r02 * cx + r12 * cy + r22 * cz
        d = self._M_A_diag
        if d is not None:
            a1x, a1y, a1z, a2x, a2y, a2z = d[0] * bx, d[1] * by, d[2] * bz, d[3] * p, d[4] * q, d[5] * r
        else:
            a1x, a1y, a1z, a2x, a2y, a2z = (self._M_A @ np.array([bx, by, bz, p, q, r])).tolist()
        q0, q1, q2, q3, q4, q5 = self._D_Q
        # Fossen (2011) ch. 6: C_A nu_r = (omega x a1, v_r x a1 + omega x a2), a = M_A nu_r;
        # D_Q diag(abs(nu_r)) nu_r
        z = [gx, gy, gz, f4, f5, f6,
             q * bz - r * by, r * bx - p * bz, p * by - q * bx,
             q * a1z - r * a1y + q0 * abs(bx) * bx,
             r * a1x - p * a1z + q1 * abs(by) * by,
             p * a1y - q * a1x + q2 * abs(bz) * bz,
             by * a1z - bz * a1y + q * a2z - r * a2y + q3 * abs(p) * p,
             bz * a1x - bx * a1z + r * a2x - p * a2z + q4 * abs(q) * q,
             bx * a1y - by * a1x + p * a2y - q * a2x + q5 * abs(r) * r,
             kx, ky, kz]
        hx, hy, hz, h4, h5, h6 = self.H.dot(z).tolist()
        # F = J^T h
        return (r00 * hx + r01 * hy + r02 * hz, r10 * hx + r11 * hy + r12 * hz,
                r20 * hx + r21 * hy + r22 * hz, h4, h5, h6)
