"""The vehicle file: one description of a vehicle (``vehicles/<name>.toml``).

``load_vehicle(path)`` reads a vehicle file and returns a frozen :class:`Vehicle`:
rigid body, hydrodynamics (Fossen form), hull shape, N thrusters (pose, speed limit,
rotor dynamics, thrust curve), rate sensor and camera (pose, intrinsics, port).
Each dataclass below is its own schema: a field's ``metadata["schema"]`` is the
:class:`~star_twin.core.schema.Field` that checks it (configuration is data, never
eval). Every error is one line naming the file, the key and what is allowed.

The body frame is the thesis's (X_b forward, Y_b right, Z_b down) with its origin at
the centre of gravity: every position in the file is measured from the CoG.
docs/vehicles.md describes the file key by key.
"""
from __future__ import annotations

from dataclasses import MISSING, dataclass, field, fields, replace
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from star_twin.core.errors import ConfigError
from star_twin.core.schema import Field, parse_table, read_toml

#: Hard thruster velocity limit, rev/min (thesis app. B): the one global ceiling. No
#: code path commands more, and a vehicle file whose limit exceeds it is refused.
THRUSTER_RPM_LIMIT = 3200.0

REPO_ROOT = Path(__file__).resolve().parents[2]
VEHICLES = REPO_ROOT / "vehicles"
DEFAULT_VEHICLE = VEHICLES / "star.toml"


def _f(kind: str, default: Any = MISSING, **kw) -> Any:
    """A dataclass field whose metadata carries its schema Field (``default``: optional key)."""
    from star_twin.core.schema import _MISSING
    schema = Field(kind, _MISSING if default is MISSING else default, **kw)
    if default is MISSING:
        return field(metadata={"schema": schema})
    return field(default=default, metadata={"schema": schema})


def schema_of(cls) -> dict[str, Field]:
    """The schema of a dataclass whose fields carry ``metadata["schema"]``."""
    return {f.name: f.metadata["schema"] for f in fields(cls) if "schema" in f.metadata}


def _unit(v) -> str | None:
    return None if abs(np.linalg.norm(v) - 1.0) <= 1e-6 else "not a unit vector"


def _build(cls, table: Any, where: str):
    """Validate ``table`` against ``cls``'s own schema and construct it (lists -> tuples)."""
    parsed = parse_table(schema_of(cls), table, where)
    return cls(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in parsed.items()})


@dataclass(frozen=True)
class Identity:
    """``[vehicle]``: names. ``model`` names the MJCF model and its body (an identifier)."""

    name: str = _f("str")
    model: str = _f("str", check=lambda s: None if s.isidentifier() and s.islower()
                    else "must be a lowercase identifier (letters, digits, _)")
    description: str = _f("str", "")


@dataclass(frozen=True)
class RigidBody:
    """``[body]``: M_RB about the CoG (body axes) and the buoyancy.

    mass_kg : kg.  inertia_kgm2 : (3,) principal, kg m^2.  volume_m3 : displaced
    volume, m^3 (buoyancy rho V g).  cob_body_m : (3,) centre of buoyancy from the CoG, m.
    """

    mass_kg: float = _f("float", lo=0.01, hi=1e5)
    inertia_kgm2: tuple = _f("floats", length=3, lo=0.0, hi=1e5, lo_open=True)
    volume_m3: float = _f("float", lo=0.0, hi=100.0, lo_open=True)
    cob_body_m: tuple = _f("floats", length=3, lo=-2.0, hi=2.0)


@dataclass(frozen=True)
class Hydro:
    """``[hydro]``: Fossen's diagonal M_A, D_L and D_Q in the body frame, (6,) each.

    added_mass : kg (surge, sway, heave), kg m^2 (roll, pitch, yaw).
    damping_linear : N s/m, N m s/rad.  damping_quadratic : N s^2/m^2, N m s^2/rad^2.
    """

    added_mass: tuple = _f("floats", length=6, lo=0.0, hi=1e5)
    damping_linear: tuple = _f("floats", length=6, lo=0.0, hi=1e7)
    damping_quadratic: tuple = _f("floats", length=6, lo=0.0, hi=1e6)


