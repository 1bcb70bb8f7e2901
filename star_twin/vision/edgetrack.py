"""Array kernels of the tracking estimator (:mod:`star_twin.vision.tracking`).

Written for few numpy calls per frame: the tracker runs on 84 scans, where each numpy
call costs about as much as its arithmetic, so every function here works on whole
(N,) rows and fills preallocated arrays.

- :func:`rotation`: R_nc = Ry(gamma) Rx(beta) Rz(alpha) in closed form (the product of
  :func:`star_twin.core.frames.R_nc_from_angles`, multiplied out).
- :func:`predict`: the sample points' pixels, the edges' unit image normals (dark ->
  bright) and the points' camera-frame coordinates, for a camera pose (R_nc, t).
- :func:`edge_jacobian`: d r / d(displacement of the current camera), r the distance
  of a measured point from its predicted edge line, eq. 2.9-2.15 projected on the normal.
- :class:`AxisScans` and :func:`scan`: each scan runs along an image axis (rows for
  the vertical edges, columns for the horizontal ones, as the thesis's scans do),
  +-reach whole pixels about the predicted point, dark to bright; the threshold
  crossing nearest the prediction is taken (sub-pixel by linear interpolation between
  the two pixels, or their boundary). Whole pixels are read: no interpolation of the
  image, one gather per table.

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


def rotation_T(alpha: float, beta: float, gamma: float) -> np.ndarray:
    """R_nc^T of :func:`rotation`, shape (3, 3), C-contiguous."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = _rotation_rows(alpha, beta, gamma)
    return np.array([[r00, r10, r20], [r01, r11, r21], [r02, r12, r22]])


def extrinsic(x: np.ndarray) -> np.ndarray:
    """E = [R_nc^T | -R_nc^T t], shape (3, 4), of the camera state x (6,) (m, rad): it maps
    nominal-camera-frame points (homogeneous, (4, N)) into the displaced camera's frame
    (camera.points_in_displaced_camera: R_nc^T (P_n - t))."""
    X, Y, Z, alpha, beta, gamma = x.tolist()
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = _rotation_rows(alpha, beta, gamma)
    return np.array([[r00, r10, r20, -(r00 * X + r10 * Y + r20 * Z)],
                     [r01, r11, r21, -(r01 * X + r11 * Y + r21 * Z)],
                     [r02, r12, r22, -(r02 * X + r12 * Y + r22 * Z)]])


