"""Load the MJCF scene and make it agree with the flight configuration.

The vehicle's model file is generated from its vehicle file (star_twin.twin.mjcf;
``tests/twin/test_mjcf.py`` checks the committed ``models/star.xml``), the target's
holds the default numbers (``tests/twin/test_model.py`` checks them against
``config/flight.toml``); :func:`load_model` then writes camera intrinsics, camera
mount, thruster layout and target geometry from the configuration actually in use,
and the plant parameters, into the compiled model. Elements are reached by name
through MuJoCo's named views (``model.geom(name)``, ``data.joint(name)``).
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from star_twin.twin import gl  # noqa: F401  (sets MUJOCO_GL before mujoco loads)
import mujoco

from star_twin.core.config import DEFAULT_VEHICLE, REPO_ROOT, FlightConfig
from star_twin.core.errors import ConfigError, UserError
from star_twin.core.frames import is_thesis_mount, mount_position, quat_wxyz_from_R
from star_twin.core.vehicle import Vehicle, load_vehicle
from star_twin.twin.lights import apply_lights
from star_twin.twin.mjcf import camera_xyaxes, nominal_body_pose, principal_pixel, vehicle_mjcf
from star_twin.twin.params import PlantParams

MODELS = REPO_ROOT / "models"
SCENE = MODELS / "scene.xml"

DRAG_ACTUATORS = tuple(f"drag_{i}" for i in range(1, 7))
TARGET_GEOMS = ("square_left", "square_centre", "square_right", "centre_support")


@dataclass(frozen=True)
class Names:
    """The names of the scene elements the twin uses (MuJoCo's named views take them)."""

    body: str
    joint: str
    thruster_sites: tuple
    thrust_actuators: tuple
    camera: str = "nav_camera"
    gyro: str = "gyro"
    target: str = "target"
    drag_actuators: tuple = DRAG_ACTUATORS

    @classmethod
    def of(cls, v: Vehicle) -> "Names":
        n = v.n_thrusters
        return cls(v.identity.model, f"{v.identity.model}_free",
                   tuple(f"thruster_{i}" for i in range(1, n + 1)),
                   tuple(f"thrust_{i}" for i in range(1, n + 1)))

    def required(self) -> dict:
        """kind -> names every scene must have."""
        return {"body": (self.body, self.target), "joint": (self.joint,), "camera": (self.camera,),
                "site": self.thruster_sites + ("com", "imu"),
                "actuator": self.thrust_actuators + self.drag_actuators,
                "sensor": (self.gyro,), "geom": TARGET_GEOMS}


#: What STAR's scene must name (a vehicle's own: ``Names.of(vehicle).required()``).
REQUIRED = Names.of(load_vehicle()).required()
_OBJ = {"body": mujoco.mjtObj.mjOBJ_BODY, "joint": mujoco.mjtObj.mjOBJ_JOINT,
        "camera": mujoco.mjtObj.mjOBJ_CAMERA, "site": mujoco.mjtObj.mjOBJ_SITE,
        "actuator": mujoco.mjtObj.mjOBJ_ACTUATOR, "sensor": mujoco.mjtObj.mjOBJ_SENSOR,
        "geom": mujoco.mjtObj.mjOBJ_GEOM}


__all__ = ["MODELS", "SCENE", "REQUIRED", "Names", "LoadedModel", "ModelError", "apply_config", "apply_params",
           "check_names", "compile_file", "compile_vehicle_scene", "load_model", "nominal_body_pose",
           "principal_pixel_mujoco", "quat_z_to"]


class ModelError(UserError):
    """The MJCF file is malformed or lacks a named element."""


def _one_line(err: Exception) -> str:
    """MuJoCo's multi-line message as one line ("line 0" context dropped)."""
    parts = [x.strip() for x in str(err).strip().splitlines() if x.strip()]
    parts = [x for x in parts if not x.endswith(", line 0")] or ["unknown error"]
    return "; ".join(parts)


def _includes(path: Path) -> list[Path]:
    """The files a well-formed MJCF file includes (``<include file=...>``), relative to it."""
    root = ET.parse(path).getroot()
    return [path.parent / el.get("file") for el in root.iter("include") if el.get("file")]


def _culprit(path: Path, err: Exception, depth: int = 0) -> str:
    """One line naming the file of a scene that MuJoCo cannot load, and why.

    MuJoCo reports a broken included file as an error of the including scene,
    with the detail cut to its first line; so each file is checked on its own:
    well-formed XML first (line and column), then compiled alone (MJCF files
    here stand alone).
    """
    try:
        incs = _includes(path)
    except ET.ParseError as e:
        line, col = e.position
        return f"{path}: not well-formed XML (line {line}, column {col + 1}: {str(e).split(':')[0]})"
    except OSError as e:
        return f"{path}: cannot read ({e.strerror})"
    for inc in incs:
        if not inc.is_file():
            return f"{inc}: file not found (included by {path})"
        if depth < 4:
            try:
                mujoco.MjModel.from_xml_path(str(inc))
            except ValueError as e2:
                return _culprit(inc, e2, depth + 1)
    return f"{path}: MuJoCo cannot load it: {_one_line(err)}"


def compile_file(path: str | Path) -> mujoco.MjModel:
    """Compile an MJCF file; any failure is a one-line ModelError naming the broken file.

    For a scene whose included file is broken, the included file is named
    (:func:`_culprit`), with the full reason on one line.
    """
    p = Path(path)
    if not p.exists():
        raise ModelError(f"{p}: file not found")
    try:
        return mujoco.MjModel.from_xml_path(str(p))
    except ValueError as e:
        raise ModelError(_culprit(p, e)) from None


def check_names(model: mujoco.MjModel, path: str | Path, required=REQUIRED) -> None:
    """Raise ModelError naming the file and the first missing named element."""
    for kind, names in required.items():
        for name in names:
            if mujoco.mj_name2id(model, _OBJ[kind], name) < 0:
                raise ModelError(f"{path}: missing {kind} named '{name}'")


def quat_z_to(axis: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) rotating +z onto ``axis``."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    z = np.array([0.0, 0.0, 1.0])
    c = float(z @ a)
    if c < -1 + 1e-12:
        return np.array([0.0, 1.0, 0.0, 0.0])
    v = np.cross(z, a)
    q = np.array([1.0 + c, *v])
    return q / np.linalg.norm(q)


def principal_pixel_mujoco(cfg: FlightConfig) -> tuple[float, float]:
    """MuJoCo ``principalpixel`` for the configuration's principal point and resolution
    (:func:`mjcf.principal_pixel`: (image centre - principal point), OpenCV pixels, measured
    in tests/twin/test_camera_conventions.py)."""
    return principal_pixel(cfg)


@dataclass
class LoadedModel:
    """A compiled scene that agrees with a configuration.

    Attributes
    ----------
    model : mujoco.MjModel
    path : Path
        The scene file, or ``<generated from VEHICLE>`` for a vehicle's in-memory scene.
    names : Names
        The named elements the twin uses (``model.body(names.body)`` and so on).
    R_nom_w : np.ndarray
        Nominal body orientation in the world, shape (3, 3).
    p_nom_w : np.ndarray
        Nominal body origin (CoM) in the world, shape (3,), m.
    occluder : bool
        Whether the scene has the mocap ``occluder`` body.
    """

    model: mujoco.MjModel
    path: Path
    names: Names
    R_nom_w: np.ndarray
    p_nom_w: np.ndarray
    occluder: bool = False


def _set_box(model: mujoco.MjModel, name: str, half: tuple, pos: tuple) -> None:
    """Resize and move the box geom ``name`` (half sizes and position, m), with its bound."""
    g = model.geom(name)
    g.size[:] = half
    g.pos[:] = pos
    g.rbound[:] = np.linalg.norm(g.size)


def apply_config(model: mujoco.MjModel, cfg: FlightConfig, names: Names) -> None:
    """Write the configuration's shared numbers into a compiled model (in place)."""
    cols, rows = cfg.resolution_px
    Sx, Sy = cfg.pixel_scale_m
    cam = model.camera(names.camera)
    # the camera view has no resolution, sensor size or intrinsics (mujoco 4.1): by its id
    model.cam_resolution[cam.id] = (cols, rows)
    model.cam_sensorsize[cam.id] = (cols * Sx, rows * Sy)
    ppx, ppy = principal_pixel_mujoco(cfg)
    model.cam_intrinsic[cam.id] = (cfg.f_prime_m, cfg.f_prime_m, ppx * Sx, ppy * Sy)
    cam.pos[:] = mount_position(cfg.camera_body_m)
    if not is_thesis_mount(cfg.C_cb):     # a rotated mount (a changed vehicle over STAR's scene file)
        xy = camera_xyaxes(cfg.vehicle.camera)
        cam.quat[:] = quat_wxyz_from_R(np.column_stack([xy[:3], xy[3:], np.cross(xy[:3], xy[3:])]))
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, cols)
    model.vis.global_.offheight = max(model.vis.global_.offheight, rows)
    for i, sname in enumerate(names.thruster_sites):
        site = model.site(sname)
        site.pos[:] = cfg.thruster_positions_body_m[i]
        site.quat[:] = quat_z_to(cfg.thruster_axes_body[i])
    # Target: squares' front faces at x = 0 (outer) and x = -raise (centre).
    h = cfg.square_width_m / 2
    for gname, y in (("square_left", cfg.square_pitch_m), ("square_right", -cfg.square_pitch_m)):
        _set_box(model, gname, (float(model.geom(gname).size[0]), h, h), (float(model.geom(gname).size[0]), y, 0.0))
    t = float(model.geom("square_centre").size[0])
    _set_box(model, "square_centre", (t, h, h), (-cfg.centre_raise_m + t, 0.0, 0.0))
    sup = model.geom("centre_support")
    half = max(cfg.centre_raise_m / 2 - t, 1e-4)
    _set_box(model, "centre_support", (half, float(sup.size[1]), float(sup.size[2])),
             (-cfg.centre_raise_m / 2, 0.0, 0.0))


