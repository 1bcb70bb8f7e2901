"""The chapter-5 tracking estimator: scans that follow the target, H re-linearised each frame.

The thesis's fixed scans lose the target a few centimetres from nominal (sec. 3.4, ch. 5).
LSTAR's next step was to track the squares from the previous image and compute the
state with the pseudo-inverse of the sensitivity matrix linearised there. This module
does that:

1. **Predict.** From the last estimate x_c (camera state), project ``samples_per_edge``
   points along the central 70 % of each of the 12 edges, and each edge's image normal
   (oriented dark to bright).
2. **Scan.** Sample the image along each normal, +-``reach_px`` about the predicted point,
   and take the threshold crossing nearest to it (sub-pixel by linear interpolation, or
   the integer boundary). Only these short scans are read: no whole-image processing.
3. **Gauss-Newton.** Residual r_i = n_i . (m_i - p_i(x)): the measured point's distance
   from the predicted edge line. Its Jacobian comes from eq. 2.9-2.15 evaluated at the
   *current* camera-frame points (``point_jacobian_px``), for a displacement of the
   current camera; the update is composed onto the pose. Scans whose residual is far
   from the others (median absolute deviation) are dropped as outliers: a diver's arm
   over a few scans does not lose lock.
4. Two predict/scan passes, a few iterations each. Lock holds while at least half the
   scans are used, the used scans determine all six degrees of freedom, and the residual
   RMS is small.

With no prior (the first image, or after a loss) :func:`star_twin.vision.acquire.acquire`
finds the three squares in the whole image and initialises the tracker.

Imports: numpy, the vision package, star_twin.core.frames and the configuration (flight code).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from star_twin.core.config import FlightConfig
from star_twin.core.frames import body_state_from_camera_state, mount_position
from star_twin.vision.acquire import acquire
from star_twin.vision.camera import CameraModel, compose, points_in_displaced_camera
from star_twin.vision.edges import EdgeCounts
from star_twin.vision.sensitivity import MAX_CONDITION, point_jacobian_px, scaled_condition
from star_twin.vision.target import R_aligned_to_nominal, target_edges

#: Largest accepted residual RMS of the used scans, px.
MAX_RESIDUAL_PX = 1.5
#: Smallest fraction of the scans that must be used (found and not outliers).
MIN_USED_FRACTION = 0.5


@dataclass(frozen=True)
class TrackEdges:
    """What the tracker's scans saw (for display and the contract of ``Estimate``).

    Attributes
    ----------
    found : np.ndarray
        Scans that found their edge and were used, shape (N,), bool.
    points_px : np.ndarray
        Measured edge points (u, v), shape (N, 2), px (NaN where not found).
    """

    found: np.ndarray
    points_px: np.ndarray


@dataclass(frozen=True)
class TrackEstimate(EdgeCounts):
    """One frame's estimate (the fields of :class:`star_twin.vision.estimator.Estimate`).

    Attributes
    ----------
    state_camera, state_body : np.ndarray
        Shape (6,), m and rad; NaN when not locked.
    edges : TrackEdges
    locked : bool
    why : str
    residual_px : float
        RMS of the used scans' residuals, px (NaN when lost).
    acquired : bool
        The prior came from whole-image acquisition this frame.
    """

    state_camera: np.ndarray
    state_body: np.ndarray
    edges: TrackEdges
    locked: bool
    why: str = ""
    residual_px: float = float("nan")
    acquired: bool = False
    missing: int = 0          # as Estimate.missing: no strips are ever missing from a full image


class TrackingEstimator:
    """Edge tracking with a re-linearised H (module docstring).

    Parameters
    ----------
    cfg : FlightConfig
    subpixel : bool, optional
        Sub-pixel crossings (default True: the modern profile); False gives integer ones.
    reach_px : int
        Half-length of each scan, px.
    """

    name = "tracking"
    #: the flight computer must hand it full images (its scan lines follow the target)
    needs_image = True

    def overlay(self, edges) -> tuple[np.ndarray, np.ndarray, None]:
        """For display: measured edge points (N, 2) px, found flags (N,); the scans move, so no segments."""
        return np.nan_to_num(edges.points_px), edges.found.copy(), None

    def __init__(self, cfg: FlightConfig, subpixel: bool | None = None, reach_px: int = 12,
                 passes: int = 2, iterations: int = 2):
        self.cfg = cfg
        self.cam = CameraModel.from_config(cfg)
        self.subpixel = True if subpixel is None else bool(subpixel)
        self.reach = int(reach_px)
        self.passes, self.iterations = int(passes), int(iterations)
        self.threshold = float(cfg.threshold)
        self.mount = mount_position(cfg.camera_body_m)
        R = R_aligned_to_nominal(cfg)
        n = int(cfg.samples_per_edge)
        frac = np.linspace(0.15, 0.85, n)                   # the central 70 % of each edge
        pts, dirs, axis, rising = [], [], [], []
        for e in target_edges(cfg):
            a, b = R @ e.a, R @ e.b
            for f in frac:
                pts.append(a + f * (b - a))
                dirs.append(b - a)
                axis.append(0 if e.axis == "u" else 1)
                rising.append(1.0 if e.rising else -1.0)
        #: sample points on the edges in the nominal camera frame, (N, 3), m
        self.P_n = np.array(pts)
        self._D_n = np.array(dirs) / np.linalg.norm(dirs, axis=1)[:, None] * 0.01
        self._PD_n = np.vstack([self.P_n, self.P_n + self._D_n])          # (2N, 3)
        self._axis = np.array(axis)
        self._sign = np.array(rising)
        self._s = np.arange(-self.reach, self.reach + 1, dtype=float)     # samples along a scan
        self.x: np.ndarray | None = None                                   # the prior (camera state)

    @property
    def n(self) -> int:
        return len(self.P_n)

    def reset(self) -> None:
        """Forget the prior: the next frame acquires from the whole image."""
        self.x = None

    # --------------------------------------------------------------------- pieces
    def predict(self, x_c: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Predicted points (N, 2) px, unit normals (N, 2) dark->bright, camera-frame points (N, 3)."""
        # the sample points and points a little along each edge, in one product
        PD_c = points_in_displaced_camera(self._PD_n, x_c)
        both = self.cam.project(PD_c)
        P_c, uv = PD_c[:self.n], both[:self.n]
        t = both[self.n:] - uv
        nrm = np.stack([-t[:, 1], t[:, 0]], axis=1)
        nrm /= np.linalg.norm(nrm, axis=1)[:, None]
        # orient: dark -> bright along +n (rising edges brighten along +u or +v)
        flip = np.sign(nrm[np.arange(self.n), self._axis]) * self._sign < 0
        nrm[flip] *= -1.0
        return uv, nrm, P_c

    def scan(self, image: np.ndarray, uv: np.ndarray, nrm: np.ndarray) -> np.ndarray:
        """Crossing offset along each normal nearest the prediction, shape (N,), px (NaN: none)."""
        rows, cols = image.shape
        if not (np.all(np.isfinite(uv)) and np.all(np.isfinite(nrm))):
            return np.full(self.n, np.nan)
        u = uv[:, :1] + self._s[None, :] * nrm[:, :1]                         # (N, S)
        v = uv[:, 1:] + self._s[None, :] * nrm[:, 1:]
        inside = (u >= 0) & (u <= cols - 1.001) & (v >= 0) & (v <= rows - 1.001)
        u, v = np.clip(u, 0, cols - 1.001), np.clip(v, 0, rows - 1.001)
        u0, v0 = u.astype(np.intp), v.astype(np.intp)
        fu, fv = u - u0, v - v0
        flat = image.reshape(-1)
        i00 = v0 * cols + u0                             # gather the four neighbours, then blend
        quad = flat.take(i00[..., None] + np.array([0, 1, cols, cols + 1])).astype(np.float32)
        a, b, c, d = quad[..., 0], quad[..., 1], quad[..., 2], quad[..., 3]
        val = (a + (b - a) * fu) * (1 - fv) + (c + (d - c) * fu) * fv
        val = np.where(inside, val, np.nan)
        lo, hi = val[:, :-1], val[:, 1:]
        up = (lo < self.threshold) & (hi >= self.threshold)                  # dark -> bright
        if not up.any():
            return np.full(self.n, np.nan)
        if self.subpixel:
            frac = (self.threshold - lo) / np.where(hi - lo == 0, 1.0, hi - lo)
        else:
            frac = np.full(lo.shape, 0.5)                # the boundary between the two pixels
        pos = self._s[:-1][None, :] + frac                                   # (N, S-1)
        dist = np.where(up, np.abs(pos), np.inf)
        k = np.argmin(dist, axis=1)
        best = pos[np.arange(self.n), k]
        return np.where(np.isfinite(dist[np.arange(self.n), k]), best, np.nan)

    def refine(self, image: np.ndarray, x_c: np.ndarray) -> TrackEstimate:
        """Scan and Gauss-Newton from ``x_c`` (module docstring); does not touch the prior."""
        x = np.asarray(x_c, float).copy()
        used = np.zeros(self.n, bool)
        m = np.full((self.n, 2), np.nan)
        r = np.full(self.n, np.nan)
        for p in range(self.passes):
            uv, nrm, P_c = self.predict(x)
            off = self.scan(image, uv, nrm)
            found = np.isfinite(off)
            m = uv + np.where(found, off, 0.0)[:, None] * nrm                 # measured points
            used = found.copy()
            moved = 0.0
            for it in range(self.iterations):
                if it:
                    uv, nrm, P_c = self.predict(x)
                # residual: measured point's distance from the predicted edge line
                r = np.einsum("nk,nk->n", nrm, m - uv)
                if it == 0:                                                    # outliers out
                    med = np.median(r[found]) if found.any() else 0.0
                    mad = 1.4826 * np.median(np.abs(r[found] - med)) if found.any() else 0.0
                    used = found & (np.abs(r - med) <= max(3.0 * mad, 1.0))
                    moved = float(np.abs(r[used]).max()) if used.any() else 0.0
                if used.sum() < 6:
                    break
                # dr/d(delta) = n . d(u,v)/d(delta), eq. 2.9-2.15 at the current points;
                # Gauss-Newton step from the 6 x 6 normal equations
                A = np.einsum("nk,nkj->nj", nrm[used], point_jacobian_px(P_c[used], self.cam))
                try:
                    delta = np.linalg.solve(A.T @ A, A.T @ r[used])
                except np.linalg.LinAlgError:
                    break
                x = compose(x, delta)
                if not np.all(np.isfinite(x)) or np.abs(x[:3]).max() > 0.5 * self.cfg.range_m:
                    break                                                     # diverged
                if np.abs(delta[:3]).max() < 1e-6 and np.abs(delta[3:]).max() < 1e-6:
                    break
            if p + 1 < self.passes and moved < 0.5 * self.reach and found.all():
                break                           # the scans were well centred: no second pass
        uv, nrm, P_c = self.predict(x)
        r = np.einsum("nk,nk->n", nrm, m - uv)
        edges = TrackEdges(used.copy(), np.where(used[:, None], m, np.nan))
        nan = np.full(6, np.nan)
        if used.sum() < MIN_USED_FRACTION * self.n:
            return TrackEstimate(nan, nan, edges, False,
                                 f"only {int(used.sum())} of {self.n} scans found their edge")
        A = np.einsum("nk,nkj->nj", nrm[used], point_jacobian_px(P_c[used], self.cam))
        cond = scaled_condition(A, self.cfg.range_m)
        if cond > MAX_CONDITION:
            return TrackEstimate(nan, nan, edges, False,
                                 f"the scans used do not fix the pose (condition {cond:.3g})")
        rms = float(np.sqrt(np.mean(r[used] ** 2)))
        if not np.isfinite(rms) or rms > MAX_RESIDUAL_PX or not np.all(np.isfinite(x)):
            return TrackEstimate(nan, nan, edges, False, f"residual {rms:.2f} px > {MAX_RESIDUAL_PX} px")
        return TrackEstimate(x, body_state_from_camera_state(x, self.mount), edges, True, "", rms)

    # ---------------------------------------------------------------- estimator API
    def from_image(self, image: np.ndarray) -> TrackEstimate:
        """Estimate from a full frame (rows, cols) uint8: track from the prior, else acquire."""
        img = np.asarray(image)
        acquired = False
        if self.x is None:
            x0, why = acquire(self.cfg, img, self.cam)
            if x0 is None:
                nan = np.full(6, np.nan)
                return TrackEstimate(nan, nan, TrackEdges(np.zeros(self.n, bool), np.full((self.n, 2), np.nan)),
                                     False, f"acquisition: {why}")
            self.x, acquired = x0, True
        e = self.refine(img, self.x)
        self.x = e.state_camera.copy() if e.locked else None
        return TrackEstimate(e.state_camera, e.state_body, e.edges, e.locked, e.why, e.residual_px,
                             acquired)

    def from_strips(self, strips, valid=None):
        """Not possible: tracking scans move with the target, so it needs the image."""
        raise ValueError("the tracking estimator needs full images (its scans move with the target)")


__all__ = ["TrackingEstimator", "TrackEstimate", "TrackEdges", "MAX_RESIDUAL_PX"]
