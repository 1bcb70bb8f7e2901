"""Array kernels of the tracking estimator (:mod:`star_twin.vision.tracking`).

Written for few numpy calls per frame: the tracker runs on 84 scans, where each numpy
call costs about as much as its arithmetic (and a call on a broadcast or strided operand
about twice one on whole contiguous rows of the same shape), so every function here
works on whole contiguous (N,) rows and fills arrays made once.

- :func:`rotation`: R_nc = Ry(gamma) Rx(beta) Rz(alpha) in closed form (the product of
  :func:`star_twin.core.frames.R_nc_from_angles`, multiplied out).
- :class:`Projector`: the tracker's pose as H = [[R_nc^T, -R_nc^T t], [0, 1]] (4, 4),
  composed in place with each Gauss-Newton step (camera.compose as one 4 x 4 product),
  and the projection of the sample points and their edges' directions from it through
  [K | 0] H: the points' pixels, the edges' unit image normals (dark -> bright) and the
  points' camera-frame coordinates. :func:`predict` is the same for a pose (R_nc, t).
- :func:`edge_jacobian`: d r / d(displacement of the current camera), r the distance
  of a measured point from its predicted edge line, eq. 2.9-2.15 projected on the normal.
- :class:`AxisScans` and :func:`scan`: each scan runs along an image axis (rows for
  the vertical edges, columns for the horizontal ones, as the thesis's scans do),
  +-reach whole pixels about the predicted point, dark to bright; the threshold
  crossing nearest the prediction is taken (sub-pixel by linear interpolation between
  the two pixels, or their boundary). Whole pixels are read: no interpolation of the
  image, one gather of (2 reach + 1) x N pixels, laid out a scan per column.

Imports: numpy and math only (flight code).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np


def _rotation_rows(alpha: float, beta: float, gamma: float) -> list:
    """The rows of R_nc = Ry(gamma) Rx(beta) Rz(alpha) as nested lists of floats (3 x 3)."""
    ca, sa = math.cos(alpha), math.sin(alpha)
    cb, sb = math.cos(beta), math.sin(beta)
    cg, sg = math.cos(gamma), math.sin(gamma)
    return [[cg * ca + sg * sb * sa, sg * sb * ca - cg * sa, sg * cb],
            [cb * sa, cb * ca, -sb],
            [cg * sb * sa - sg * ca, sg * sa + cg * sb * ca, cg * cb]]


def rotation(alpha: float, beta: float, gamma: float) -> np.ndarray:
    """R_nc = Ry(gamma) Rx(beta) Rz(alpha), shape (3, 3) (frames.R_nc_from_angles, multiplied out)."""
    return np.array(_rotation_rows(alpha, beta, gamma))


def extrinsic_rows(x: np.ndarray) -> list:
    """H = [[R_nc^T, -R_nc^T t], [0, 0, 0, 1]] of the camera state x (6,) (m, rad), its 16
    entries row by row as floats: H maps nominal-camera-frame points (homogeneous) into the
    displaced camera's frame (camera.points_in_displaced_camera: R_nc^T (P_n - t)), R_nc
    from :func:`rotation`."""
    X, Y, Z, alpha, beta, gamma = x.tolist()
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = _rotation_rows(alpha, beta, gamma)
    return [r00, r10, r20, -(r00 * X + r10 * Y + r20 * Z),
            r01, r11, r21, -(r01 * X + r11 * Y + r21 * Z),
            r02, r12, r22, -(r02 * X + r12 * Y + r22 * Z),
            0.0, 0.0, 0.0, 1.0]


def _angles_rows(r02: float, r10: float, r11: float, r12: float, r22: float) -> tuple[float, float, float]:
    """(alpha, beta, gamma), rad, from the entries of R_nc that :func:`angles` reads."""
    return math.atan2(r10, r11), math.asin(min(1.0, max(-1.0, -r12))), math.atan2(r02, r22)


def angles(R: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rotation`: (alpha, beta, gamma), rad, shape (3,) (frames.angles_from_R_nc)."""
    (_, _, r02), (r10, r11, r12), (_, _, r22) = R.tolist()
    return np.array(_angles_rows(r02, r10, r11, r12, r22))


