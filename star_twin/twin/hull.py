"""STAR's hydrodynamic coefficients from its dimensions (the derivation of the default plant).

Pure functions; :mod:`star_twin.twin.params` holds the numbers they give (rounded), and
``tests/twin/test_hull.py`` checks that the two agree. docs/twin.md tabulates each number,
its source and the method.

Dimensions (sec. 1.2, 3.1.1): sealed body 3 ft x 2 ft x 2.25 ft (X_b x Y_b x Z_b); with the
cages about 4 ft x 3.75 ft x 3 ft; read from ``vehicles/star.toml``'s ``[hull]``.
"""
from __future__ import annotations

import numpy as np

from star_twin.core.vehicle import DEFAULT_VEHICLE, load_vehicle

#: fresh water: density kg/m^3, kinematic viscosity m^2/s (20 C)
RHO, NU_WATER = 998.0, 1.0e-6
#: sealed body 3 ft x 2 ft x 2.25 ft and cage envelope about 4 ft x 3.75 ft x 3 ft, full
#: lengths along X_b, Y_b, Z_b, m: STAR's vehicle file (``[hull] size_m``, ``envelope_m``),
#: the one place they are written
SEALED_M = np.array(load_vehicle(DEFAULT_VEHICLE).hull.size_m, float)
CAGE_M = np.array(load_vehicle(DEFAULT_VEHICLE).hull.envelope_m, float)
#: drag coefficient of a bluff body (Hoerner, Fluid-Dynamic Drag, ch. 3: a cube broadside 1.05)
CD_BLUFF = 1.0
#: solid fraction of the cage envelope outside the sealed body (tubes, thrusters, camera): chosen
CAGE_SOLIDITY = 0.25
#: reference speed at which the laminar skin friction is linearised, m/s: chosen
U_SKIN = 0.1


def box_inertia(m: float, L: np.ndarray) -> np.ndarray:
    """Principal inertia of a uniform box, shape (3,), kg m^2; L full lengths (3,), m."""
    a, b, c = L
    return m / 12.0 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])


def lamb_integrals(a: float, b: float, c: float) -> np.ndarray:
    """Lamb's alpha0, beta0, gamma0 of an ellipsoid with semi-axes a, b, c (m), shape (3,).

    Lamb, *Hydrodynamics* (1932) sec. 114: alpha0 = a b c int_0^inf dl / ((a^2+l) Delta),
    Delta = sqrt((a^2+l)(b^2+l)(c^2+l)).
    """
    from scipy.integrate import quad      # here: importing scipy.integrate costs 0.4 s, and
                                          # every run imports this module (params' RHO)

    def one(s2):
        f = lambda lam: a * b * c / ((s2 + lam) * np.sqrt((a * a + lam) * (b * b + lam) * (c * c + lam)))  # noqa: E731
        return quad(f, 0.0, np.inf, epsabs=1e-13, epsrel=1e-11)[0]
    return np.array([one(a * a), one(b * b), one(c * c)])


def ellipsoid_added_mass(a: float, b: float, c: float, rho: float = RHO) -> np.ndarray:
    """Diagonal added mass of an ellipsoid, (X_u, Y_v, Z_w, K_p, M_q, N_r) magnitudes, (6,).

    Lamb (1932) sec. 114-115 (also Korotkin, *Added Masses of Ship Structures*, 2009, ch. 3):
    m_x = alpha0 / (2 - alpha0) rho V, and for rotation about x
    I_x = rho V (b^2 - c^2)^2 (gamma0 - beta0) / (5 (2 (b^2 - c^2) + (b^2 + c^2)(beta0 - gamma0))).
    Units kg (translation), kg m^2 (rotation).
    """
    al, be, ga = lamb_integrals(a, b, c)
    V = 4.0 / 3.0 * np.pi * a * b * c
    trans = [x / (2.0 - x) * rho * V for x in (al, be, ga)]

    def rot(b_, c_, be_, ga_):
        d = b_ * b_ - c_ * c_
        if abs(d) < 1e-12:
            return 0.0
        return rho * V * d * d * (ga_ - be_) / (5.0 * (2.0 * d + (b_ * b_ + c_ * c_) * (be_ - ga_)))
    return np.array(trans + [rot(b, c, be, ga), rot(c, a, ga, al), rot(a, b, al, be)])


