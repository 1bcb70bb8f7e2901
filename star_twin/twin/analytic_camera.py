"""The analytic strip camera: the twin's navigation camera without a renderer.

It draws only the pixels the flight code reads (the scan strips: 84 x 109 samples,
8,182 distinct pixels with the default scan table), each by the exact area of it that
the projected white squares cover (:func:`star_twin.twin.coverage.run_pieces` and
:func:`~star_twin.twin.coverage.paint_spans`; :func:`~star_twin.twin.coverage.run_coverage` is the
same sum in one call, the tests' reference): the three squares' front faces, the
centre one at its true height, on a black background. The camera model is the MuJoCo
camera's: its pose is MuJoCo's own (``data.cam_xpos``, ``cam_xmat``: the kinematics the
renderer draws), the squares are the scene's geoms where MuJoCo has them
(``geom_xpos``, ``geom_xmat``, ``geom_size``), and the intrinsics and pixel convention are
the flight configuration's (DESIGN.md: pixel (i, j) centred on (i, j)). The grey levels
of the squares and the background come from the scene's materials and lights
(:func:`surface_level`). After that, refraction, blur, gain, offset and noise are the
very functions the MuJoCo camera uses (:mod:`star_twin.twin.video`).

Where it differs from the MuJoCo render: the render's edges are multisampled (on
llvmpipe, 4 samples: a pixel's coverage in quarters), the analytic one's exact; the
video noise has the same distribution and seed source but not the same values (it is
drawn for the strips, not for the whole image). Scenes with anything else in view (the
occluder, water, lamps) it cannot draw: :func:`cannot_draw` says why, and the camera
refuses them.
"""
from __future__ import annotations

from dataclasses import fields

import cv2
import mujoco
import numpy as np

from star_twin.core.errors import UserError
from star_twin.core.ports import Frame
from star_twin.twin.coverage import RunTable, crossed_cover, paint_spans, row_column_table, run_pieces, span_values
from star_twin.twin.plant import Twin
from star_twin.twin.video import blur, blur_margin, draw_noise, refract, snell_remap, video_levels
from star_twin.vision.camera import CameraModel

#: the white squares it draws (front faces), in the order of the scene's geoms
SQUARES = ("square_left", "square_centre", "square_right")
#: the black surfaces behind them (drawn as the background)
BACKGROUND = ("board", "centre_support", "target_stand")
#: PlantParams fields (by prefix) of the optics it does not draw: the scenario's [water],
#: [light], [lens] and [camera] tables (star_twin.twin.optics_tables)
_UNDRAWN_PREFIXES = ("water_", "light_", "lens_", "camera_agc_")
_GRAY = np.array([0.299, 0.587, 0.114])       # OpenCV's RGB -> grey weights


def cannot_draw(scenario) -> str | None:
    """Why the analytic camera cannot fly ``scenario``, or None when it can.

    ``scenario`` is a :class:`star_twin.session.scenario.Scenario` (read for its
    ``occluder`` path and its plant ``params``, where the [water], [light], [lens] and
    [camera] tables land).
    """
    if len(getattr(scenario, "occluder", ())):
        return "it has an [[occluder]] (the analytic camera draws the target only)"
    params = getattr(scenario, "params", None)
    if params is not None:
        for f in fields(params):
            if f.name.startswith(_UNDRAWN_PREFIXES) and getattr(params, f.name) != f.default:
                return f"its [twin] sets {f.name} (the analytic camera does not draw it)"
    return None