def compose(E: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """E (3, 4) of the camera displaced further by delta (6,) (m, rad) in its own axes
    (camera.compose): t' = t + R_nc delta_t and R_nc' = R_nc R(delta_a), so
    E' = R(delta_a)^T (E - [0 | delta_t]). Changes ``E``'s last column in place; returns E'."""
    d = delta.tolist()
    E[:, 3] -= delta[:3]
    return rotation_T(d[3], d[4], d[5]) @ E


def pose(E: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R_nc (3, 3), t (3,) m) of an extrinsic matrix E (3, 4) (:func:`extrinsic`)."""
    R = E[:, :3].T
    return R, -(R @ E[:, 3])


def angles(R: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rotation`: (alpha, beta, gamma), rad, shape (3,) (frames.angles_from_R_nc)."""
    (_, _, r02), (r10, r11, r12), (_, _, r22) = R.tolist()
    return np.array([math.atan2(r10, r11), math.asin(min(1.0, max(-1.0, -r12))), math.atan2(r02, r22)])


class Prediction(NamedTuple):
    """Where the edges should be seen from a pose (a tuple: cheap to build).

    uv : pixels of the sample points, (2, N) px.  n : unit image normals, dark -> bright,
    (2, N).  xy : X/Z and Y/Z of the points in the camera frame, (2, N).  iz : 1/Z, (N,) 1/m.
    """

    uv: np.ndarray
    n: np.ndarray
    xy: np.ndarray
    iz: np.ndarray


def project(G: np.ndarray, PH: np.ndarray, orient: np.ndarray, c: np.ndarray | None = None,
            f_inv: np.ndarray | None = None) -> Prediction:
    """Project the sample points and their edges' directions through G = K E (3, 4).

    Parameters
    ----------
    G : np.ndarray
        K [R_nc^T | -R_nc^T t], shape (3, 4): the camera matrix K (px) times :func:`extrinsic`.
    PH : np.ndarray
        Shape (4, 2N): the N sample points (m, homogeneous: last row 1) then their edges'
        unit directions (last row 0), nominal camera frame, as columns.
    orient : np.ndarray
        Shape (2, N): :func:`normal_signs`.
    c, f_inv : np.ndarray, optional
        The principal point (u0, v0) px and (S_x/f', S_y/f'), each (2, 1): given, the
        prediction carries xy (for :func:`edge_jacobian`); else its xy is None.
    """
    n = orient.shape[1]
    Q = G @ PH                       # (3, 2N): K R^T (P - t) (Z in the last row), K R^T D
    iz = 1.0 / Q[2, :n]
    # eq. 2.1, 2.2 with eq. 3.1, 3.2: u = u0 + (f' X / Z) / S_x, as (K P)_u / Z
    uv = Q[:2, :n] * iz
    # image tangent of each edge, d(u, v) along D times Z: (K D)_uv - (u, v) (K D)_z
    tg = Q[:2, n:] - uv * Q[2, n:]
    # unit normal (-t_v, t_u) / |t|, turned dark -> bright: ``orient`` is (2, N), the signs of
    # both components (edgetrack.normal_signs)
    nrm = tg[::-1] * orient
    nrm /= np.hypot(tg[0], tg[1])
    return Prediction(uv, nrm, None if c is None else (uv - c) * f_inv, iz)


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
    (:func:`project` with the tables built on the spot: for tests and one-off use).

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
    E = np.hstack([R.T, -(R.T @ t)[:, None]])
    return project(camera_matrix(f, c) @ E, homogeneous(PD_t), orient, c, 1.0 / f)


def normal_signs(orient: np.ndarray) -> np.ndarray:
    """(2, N) factors turning (t_v, t_u) into the dark -> bright normal: (-1, +1) times orient (N,) +-1."""
    return np.array([[-1.0], [1.0]]) * orient[None, :]


def edge_jacobian(p: Prediction, f: np.ndarray, out: np.ndarray) -> np.ndarray:
    """d r_i / d(camera displacement), rows of ``out`` (6, N), px per m and px per rad.

    r_i = n_i . (m_i - p_i): the point sensitivities of eq. 2.9-2.15 (camera.point_jacobian_px)
    at the current camera-frame points, projected on the edge normals n_i, with
    (a, b) = (n_u f'/S_x, n_v f'/S_y) and x, y = X/Z, Y/Z.
    """
    ab = p.n * f                                               # (2, N): a, b
    x, y = p.xy
    s = np.add.reduce(ab * p.xy, 0)                            # a x + b y
    np.multiply(ab, -p.iz, out=out[:2])                        # eq. 2.9, 2.15: -a/Z, -b/Z
    np.multiply(s, p.iz, out=out[2])                           # eq. 2.11: (a x + b y)/Z
    np.subtract(ab[0] * y, ab[1] * x, out=out[3])              # eq. 2.12: a y - b x
    np.add(s * y, ab[1], out=out[4])                           # eq. 2.13: a x y + b (1 + y^2)
    np.negative(s * x + ab[0], out=out[5])                     # eq. 2.14: -a (1 + x^2) - b x y
    return out


class AxisScans:
    """Index tables of the axis-aligned scans for one image width (module docstring).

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
        n, self.reach, self.cols = len(is_u), int(reach), int(cols)
        s = np.arange(-self.reach, self.reach + 1)          # scan coordinates, dark -> bright
        w = self.width = len(s)
        step = (np.where(is_u, 1, self.cols) * rising).astype(np.intp)
        #: flat-index offsets of each scan's W = 2 reach + 1 pixels from its centre, (N, W)
        self.off = (s[None, :] * step[:, None]).astype(np.intp)
        # pair j is (s_j, s_j + 1); its priority is W - 1 for the pair nearest the
        # prediction down to 1 for the farthest (the lower s first on a tie), so that the
        # largest priority among a scan's crossings is its nearest one
        order = np.argsort(np.abs(s[:-1] + 0.5), kind="stable")
        prio = np.empty(w - 1, np.intp)
        prio[order] = np.arange(w - 1, 0, -1)
        self.prio = prio.astype(np.uint8 if w <= 256 else np.int32)     # (W - 1,)
        #: by priority (0: no crossing): the pair's index j and its scan coordinate s_j
        self.j_of = np.zeros(w, np.intp)
        self.j_of[prio] = np.arange(w - 1)
        self.s_of = np.zeros(w)
        self.s_of[prio] = s[:-1]
        #: flat indices of pair 0's two pixels in the (N, W) gather, (N, 2)
        self.pair_px = (np.arange(n) * w)[:, None] + np.array([0, 1])
        self.uv_flat = np.array([1.0, self.cols])                      # (u, v) -> flat index
        #: pixels moved per scan px along u and v, (2, N)
        self.dir = np.vstack([np.where(is_u, rising, 0.0), np.where(is_u, 0.0, rising)])
        self.is_u = np.asarray(is_u, bool)
        #: scan coordinate times direction sign: each pixel's offset along its axis, (N, W)
        self.along = s[None, :] * np.where(self.is_u, self.dir[0], self.dir[1])[:, None]
        self._frac: dict[float, np.ndarray] = {}
        self._lim: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def frac_table(self, threshold: float) -> np.ndarray:
        """(65536,) the crossing's fraction between a pair's pixels, (threshold - lo) /
        max(hi - lo, 1), indexed by lo + 256 hi (the pair's two uint8 read as one '<u2')."""
        T = self._frac.get(threshold)
        if T is None:
            lo, hi = np.meshgrid(np.arange(256.0), np.arange(256.0))      # T[hi, lo]
            T = self._frac[threshold] = ((threshold - lo) / np.maximum(hi - lo, 1.0)).ravel()
        return T

    def limits(self, rows: int) -> tuple[np.ndarray, np.ndarray]:
        """Image size along and across each scan, px, each (N,)."""
        lim = self._lim.get(rows)
        if lim is None:
            lim = self._lim[rows] = (np.where(self.is_u, self.cols, rows), np.where(self.is_u, rows, self.cols))
        return lim


def _inside(sc: AxisScans, ruv: np.ndarray, rows: int) -> np.ndarray:
    """Per-pair validity (N, W - 1) of scans that reach past the image border (a pair with
    a pixel outside the image finds no crossing); ``ruv`` the rounded centres (2, N)."""
    along, across = np.where(sc.is_u, ruv, ruv[::-1])
    lim_a, lim_x = sc.limits(rows)
    pos = along[:, None] + sc.along                                   # (N, W) along the axis
    ok = (pos >= 0) & (pos < lim_a[:, None]) & ((across >= 0) & (across < lim_x))[:, None]
    return ok[:, :-1] & ok[:, 1:]


def scan(flat: np.ndarray, rows: int, cols: int, sc: AxisScans, uv: np.ndarray,
         threshold: float, subpixel: bool) -> tuple[np.ndarray, np.ndarray]:
    """Measured edge points along the axis scans centred on the predictions ``uv``.

    One gather of the N x W pixels (W = 2 reach + 1, in scan order); the dark -> bright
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
    lo_, hi_ = np.minimum.reduce(ruv, 1), np.maximum.reduce(ruv, 1)
    r = sc.reach
    idx = (sc.uv_flat @ ruv).astype(np.intp)[:, None] + sc.off        # (N, W)
    px = flat.take(idx, mode="clip")
    below = px < threshold
    pr = (below[:, :-1] > below[:, 1:]) * sc.prio    # first pixel dark, second bright: priority
    if not (lo_[0] >= r and hi_[0] < cols - r and lo_[1] >= r and hi_[1] < rows - r):
        pr *= _inside(sc, ruv, rows)                                  # a scan reaches out
    best = np.maximum.reduce(pr, 1)                  # the nearest crossing's priority, 0: none
    found = best > 0
    if subpixel:
        # crossing between the pixels by linear interpolation (found: hi - lo >= 1)
        pair = px.take(sc.pair_px + sc.j_of.take(best)[:, None])      # (N, 2) uint8: lo, hi
        frac = sc.frac_table(threshold).take(pair.view("<u2")[:, 0])
    else:
        frac = 0.5                                   # the boundary between the two pixels
    off = (sc.s_of.take(best) + frac) * found                          # along the scan, px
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


__all__ = ["rotation", "rotation_T", "extrinsic", "compose", "pose", "angles", "normal_signs", "Prediction",
           "project", "homogeneous", "camera_matrix", "predict", "edge_jacobian", "AxisScans", "scan", "median"]