@dataclass(frozen=True)
class Hull:
    """``[hull]``: the shape drawn (MJCF, rerun) and used for added-mass estimates.

    size_m : (3,) full lengths along X_b, Y_b, Z_b of the sealed hull box, m.
    envelope_m : (3,) full lengths of the outer envelope (frame, cages), m; drawn translucent.
    """

    shape: str = _f("str", choices=("box",))
    size_m: tuple = _f("floats", length=3, lo=0.0, hi=20.0, lo_open=True)
    envelope_m: tuple = _f("floats", length=3, lo=0.0, hi=20.0, lo_open=True)

    def corner(self, words: str) -> np.ndarray | None:
        """A corner of the sealed hull box named by one word per axis, e.g. ``"rear left
        bottom"`` (front/rear along X_b, right/left along Y_b, bottom/top along Z_b, down),
        shape (3,), m from the CoG (the box centred there); None when the words name none."""
        sign = {"front": (0, 1.0), "rear": (0, -1.0), "right": (1, 1.0), "left": (1, -1.0),
                "bottom": (2, 1.0), "top": (2, -1.0)}
        ws = words.split()
        if len(ws) != 3 or any(w not in sign for w in ws) or sorted(sign[w][0] for w in ws) != [0, 1, 2]:
            return None
        p = np.zeros(3)
        for w in ws:
            axis, sg = sign[w]
            p[axis] = sg * self.size_m[axis] / 2
        return p


@dataclass(frozen=True)
class RateSensor:
    """``[rate_sensor]``: the rate gyros. position_m (3,) m; noise rad/s, bias rad/s,
    bias walk rad/s per sqrt(s)."""

    position_m: tuple = _f("floats", length=3, lo=-5.0, hi=5.0)
    noise_std: float = _f("float", lo=0.0, hi=1.0)
    bias_std: float = _f("float", lo=0.0, hi=1.0)
    bias_walk: float = _f("float", lo=0.0, hi=1.0)


@dataclass(frozen=True)
class Camera:
    """``[camera]``: pose in the body frame, pinhole intrinsics and the port.

    position_m : (3,) centre of projection, m.  look_body : (3,) unit optical axis Z_c.
    right_body : (3,) unit image-right axis X_c, normal to look_body; image down
    Y_c = Z_c x X_c.  lens_focal_m : in-air focal length f, m.  water_factor : f'/f.
    pixel_scale_m : (S_x, S_y) m/pixel.  principal_point_px : (u0, v0).
    resolution_px : (cols, rows).  port : ``"flat"`` (paraxial f' = water_factor f).
    """

    position_m: tuple = _f("floats", length=3, lo=-5.0, hi=5.0)
    look_body: tuple = _f("floats", length=3, lo=-1.0, hi=1.0, check=_unit)
    right_body: tuple = _f("floats", length=3, lo=-1.0, hi=1.0, check=_unit)
    lens_focal_m: float = _f("float", lo=0.0, hi=1.0, lo_open=True)
    water_factor: float = _f("float", lo=1.0, hi=2.0)
    pixel_scale_m: tuple = _f("floats", lo=1e-7, hi=1e-3, length=2)
    principal_point_px: tuple = _f("floats", lo=0.0, hi=8192.0, length=2)
    resolution_px: tuple = _f("ints", lo=16, hi=8192, length=2)
    port: str = _f("str", "flat", choices=("flat",))

    @property
    def C_cb(self) -> np.ndarray:
        """Body -> camera axes, shape (3, 3): rows X_c, Y_c, Z_c in body coordinates."""
        x = np.array(self.right_body, float)
        z = np.array(self.look_body, float)
        return np.array([x, np.cross(z, x), z])


