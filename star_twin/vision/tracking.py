"""The chapter-5 tracking estimator: scans that follow the target, H re-linearised each frame.

The thesis's fixed scans lose the target a few centimetres from nominal (sec. 3.4, ch. 5).
LSTAR's next step was to track the squares from the previous image and compute the
state with the pseudo-inverse of the sensitivity matrix linearised there. This module
does that:

1. **Predict.** From the last estimate (camera pose R_nc, t), project ``samples_per_edge``
   points along the central 70 % of each of the 12 edges, and each edge's unit image
   normal (oriented dark to bright) (:func:`star_twin.vision.edgetrack.predict`).
2. **Scan.** Read the image along an image axis through each predicted point, +-``reach_px``
   whole pixels: along the row for the vertical edges, along the column for the horizontal
   ones, as the thesis's scans do; take the dark -> bright threshold crossing nearest the
   prediction (sub-pixel by linear interpolation between the two pixels, or their
   boundary). Only these short scans are read: no whole-image processing, no resampling of
   the image (:func:`star_twin.vision.edgetrack.scan`).
3. **Gauss-Newton.** Residual r_i = n_i . (m_i - p_i(x)): the measured point's distance
   from the predicted edge line (the scan's direction does not enter it). Its Jacobian
   comes from eq. 2.9-2.15 evaluated at the *current* camera-frame points
   (:func:`star_twin.vision.edgetrack.edge_jacobian`), for a displacement of the current
   camera; the update is composed onto the pose. The Jacobian of a pass's first prediction
   serves its later steps (a chord iteration: it changes by about 1e-3 over a step), and a
   step that moves no point more than ``STEP_PX`` is the last. Scans whose residual is far
   from the others (median absolute deviation) are dropped as outliers: a diver's arm over
   a few scans does not lose lock.
4. A second predict/scan pass only where scans were lost (not found, or outliers) and the
   prior was far off or led a scan astray. Lock holds while at least half the scans are
   used, the used scans determine all six degrees of freedom, and the residual RMS is small.

The arithmetic is arranged for few numpy calls per frame (the array kernels in
:mod:`star_twin.vision.edgetrack`, on arrays the tracker makes once: the pose matrix and
the projection in an :class:`~star_twin.vision.edgetrack.Projector`, the Jacobian's and
the scans' scratch; the 6 x 6 solve and the condition number by LAPACK directly; the
camera and body state of the verdict on floats): on 84 scans a numpy call costs about as
much as its arithmetic. One tracker handles one frame at a time.

With no prior (the first image, or after a loss) :func:`star_twin.vision.acquire.acquire`
finds the three squares in the whole image and initialises the tracker.

Imports: numpy, scipy's LAPACK (via sensitivity), the vision package, star_twin.core.frames and
the configuration (flight code).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from star_twin.core.config import FlightConfig
from star_twin.core.frames import C_CB, body_angles_from_camera_R, is_thesis_mount, mount_position
from star_twin.vision.acquire import acquire
from star_twin.vision.camera import CameraModel
from star_twin.vision.edges import EdgeCounts
from star_twin.vision.edgetrack import (AxisScans, JacobianWork, Projector, edge_jacobian, homogeneous,
                                        median, normal_signs, scan)
from star_twin.vision.sensitivity import MAX_CONDITION, normal_condition, solve_normal
from star_twin.vision.target import R_aligned_to_nominal, target_edges

#: Largest accepted residual RMS of the used scans, px.
MAX_RESIDUAL_PX = 1.5
#: Smallest fraction of the scans that must be used (found and not outliers).
MIN_USED_FRACTION = 0.5
_SUM, _MAX = np.add.reduce, np.maximum.reduce      # the ufuncs' reductions without their wrappers
#: A Gauss-Newton step that moves no predicted point more than this is the last, px.
STEP_PX = 0.5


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
        self.C_cb = None if is_thesis_mount(cfg.C_cb) else cfg.C_cb   # None: the thesis's mount
        C = C_CB if self.C_cb is None else np.asarray(self.C_cb, float)
        self._C, self._Cc, self._c_m = C.tolist(), (C @ self.mount).tolist(), self.mount.tolist()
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
        self.n = len(self.P_n)                              #: number of scans
        D_n = np.array(dirs) / np.linalg.norm(dirs, axis=1)[:, None]
        #: the points then the edges' unit directions, as columns (3, 2N)
        self._PD_t = np.ascontiguousarray(np.vstack([self.P_n, D_n]).T)
        self._axis = np.array(axis)
        self._sign = np.array(rising)
        # orient each normal dark -> bright at the nominal pose (rising edges brighten
        # along +u or +v); the target never turns by a right angle in view
        self._orient = normal_signs(np.ones(self.n))
        self._f = np.array([[self.cam.fu], [self.cam.fv]])                  # (2, 1) px
        self._c = np.array([[self.cam.u0], [self.cam.v0]])
        n_axis = np.where(self._axis == 0, *Projector(homogeneous(self._PD_t), self._orient, self.cam.K).project().n)
        self._orient = normal_signs(np.where(np.sign(n_axis) * self._sign < 0, -1.0, 1.0))
        #: the pose and the projection from it (preallocated; one frame at a time)
        self._proj = Projector(homogeneous(self._PD_t), self._orient, self.cam.K)
        self._A = np.empty((6, self.n))                                   # the edge Jacobian
        self._jw = JacobianWork(self.n, self._f)
        self._limit = 0.5 * cfg.range_m           # |t| beyond this: the step diverged, m
        sc = np.array([cfg.range_m] * 3 + [1.0] * 3)                      # metres ~ range
        self._cond_scale = np.outer(sc, sc)
        self._scans: AxisScans | None = None
        self.x: np.ndarray | None = None                                   # the prior (camera state)

    def reset(self) -> None:
        """Forget the prior: the next frame acquires from the whole image."""
        self.x = None

    # --------------------------------------------------------------------- pieces
    def _tables(self, cols: int) -> AxisScans:
        if self._scans is None or self._scans.cols != cols:
            self._scans = AxisScans(self._axis == 0, self._sign, self.reach, cols)
        return self._scans

    def _outliers(self, r: np.ndarray, found: np.ndarray) -> np.ndarray:
        """Scans used: found, and residual within 3 MADs of the median or 1 px; (N,) bool."""
        rf = r[found]
        if rf.shape[0] == 0:
            return found
        dev = np.abs(r - median(rf))       # (median reorders rf, a copy)
        mad = 1.4826 * median(dev[found])
        return found & (dev <= max(3.0 * mad, 1.0))

    def _steps(self, A, r, m, used):
        """Gauss-Newton from the working pose on the fixed measurements m (2, N): up to
        ``iterations`` steps, composed onto the pose.

        The Jacobian A (6, N) is the pass's first (its change over a step is about 1e-3 of
        it: a chord iteration). A step that moves no predicted point more than STEP_PX is
        the last: the residual after it is the linear model's, r - A^T delta (the
        second-order rest is about 1e-3 of the step). Returns the residuals (N,) px and the
        normal matrix (6, 6).
        """
        pr, limit = self._proj, self._limit
        Aw = A * used
        N = Aw @ A.T                               # the 6 x 6 normal equations' matrix
        for it in range(self.iterations):
            if it:
                p = pr.project()
                r = _SUM(p.n * (m - p.uv), 0)
            # dr/d(delta) = n . d(u,v)/d(delta), eq. 2.9-2.15 at the current points;
            # Gauss-Newton step from the normal equations (Cholesky)
            delta = solve_normal(N, Aw @ r)
            if delta is None:
                break
            tx, ty, tz = pr.compose(delta)         # camera.compose, on the pose matrix
            if not (abs(tx) <= limit and abs(ty) <= limit and abs(tz) <= limit):
                break                                                     # diverged (or NaN)
            moved = delta @ A
            if _MAX(np.abs(moved)) < STEP_PX:
                r = r - moved
                break
        return r, N

    def refine(self, image: np.ndarray, x_c: np.ndarray) -> TrackEstimate:
        """Scan and Gauss-Newton from ``x_c`` (module docstring); does not touch the prior.

        ``image`` is 8-bit grey, (rows, cols) uint8 (the scans gather into uint8 buffers:
        another dtype is refused, not cast)."""
        if image.dtype != np.uint8:
            raise ValueError(f"tracking: the image must be 8-bit grey (uint8), got {image.dtype}")
        img = image if image.flags.c_contiguous else np.ascontiguousarray(image)
        rows, cols = img.shape
        flat, sc, pr = img.reshape(-1), self._tables(cols), self._proj
        pr.set(x_c if isinstance(x_c, np.ndarray) else np.asarray(x_c, float))
        N = None
        for ps in range(self.passes):
            p = pr.project(xy=True)
            if not math.isfinite(p.uv.sum()):
                m, used, r, n_used = p.uv, np.zeros(self.n, bool), np.full(self.n, np.nan), 0
                break
            m, found = scan(flat, rows, cols, sc, p.uv, self.threshold, self.subpixel)
            # residual: measured point's distance from the predicted edge line
            r = _SUM(p.n * (m - p.uv), 0)
            used = self._outliers(r, found)
            n_used = np.count_nonzero(used)
            if n_used < 6:
                break
            # a second pass from the better pose where scans were lost (not found, or
            # outliers) and the prior was far off (the largest used residual) or led a
            # scan to a wrong crossing (an outlier)
            again = n_used < self.n and (n_used < np.count_nonzero(found)
                                         or _MAX(np.abs(r * used)) >= 0.5 * self.reach)
            r, N = self._steps(edge_jacobian(p, self._f, self._A, self._jw), r, m, used)
            if not again:
                break
        return self._verdict(r, N, m, used, int(n_used))

    def _verdict(self, r, N, m, used, n_used) -> TrackEstimate:
        """Lock or loss of the working pose from the final residuals r (N,) px, the normal
        matrix N (6, 6) (None: no step was taken) and the n_used scans used."""
        edges = TrackEdges(used, np.where(used[:, None], m.T, np.nan))
        if n_used < MIN_USED_FRACTION * self.n:
            return self._lost(edges, f"only {n_used} of {self.n} scans found their edge")
        cond = math.inf if N is None else normal_condition(N, self._cond_scale)
        if cond > MAX_CONDITION:
            return self._lost(edges, f"the scans used do not fix the pose (condition {cond:.3g})")
        ru = r * used
        rms = math.sqrt(ru @ ru / n_used)
        x, R = self._proj.state()
        if not math.isfinite(rms) or rms > MAX_RESIDUAL_PX or not math.isfinite(sum(x)):
            return self._lost(edges, f"residual {rms:.2f} px > {MAX_RESIDUAL_PX} px")
        # frames.body_state_from_camera_state, from the matrix at hand
        a_b = x[3:] if self.C_cb is None else body_angles_from_camera_R(np.array(R), self.C_cb).tolist()
        return TrackEstimate(np.array(x), np.array(self._body_translation(R, x[:3]) + a_b), edges, True, "", rms)

    def _body_translation(self, R: list, t: list) -> list:
        """frames.body_translation_from_camera_pose on floats (R_nc 3 x 3, t 3, m):
        d_b = C^T (t - R_nc C c) + c, C the mount's C_cb, c its position."""
        (C00, C01, C02), (C10, C11, C12), (C20, C21, C22) = self._C
        w0, w1, w2 = self._Cc                                            # C c
        (R00, R01, R02), (R10, R11, R12), (R20, R21, R22) = R
        u0 = t[0] - (R00 * w0 + R01 * w1 + R02 * w2)
        u1 = t[1] - (R10 * w0 + R11 * w1 + R12 * w2)
        u2 = t[2] - (R20 * w0 + R21 * w1 + R22 * w2)
        c0, c1, c2 = self._c_m
        return [C00 * u0 + C10 * u1 + C20 * u2 + c0, C01 * u0 + C11 * u1 + C21 * u2 + c1,
                C02 * u0 + C12 * u1 + C22 * u2 + c2]

    def _lost(self, edges: TrackEdges, why: str) -> TrackEstimate:
        nan = np.full(6, np.nan)
        return TrackEstimate(nan, nan, edges, False, why)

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
