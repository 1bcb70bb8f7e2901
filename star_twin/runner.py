"""``star-twin run``: fly a scenario in the twin, lockstep, and write the run folder.

DIR/log.csv (written as it goes), DIR/metrics.json, DIR/response.png, DIR/thrust.png
and DIR/run.rrd. On any failure the thrusters are stopped and what was logged stays.
"""
from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from star_twin.config import FlightConfig
from star_twin.control.events import EventKind
from star_twin.control.flight import FlightComputer
from star_twin.control.gains import Gains
from star_twin.control.loop import ControlLoop, LoopRecord
from star_twin.control.mixer import Mixer
from star_twin.frames import R_nb_from_angles, quat_wxyz_from_R
from star_twin.metrics import run_metrics
from star_twin.rundir import default_run_dir, mark_finished, mark_started, prepare_run_dir
from star_twin.runlog import DOFS, CsvLog, read_log
from star_twin.scenario import Scenario, run_duration
from star_twin.vision.estimator import ESTIMATORS


class Progress:
    """A progress line on stderr (rewritten in place on a terminal, every 10 % otherwise)."""

    def __init__(self, label: str, total_s: float, enabled: bool = True, stream=None):
        self.label, self.total, self.enabled = label, total_s, enabled
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.t0 = time.monotonic()
        self.next_pct = 10

    def update(self, t: float) -> None:
        if not self.enabled:
            return
        pct = 100.0 * t / self.total if self.total else 100.0
        wall = time.monotonic() - self.t0
        line = f"{self.label}: {pct:5.1f}%  sim {t:6.1f}/{self.total:.1f} s  wall {wall:5.1f} s"
        if self.tty:
            self.stream.write("\r" + line)
            self.stream.flush()
        elif pct + 1e-9 >= self.next_pct:
            self.stream.write(line + "\n")
            self.stream.flush()
            self.next_pct += 10

    def done(self) -> None:
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()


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
    return FlightComputer(est, gains, Mixer(cfg, gains.weights, gains.source), cfg.period_s)


