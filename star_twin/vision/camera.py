"""Pinhole camera model with underwater focal length and frame-grabber pixels.

x = f' X / Z, y = f' Y / Z (eq. 2.1, 2.2, f' = 4/3 f by eq. 2.19), then
u = u0 + x / S_x, v = v0 + y / S_y (eq. 3.1, 3.2). Pixel (column i, row j) is
centred on (i, j) (OpenCV convention).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from star_twin.core.config import FlightConfig
from star_twin.core.frames import R_nc_from_angles, angles_from_R_nc


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics in pixels.

    Attributes
    ----------
    fu, fv : float
        f'/S_x and f'/S_y, px.
    u0, v0 : float
        Principal point, px.
    cols, rows : int
        Image size, px.
    """

    fu: float
    fv: float
    u0: float
    v0: float
    cols: int
    rows: int

    @classmethod
    def from_config(cls, cfg: FlightConfig) -> "CameraModel":
        fu, fv = cfg.focal_px
        return cls(fu, fv, cfg.principal_point_px[0], cfg.principal_point_px[1],
                   cfg.resolution_px[0], cfg.resolution_px[1])

    @property
    def K(self) -> np.ndarray:
        """OpenCV camera matrix, shape (3, 3), px."""
        return np.array([[self.fu, 0.0, self.u0], [0.0, self.fv, self.v0], [0.0, 0.0, 1.0]])

    def project(self, P_c: np.ndarray) -> np.ndarray:
        """Project camera-frame points to pixels.

        Parameters
        ----------
        P_c : np.ndarray
            Points (X, Y, Z) in the camera frame, shape (..., 3), m, Z > 0.

        Returns
        -------
        np.ndarray
            Pixel coordinates (u, v), shape (..., 2).
        """
        P_c = np.asarray(P_c, float)
        # eq. 2.1, 2.2 with eq. 3.1, 3.2: u = u0 + (f' X / Z) / S_x
        return self._f * P_c[..., :2] / P_c[..., 2:] + self._c

    @cached_property
    def _f(self) -> np.ndarray:
        """(f'/S_x, f'/S_y), shape (2,), px (the model is frozen: made once)."""
        return np.array([self.fu, self.fv])

    @cached_property
    def _c(self) -> np.ndarray:
        """(u0, v0), shape (2,), px."""
        return np.array([self.u0, self.v0])

    def backproject_ray(self, uv: np.ndarray) -> np.ndarray:
        """Camera-frame ray direction (x/f', y/f', 1) of pixels, shape (..., 2) -> (..., 3)."""
        uv = np.asarray(uv, float)
        return np.stack([(uv[..., 0] - self.u0) / self.fu, (uv[..., 1] - self.v0) / self.fv,
                         np.ones(uv.shape[:-1])], axis=-1)


def points_in_displaced_camera(P_n: np.ndarray, x_c: np.ndarray) -> np.ndarray:
    """Express nominal-camera-frame points in the frame of a displaced camera.

    Parameters
    ----------
    P_n : np.ndarray
        Points in the nominal camera frame, shape (..., 3), m.
    x_c : np.ndarray
        Camera state [X, Y, Z, alpha, beta, gamma], shape (6,), m and rad: the
        camera's displacement from nominal, in the nominal camera frame.

    Returns
    -------
    np.ndarray
        The same points in the displaced camera frame, shape (..., 3), m:
        ``R_nc^T (P_n - t)``.
    """
    x_c = np.asarray(x_c, float)
    R_nc = R_nc_from_angles(x_c[3], x_c[4], x_c[5])
    return (np.asarray(P_n, float) - x_c[:3]) @ R_nc


def compose(x_c: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """The camera state after a displacement ``delta`` expressed in the camera's own frame.

    t' = t + R_nc delta_t and R' = R_nc R(delta_angles), so that
    ``points_in_displaced_camera(P, x')`` equals displacing ``points_in_displaced_camera(P, x)``
    by ``delta``. Shapes (6,), (6,) -> (6,).
    """
    R = R_nc_from_angles(*x_c[3:])
    t = x_c[:3] + R @ delta[:3]
    return np.concatenate([t, angles_from_R_nc(R @ R_nc_from_angles(*delta[3:]))])
