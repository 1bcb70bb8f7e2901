"""Vision benchmark: STAR's fixed-scan linear estimator against an OpenCV PnP pipeline.

Both run in the same process on the same pre-rendered 640x480 analytic images
(star_twin.twin.synth.render_target, area-sampled, in memory), cycling over several poses:

- star-twin, thesis default: ``LinearEstimator.from_image`` -- the binary threshold
  search of sec. 3.4 on 84 fixed scans (table look-ups straight on the frame,
  star_twin.vision.binsearch), one 6x84 matrix product (eq. 2.20, 2.23);
- star-twin, sub-pixel: the same with the strips gathered and the crossing interpolated;
- OpenCV: ``threshold`` + ``findContours`` + ``approxPolyDP`` (the quads) +
  ``cornerSubPix`` (12 corners) + ``solvePnP`` (ITERATIVE, from the nominal pose) on the
  target's 12 3-D corners (``square_corners_nominal``, the raised centre square
  included) with the CameraModel K; correspondence by geometry: quads are matched to
  squares L, C, R by the x order of their centroids, corners by their angle about the
  centroid; quad vertices on the frame's border (a square cut by the frame) are left
  out (at least 6 corners needed).

Prints the medians per frame, the ratios (OpenCV / thesis default; integer / sub-pixel,
round by round) and a markdown table; ``--write`` puts the table
in docs/performance.md between ``<!-- vision-bench -->`` and ``<!-- /vision-bench -->``.

    .venv/bin/python benchmarks/bench_vision.py [--frames 2000] [--poses 8] [--rounds 5] [--write]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from star_twin.core.config import load_config
from star_twin.core.frames import angles_from_R_nc
from star_twin.twin.synth import render_target
from star_twin.vision.camera import CameraModel
from star_twin.vision.estimator import LinearEstimator
from star_twin.vision.target import square_corners_nominal

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _doc import DOC, REPO, machine, write_section  # noqa: E402

SECTION = "vision-bench"
#: A quad vertex this close to the frame's border (px) is a cut, not a corner.
BORDER_PX = 1.5


class OpenCVPipeline:
    """Threshold, contours, quads, corner refinement and PnP; returns the camera state."""

    def __init__(self, cfg, guess: bool = True):
        self.guess = guess
        self.cam = CameraModel.from_config(cfg)
        self.K = self.cam.K
        self.threshold = cfg.threshold
        sq = square_corners_nominal(cfg)                      # L, C, R; TL, TR, BR, BL
        self.obj = np.concatenate([sq["L"], sq["C"], sq["R"]]).astype(np.float64)
        self.criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 20, 0.01)
        self.min_area = 0.25 * (self.cam.fu * cfg.square_width_m / cfg.range_m) ** 2

    def estimate(self, img: np.ndarray) -> np.ndarray | None:
        _, bw = cv2.threshold(img, self.threshold - 1, 255, cv2.THRESH_BINARY)   # >= threshold
        contours, _ = cv2.findContours(bw, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        quads = []
        for c in contours:
            if cv2.contourArea(c) < self.min_area:
                continue
            q = cv2.approxPolyDP(c, 0.02 * cv2.arcLength(c, True), True)
            if len(q) == 4:
                quads.append(q.reshape(4, 2).astype(np.float32))
        if len(quads) != 3:
            return None
        # correspondence by geometry: squares L, C, R by the x order of their centroids;
        # in each, the corners by their angle about the centroid (top-left first, then
        # clockwise in the image, the order of square_corners_nominal)
        quads.sort(key=lambda q: float(q[:, 0].mean()))
        pts = []
        for q in quads:
            c = q.mean(axis=0)
            ang = np.mod(np.arctan2(q[:, 1] - c[1], q[:, 0] - c[0]) + np.pi, 2 * np.pi)
            pts.append(q[np.argsort(ang)])
        corners = np.concatenate(pts).astype(np.float32)
        # a vertex on the frame's border is where the frame cut a square, not a corner
        rows, cols = img.shape
        keep = ((corners[:, 0] > BORDER_PX) & (corners[:, 0] < cols - 1 - BORDER_PX)
                & (corners[:, 1] > BORDER_PX) & (corners[:, 1] < rows - 1 - BORDER_PX))
        if keep.sum() < 6:
            return None
        corners = corners[keep].reshape(-1, 1, 2)
        obj = self.obj[keep]
        cv2.cornerSubPix(img, corners, (5, 5), (-1, -1), self.criteria)
        if self.guess:                        # Levenberg-Marquardt from the nominal pose
            ok, rvec, tvec = cv2.solvePnP(obj, corners, self.K, None, np.zeros((3, 1)),
                                          np.zeros((3, 1)), useExtrinsicGuess=True,
                                          flags=cv2.SOLVEPNP_ITERATIVE)
        else:                                 # OpenCV's default: DLT start, then LM
            ok, rvec, tvec = cv2.solvePnP(obj, corners, self.K, None)
        if not ok:
            return None
        R, _ = cv2.Rodrigues(rvec)            # P_displaced = R P_nominal + t
        R_nc = R.T                            # displaced camera axes in the nominal frame
        t_c = -R.T @ tvec.ravel()
        return np.concatenate([t_c, angles_from_R_nc(R_nc)])


def _poses(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.hstack([rng.uniform(-0.01, 0.01, (n, 3)), rng.uniform(-0.01, 0.01, (n, 3))])


def _time(fns, images, frames: int) -> list[np.ndarray]:
    """Per-frame times of each function, interleaved frame by frame so that all see the
    same machine load; frame i uses image i mod len(images)."""
    k = len(images)
    for img in images:                        # warm-up
        for fn in fns:
            fn(img)
    t = np.empty((len(fns), frames))
    clock = time.perf_counter
    for i in range(frames):
        img = images[i % k]
        for j, fn in enumerate(fns):
            t0 = clock()
            fn(img)
            t[j, i] = clock() - t0
    return list(t)


def _max_err(fn, images, poses) -> tuple[float, float]:
    errs = []
    for img, x in zip(images, poses):
        est = fn(img)
        if est is None:
            return float("nan"), float("nan")
        errs.append(np.asarray(est) - x)
    e = np.abs(np.array(errs))
    return float(e[:, :3].max()), float(e[:, 3:].max())


INTEGER = "star-twin `LinearEstimator.from_image`, thesis default (84 fixed scans, integer binary search, M = T H+)"
SUBPIXEL = "star-twin, same with sub-pixel edges (`--subpixel`)"


def _one_round(frames, images, est, est_sub, ocv, ocv_default, default_threads):
    rows = []                                   # (label, times)

    def block(label, fn, threads=default_threads):
        cv2.setNumThreads(threads)
        rows.append((label, _time([fn], images, frames)[0]))

    block(INTEGER, est.from_image)
    block(SUBPIXEL, est_sub.from_image)
    for th in sorted({default_threads, 1}, reverse=True):
        block(f"OpenCV threshold + findContours + cornerSubPix + solvePnP (LM from nominal), "
              f"{th} thread{'s' if th > 1 else ''}", ocv.estimate, th)
        block(f"OpenCV, same with default solvePnP (no initial guess), "
              f"{th} thread{'s' if th > 1 else ''}", ocv_default.estimate, th)
    cv2.setNumThreads(default_threads)
    # cold: alternate the two pipelines frame by frame (caches and predictors are cold
    # for each, as in a control loop that does other work between frames)
    t_cold, _ = _time([est.from_image, ocv.estimate], images, frames)
    rows.insert(2, ("star-twin thesis default, interleaved frame by frame with the OpenCV pipeline "
                    "(cold caches)", t_cold))
    return rows


def run(frames: int, n_poses: int, rounds: int) -> dict:
    """Time every variant ``rounds`` times; each block of ``frames`` frames cycles over
    the same images. Per row: the lowest of the rounds' medians (the least disturbed by
    other processes on a shared machine) and the highest, to show the spread."""
    cfg = load_config()
    poses = _poses(n_poses)
    images = [render_target(cfg, p) for p in poses]
    est = LinearEstimator(cfg, subpixel=False)
    est_sub = LinearEstimator(cfg, subpixel=True)
    ocv = OpenCVPipeline(cfg, guess=True)
    ocv_default = OpenCVPipeline(cfg, guess=False)
    default_threads = cv2.getNumThreads()
    all_rounds = [_one_round(frames, images, est, est_sub, ocv, ocv_default, default_threads)
                  for _ in range(rounds)]
    labels = [l for l, _ in all_rounds[0]]
    meds = np.array([[np.median(t) * 1e6 for _, t in rr] for rr in all_rounds])   # (rounds, rows)
    p90s = np.array([[np.percentile(t, 90) * 1e6 for _, t in rr] for rr in all_rounds])
    best = meds.argmin(axis=0)
    med = [float(meds[b, j]) for j, b in enumerate(best)]
    p90 = [float(p90s[b, j]) for j, b in enumerate(best)]
    worst = [float(v) for v in meds.max(axis=0)]
    errs = [_max_err(lambda im: est.from_image(im).state_camera, images, poses),
            _max_err(lambda im: est_sub.from_image(im).state_camera, images, poses)]
    errs.append(errs[0])
    for label in labels[3:]:
        errs.append(_max_err((ocv_default if "default solvePnP" in label else ocv).estimate,
                             images, poses))
    best_ocv = min(med[3:])
    # the same round for the two star-twin rows: integer / sub-pixel, each round
    int_sub = meds[:, 0] / meds[:, 1]
    return dict(frames=frames, poses=n_poses, rounds=rounds, machine=machine(), labels=labels,
                median_us=med, worst_median_us=worst, p90_us=p90, errors=errs,
                star_us=med[0], sub_us=med[1], best_ocv_us=best_ocv, ratio=best_ocv / med[0],
                int_sub=[float(v) for v in int_sub])


def table(r: dict) -> str:
    lines = [
        "## Vision: one pose estimate per 640x480 frame",
        "",
        f"`benchmarks/bench_vision.py`: median of {r['frames']} frames per row, cycling over "
        f"{r['poses']} analytic renders (camera state within +-1 cm, +-10 mrad; "
        "`star_twin.twin.synth.render_target`), images in memory, all rows in the same run. "
        f"The run repeats every row {r['rounds']} times; the table gives the lowest median "
        "(least disturbed by other processes) and the highest.",
        "",
        "| pipeline | median / frame | 90th pct (same round) | highest round median "
        "| max error vs truth (mm, mrad) |",
        "|---|---:|---:|---:|---:|",
    ]
    for label, m, p, w, e in zip(r["labels"], r["median_us"], r["p90_us"], r["worst_median_us"],
                                 r["errors"]):
        lines.append(f"| {label} | {m:.1f} us | {p:.1f} us | {w:.1f} us "
                     f"| {e[0] * 1e3:.2f}, {e[1] * 1e3:.2f} |")
    ok = r["ratio"] >= 10 and r["star_us"] <= 30
    sub_ok = r["star_us"] <= r["sub_us"]
    lines += [
        "",
        f"Ratio, fastest OpenCV row / star-twin thesis default (warm): **{r['ratio']:.1f}x** "
        f"({r['best_ocv_us']:.1f} us / {r['star_us']:.1f} us). Goal: >= 10x and a median "
        f"<= 30 us: median {'met' if r['star_us'] <= 30 else 'NOT met'}, ratio "
        f"{'met' if r['ratio'] >= 10 else 'NOT met'}{'' if ok else ' (see docs/vision.md)'}.",
        "",
        f"Integer binary search / sub-pixel, lowest medians: **{r['star_us'] / r['sub_us']:.2f}** "
        f"(goal <= 1: {'met' if sub_ok else 'NOT met'}); round by round: "
        + ", ".join(f"{v:.2f}" for v in r["int_sub"]) + ".",
        "",
        f"Machine: {r['machine']}.",
    ]
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=2000, help="timed frames per pipeline (>= 1000)")
    p.add_argument("--poses", type=int, default=8, help="distinct pre-rendered poses")
    p.add_argument("--rounds", type=int, default=5, help="repeat every row; keep the lowest median")
    p.add_argument("--write", action="store_true", help="update docs/performance.md")
    a = p.parse_args(argv)
    if a.frames < 1000:
        p.error("--frames must be >= 1000")
    r = run(a.frames, a.poses, max(1, a.rounds))
    for label, m in zip(r["labels"], r["median_us"]):
        print(f"{m:8.1f} us/frame  {label}")
    print(f"star-twin median {r['star_us']:.1f} us, fastest OpenCV {r['best_ocv_us']:.1f} us, "
          f"ratio {r['ratio']:.1f}x")
    t = table(r)
    print(t)
    if a.write:
        write_section(SECTION, t)
        print(f"\nwrote {DOC.relative_to(REPO)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
