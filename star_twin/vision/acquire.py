"""Acquisition: the pose from a whole image with no prior (threshold and contours).

Used once, on the first image or after the tracker lost the target:

1. threshold at the configured level, external contours (OpenCV);
2. the three largest four-cornered convex blobs are the squares, ordered left to right
   in the image (L, C, R: the centre one is raised);
3. each square's corners in the order of ``square_corners_nominal`` (top-left first,
   clockwise in the image), from the polygon's vertices by their angle about its centre;
4. Gauss-Newton on the 12 corners' reprojection error from the nominal pose, with the
   point sensitivities of eq. 2.9-2.15 evaluated at the current camera-frame points.

The result is coarse (corner pixels) and is refined by the tracker.
"""
from __future__ import annotations

import cv2
import numpy as np

from star_twin.core.config import FlightConfig
from star_twin.vision.camera import CameraModel, compose, points_in_displaced_camera
from star_twin.vision.sensitivity import point_jacobian_px
from star_twin.vision.target import square_corners_nominal

#: Smallest blob area accepted as a square, px^2.
MIN_AREA_PX = 200.0


def find_squares(image: np.ndarray, threshold: float) -> tuple[np.ndarray | None, str]:
    """Corners of the three squares, shape (12, 2) px in L, C, R order; or (None, why)."""
    _, bw = cv2.threshold(np.asarray(image, np.uint8), float(threshold) - 0.5, 255, cv2.THRESH_BINARY)
    contours, _ = cv2.findContours(bw, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    quads = []
    for c in contours:
        area = cv2.contourArea(c)
        if area < MIN_AREA_PX:
            continue
        poly = cv2.approxPolyDP(c, 0.04 * cv2.arcLength(c, True), True)
        if len(poly) == 4 and cv2.isContourConvex(poly):
            quads.append((area, poly.reshape(4, 2).astype(float)))
    if len(quads) < 3:
        return None, f"{len(quads)} square-like blobs in the image (3 needed)"
    quads = sorted(quads, key=lambda q: -q[0])[:3]
    quads.sort(key=lambda q: q[1][:, 0].mean())                  # left to right: L, C, R
    out = []
    for _, q in quads:
        c = q.mean(axis=0)
        ang = np.arctan2(q[:, 1] - c[1], q[:, 0] - c[0])           # image angle, v down
        # top-left first (about -135 deg), then clockwise in the image (increasing angle);
        # shifted by 180 deg so that each corner sits mid-way in its own quarter
        order = np.argsort(np.mod(ang + np.pi, 2 * np.pi))
        out.append(q[order])
    return np.vstack(out), ""


def pose_from_corners(cfg: FlightConfig, corners_px: np.ndarray, cam: CameraModel,
                      iterations: int = 10) -> np.ndarray | None:
    """Camera state (6,) that reprojects the model corners onto ``corners_px`` (12, 2); None if it diverges."""
    model = square_corners_nominal(cfg)
    P_n = np.vstack([model[k] for k in ("L", "C", "R")])
    x = np.zeros(6)
    for _ in range(iterations):
        P_c = points_in_displaced_camera(P_n, x)
        if np.any(P_c[:, 2] <= 0):
            return None
        r = (corners_px - cam.project(P_c)).reshape(-1)
        # d(u, v)/d(displacement of the current camera): eq. 2.9-2.15 at the current points
        J = point_jacobian_px(P_c, cam).reshape(-1, 6)
        # least squares by the 6 x 6 normal equations (J has full rank: 12 corners, 3 depths)
        try:
            delta = np.linalg.solve(J.T @ J, J.T @ r)
        except np.linalg.LinAlgError:
            return None
        x = compose(x, delta)
        if np.abs(delta).max() < 1e-7:
            break
    P_c = points_in_displaced_camera(P_n, x)
    rms = float(np.sqrt(np.mean((corners_px - cam.project(P_c)) ** 2)))
    return x if np.all(np.isfinite(x)) and rms < 5.0 else None


def acquire(cfg: FlightConfig, image: np.ndarray, cam: CameraModel | None = None) -> tuple[np.ndarray | None, str]:
    """The camera state from a whole image, or (None, why not)."""
    cam = cam or CameraModel.from_config(cfg)
    corners, why = find_squares(image, cfg.threshold)
    if corners is None:
        return None, why
    x = pose_from_corners(cfg, corners, cam)
    if x is None:
        return None, "the corners found do not fit the target"
    return x, ""


__all__ = ["acquire", "find_squares", "pose_from_corners"]