class Prediction(NamedTuple):
    """Where the edges should be seen from a pose (a tuple: cheap to build).

    uv : pixels of the sample points, (2, N) px.  n : unit image normals, dark -> bright,
    (2, N).  xy : X/Z and Y/Z of the points in the camera frame, (2, N).  iz : 1/Z, (N,) 1/m.
    """

    uv: np.ndarray
    n: np.ndarray
    xy: np.ndarray
    iz: np.ndarray


class Projector:
    """The tracker's pose, kept in place, and the projection of its sample points from it.

    The pose is H = [[R_nc^T, -R_nc^T t], [0, 0, 0, 1]] (4, 4): it maps nominal-camera-frame
    points (homogeneous) into the displaced camera's frame. Everything a frame needs is
    preallocated here, with its views, so that a projection is a handful of whole-row
    operations (one tracker, one frame at a time).

    Parameters
    ----------
    PH : np.ndarray
        Shape (4, 2N): the N sample points (m, homogeneous: last row 1) then their edges'
        unit directions (last row 0), nominal camera frame, as columns (:func:`homogeneous`).
    orient : np.ndarray
        Shape (2, N): :func:`normal_signs`.
    K : np.ndarray
        The camera matrix (3, 3), px (CameraModel.K).
    """

    def __init__(self, PH: np.ndarray, orient: np.ndarray, K: np.ndarray):
        n = orient.shape[1]
        self._args = (PH, orient, K)
        # the dark -> bright sign s folded into the directions: (-t_v, t_u) of s D's image
        # tangent is the oriented normal (orient = normal_signs(s) = (-s, s))
        self.PH = np.ascontiguousarray(np.hstack([PH[:, :n], PH[:, n:] * orient[1]]))
        (fu, _, self.u0), (_, fv, self.v0), _ = K.tolist()
        self.fu_inv, self.fv_inv = 1.0 / fu, 1.0 / fv
        self.K4 = np.hstack([K, np.zeros((3, 1))])           # [K | 0], (3, 4)
        self.H, self._H2 = np.eye(4), np.eye(4)             # the pose and the next one (swapped)
        self._D = np.eye(4)                                  # a step's displacement
        self._Df = self._D.reshape(-1)
        self._G = np.empty((3, 4))
        Q = self._Q = np.empty((3, 2 * n))
        (self._Qu, self._Qv, self._Qz), (self._Du, self._Dv, self._Dz) = Q[:, :n], Q[:, n:]
        self._Qp = Q[:2, :n]
        #: the projection's own rows (overwritten by the next projection): uv, n, xy (2, N), 1/Z
        self._uv, self._n, self._xy, self._iz = np.empty((2, n)), np.empty((2, n)), np.empty((2, n)), np.empty(n)
        (self._u, self._v), (self._n0, self._n1), (self._x, self._y) = self._uv, self._n, self._xy
        self._tu, self._tv, self._h = np.empty(n), np.empty(n), np.empty(n)

    def __reduce__(self):
        # a copy or a pickle is built afresh: its rows and their views stay one array
        return type(self), self._args

    def set(self, x: np.ndarray) -> None:
        """The pose of the camera state x (6,), m and rad (all of H: a NaN composed onto the
        last frame's pose reaches its last row too)."""
        self.H.reshape(-1)[:] = extrinsic_rows(x)

    def set_pose(self, R: np.ndarray, t: np.ndarray) -> None:
        """The pose R_nc (3, 3), t (3,) m."""
        self.H[...] = np.eye(4)
        self.H[:3, :3] = R.T
        self.H[:3, 3] = -(R.T @ t)

    def compose(self, delta: np.ndarray) -> tuple[float, float, float]:
        """Displace the camera further by delta (6,) (m, rad) in its own axes (camera.compose):
        t' = t + R_nc delta_t and R_nc' = R_nc R(delta_a), so H' = D H with
        D = [[R(delta_a)^T, -R(delta_a)^T delta_t], [0, 1]]. Returns t' (m, floats)."""
        dx, dy, dz = delta[:3].tolist()
        (q00, q01, q02, h0), (q10, q11, q12, h1), (q20, q21, q22, h2), _ = self.H.tolist()
        # t' = t + R delta_t = R (delta_t - h), h = -R^T t; R[i][j] = q[j][i]
        ex, ey, ez = dx - h0, dy - h1, dz - h2
        t = (q00 * ex + q10 * ey + q20 * ez, q01 * ex + q11 * ey + q21 * ez, q02 * ex + q12 * ey + q22 * ez)
        self._Df[:12] = extrinsic_rows(delta)[:12]                  # D: H of delta; last row 0 0 0 1
        np.matmul(self._D, self.H, out=self._H2)
        self.H, self._H2 = self._H2, self.H
        return t

    def state(self) -> tuple[list, list]:
        """The camera state [X, Y, Z, alpha, beta, gamma] (m, rad) of the pose, and R_nc
        (3 x 3), as floats (t = -R_nc h; the angles as :func:`angles`)."""
        (q00, q01, q02, h0), (q10, q11, q12, h1), (q20, q21, q22, h2), _ = self.H.tolist()
        R = [[q00, q10, q20], [q01, q11, q21], [q02, q12, q22]]          # R_nc = (R_nc^T)^T
        t = [-(q00 * h0 + q10 * h1 + q20 * h2), -(q01 * h0 + q11 * h1 + q21 * h2),
             -(q02 * h0 + q12 * h1 + q22 * h2)]
        return t + list(_angles_rows(q20, q01, q11, q21, q22)), R

    def project(self, xy: bool = False) -> Prediction:
        """The sample points' pixels, unit normals (dark -> bright) and, when ``xy``, 1/Z,
        X/Z and Y/Z, from the current pose (:class:`Prediction`). Its arrays are this
        projector's own: the next projection overwrites them. Row by row, each operation on
        whole contiguous rows."""
        np.matmul(self.K4, self.H, out=self._G)
        np.matmul(self._G, self.PH, out=self._Q)   # (3, 2N): K R^T (P - t) (last row Z), K R^T s D
        u, v, iz, tu, tv, h = self._u, self._v, self._iz, self._tu, self._tv, self._h
        # eq. 2.1, 2.2 with eq. 3.1, 3.2: u = u0 + (f' X / Z) / S_x, as (K P)_u / Z
        if xy:
            np.divide(1.0, self._Qz, out=iz)
            np.multiply(self._Qu, iz, out=u)
            np.multiply(self._Qv, iz, out=v)
        else:
            np.divide(self._Qp, self._Qz, out=self._uv)
        # image tangent of each edge, d(u, v) along s D times Z: (K s D)_uv - (u, v) (K s D)_z,
        # its v component negated: (-t_v, t_u) / |t| is the normal, dark -> bright
        np.multiply(u, self._Dz, out=tu)
        np.subtract(self._Du, tu, out=tu)
        np.multiply(v, self._Dz, out=tv)
        np.subtract(tv, self._Dv, out=tv)
        np.hypot(tu, tv, out=h)
        np.divide(tv, h, out=self._n0)
        np.divide(tu, h, out=self._n1)
        if not xy:
            return Prediction(self._uv, self._n, None, None)
        np.subtract(u, self.u0, out=self._x)
        np.multiply(self._x, self.fu_inv, out=self._x)
        np.subtract(v, self.v0, out=self._y)
        np.multiply(self._y, self.fv_inv, out=self._y)
        return Prediction(self._uv, self._n, self._xy, iz)


