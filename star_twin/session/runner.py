"""``star-twin run``: fly a scenario in the twin, lockstep, and write the run folder.

DIR/log.csv (written as it goes), DIR/metrics.json, DIR/response.png, DIR/thrust.png
and DIR/run.rrd. On any failure the thrusters are stopped and what was logged stays.
The loop is the session loop (:func:`star_twin.session.loop.fly`) on the lockstep
clock; ``validate``, ``compare`` and ``sweep`` fly their runs through :func:`run_sim`.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from star_twin.control.flight import FlightComputer
from star_twin.control.gains import Gains
from star_twin.control.loop import ControlLoop
from star_twin.control.mixer import Mixer
from star_twin.core.config import FlightConfig
from star_twin.core.frames import R_nb_from_angles, quat_wxyz_from_R
from star_twin.core.progress import Progress
from star_twin.session.loop import LockstepClock, fly
from star_twin.session.rundir import mark_finished, mark_started, prepare_run_dir, run_file
from star_twin.session.runbook import RunBook, world_for_recorder
from star_twin.session.scenario import Scenario, check_flown_vehicle, run_duration
from star_twin.vision.estimator import ESTIMATORS


def make_flight_computer(cfg: FlightConfig, gains: Gains, estimator: str = "linear",
                         subpixel: bool | None = None) -> FlightComputer:
    """The flight code as the vehicle runs it.

    A gain file whose ``[profile]`` names an estimator (and sub-pixel edges) flies
    those, whatever the scenario asks: the profile is the flight software.
    """
    if gains.estimator:
        estimator = gains.estimator
    if gains.subpixel is not None:
        subpixel = gains.subpixel
    est = ESTIMATORS[estimator](cfg, subpixel=subpixel)
    return FlightComputer(est, gains, Mixer(cfg, gains.weights, gains.source, gains.thrusters), cfg.period_s)


def make_camera(scenario: Scenario, twin, full_every: int):
    """The twin's camera the scenario asks for (``scenario.camera``): the MuJoCo render
    (SimCamera) or the analytic strip camera (AnalyticCamera); both behind the same port."""
    if scenario.camera == "analytic":
        from star_twin.session.scenario import check_camera
        from star_twin.twin.analytic_camera import AnalyticCamera

        check_camera(scenario, f"{scenario.path}: camera")
        return AnalyticCamera(twin, full_every=full_every)
    from star_twin.twin.devices import SimCamera

    return SimCamera(twin, full_every=full_every)


@dataclass
class RunResult:
    out_dir: Path
    metrics: dict
    plots: list = field(default_factory=list)


def pose_logger(twin, cfg: FlightConfig, book: RunBook):
    """``after_step`` for :func:`~star_twin.session.loop.fly`: true and estimated pose, thrust vectors, to run.rrd."""
    p_nom, R_nom = twin.nominal_world()

    def log_pose(k: int, t: float, r) -> None:
        p, R = twin.pose_world()
        est_p = est_q = None
        if np.all(np.isfinite(r.out.meas)):
            est_p = p_nom + R_nom @ r.out.meas[:3]
            est_q = quat_wxyz_from_R(R_nom @ R_nb_from_angles(*r.out.meas[3:]))
        book.rec.log_pose(t, p, quat_wxyz_from_R(R), est_p, est_q,
                          thrust_vectors_body=cfg.thruster_axes_body * twin.last_thrust[:, None])
    return log_pose


def _finish_partial(book: RunBook, scenario: Scenario, duration: float, err: BaseException) -> None:
    """An interrupted run: metrics.json of the rows logged so far, marked ``"stopped"``
    (run.json keeps ``finished: false``)."""
    from star_twin.core.errors import signal_name

    err.note = f"partial run in {book.out}/ (metrics.json of what was flown, finished false)"
    try:
        book.finish(scenario.name, scenario.reference, {"duration_s": duration, "partial": True,
                                                         "stopped": f"interrupted ({signal_name(err)})"})
    except Exception:  # noqa: BLE001 - too little logged for metrics: the log is what is kept
        book.abort()
        err.note = f"partial log in {book.out}/ (finished false)"


def run_sim(scenario: Scenario, cfg: FlightConfig, gains: Gains, out_dir: Path | None = None,
            duration_s: float | None = None, rrd: bool = True, progress: bool = True,
            image_every: int = 1, force: bool = False, plots: bool = True) -> RunResult:
    """Fly a scenario in the twin in lockstep (as fast as the machine allows).

    The run folder gets ``run.json`` with ``finished: false`` first, ``true`` once
    metrics.json and the plots are written (:mod:`star_twin.session.rundir`). ``force``
    replaces a run already in ``out_dir`` (else that is refused); ``plots=False``
    skips the PNGs (campaigns).
    """
    from star_twin.twin.devices import SimRateSensor, SimThrusters
    check_flown_vehicle(scenario, cfg)
    duration = run_duration(scenario, duration_s, cfg.period_s)
    out = prepare_run_dir(out_dir, scenario.name, force=force)
    mark_started(out, kind="sim", scenario=scenario.name, scenario_file=str(scenario.path),
                 duration_s=duration, config=cfg.source, gains=gains.source, camera=scenario.camera,
                 vehicle=cfg.vehicle.name, vehicle_file=cfg.vehicle.source)
    from star_twin.twin.plant import Twin

    twin = Twin.for_scenario(scenario, cfg)
    fc = make_flight_computer(cfg, gains, scenario.estimator, scenario.subpixel)
    # The camera renders a full image only when the recording keeps one (every
    # image_every-th frame); the flight code needs the scan strips alone.
    camera = make_camera(scenario, twin, image_every if rrd else 0)
    rates, thrusters = SimRateSensor(twin), SimThrusters(twin)
    loop = ControlLoop(fc, camera, rates, thrusters, scenario.reference,
                       pilot=scenario.pilot_wrench if scenario.pilot else None)
    book = RunBook(out, fc, rrd, 1, world=world_for_recorder(twin, cfg, fc))
    wall0 = time.perf_counter()
    try:
        fly(loop, book, LockstepClock(twin), int(round(duration / cfg.period_s)), cfg.period_s,
            truth=twin.true_body_state, after_step=pose_logger(twin, cfg, book) if book.rec else None,
            progress=Progress(scenario.name, duration, progress))
        wall = time.perf_counter() - wall0
    except BaseException as err:
        thrusters.stop()
        camera.close()
        if isinstance(err, KeyboardInterrupt):    # SIGINT / SIGTERM: metrics.json of what was flown
            _finish_partial(book, scenario, duration, err)
        else:
            book.abort()
        raise
    thrusters.stop()
    camera.close()
    extra = {"real_time_factor": float(duration / wall) if wall > 0 else None,
             "duration_s": duration, "warnings": twin.warnings()}
    metrics = book.finish(scenario.name, scenario.reference, extra, scenario.end_effector_body_m,
                          scenario.near_command())
    log = book.final_log
    if plots:           # matplotlib only when drawing: its import is 0.5-0.7 s of a worker's first run
        from star_twin.analysis.plots import plot_response, plot_thrust
    pngs = [plot_response(log, run_file(out, "response.png"), f"{scenario.name}: state and command"),
            plot_thrust(log, run_file(out, "thrust.png"), f"{scenario.name}: thrusters")] if plots else []
    mark_finished(out)
    return RunResult(out, metrics, pngs)
