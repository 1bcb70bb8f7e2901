"""Twin speed: real-time factors, physics only and closed-loop shaped (a render every 0.1 s).

Every case flies the same seeded noisy thrust commands for ``--seconds`` of simulated
time; the cases take turns, ``--rounds`` times, and the table gives the best round
(least disturbed by other processes) and the median round:

- physics only: 8 motors, drag, command latency, 20 physics steps per 0.1 s;
- closed loop, full image every step: a 640x480 render, its scan strips, one estimate
  (``LinearEstimator.from_strips``) and the physics, every 0.1 s;
- closed loop, as ``star-twin run`` records (default ``--image-every 5``): strips every
  step, drawn as the band around the scan lines, and a full image every 5th step;
- closed loop, strips only (``--no-rrd``, ``validate``, the thesis tests);
- closed loop, strips only, with the analytic strip camera (``camera = "analytic"``,
  ``--camera analytic``; star_twin.twin.analytic_camera);
- the camera and the estimate alone (no physics), with each camera: what the camera
  itself costs; and the analytic camera's strips without the estimate (the breakdown).

Targets (issue 3): >= 500x physics only and >= 10x closed-loop shaped; issue 29: >= 150x
closed loop with the analytic camera. Ratios are against the MuJoCo camera in the same
rounds.
``--write`` puts the table in docs/performance.md between ``<!-- twin-bench -->`` markers.

    .venv/bin/python benchmarks/bench_twin.py [--seconds 10] [--rounds 3] [--write]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from star_twin.core.config import load_config
from star_twin.twin.analytic_camera import AnalyticCamera
from star_twin.twin.devices import SimCamera
from star_twin.twin.plant import Twin
from star_twin.vision.estimator import LinearEstimator

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _doc import DOC, REPO, machine, write_section  # noqa: E402

SECTION = "twin-bench"
#: the breakdown row: the analytic camera's strips alone (the estimate left out)
NO_ESTIMATE = "of which the analytic camera's strips alone, no physics, no estimate"
CASES = [  # label, camera (None: none), full_every, physics, target
    ("physics only", None, 0, True, 500.0),
    ("render + estimate + physics, full 640x480 image every step", "mujoco", 1, True, 10.0),
    ("same, as `star-twin run` records: strips every step, full image every 5th", "mujoco", 5, True, 10.0),
    ("same, strips only (`--no-rrd`, `validate`)", "mujoco", 0, True, 10.0),
    ("same, strips only, analytic strip camera (`--camera analytic`)", "analytic", 0, True, 150.0),
    ("MuJoCo camera strips + estimate, no physics", "mujoco", 0, False, None),
    ("analytic camera strips + estimate, no physics", "analytic", 0, False, None),
    (NO_ESTIMATE, "analytic", 0, False, None),
]
CAMERAS = {"mujoco": SimCamera, "analytic": AnalyticCamera}


def one_case(cfg, est, cmds, camera, full_every, physics=True, estimate=True) -> float:
    """Real-time factor of one case: simulated s / wall s (``estimate``: the strips go
    through ``est.from_strips``, as the flight computer does)."""
    tw = Twin(cfg)
    cam = None
    if camera is not None:
        cam = CAMERAS[camera](tw, full_every=full_every)
        cam.set_scan_table(est.scans.flat_index)
        cam.grab()                                   # first draw compiles shaders: not timed
    wall = 0.0
    t0 = time.perf_counter()
    for k in range(len(cmds)):
        if not physics:                              # the pose still changes every frame (not timed)
            tw.set_body_state(cmds[k][:6] * 2e-5)
            t0 = time.perf_counter()
        if cam is not None:
            frame = cam.grab()
            if estimate:
                est.from_strips(frame.strips)
        if physics:
            tw.motors.command(cmds[k])
            tw.advance()
        else:
            wall += time.perf_counter() - t0
    if physics:
        wall = time.perf_counter() - t0
    if cam is not None:
        cam.close()
    return len(cmds) * cfg.period_s / wall


def table(best, median, seconds, rounds, mach, period_s) -> str:
    lines = [
        "## Twin: real-time factor (benchmarks/bench_twin.py)",
        "",
        f"{seconds:g} s of simulated time per case, seeded noisy thrust, the cases taking turns "
        f"{rounds} times; llvmpipe EGL, 4x multisampling (llvmpipe's most). The no-physics rows "
        "move the vehicle to a new pose every frame instead (set_body_state, outside the timing).",
        "",
        "| case | best round | median round | target |",
        "|---|---:|---:|---:|",
    ]
    for (label, *_, target), b, m in zip(CASES, best, median):
        mark = "" if target is None else f">= {target:g}x ({'met' if m >= target else '**not met**'} at the median)"
        lines.append(f"| {label} | {b:.1f}x | {m:.1f}x | {mark} |")
    lines += ["", f"Against the full image every step, same rounds (median): {median[2] / median[1]:.1f}x "
              f"as `star-twin run` records, {median[3] / median[1]:.1f}x on strips only.",
              f"Analytic strip camera against the MuJoCo camera (strips only), same rounds (median): "
              f"**{median[4] / median[3]:.2f}x** closed loop, **{median[6] / median[5]:.1f}x** for the camera "
              f"and estimate alone. Closed loop the physics bounds it: physics alone runs at "
              f"{median[0]:.0f}x, so no camera can take the loop past that.",
              f"Per frame, no physics (median): analytic camera and estimate {1e6 * period_s / median[6]:.0f} us, "
              f"of which the camera's strips {1e6 * period_s / median[7]:.0f} us.",
              "", f"Machine: {mach}."]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per case and round")
    ap.add_argument("--rounds", type=int, default=3, help="rounds of every case")
    ap.add_argument("--write", action="store_true", help="update docs/performance.md")
    a = ap.parse_args(argv)
    mach = machine()
    cfg = load_config()
    est = LinearEstimator(cfg)
    n = max(1, int(round(a.seconds / cfg.period_s)))
    cmds = np.random.default_rng(0).normal(0, 300, (n, 8))
    rtf = np.empty((max(1, a.rounds), len(CASES)))
    for r in range(rtf.shape[0]):
        for i, (label, camera, full_every, physics, _) in enumerate(CASES):
            rtf[r, i] = one_case(cfg, est, cmds, camera, full_every, physics, label != NO_ESTIMATE)
            print(f"round {r + 1}: {rtf[r, i]:8.1f}x  {label}", flush=True)
    t = table(rtf.max(axis=0), np.median(rtf, axis=0), a.seconds, rtf.shape[0], mach, cfg.period_s)
    print(t)
    if a.write:
        write_section(SECTION, t)
        print(f"\nwrote {DOC.relative_to(REPO)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
