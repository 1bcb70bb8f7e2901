"""Twin speed: real-time factors, physics only and closed-loop shaped (a render every 0.1 s).

Every case flies the same seeded noisy thrust commands for ``--seconds`` of simulated
time; the cases take turns, ``--rounds`` times, and the table gives the best round
(least disturbed by other processes) and the median round:

- physics only: 8 motors, drag, command latency, 20 physics steps per 0.1 s;
- closed loop, full image every step: a 640x480 render, its scan strips, one estimate
  (``LinearEstimator.from_strips``) and the physics, every 0.1 s;
- closed loop, as ``star-twin run`` records (default ``--image-every 5``): strips every
  step, drawn as the band around the scan lines, and a full image every 5th step;
- closed loop, strips only (``--no-rrd``, ``validate``, the thesis tests).

Targets (issue 3): >= 500x physics only and >= 10x closed-loop shaped.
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
from star_twin.twin.devices import SimCamera
from star_twin.twin.plant import Twin
from star_twin.vision.estimator import LinearEstimator

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _doc import DOC, REPO, machine, write_section  # noqa: E402

SECTION = "twin-bench"
CASES = [  # label, camera full_every (None: no camera), target
    ("physics only", None, 500.0),
    ("render + estimate + physics, full 640x480 image every step", 1, 10.0),
    ("same, as `star-twin run` records: strips every step, full image every 5th", 5, 10.0),
    ("same, strips only (`--no-rrd`, `validate`)", 0, 10.0),
]


def one_case(cfg, est, cmds, full_every) -> float:
    """Real-time factor of one case: simulated s / wall s."""
    tw = Twin(cfg)
    cam = None
    if full_every is not None:
        cam = SimCamera(tw, full_every=full_every)
        cam.set_scan_table(est.scans.flat_index)
        cam.grab()                                   # first draw compiles shaders: not timed
    t0 = time.perf_counter()
    for k in range(len(cmds)):
        if cam is not None:
            est.from_strips(cam.grab().strips)
        tw.motors.command(cmds[k])
        tw.advance()
    wall = time.perf_counter() - t0
    if cam is not None:
        cam.close()
    return len(cmds) * cfg.period_s / wall


def table(best, median, seconds, rounds, mach) -> str:
    lines = [
        "## Twin: real-time factor (benchmarks/bench_twin.py)",
        "",
        f"{seconds:g} s of simulated time per case, seeded noisy thrust, the cases taking turns "
        f"{rounds} times; llvmpipe EGL, 4x multisampling (llvmpipe's most).",
        "",
        "| case | best round | median round | target |",
        "|---|---:|---:|---:|",
    ]
    for (label, _, target), b, m in zip(CASES, best, median):
        mark = "met" if m >= target else "**not met**"
        lines.append(f"| {label} | {b:.1f}x | {m:.1f}x | >= {target:g}x ({mark} at the median) |")
    lines += ["", f"Against the full image every step, same rounds (median): {median[2] / median[1]:.1f}x "
              f"as `star-twin run` records, {median[3] / median[1]:.1f}x on strips only.",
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
        for i, (label, full_every, _) in enumerate(CASES):
            rtf[r, i] = one_case(cfg, est, cmds, full_every)
            print(f"round {r + 1}: {rtf[r, i]:8.1f}x  {label}", flush=True)
    t = table(rtf.max(axis=0), np.median(rtf, axis=0), a.seconds, rtf.shape[0], mach)
    print(t)
    if a.write:
        write_section(SECTION, t)
        print(f"\nwrote {DOC.relative_to(REPO)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