def surface_level(model, data, geom: int, normal_w: np.ndarray) -> float:
    """Grey level (0..255, before the video chain) of a flat, matte face of ``geom``.

    MuJoCo's fixed-function model without specular light: emission * rgb plus, per
    active light (and the headlight), ambient * rgb and diffuse * rgb * max(0, n.l),
    clipped to 1 per channel, then OpenCV's grey weights. ``normal_w``: the face's unit
    normal in the world, (3,); the light direction is taken at the geom's centre. Spot
    cones and attenuation are not modelled: the test against the render
    (tests/twin/test_analytic_camera.py) checks the scene's levels.
    """
    mat = model.geom_matid[geom]
    rgb = (model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[geom])[:3].astype(float)
    emission = float(model.mat_emission[mat]) if mat >= 0 else 0.0
    lit = emission * rgb
    for i in range(model.nlight):
        if not model.light_active[i]:
            continue
        if model.light_type[i] == mujoco.mjtLightType.mjLIGHT_DIRECTIONAL:
            to_light = -data.light_xdir[i]
        else:
            to_light = data.light_xpos[i] - data.geom_xpos[geom]
        cos = max(0.0, float(np.dot(normal_w, to_light / max(np.linalg.norm(to_light), 1e-12))))
        lit = lit + rgb * (model.light_ambient[i] + model.light_diffuse[i] * cos)
    if model.vis.headlight.active:
        lit = lit + rgb * np.asarray(model.vis.headlight.ambient)
    return float(255.0 * np.clip(lit, 0.0, 1.0) @ _GRAY)


def square_faces_local(twin: Twin) -> tuple[int, np.ndarray, np.ndarray]:
    """What :func:`faces_camera` needs of the model: the camera's id, the squares' geom ids
    (3,) and their front faces' corners in each geom's frame, shape (3, 4, 3), m."""
    m = twin.model
    local = np.empty((len(SQUARES), 4, 3))
    for k, name in enumerate(SQUARES):
        t, hy, hz = m.geom(name).size
        local[k] = [[-t, -hy, hz], [-t, hy, hz], [-t, hy, -hz], [-t, -hy, -hz]]
    ids = np.array([m.geom(name).id for name in SQUARES])
    return m.camera(twin.lm.names.camera).id, ids, local


def faces_camera(data, cam_id: int, ids: np.ndarray, local: np.ndarray) -> np.ndarray:
    """The squares' front faces in the camera frame, shape (3, 4, 3), m, from MuJoCo's
    kinematics in ``data`` (:func:`square_faces_local` gives ``cam_id``, ``ids``, ``local``).

    Camera frame: X_c right, Y_c down, Z_c along the optical axis (DESIGN.md); MuJoCo's
    camera looks along its -z with y up, so R_wc = cam_xmat diag(1, -1, -1).
    """
    R_wc = data.cam_xmat[cam_id].reshape(3, 3) * _FLIP_YZ
    P_w = data.geom_xpos[ids][:, None, :] + local @ data.geom_xmat[ids].reshape(-1, 3, 3).transpose(0, 2, 1)
    return (P_w - data.cam_xpos[cam_id]) @ R_wc


_FLIP_YZ = np.array([1.0, -1.0, -1.0])