def homogeneous(PD_t: np.ndarray) -> np.ndarray:
    """(3, 2N) points then directions -> (4, 2N) with the homogeneous row (1 for points, 0
    for directions)."""
    n = PD_t.shape[1] // 2
    return np.ascontiguousarray(np.vstack([PD_t, np.r_[np.ones(n), np.zeros(n)][None, :]]))


def camera_matrix(f: np.ndarray, c: np.ndarray) -> np.ndarray:
    """K (3, 3) px from (f'/S_x, f'/S_y) and (u0, v0), each (2, 1) (CameraModel.K)."""
    (fu,), (fv,) = f.tolist()
    (u0,), (v0,) = c.tolist()
    return np.array([[fu, 0.0, u0], [0.0, fv, v0], [0.0, 0.0, 1.0]])


def predict(PD_t: np.ndarray, orient: np.ndarray, R: np.ndarray, t: np.ndarray,
            f: np.ndarray, c: np.ndarray) -> Prediction:
    """Project the sample points and their edges' directions for camera pose (R, t)
    (:meth:`Projector.project` with a projector built on the spot: for tests and one-off use).

    Parameters
    ----------
    PD_t : np.ndarray
        Shape (3, 2N): the N sample points (m) then their edges' unit directions, nominal
        camera frame, as columns.
    orient : np.ndarray
        Shape (2, N): :func:`normal_signs` of the +-1 that turn (-t_v, t_u) of each image
        tangent t to dark -> bright.
    R, t : np.ndarray
        R_nc (3, 3) and the camera's displacement (3,), m (camera.points_in_displaced_camera).
    f, c : np.ndarray
        (f'/S_x, f'/S_y) and the principal point (u0, v0), px, each shape (2, 1).
    """
    pr = Projector(homogeneous(PD_t), orient, camera_matrix(f, c))
    pr.set_pose(R, t)
    return pr.project(xy=True)