def equivalent_ellipsoid(L: np.ndarray) -> np.ndarray:
    """Semi-axes (3,) m of the ellipsoid with the box's volume and axis ratios; L full lengths."""
    return np.asarray(L, float) / 2.0 * (6.0 / np.pi) ** (1.0 / 3.0)


def frontal_areas(L: np.ndarray) -> np.ndarray:
    """Projected areas of a box normal to X, Y, Z, shape (3,), m^2."""
    a, b, c = L
    return np.array([b * c, a * c, a * b])


def rotational_drag_box(L: np.ndarray, cd: float = CD_BLUFF, rho: float = RHO) -> np.ndarray:
    """Quadratic rotational drag of a box, N m s^2/rad^2, about X, Y, Z, shape (3,).

    Strip theory: each pair of faces normal to the motion of a point at lever s is a plate
    of height h and width w with 0.5 rho cd (omega s)^2 per unit area; the moment over
    s in [-w/2, w/2] is rho cd h w^4 omega^2 / 64.
    """
    a, b, c = L
    plate = lambda h, w: rho * cd * h * w ** 4 / 64.0  # noqa: E731
    # about X: faces normal to Y (height a, lever along Z) and to Z (height a, lever along Y)
    return np.array([plate(a, c) + plate(a, b), plate(b, c) + plate(b, a), plate(c, b) + plate(c, a)])


def blended(sealed: np.ndarray, cage: np.ndarray, solidity: float = CAGE_SOLIDITY) -> np.ndarray:
    """The sealed body's value plus the cage envelope's surplus times its solid fraction."""
    return sealed + solidity * (cage - sealed)


def skin_friction_linear(L: np.ndarray, I: np.ndarray, m: float, rho: float = RHO,
                         nu: float = NU_WATER, U: float = U_SKIN) -> np.ndarray:
    """Linear damping from laminar skin friction on the sealed body, shape (6,).

    Blasius: C_f = 1.328 / sqrt(Re_L), Re_L = U L / nu, on the four faces parallel to
    the motion; linearised at U: D = 0.5 rho C_f S U (N s/m). Rotation: the same
    per-axis coefficient over the body's radius of gyration, D_rot = D k^2 with
    k^2 = I / m (N m s/rad), the mean of the two translations normal to the axis.
    """
    a, b, c = L
    S = np.array([2 * a * (b + c), 2 * b * (a + c), 2 * c * (a + b)])
    Cf = 1.328 / np.sqrt(U * np.asarray(L) / nu)
    D = 0.5 * rho * Cf * S * U
    k2 = np.asarray(I) / m
    Dr = np.array([(D[1] + D[2]) / 2, (D[0] + D[2]) / 2, (D[0] + D[1]) / 2]) * k2
    return np.concatenate([D, Dr])


def star_coefficients() -> dict:
    """Every derived number of the default plant (SI), keyed by PlantParams field."""
    V = float(SEALED_M[0] * SEALED_M[1] * SEALED_M[2])
    m = RHO * V
    I = box_inertia(m, SEALED_M)
    ma = ellipsoid_added_mass(*equivalent_ellipsoid(SEALED_M))
    A = blended(frontal_areas(SEALED_M), frontal_areas(CAGE_M))
    dq_t = 0.5 * RHO * CD_BLUFF * A
    dq_r = blended(rotational_drag_box(SEALED_M), rotational_drag_box(CAGE_M))
    return {"mass_kg": m, "inertia_kgm2": I, "added_mass_diag": ma,
            "drag_quadratic_diag": np.concatenate([dq_t, dq_r]),
            "drag_diag": skin_friction_linear(SEALED_M, I, m), "frontal_area_m2": A}