@dataclass(frozen=True)
class Thruster:
    """One ``[[thruster]]`` (keys not given come from ``[thrusters]``).

    position_m : (3,) m.  axis : (3,) unit direction of positive thrust.
    rpm_limit : rev/min, (0, 3200].  rotor : ``"lm629"`` (the LM629 velocity loop: closed
    loop, or open-loop PWM where a plant asks) or ``"first_order"`` (a lag, no PWM mode).
    tau_s : rotor time constant, s.  curve : ``"quadratic"`` (forward_n and reverse_n at
    +-rpm_limit, thrust = k rpm |rpm| on each side) or ``"table"`` (table_rpm, increasing,
    from -rpm_limit to +rpm_limit through 0; table_thrust_n, increasing, 0 at 0 rpm;
    linear between points).
    """

    name: str = _f("str")
    position_m: tuple = _f("floats", length=3, lo=-5.0, hi=5.0)
    axis: tuple = _f("floats", length=3, lo=-1.0, hi=1.0, check=_unit)
    rpm_limit: float = _f("float", lo=0.0, hi=THRUSTER_RPM_LIMIT, lo_open=True)
    rotor: str = _f("str", choices=("lm629", "first_order"))
    tau_s: float = _f("float", lo=0.0, hi=5.0, lo_open=True)
    curve: str = _f("str", choices=("quadratic", "table"))
    forward_n: float = _f("float", None, lo=0.0, hi=1e4, lo_open=True)
    reverse_n: float = _f("float", None, lo=0.0, hi=1e4, lo_open=True)
    table_rpm: tuple = _f("floats", None, lo=-THRUSTER_RPM_LIMIT, hi=THRUSTER_RPM_LIMIT)
    table_thrust_n: tuple = _f("floats", None, lo=-1e4, hi=1e4)

    def thrust(self, rpm) -> np.ndarray:
        """Thrust along ``axis`` at shaft speed ``rpm`` (rev/min), N; shape of ``rpm``."""
        r = np.asarray(rpm, float)
        if self.curve == "table":
            return np.interp(r, self.table_rpm, self.table_thrust_n)
        k_fwd = self.forward_n / self.rpm_limit ** 2
        k_rev = self.reverse_n / self.rpm_limit ** 2
        return np.where(r >= 0, k_fwd, k_rev) * r * np.abs(r)

    def rpm_for(self, thrust) -> np.ndarray:
        """Inverse of :meth:`thrust`, clamped to +-rpm_limit; shape of ``thrust``, rev/min."""
        t = np.asarray(thrust, float)
        if self.curve == "table":
            return np.interp(t, self.table_thrust_n, self.table_rpm)
        k = np.where(t >= 0, self.forward_n, self.reverse_n) / self.rpm_limit ** 2
        return np.clip(np.sign(t) * np.sqrt(np.abs(t) / k), -self.rpm_limit, self.rpm_limit)