def scan_overlay(est, edges) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Image points (N, 2), found flags (N,) and scan segments (N, 2, 2) for display.

    The tracking estimator's scans move: its measured points, and no fixed segments.
    """
    if getattr(est, "needs_image", False):
        return np.nan_to_num(edges.points_px), edges.found.copy(), None
    sc = est.scans
    pos = np.where(edges.found, edges.position_px, sc.nominal_px)
    pts = np.where(sc.is_u[:, None], np.stack([pos, sc.line_px], 1), np.stack([sc.line_px, pos], 1))
    end = sc.start_px + sc.step * (sc.length - 1)
    a = np.where(sc.is_u[:, None], np.stack([sc.start_px, sc.line_px], 1), np.stack([sc.line_px, sc.start_px], 1))
    b = np.where(sc.is_u[:, None], np.stack([end, sc.line_px], 1), np.stack([sc.line_px, end], 1))
    return pts.astype(float), edges.found.copy(), np.stack([a, b], 1).astype(float)


@dataclass
class RunResult:
    out_dir: Path
    metrics: dict
    plots: list = field(default_factory=list)


def default_out_dir(name: str) -> Path:
    """``runs/<safe name>-<timestamp>`` (:func:`star_twin.rundir.default_run_dir`)."""
    return default_run_dir(name)


def prepare_out_dir(out_dir, name: str, force: bool = False) -> Path:
    """The run folder, created and holding no other run (:func:`star_twin.rundir.prepare_run_dir`)."""
    return prepare_run_dir(out_dir, name, force=force)


class RunBook:
    """Logging side of a run: CSV row, recorder, counters for the metrics."""

    def __init__(self, out_dir: Path, fc: FlightComputer, rrd: bool, image_every: int = 1,
                 world=None):
        self.out = out_dir
        self.log = CsvLog(out_dir / "log.csv")
        self.fc = fc
        self.t_engage = None
        self.lock_lost = 0
        self.engaged = 0
        self.saturated = 0
        self.events: list[tuple[float, str]] = []
        self.rec = None
        self.final_log: dict | None = None
        self._scans_logged = False
        if rrd:
            from star_twin.record import RunRecorder
            self.rec = RunRecorder(out_dir / "run.rrd", image_every=image_every, **(world or {}))

    def add(self, r: LoopRecord, true_state) -> None:
        o = r.out
        self.log.write(r.t, r.ref, o.meas, true_state, o.rates, o.thrust, r.thrusters.rpm, o.locked)
        if o.mode == "engaged":
            self.engaged += 1
            if self.t_engage is None:
                self.t_engage = r.t
            if o.saturated.any() or np.any(np.abs(o.rpm) >= self.fc.mixer.rpm_limit - 1e-6):
                self.saturated += 1
        for ev in o.events:
            if ev.kind is EventKind.TARGET_LOST:
                self.lock_lost += 1
            self.events.append((r.t, ev))
            if self.rec:
                self.rec.log_event(r.t, ev, "warn" if ev.kind.lost else "info")
        for f in r.thrusters.faults:
            self.events.append((r.t, f))
            if self.rec:
                self.rec.log_event(r.t, f, "error")
        if self.rec:
            self.rec.log_state(r.t, r.ref, o.meas, true_state, o.thrust, r.thrusters.rpm, o.locked)
            pts, found, seg = scan_overlay(self.fc.est, o.edges)
            # the edges every frame, the image when the camera gave one; the scan lines
            # are fixed: log them once
            self.rec.log_camera(r.t, r.frame.image, pts, found,
                                scan_segments_px=None if self._scans_logged else seg)
            self._scans_logged = True

    def finish(self, name: str, reference, extra: dict, end_effector_body_m=None) -> dict:
        """Close the files, compute metrics.json from the log as written; ``self.final_log``."""
        self.log.close()
        if self.rec:
            self.rec.close()
        log = self.final_log = read_log(self.out / "log.csv")
        m = {"scenario": name}
        m.update(run_metrics(log, reference, self.t_engage, self.lock_lost, self.saturated, self.engaged))
        m.update(extra)
        if end_effector_body_m is not None:
            m["end_effector_std_m"] = end_effector_std(log, end_effector_body_m, (self.t_engage or 0.0) + 5.0)
        m["events"] = [{"t": t, "text": e} for t, e in self.events][:200]
        (self.out / "metrics.json").write_text(json.dumps(m, indent=2))
        return m

    def abort(self) -> None:
        self.log.close()
        if self.rec:
            self.rec.close()


def end_effector_std(log: dict, point_body: np.ndarray, t_from: float) -> float | None:
    """Precision of a body-fixed point, m: 3-D std of (true - commanded) position over t >= t_from."""
    sel = log["t"] >= t_from
    errs = []
    for k in np.flatnonzero(sel):
        s = np.array([log[f"true_{d}"][k] for d in DOFS])
        r = np.array([log[f"ref_{d}"][k] for d in DOFS])
        if np.all(np.isfinite(s)):
            errs.append(s[:3] + R_nb_from_angles(*s[3:]) @ point_body
                        - (r[:3] + R_nb_from_angles(*r[3:]) @ point_body))
    if len(errs) < 2:
        return None
    return float(np.sqrt(np.sum(np.var(np.array(errs), axis=0))))


def twin_for(scenario: Scenario, cfg: FlightConfig):
    """The twin a scenario flies: its plant, seed, start offset, disturbances, occluder.

    The one place a scenario becomes a twin (the sim runs and the HIL bench both use it).
    """
    from star_twin.twin.plant import Disturbance, Twin

    twin = Twin(cfg, scenario.params, seed=scenario.seed)
    twin.reset(scenario.initial_body_offset)
    twin.set_occluder_path(scenario.occluder)
    twin.disturbances = [Disturbance(np.array(d["force_fixed_n"]), np.array(d["point_body_m"]),
                                     d["t_start"], d["t_end"], d.get("ramp_s", 0.0))
                         for d in scenario.disturbances]
    return twin


def run_sim(scenario: Scenario, cfg: FlightConfig, gains: Gains, out_dir: Path | None = None,
            duration_s: float | None = None, rrd: bool = True, progress: bool = True,
            image_every: int = 1, force: bool = False, plots: bool = True) -> RunResult:
    """Fly a scenario in the twin in lockstep (as fast as the machine allows).

    The run folder gets ``run.json`` with ``finished: false`` first, ``true`` once
    metrics.json and the plots are written (:mod:`star_twin.rundir`). ``force``
    replaces a run already in ``out_dir`` (else that is refused); ``plots=False``
    skips the PNGs (campaigns).
    """
    from star_twin.plots import plot_response, plot_thrust
    from star_twin.twin.devices import SimCamera, SimRateSensor, SimThrusters
    duration = run_duration(scenario, duration_s, cfg.period_s)
    out = prepare_out_dir(out_dir, scenario.name, force)
    mark_started(out, kind="sim", scenario=scenario.name, scenario_file=str(scenario.path),
                 duration_s=duration, config=cfg.source, gains=gains.source)
    twin = twin_for(scenario, cfg)
    fc = make_flight_computer(cfg, gains, scenario.estimator, scenario.subpixel)
    # The camera renders a full image only when the recording keeps one (every
    # image_every-th frame); the flight code needs the scan strips alone.
    camera = SimCamera(twin, full_every=image_every if rrd else 0)
    rates, thrusters = SimRateSensor(twin), SimThrusters(twin)
    loop = ControlLoop(fc, camera, rates, thrusters, scenario.reference,
                       pilot=scenario.pilot_wrench if scenario.pilot else None)
    book = RunBook(out, fc, rrd, 1, world=_world_for_recorder(twin, cfg, fc))
    bar = Progress(scenario.name, duration, progress)
    n = int(round(duration / cfg.period_s))
    wall0 = time.perf_counter()
    try:
        for k in range(n):
            t = k * cfg.period_s                 # exact control times (twin.time accumulates round-off)
            r = loop.step(t)
            truth = twin.true_body_state()
            book.add(r, truth)
            if book.rec:
                p, R = twin.pose_world()
                est_p = est_R = None
                if np.all(np.isfinite(r.out.meas)):
                    est_p = twin.lm.p_nom_w + twin.lm.R_nom_w @ r.out.meas[:3]
                    est_R = twin.lm.R_nom_w @ R_nb_from_angles(*r.out.meas[3:])
                book.rec.log_pose(t, p, quat_wxyz_from_R(R), est_p, None if est_R is None else quat_wxyz_from_R(est_R),
                                  thrust_vectors_body=cfg.thruster_axes_body * twin.last_thrust[:, None])
            twin.advance()
            if k % 10 == 0:
                bar.update(twin.time)
        wall = time.perf_counter() - wall0
        bar.update(twin.time)
        bar.done()
    except BaseException:
        thrusters.stop()
        book.abort()
        camera.close()
        raise
    thrusters.stop()
    camera.close()
    extra = {"real_time_factor": float(duration / wall) if wall > 0 else None,
             "duration_s": duration, "warnings": twin.warnings()}
    metrics = book.finish(scenario.name, scenario.reference, extra, scenario.end_effector_body_m)
    log = book.final_log
    pngs = [plot_response(log, out / "response.png", f"{scenario.name}: state and command"),
            plot_thrust(log, out / "thrust.png", f"{scenario.name}: thrusters")] if plots else []
    mark_finished(out)
    return RunResult(out, metrics, pngs)


def recorder_geometry(cfg: FlightConfig, fc: FlightComputer) -> dict:
    """Static geometry the recorder shows for any run: camera intrinsics and mount, thrusters."""
    from star_twin.frames import C_CB, mount_position

    return {"K": fc.est.cam.K, "resolution": cfg.resolution_px,
            "camera_pose_body": (mount_position(cfg.camera_body_m), quat_wxyz_from_R(C_CB.T)),
            "thruster_positions_body": cfg.thruster_positions_body_m}


def _world_for_recorder(twin, cfg: FlightConfig, fc: FlightComputer) -> dict:
    """:func:`recorder_geometry` plus the target's corners in the twin's world."""
    from star_twin.frames import C_CB, mount_position
    from star_twin.vision.target import square_corners_nominal

    # nominal camera frame -> world: axes of the nominal camera in the world
    R_wc = twin.lm.R_nom_w @ C_CB.T
    cop = twin.lm.p_nom_w + twin.lm.R_nom_w @ mount_position(cfg.camera_body_m)
    corners = {k: cop + v @ R_wc.T for k, v in square_corners_nominal(cfg).items()}
    return {"target_corners_world": corners, **recorder_geometry(cfg, fc)}