def normal_signs(orient: np.ndarray) -> np.ndarray:
    """(2, N) factors turning (t_v, t_u) into the dark -> bright normal: (-1, +1) times orient (N,) +-1."""
    return np.array([[-1.0], [1.0]]) * orient[None, :]


class JacobianWork:
    """Scratch rows of :func:`edge_jacobian` for N scans and the focal lengths f (2, 1) px,
    made once: W' = (-a, -b, s, -a) and q = (x, y, 1, x), each (4, N), with their views."""

    def __init__(self, n: int, f: np.ndarray):
        self._args = (n, f)
        self.f, self.nf = f, np.ascontiguousarray(np.broadcast_to(-f, (2, n)))
        self.W, self.q, self.T = np.empty((4, n)), np.ones((4, n)), np.empty((3, n))
        W, q = self.W, self.q
        self.W01, self.W2, self.W3, self.W0 = W[:2], W[2], W[3], W[0]
        self.W03, self.W14, self.q01, self.q3, self.q03, self.q14 = W[:3], W[1:], q[:2], q[3], q[:3], q[1:]
        self.T0, self.T1, self.T01 = self.T[0], self.T[1], self.T[:2]

    def __reduce__(self):
        return type(self), self._args                    # built afresh (views of one array)


def edge_jacobian(p: Prediction, f: np.ndarray, out: np.ndarray, work: JacobianWork | None = None) -> np.ndarray:
    """d r_i / d(camera displacement), rows of ``out`` (6, N), px per m and px per rad.

    r_i = n_i . (m_i - p_i): the point sensitivities of eq. 2.9-2.15 (camera.point_jacobian_px)
    at the current camera-frame points, projected on the edge normals n_i, with
    (a, b) = (n_u f'/S_x, n_v f'/S_y), x, y = X/Z, Y/Z and s = a x + b y. In rows of
    w = (a, b, -s) and q = (x, y, 1): the translation rows are -w/Z, the rotation rows the
    components (2, 0, 1) of w x q. ``work``: :class:`JacobianWork` of the same f (else made here).
    """
    w = JacobianWork(out.shape[1], f) if work is None else work
    np.multiply(p.n, w.nf, out=w.W01)                          # -a, -b
    np.multiply(w.W01, p.xy, out=w.T01)
    np.add(w.T0, w.T1, out=w.W2)
    np.negative(w.W2, out=w.W2)                                # s = a x + b y
    np.copyto(w.W3, w.W0)
    np.copyto(w.q01, p.xy)
    np.copyto(w.q3, w.q01[0])
    # eq. 2.9, 2.15: -a/Z, -b/Z; eq. 2.11: (a x + b y)/Z
    np.multiply(w.W03, p.iz, out=out[:3])
    # eq. 2.12: a y - b x; eq. 2.13: a x y + b (1 + y^2); eq. 2.14: -a (1 + x^2) - b x y:
    # w_k q_(k+1) - w_(k+1) q_k for k = 0, 1, 2, with w = -W'
    rot = out[3:]
    np.multiply(w.W14, w.q03, out=rot)
    np.multiply(w.W03, w.q14, out=w.T)
    np.subtract(rot, w.T, out=rot)
    return out