def project_faces(cam: CameraModel, faces_c: np.ndarray, z_min: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Pixel polygons of camera-frame faces (P, V, 3) -> (P, V, 2) px, and which are drawn (P,).

    A face with a corner closer than ``z_min`` (m) along the optical axis is not drawn.
    """
    ok = (faces_c[..., 2] > z_min).all(axis=-1)
    safe = faces_c if ok.all() else np.where(ok[:, None, None], faces_c, np.array([0.0, 0.0, 1.0]))
    return cam.project(safe), ok


def scan_runs(flat: np.ndarray, cols: int, margin: int) -> list[dict]:
    """Bands of pixels to draw for the scans: each scan and ``margin`` px around it (blur).

    A scan whose pixels all lie on one row (or one column), as the scan table's do
    (repeated end pixels included), is drawn as a band of 2 margin + 1 runs along that
    row (column), each L + 2 margin px long from its first pixel less the margin; any
    other scan pixel by pixel (a band of 2 margin + 1 squared pixels round each).

    Parameters
    ----------
    flat : np.ndarray
        Scan table, shape (N, L), row-major flat pixel indices.
    cols : int
        Image width, px.
    margin : int
        Blur reach, px (:func:`star_twin.twin.video.blur_margin`).

    Returns
    -------
    list of dict
        One per group of equal band shape: ``u``, ``v`` (S, A, B) int, the band's image
        coordinates, px; ``swap`` (S,) bool, its runs go along a column; ``at`` (S, L) int,
        where each scan pixel sits along the band's middle run; ``scans`` (S,) which scans
        (for pixel by pixel: (S,) places in the flattened table, and ``at`` (S, 1)).
    """
    flat = np.asarray(flat, np.intp)
    r, c = np.divmod(flat, cols)
    N, L = flat.shape
    horiz = np.all(r == r[:, :1], axis=1)
    vert = np.all(c == c[:, :1], axis=1) & ~horiz
    lines = np.flatnonzero(horiz | vert)
    single = np.flatnonzero(~(horiz | vert))
    a = np.arange(-margin, margin + 1)
    groups = []
    if lines.size:
        sw = vert[lines]
        along = np.where(sw[:, None], r[lines], c[lines])                 # (S, L)
        fixed = np.where(sw, c[lines, 0], r[lines, 0])                     # (S,)
        first = along.min(axis=1) - margin
        run = first[:, None, None] + np.arange(L + 2 * margin)[None, None, :] + 0 * a[None, :, None]
        across = fixed[:, None, None] + a[None, :, None] + 0 * run
        groups.append({"scans": lines, "u": np.where(sw[:, None, None], across, run),
                       "v": np.where(sw[:, None, None], run, across), "swap": sw,
                       "at": along - first[:, None]})
    if single.size:
        idx = np.arange(N * L).reshape(N, L)[single].ravel()            # their places in the table
        rr, cc = np.divmod(flat.ravel()[idx], cols)
        zero = np.zeros((1, a.size, a.size), np.intp)
        groups.append({"scans": idx, "u": cc[:, None, None] + a[None, None, :] + zero,
                       "v": rr[:, None, None] + a[None, :, None] + zero,
                       "swap": np.zeros(idx.size, bool), "at": np.full((idx.size, 1), margin)})
    return groups


def band_runs(u: np.ndarray, v: np.ndarray, swap: np.ndarray, P: int) -> RunTable:
    """The runs of bands of pixels, for :func:`~star_twin.twin.coverage.run_pieces`.

    u, v (S, A, B) int: the bands' pixels, each band row a run along a row (along a column
    where ``swap`` (S,)); each run meets the P squares of :meth:`AnalyticCamera._view`'s
    table, the swapped ones for a column.
    """
    S, A, B = u.shape
    pick = np.repeat(swap.astype(int), A)                                # (S * A,)
    run_v = np.where(swap[:, None], u[:, :, 0], v[:, :, 0]).reshape(-1).astype(float)
    first = np.where(swap[:, None], v[:, :, 0], u[:, :, 0]).reshape(-1)
    return RunTable(pick[:, None] * P + np.arange(P), run_v, first, B)


def rect_runs(c0: int, r0: int, c1: int, r1: int, P: int) -> RunTable:
    """:func:`band_runs` of the rectangle of pixels columns c0..c1 - 1, rows r0..r1 - 1."""
    vv, uu = np.mgrid[r0:r1, c0:c1]
    return band_runs(uu[None], vv[None], np.zeros(1, bool), P)


class AnalyticCamera:
    """The analytic strip camera behind the Camera port (same contract as SimCamera).

    :meth:`grab` gives the scan strips of every frame and, on every ``full_every``-th
    grab (1: always, 0: never), the full image too (drawn the same way, all 640 x 480
    pixels: slow, for people). Without a scan table every grab is a full image.

    Parameters
    ----------
    twin : Twin
        Its scene must hold nothing but the target in view (:func:`cannot_draw`).
    full_every : int

    Raises
    ------
    UserError
        The twin has an occluder path (the analytic camera cannot draw it).
    """

    def __init__(self, twin: Twin, full_every: int = 1):
        if int(full_every) < 0:
            raise ValueError(f"full_every must be >= 0, got {full_every}")
        if len(getattr(twin, "_occluder_path", ())):
            raise UserError("camera analytic: this twin has an occluder path; allowed: the mujoco camera")
        self.twin = twin
        self.full_every = int(full_every)
        self.cam = CameraModel.from_config(twin.cfg)
        self._shape = (self.cam.rows, self.cam.cols)
        centre = twin.model.geom(SQUARES[1]).id
        toward_camera = -twin.data.geom(centre).xmat.reshape(3, 3)[:, 0]       # the faces' normal
        self.white = surface_level(twin.model, twin.data, centre, toward_camera)
        board = mujoco.mj_name2id(twin.model, mujoco.mjtObj.mjOBJ_GEOM, "board")
        self.black = surface_level(twin.model, twin.data, board, toward_camera) if board >= 0 else 0.0
        self._faces = square_faces_local(twin)
        # grey levels of coverage 0 and 1 (as _paraxial rounds any coverage)
        self._levels = tuple(np.rint(self.black + (self.white - self.black) * np.array([0.0, 1.0]))
                             .astype(np.uint8))
        self._span_values: dict = {}                 # paint_spans' values, per number of runs
        cv2.setRNGSeed(int(twin.rng.integers(2**31)))
        self._refract = (snell_remap(twin.cfg, self.cam.cols, self.cam.rows)
                         if twin.params.refraction == "snell" else None)
        self._margin = blur_margin(twin.params.video_blur_px)
        self._flat: np.ndarray | None = None
        self._groups: list = []
        self._whole: dict | None = None
        self._noise = np.empty(0, np.float32)
        self.counter = 0
        self._grabs = 0

    # ------------------------------------------------------------------ drawing
    def _paraxial(self, runs: RunTable, view: np.ndarray) -> np.ndarray:
        """Paraxial grey levels (uint8) of runs of pixels, shape (R, B): ``runs`` from
        :func:`band_runs`, ``view`` the frame's polygon edge table (:meth:`_view`)."""
        f0, f1, q, c = run_pieces(view, runs)
        g0, g1 = self._levels
        vals = self._span_values.get(runs.R)
        if vals is None:
            vals = self._span_values.setdefault(runs.R, span_values(g0, g1, np.uint8, runs.P, runs.R))
        gray = paint_spans(f0, f1, runs.B, vals)
        if q.size:
            # the pixels an edge crosses, where no square covers them wholly
            level = np.rint(self.black + (self.white - self.black) * crossed_cover(q, c, gray.size))
            gray[q] = np.where(gray.take(q) == g1, g1, level.astype(np.uint8))
        return gray.reshape(runs.R, runs.B)

    def _pixels_refracted(self, u, v, view) -> np.ndarray:
        """Grey levels (uint8) after flat-port refraction of pixels u, v (int, (S, A, B)).

        The paraxial image is drawn over the rectangle of render pixels these pixels'
        rays come from (:func:`~star_twin.twin.video.snell_remap`'s maps), then resampled
        by the shared :func:`~star_twin.twin.video.refract`.
        """
        map_u, map_v = self._refract
        rows, cols = self._shape
        su, sv = map_u[v, u], map_v[v, u]
        c0, r0 = max(int(np.floor(su.min())), 0), max(int(np.floor(sv.min())), 0)
        c1, r1 = min(int(np.floor(su.max())) + 2, cols), min(int(np.floor(sv.max())) + 2, rows)
        box = self._paraxial(rect_runs(c0, r0, c1, r1, len(SQUARES)), view)
        S, A, B = u.shape
        out = refract(box, (su - c0).astype(np.float32).reshape(S * A, B),
                      (sv - r0).astype(np.float32).reshape(S * A, B))
        return out.reshape(S, A, B)

    def _draw_group(self, grp: dict, view: np.ndarray) -> np.ndarray:
        """One group's scan pixels before the video chain, (S, L) uint8 (or (S,) pixel by pixel)."""
        m = self._margin
        S, A, B = grp["u"].shape
        if self._refract is None:
            band = self._paraxial(grp["runs"], view)
        else:
            rows, cols = self._shape
            band = self._pixels_refracted(np.clip(grp["u"], 0, cols - 1), np.clip(grp["v"], 0, rows - 1), view)
        if m:
            # the shared blur on the bands stacked one under another: the kernel (radius
            # <= 3 sigma < margin) never reaches from one band's middle row into the next
            band = blur(np.ascontiguousarray(band.reshape(S * A, B)), self.twin.params.video_blur_px)
            band = band.reshape(S, A, B)
        return np.take(band.reshape(-1), grp["take"])

    def _view(self) -> np.ndarray:
        """The frame's projected squares as an edge table of 2 P polygons
        (:func:`~star_twin.twin.coverage.row_column_table`): the P squares in (u, v), then in
        (v, u) (for runs along a column)."""
        return row_column_table(*project_faces(self.cam, faces_camera(self.twin.data, *self._faces)))

    def _strips(self) -> np.ndarray:
        """The scan strips before the video chain, (N, L) uint8."""
        view = self._view()
        if self._whole is not None:                  # one band group, every scan in order
            return self._draw_group(self._whole, view)
        out = np.empty(self._flat.shape, np.uint8)
        for grp in self._groups:
            vals = self._draw_group(grp, view)
            if grp["at"].shape[1] == 1 and out.shape[1] != 1:       # pixel by pixel
                out.reshape(-1)[grp["scans"]] = vals[:, 0]
            else:
                out[grp["scans"]] = vals
        return out

    def render_gray(self, region=None, noise: np.ndarray | None = None) -> np.ndarray:
        """The whole view (or ``region`` (col0, row0, col1, row1), ends exclusive), uint8,
        through the same video chain; ``noise``: that image's noise, None draws a fresh one."""
        rows, cols = self._shape
        c0, r0, c1, r1 = region or (0, 0, cols, rows)
        gray = self._paraxial(rect_runs(0, 0, cols, rows, len(SQUARES)), self._view())
        if self._refract is not None:           # as SimCamera: the whole image, then the region
            gray = refract(gray, *self._refract)
        gray = np.ascontiguousarray(blur(gray, self.twin.params.video_blur_px)[r0:r1, c0:c1])
        if noise is None:
            noise = draw_noise(np.empty((rows, cols), np.float32), self.twin.params)
        if noise is not None:
            noise = noise[r0:r1, c0:c1]
        return video_levels(gray, self.twin.params, noise)

    # ------------------------------------------------------------------ the port
    def set_scan_table(self, flat_index: np.ndarray) -> None:
        """Scan table: row-major flat pixel indices, shape (N, L), int."""
        flat = np.asarray(flat_index, dtype=np.intp)
        rows, cols = self._shape
        if flat.ndim != 2 or flat.size == 0 or flat.min() < 0 or flat.max() >= rows * cols:
            raise ValueError(f"scan table indices must lie in 0..{rows * cols - 1}, shape (N, L)")
        self._flat = flat
        self._groups = scan_runs(flat, cols, self._margin)
        for g in self._groups:   # where each strip pixel sits in its band (S, A, B), flat
            S, A, B = g["u"].shape
            g["take"] = (np.arange(S)[:, None] * A + self._margin) * B + g["at"]
            g["runs"] = band_runs(g["u"], g["v"], g["swap"], len(SQUARES))
        one = self._groups[0] if len(self._groups) == 1 else None
        self._whole = one if (one is not None and one["at"].shape == flat.shape
                              and np.array_equal(one["scans"], np.arange(flat.shape[0]))) else None
        self._noise = np.empty(flat.shape, np.float32)

    def grab(self) -> Frame:
        self.counter += 1
        self._grabs += 1
        t = self.twin.time
        if self._flat is None:
            return Frame(t=t, image=self.render_gray(), counter=self.counter)
        strips = video_levels(self._strips(), self.twin.params, draw_noise(self._noise, self.twin.params))
        img = None
        if self.full_every and (self._grabs - 1) % self.full_every == 0:
            img = self.render_gray()
        return Frame(t=t, image=img, strips=strips, counter=self.counter)

    def close(self) -> None:
        """Nothing to free (no GL context); for the port's users."""
