"""Pose bias of the paraxial flight code under exact flat-port refraction (twin option).

The twin camera renders through exact Snell refraction at a flat port
(``PlantParams.refraction = "snell"``, star_twin.twin.devices.snell_remap); the flight
code keeps the paraxial f' = 4/3 f model of eq. 2.19, as on the vehicle. For body poses at
nominal and across the scan reach this prints the estimate minus the truth, integer and
sub-pixel edges, and the mean shift of the outer edges, as a markdown table.

    .venv/bin/python benchmarks/refraction_bias.py
"""
from __future__ import annotations

import numpy as np

from star_twin.core.config import load_config
from star_twin.twin.devices import SimCamera
from star_twin.twin.params import PlantParams
from star_twin.twin.plant import Twin
from star_twin.vision.estimator import LinearEstimator

POSES = [("nominal", [0, 0, 0, 0, 0, 0]), ("x +20 mm", [0.02, 0, 0, 0, 0, 0]),
         ("x -20 mm", [-0.02, 0, 0, 0, 0, 0]), ("x -40 mm", [-0.04, 0, 0, 0, 0, 0]),
         ("y +5 mm", [0, 0.005, 0, 0, 0, 0]), ("y -5 mm", [0, -0.005, 0, 0, 0, 0]),
         ("z +10 mm", [0, 0, 0.01, 0, 0, 0]), ("z -10 mm", [0, 0, -0.01, 0, 0, 0]),
         ("roll 15 mrad", [0, 0, 0, 0.015, 0, 0]), ("pitch 5 mrad", [0, 0, 0, 0, 0.005, 0]),
         ("yaw 5 mrad", [0, 0, 0, 0, 0, 0.005])]


def main() -> int:
    cfg = load_config()
    tw = Twin(cfg, PlantParams(refraction="snell"))
    cam = SimCamera(tw)
    ests = {"integer": LinearEstimator(cfg, subpixel=False), "sub-pixel": LinearEstimator(cfg, subpixel=True)}
    print("| body pose | edges | locked | x (mm) | y (mm) | z (mm) | roll (mrad) | pitch (mrad) | yaw (mrad) | L.left / R.right shift (px) |")
    print("|---|---|---|---:|---:|---:|---:|---:|---:|---|")
    try:
        for name, xb in POSES:
            xb = np.array(xb, float)
            tw.set_body_state(xb)
            img = cam.render_gray()
            for label, est in ests.items():
                e = est.from_image(img)
                ed = est.finder.find_in_image(img)
                sh = [np.mean(ed.position_px[est.scans.edge == k] - est.e0[est.scans.edge == k]) for k in (0, 3)]
                b = (e.state_body - xb) * 1e3
                cells = " | ".join(f"{v:+.1f}" for v in b) if e.locked else " | ".join(["-"] * 6)
                print(f"| {name} | {label} | {'yes' if e.locked else 'no'} | {cells} | {sh[0]:+.1f} / {sh[1]:+.1f} |")
    finally:
        cam.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