class AxisScans:
    """Index tables of the axis-aligned scans for one image width (module docstring).

    Everything is laid out (W, N): W = 2 reach + 1 pixels of N scans, a scan per column, so
    that the per-pixel work runs along whole rows of N.

    Parameters
    ----------
    is_u : np.ndarray
        Shape (N,), bool: the scan runs along u (a vertical edge), else along v.
    rising : np.ndarray
        Shape (N,), +-1: +1 where the image brightens along +u (or +v) across the edge.
    reach : int
        Half-length of a scan, px.
    cols : int
        Image width, px (the stride of a column scan).
    """

    def __init__(self, is_u: np.ndarray, rising: np.ndarray, reach: int, cols: int):
        self._args = (is_u, rising, reach, cols)
        n, self.reach, self.cols = len(is_u), int(reach), int(cols)
        s = np.arange(-self.reach, self.reach + 1)          # scan coordinates, dark -> bright
        w = self.width = len(s)
        step = (np.where(is_u, 1, self.cols) * rising).astype(np.intp)
        #: flat-index offsets of each scan's W pixels from its centre, (W, N)
        self.off = (s[:, None] * step[None, :]).astype(np.intp)
        # pair j is (s_j, s_j + 1); its priority is W - 1 for the pair nearest the
        # prediction down to 1 for the farthest (the lower s first on a tie), so that the
        # largest priority among a scan's crossings is its nearest one
        order = np.argsort(np.abs(s[:-1] + 0.5), kind="stable")
        prio = np.empty(w - 1, np.intp)
        prio[order] = np.arange(w - 1, 0, -1)
        dt = np.uint8 if w <= 256 else np.int32
        self.prio = np.ascontiguousarray(np.broadcast_to(prio.astype(dt)[:, None], (w - 1, n)))  # (W - 1, N)
        #: by priority (0: no crossing): the flat index of the pair's first row (j N) and
        #: its scan coordinate s_j
        j_of = np.zeros(w, np.intp)
        j_of[prio] = np.arange(w - 1)
        self.jN = j_of * n
        self.s_of = np.zeros(w)
        self.s_of[prio] = s[:-1]
        #: by priority: the pair's boundary s_j + 1/2 (0: no crossing), for integer crossings
        self.s_half = np.where(np.arange(w) > 0, self.s_of + 0.5, 0.0)
        #: the gather (W, N) uint8, made once, and its flat view; the scratch of scan():
        #: its indices, the pixels below the threshold, the dark -> bright pairs (also read
        #: as uint8) and their priorities
        self.px = np.zeros((w, n), np.uint8)
        self.px_flat = self.px.reshape(-1)
        self.idx = np.empty((w, n), np.intp)
        self.below = np.empty((w, n), bool)
        self.below_lo, self.below_hi = self.below[:-1], self.below[1:]
        self.up = np.empty((w - 1, n), bool)
        self.up_u8 = self.up.view(np.uint8)
        self.pr = np.empty((w - 1, n), self.prio.dtype)
        #: flat indices of scan i's pair 0 (rows 0 and 1 of column i), (N, 2)
        self.pair0 = np.stack([np.arange(n), np.arange(n) + n], 1)
        self.uv_flat = np.array([1.0, self.cols])                      # (u, v) -> flat index
        #: pixels moved per scan px along u and v, (2, N)
        self.dir = np.vstack([np.where(is_u, rising, 0.0), np.where(is_u, 0.0, rising)])
        self.is_u = np.asarray(is_u, bool)
        #: scan coordinate times direction sign: each pixel's offset along its axis, (W, N)
        self.along = s[:, None] * np.where(self.is_u, self.dir[0], self.dir[1])[None, :]
        self._frac: dict[float, np.ndarray] = {}
        self._lim: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def __reduce__(self):
        return type(self), self._args                    # built afresh (the gather and its view)

    def frac_table(self, threshold: float) -> np.ndarray:
        """(65536,) the crossing's fraction between a pair's pixels, (threshold - lo) /
        (hi - lo), indexed by lo + 256 hi (the pair's two uint8 read as one '<u2'); 0 for a
        pair that is no dark -> bright crossing (lo < threshold <= hi)."""
        T = self._frac.get(threshold)
        if T is None:
            lo, hi = np.meshgrid(np.arange(256.0), np.arange(256.0))      # T[hi, lo]
            T = np.where((lo < threshold) & (hi >= threshold), (threshold - lo) / np.maximum(hi - lo, 1.0), 0.0)
            T = self._frac[threshold] = T.ravel()
        return T

    def limits(self, rows: int) -> tuple[np.ndarray, np.ndarray]:
        """Image size along and across each scan, px, each (N,)."""
        lim = self._lim.get(rows)
        if lim is None:
            lim = self._lim[rows] = (np.where(self.is_u, self.cols, rows), np.where(self.is_u, rows, self.cols))
        return lim


