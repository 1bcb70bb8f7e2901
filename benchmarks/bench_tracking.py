"""Tracking benchmark: the chapter-5 tracking estimator and acquisition against OpenCV.

Over the large-offset workspace (body state within +-6 cm, +-0.06 rad; the fixed scans
reach only about +-2 cm), on analytic 640x480 renders with video noise 2
(star_twin.twin.synth.render_target), in the same process and the same run:

- tracking: ``TrackingEstimator.refine`` from the previous frame's estimate, along a
  smooth path through the workspace (what the flight loop does at 10 Hz);
- acquisition alone: ``acquire`` (threshold, contours, corner Gauss-Newton);
- OpenCV: threshold + findContours + cornerSubPix + solvePnP (benchmarks/bench_vision.py).

Accuracy: each pipeline on ``--poses`` random poses of the workspace, one image each (the
tracker acquires, then refines). Prints the medians, the ratios and a table; ``--write``
puts it in docs/performance.md (section ``tracking-bench``).

    .venv/bin/python benchmarks/bench_tracking.py [--frames 400] [--poses 40] [--write]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _doc import machine, write_section  # noqa: E402
from bench_vision import OpenCVPipeline  # noqa: E402

from star_twin.core.config import load_config  # noqa: E402
from star_twin.core.frames import camera_state_from_body_state, mount_position  # noqa: E402
from star_twin.twin.synth import render_target  # noqa: E402
from star_twin.vision.acquire import acquire  # noqa: E402
from star_twin.vision.tracking import TrackingEstimator  # noqa: E402

SECTION = "tracking-bench"
SPAN = 0.06


def _median_us(fn, args_list, frames: int) -> float:
    t = []
    for i in range(frames):
        a = args_list[i % len(args_list)]
        t0 = time.perf_counter()
        fn(*a)
        t.append(time.perf_counter() - t0)
    return float(np.median(t) * 1e6)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--poses", type=int, default=40)
    ap.add_argument("--write", action="store_true")
    a = ap.parse_args(argv)
    cfg = load_config()
    mount = mount_position(cfg.camera_body_m)
    rng = np.random.default_rng(0)
    to_cam = lambda xb: camera_state_from_body_state(xb, mount)  # noqa: E731
    img = lambda xb: render_target(cfg, to_cam(xb), noise_std=2.0, rng=rng)  # noqa: E731

    # accuracy over the workspace, one image per pose
    poses = [np.r_[rng.uniform(-SPAN, SPAN, 3), rng.uniform(-SPAN, SPAN, 3)] for _ in range(a.poses)]
    images = [img(x) for x in poses]
    ocv = OpenCVPipeline(cfg, guess=True)
    err = {"tracking": [], "opencv": []}
    lost = {"tracking": 0, "opencv": 0}
    for x_b, im in zip(poses, images):
        e = TrackingEstimator(cfg).from_image(im)
        if e.locked:
            err["tracking"].append(np.abs(e.state_body - x_b))
        else:
            lost["tracking"] += 1
        xc = ocv.estimate(im)
        if xc is None:
            lost["opencv"] += 1
        else:
            err["opencv"].append(np.abs(xc - to_cam(x_b)))           # OpenCV gives the camera state
    worst = {k: ((float(np.max([v[:3] for v in e_])) * 1e3, float(np.max([v[3:] for v in e_])) * 1e3)
                 if e_ else (float("nan"), float("nan"))) for k, e_ in err.items()}

    # speed: tracking along a path (each frame from the previous estimate)
    s = np.linspace(0, 2 * np.pi, 60)
    path = [np.array([SPAN * np.sin(t), SPAN * np.sin(2 * t), 0.7 * SPAN * np.cos(t), 0.5 * SPAN * np.sin(t),
                      0.5 * SPAN * np.cos(2 * t), SPAN * np.sin(t)]) for t in s]
    path_imgs = [img(x) for x in path]
    tr = TrackingEstimator(cfg)
    priors = []
    for im in path_imgs:
        e = tr.from_image(im)
        priors.append(e.state_camera)
    track_args = [(path_imgs[i], priors[i - 1]) for i in range(1, len(path_imgs))]
    t_track = _median_us(tr.refine, track_args, a.frames)
    t_acq = _median_us(lambda im: acquire(cfg, im, tr.cam), [(im,) for im in images], a.frames)
    t_ocv = _median_us(ocv.estimate, [(im,) for im in images], a.frames)
    lines = ["## Tracking estimator and acquisition against OpenCV (benchmarks/bench_tracking.py)", "",
             f"Machine: {machine()}.", "",
             f"Workspace: body state within +-{SPAN * 100:.0f} cm, +-{SPAN:.2f} rad; analytic renders with "
             f"video noise 2; accuracy over {a.poses} random poses, one image each; speed: median of "
             f"{a.frames} frames (tracking along a smooth path through the workspace, from the previous "
             "frame's estimate).", "",
             "| pipeline | median / frame | max error (mm, mrad) | lost |", "|---|---:|---:|---:|",
             f"| tracking (`TrackingEstimator.refine`, 84 moving scans, Gauss-Newton) | {t_track:.0f} us | "
             f"{worst['tracking'][0]:.2f}, {worst['tracking'][1]:.2f} | {lost['tracking']}/{a.poses} |",
             f"| acquisition alone (`acquire`: threshold, contours, corner Gauss-Newton) | {t_acq:.0f} us | "
             "(coarse; refined by tracking) | |",
             f"| OpenCV threshold + findContours + cornerSubPix + solvePnP | {t_ocv:.0f} us | "
             f"{worst['opencv'][0]:.2f}, {worst['opencv'][1]:.2f} (camera state) | {lost['opencv']}/{a.poses} |", "",
             f"- Ratio OpenCV / tracking: **{t_ocv / t_track:.2f}x** (goal >= 5x at equal or better accuracy: "
             f"{'met' if t_ocv / t_track >= 5 else 'NOT met'}).",
             f"- Acquisition: {t_acq / 1e3:.2f} ms per frame (goal < 1 ms: {'met' if t_acq < 1000 else 'NOT met'})."]
    text = "\n".join(lines)
    print(text)
    if a.write:
        write_section(SECTION, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