def apply_params(model: mujoco.MjModel, params: PlantParams, names: Names, dt: float) -> None:
    """Write mass, inertia, linear drag, time step and integrator (in place).

    MuJoCo's rigid body is M_RB plus the isotropic ``added_mass_kg`` and the diagonal
    ``added_inertia_kgm2`` (exact inside MuJoCo: their C_A is its own rigid-body
    Coriolis); the general M_A, D_Q and the current are the twin's own solve
    (star_twin.twin.plant.Twin.hydro_qfrc).
    """
    b = model.body(names.body)
    b.mass[:] = params.mass_kg + params.added_mass_kg
    b.inertia[:] = np.add(params.inertia_kgm2, params.added_inertia_kgm2)
    # MuJoCo weighs body_mass = true + added mass. Buoyancy cancels the true mass's weight;
    # the added mass (entrained water) has neither weight nor buoyancy. So all of the
    # modelled weight is cancelled (balance errors come as explicit wrenches).
    model.body_gravcomp[b.id] = 1.0                  # (no gravcomp on the body view, mujoco 4.1)
    D = params.drag()
    if np.count_nonzero(D - np.diag(np.diag(D))) == 0:
        lam, vec = np.diag(D).copy(), np.eye(6)       # keep drag_i on body axis i
    else:
        lam, vec = np.linalg.eigh(D)
    for i, aname in enumerate(names.drag_actuators):
        a = model.actuator(aname)
        a.gear[:] = vec[:, i]
        a.biasprm[:3] = (0.0, 0.0, -max(lam[i], 0.0))
    model.opt.timestep = dt
    if params.has_hydro():
        # The twin's per-step solve (star_twin.twin.hydro.added_mass_qfrc, as FossenSolve) treats D_L
        # implicitly itself and needs the step M qacc = f + F: MuJoCo 4's implicitfast
        # also takes the gyroscopic term implicitly, Euler does not. A plant without
        # these terms keeps the file's implicitfast (the pre-#23 plant, bit for bit).
        model.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER


def compile_vehicle_scene(v: Vehicle, target_model: str = "target.xml") -> tuple[mujoco.MjModel, Path]:
    """The pool scene (``models/<target_model>``, occluder) with vehicle ``v``'s generated
    MJCF, compiled in memory."""
    name = f"{v.identity.model}.xml"
    xml = (f'<mujoco model="{v.identity.model}_pool"><include file="{target_model}"/>'
           f'<include file="{name}"/><include file="occluder.xml"/></mujoco>')
    if not (MODELS / target_model).is_file():
        raise ModelError(f"{MODELS / target_model}: no such target model (target.model)")
    assets = {n: (MODELS / n).read_bytes() for n in (target_model, "occluder.xml")}
    assets[name] = vehicle_mjcf(v).encode("utf-8")
    where = Path(f"<scene generated from {v.source}>")
    try:
        return mujoco.MjModel.from_xml_string(xml, assets), where
    except ValueError as e:
        raise ModelError(f"{where}: MuJoCo cannot load it: {_one_line(e)}") from None


def load_model(cfg: FlightConfig, params: PlantParams | None = None,
               path: str | Path | None = None) -> LoadedModel:
    """Compile the scene, check its names, apply configuration and parameters.

    ``path`` None: ``models/scene.xml`` for the default vehicle (STAR) and target, else
    the pool scene of the configuration's target model with the vehicle's MJCF generated
    from its file (:func:`compile_vehicle_scene`).

    Raises
    ------
    ModelError
        Malformed file or missing named element (file and element named).
    ConfigError
        When the control period is not an integer multiple of the physics step.
    """
    v = cfg.vehicle
    params = params or PlantParams.of(v)
    if path is None and (Path(v.source).resolve() != DEFAULT_VEHICLE.resolve()
                         or cfg.target_model != "target.xml"):
        model, p = compile_vehicle_scene(v, cfg.target_model)
    else:
        p = Path(SCENE if path is None else path)
        model = compile_file(p)
    names = Names.of(v)
    check_names(model, p, names.required())
    n = cfg.period_s / params.physics_dt
    if abs(n - round(n)) > 1e-9 or round(n) < 1:
        raise ConfigError(f"{cfg.source}: control.period_s = {cfg.period_s:g} is not an integer "
                          f"multiple of the twin's physics_dt = {params.physics_dt:g} s; allowed: "
                          f"a physics_dt (scenario [twin] or override file) that divides the period")
    occ = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "occluder")   # optional: scenes without one fly too
    apply_config(model, cfg, names)
    apply_params(model, params, names, params.physics_dt)
    apply_lights(model, cfg, params, model.camera(names.camera).id)
    data = mujoco.MjData(model)
    mujoco.mj_setConst(model, data)
    R_nom_w, p_nom_w = nominal_body_pose(cfg, model.body(names.target).pos)
    return LoadedModel(model, p, names, R_nom_w, p_nom_w,
                       occluder=occ >= 0 and int(model.body(occ).mocapid[0]) >= 0)