def _inside(sc: AxisScans, ruv: np.ndarray, rows: int) -> np.ndarray:
    """Per-pair validity (W - 1, N) of scans that reach past the image border (a pair with
    a pixel outside the image finds no crossing); ``ruv`` the rounded centres (2, N)."""
    along, across = np.where(sc.is_u, ruv, ruv[::-1])
    lim_a, lim_x = sc.limits(rows)
    pos = along + sc.along                                            # (W, N) along the axis
    ok = (pos >= 0) & (pos < lim_a) & ((across >= 0) & (across < lim_x))
    return ok[:-1] & ok[1:]


def scan(flat: np.ndarray, rows: int, cols: int, sc: AxisScans, uv: np.ndarray,
         threshold: float, subpixel: bool) -> tuple[np.ndarray, np.ndarray]:
    """Measured edge points along the axis scans centred on the predictions ``uv``.

    One gather of the W x N pixels (W = 2 reach + 1, in scan order); the dark -> bright
    pairs weighted by their priority (nearest the prediction highest), the largest weight
    picks the crossing; sub-pixel by a table of the two pixels' values.

    Parameters
    ----------
    flat : np.ndarray
        The image, (rows * cols,) uint8 (row-major).
    uv : np.ndarray
        Predicted points, (2, N) px, finite.

    Returns
    -------
    m : np.ndarray
        Measured points, (2, N) px (the rounded prediction where none was found).
    found : np.ndarray
        (N,) bool.
    """
    ruv = np.rint(uv)
    (u_lo, v_lo), (u_hi, v_hi) = np.minimum.reduce(ruv, 1).tolist(), np.maximum.reduce(ruv, 1).tolist()
    r = sc.reach
    px = flat.take(np.add(sc.off, (sc.uv_flat @ ruv).astype(np.intp), out=sc.idx), out=sc.px, mode="clip")  # (W, N)
    np.less(px, threshold, out=sc.below)
    np.greater(sc.below_lo, sc.below_hi, out=sc.up)  # first pixel dark, second bright
    pr = np.multiply(sc.up_u8, sc.prio, out=sc.pr)    # their priorities
    inside = u_lo >= r and u_hi < cols - r and v_lo >= r and v_hi < rows - r
    if not inside:
        pr *= _inside(sc, ruv, rows)                                  # a scan reaches out
    best = pr.max(0)                                 # the nearest crossing's priority, 0: none
    found = best > 0
    if subpixel:
        # crossing between the pixels by linear interpolation (found: hi - lo >= 1); with
        # none, pair 0 (no crossing when every pair is inside: fraction 0)
        pair = sc.px_flat.take(sc.jN.take(best)[:, None] + sc.pair0)  # (N, 2) uint8: lo, hi
        off = sc.s_of.take(best) + sc.frac_table(threshold).take(pair.view("<u2")[:, 0])
        if not inside:
            off *= found                             # pair 0 may be a crossing left out
    else:
        off = sc.s_half.take(best)                   # the boundary between the two pixels
    return ruv + sc.dir * off, found


def median(a: np.ndarray) -> float:
    """np.median of a 1-D float array (n,), n >= 1, by one partition in place (``a`` is
    reordered; the result equals np.median's bit for bit)."""
    n = a.shape[0]
    h = n // 2
    if n % 2:
        a.partition(h)
        return float(a[h])
    a.partition((h - 1, h))
    return float((a[h - 1] + a[h]) / 2)


__all__ = ["rotation", "extrinsic_rows", "angles", "normal_signs", "Prediction", "Projector", "homogeneous",
           "camera_matrix", "predict", "edge_jacobian", "JacobianWork", "AxisScans", "scan", "median"]
