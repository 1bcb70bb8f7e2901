"""Analytic, area-sampled images of the target (no MuJoCo).

Used by the demo, the vision tests and the benchmark: the exact perspective image of
the three squares for any camera state, each pixel's brightness proportional to the
white area it covers (supersampled polygon fill, then area averaging).
"""
from __future__ import annotations

import cv2
import numpy as np

from star_twin.core.config import FlightConfig
from star_twin.vision.camera import CameraModel, points_in_displaced_camera
from star_twin.vision.target import square_corners_nominal


def render_target(cfg: FlightConfig, state_camera=None, *, black: float = 20.0,
                  white: float = 235.0, noise_std: float = 0.0, supersample: int = 8,
                  rng: np.random.Generator | None = None) -> np.ndarray:
    """Render the target as the camera sees it from a displaced pose.

    Parameters
    ----------
    cfg : FlightConfig
    state_camera : array_like, optional
        Camera state [X, Y, Z, alpha, beta, gamma], shape (6,), m and rad (zeros:
        the nominal pose).
    black, white : float
        Grey levels of the board and of the squares, 0..255.
    noise_std : float
        Standard deviation of additive Gaussian video noise, grey levels.
    supersample : int
        Sub-pixels per pixel along each axis for the area sampling.
    rng : numpy.random.Generator, optional
        Noise source (seed it for repeatable images).

    Returns
    -------
    np.ndarray
        Shape (rows, cols), uint8.
    """
    cam = CameraModel.from_config(cfg)
    x_c = np.zeros(6) if state_camera is None else np.asarray(state_camera, float)
    s = int(supersample)
    shift = 4
    canvas = np.zeros((cam.rows * s, cam.cols * s), np.uint8)
    for corners in square_corners_nominal(cfg).values():
        uv = cam.project(points_in_displaced_camera(corners, x_c))
        # pixel (i, j) covers [i - 0.5, i + 0.5]; sub-pixel k of it is centred on
        # (k + 0.5) / s - 0.5 in pixel units, i.e. canvas coordinate (uv + 0.5) s - 0.5
        pts = np.rint(((uv + 0.5) * s - 0.5) * (1 << shift)).astype(np.int32)
        cv2.fillPoly(canvas, [pts.reshape(-1, 1, 2)], 255, lineType=cv2.LINE_8, shift=shift)
    cover = cv2.resize(canvas, (cam.cols, cam.rows), interpolation=cv2.INTER_AREA).astype(np.float64) / 255.0
    img = black + (white - black) * cover
    if noise_std > 0:
        rng = rng or np.random.default_rng()
        img = img + rng.normal(0.0, noise_std, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)