def allocation_matrix(positions: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """B: thrusts (N,) N -> body wrench (6,) [F; tau] about the CoG, shape (6, N).

    positions, axes : shape (N, 3), m and unit vectors; column i is [a_i; r_i x a_i].
    """
    return np.vstack([axes.T, np.cross(positions, axes).T])


_THRUSTER_KEYS = schema_of(Thruster)
#: ``[thrusters]``: the defaults each ``[[thruster]]`` inherits (every key but the pose).
_DEFAULT_KEYS = {k: Field(f.kind, None, f.lo, f.hi, f.length, f.choices, f.check, f.lo_open, f.width)
                 for k, f in _THRUSTER_KEYS.items() if k not in ("name", "position_m", "axis")}


@dataclass(frozen=True)
class Vehicle:
    """A validated vehicle file (SI units, radians). ``thrusters`` is a tuple of N."""

    source: str
    identity: Identity
    body: RigidBody
    hydro: Hydro
    hull: Hull
    rate_sensor: RateSensor
    camera: Camera
    thrusters: tuple

    @property
    def name(self) -> str:
        return self.identity.name

    @property
    def n_thrusters(self) -> int:
        return len(self.thrusters)

    @property
    def positions_body_m(self) -> np.ndarray:
        """Thruster positions, shape (N, 3), m."""
        return np.array([t.position_m for t in self.thrusters], float)

    @property
    def axes_body(self) -> np.ndarray:
        """Thruster unit axes, shape (N, 3)."""
        return np.array([t.axis for t in self.thrusters], float)

    @property
    def rpm_limits(self) -> np.ndarray:
        """Per-thruster speed limits, shape (N,), rev/min (each <= THRUSTER_RPM_LIMIT)."""
        return np.array([t.rpm_limit for t in self.thrusters], float)

    def B(self) -> np.ndarray:
        """Thrust -> body wrench [F; tau] about the CoG, shape (6, N)."""
        return allocation_matrix(self.positions_body_m, self.axes_body)

    @cached_property
    def _curves(self) -> tuple[np.ndarray, np.ndarray, tuple[int, ...]]:
        """Quadratic coefficients forward and reverse, shape (N,) each, N/rpm^2 (NaN: a
        table), and the indices of the table thrusters (the file is frozen: computed once)."""
        kf = np.array([t.forward_n / t.rpm_limit ** 2 if t.curve == "quadratic" else np.nan
                       for t in self.thrusters])
        kr = np.array([t.reverse_n / t.rpm_limit ** 2 if t.curve == "quadratic" else np.nan
                       for t in self.thrusters])
        kf.flags.writeable = kr.flags.writeable = False
        return kf, kr, tuple(i for i, t in enumerate(self.thrusters) if t.curve == "table")

    def thrust_of(self, rpm, gain: float = 1.0) -> np.ndarray:
        """Thrust of every thruster at speeds ``rpm``, shape (..., N) rev/min -> (..., N) N.

        ``gain`` scales every curve (a plant's ``thrust_gain``).
        """
        r = np.asarray(rpm, float)
        kf, kr, tables = self._curves
        out = np.where(r >= 0, kf * gain, kr * gain) * r * np.abs(r)
        for i in tables:
            out[..., i] = gain * self.thrusters[i].thrust(r[..., i])
        return out

    def rpm_for(self, thrust) -> np.ndarray:
        """Speeds that give ``thrust``, shape (..., N) N -> (..., N) rev/min, clamped to each
        thruster's limit (and the 3200 RPM ceiling); NaN -> 0."""
        f = np.nan_to_num(np.asarray(thrust, float))
        kf, kr, tables = self._curves
        k = np.where(f >= 0, kf, kr)
        with np.errstate(invalid="ignore"):
            rpm = np.sign(f) * np.sqrt(np.abs(f) / k)
        for i in tables:
            rpm[..., i] = self.thrusters[i].rpm_for(f[..., i])
        lim = np.minimum(self.rpm_limits, THRUSTER_RPM_LIMIT)
        return np.clip(np.nan_to_num(rpm, nan=0.0, posinf=THRUSTER_RPM_LIMIT,
                                     neginf=-THRUSTER_RPM_LIMIT), -lim, lim)

    def with_changes(self, **changes) -> "Vehicle":
        """A copy with dotted keys replaced, e.g. ``{"body.mass_kg": 400.0}`` or
        ``{"thruster[3].rpm_limit": 2800.0}`` (thrusters numbered 1..N), validated again."""
        parts = {f.name: getattr(self, f.name) for f in fields(self)}
        for key, value in changes.items():
            sec, _, k = key.partition(".")
            i = thruster_number(sec, len(parts["thrusters"]))
            if i is not None and k in _THRUSTER_KEYS:
                t = parts["thrusters"][i - 1]
                table = {f.name: (list(getattr(t, f.name)) if isinstance(getattr(t, f.name), tuple)
                                  else getattr(t, f.name)) for f in fields(Thruster)}
                table[k] = value
                ts = list(parts["thrusters"])
                ts[i - 1] = _thruster({}, {a: b for a, b in table.items() if b is not None},
                                      f"{self.source}: {sec}")
                parts["thrusters"] = tuple(ts)
                continue
            if sec not in parts or sec in ("source", "thrusters") or not k:
                raise ConfigError(f"{self.source}: cannot change {key!r}; allowed: "
                                  f"<section>.<key> of body, hydro, hull, rate_sensor, camera, identity, "
                                  f"or thruster[i].<key> (i = 1..{len(parts['thrusters'])})")
            cls = type(parts[sec])
            table = {f.name: (list(getattr(parts[sec], f.name)) if isinstance(getattr(parts[sec], f.name), tuple)
                              else getattr(parts[sec], f.name)) for f in fields(cls)}
            table[k] = value
            parts[sec] = _build(cls, table, f"{self.source}: {sec}")
        v = replace(self, **{k: v for k, v in parts.items() if k != "source"})
        check_vehicle(v)
        return v


def thruster_number(sec: str, n: int) -> int | None:
    """i of ``thruster[i]`` (1..n, the thruster's number), else None."""
    if not (sec.startswith("thruster[") and sec.endswith("]") and sec[9:-1].isdigit()):
        return None
    i = int(sec[9:-1])
    return i if 1 <= i <= n else None


_SECTIONS = {"vehicle": Identity, "body": RigidBody, "hydro": Hydro, "hull": Hull,
             "rate_sensor": RateSensor, "camera": Camera}


def _thruster(defaults: dict, table: Any, where: str) -> Thruster:
    """One ``[[thruster]]`` with ``[thrusters]``'s defaults filled in, checked."""
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: expected a table, got {type(table).__name__}")
    merged = {**{k: v for k, v in defaults.items() if v is not None}, **table}
    th = _build(Thruster, merged, where)
    if th.curve == "quadratic" and (th.forward_n is None or th.reverse_n is None):
        raise ConfigError(f"{where}: curve = \"quadratic\" needs forward_n and reverse_n (N at +-rpm_limit)")
    if th.curve == "table":
        r, f = th.table_rpm, th.table_thrust_n
        if r is None or f is None or len(r) != len(f) or len(r) < 3:
            raise ConfigError(f"{where}: curve = \"table\" needs table_rpm and table_thrust_n of one "
                              f"length, at least 3 points")
        if np.any(np.diff(r) <= 0) or np.any(np.diff(f) < 0) or np.interp(0.0, r, f) != 0.0:
            raise ConfigError(f"{where}: table_rpm must increase, table_thrust_n must not decrease, "
                              f"and the thrust at 0 rpm must be 0")
        if abs(r[0]) != th.rpm_limit or r[-1] != th.rpm_limit:
            raise ConfigError(f"{where}: table_rpm must run from -rpm_limit to +rpm_limit "
                              f"(-{th.rpm_limit:g} .. {th.rpm_limit:g}), got {r[0]:g} .. {r[-1]:g}")
    return th


def check_vehicle(v: Vehicle) -> None:
    """Cross-key checks: the camera's axes are orthogonal and the thrusters span all 6 DOF."""
    c = v.camera
    if abs(float(np.dot(c.look_body, c.right_body))) > 1e-6:
        raise ConfigError(f"{v.source}: camera.right_body must be normal to camera.look_body "
                          f"(dot product {np.dot(c.look_body, c.right_body):.3g})")
    rank = int(np.linalg.matrix_rank(v.B(), tol=1e-9))
    if rank < 6:
        raise ConfigError(f"{v.source}: the {v.n_thrusters} thrusters span only {rank} of the 6 body "
                          f"directions (B has rank {rank}); allowed: a layout whose B has rank 6")
    names = [t.name for t in v.thrusters]
    if len(set(names)) != len(names):
        raise ConfigError(f"{v.source}: thruster names must be unique, got {names}")


def load_vehicle(path: str | Path | None = None) -> Vehicle:
    """Read and validate a vehicle file (``vehicles/star.toml`` when ``path`` is None).

    Raises
    ------
    ConfigError
        One line naming the file, the key and what is allowed.
    """
    p = Path(path) if path is not None else DEFAULT_VEHICLE
    raw = read_toml(p)
    allowed = sorted([*_SECTIONS, "thrusters", "thruster"])
    for key in raw:
        if key not in allowed:
            raise ConfigError(f"{p}: unknown section [{key}]; allowed: {', '.join(allowed)}")
    for key in [*_SECTIONS, "thruster"]:
        if key not in raw:
            raise ConfigError(f"{p}: missing section [{key if key != 'thruster' else '[thruster]'}]")
    parts = {("identity" if k == "vehicle" else k): _build(cls, raw[k], f"{p}: {k}")
             for k, cls in _SECTIONS.items()}
    defaults = parse_table(_DEFAULT_KEYS, raw.get("thrusters", {}), f"{p}: thrusters")
    rows = raw["thruster"]
    if not isinstance(rows, list) or not 1 <= len(rows) <= 64:
        raise ConfigError(f"{p}: thruster: expected 1 to 64 [[thruster]] tables")
    ths = tuple(_thruster(defaults, t, f"{p}: thruster[{i + 1}]") for i, t in enumerate(rows))
    v = Vehicle(source=str(p), thrusters=ths, **parts)
    check_vehicle(v)
    return v
