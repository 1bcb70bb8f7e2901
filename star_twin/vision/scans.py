"""The fixed scan table (sec. 3.4, fig. 3-5).

Seven scans per edge over the central 5 cm of each of the 12 edges (N = 84). A scan
is a fixed image row (for vertical edges, axis ``u``) or column (horizontal edges,
axis ``v``). Its nominal crossing is where the nominal projection of the edge
crosses that line. Strips are stored dark -> bright, so the search code needs no
per-edge polarity.

Reach. Each scan reaches from its nominal crossing, on each side, as far as the
geometry lets it without meeting another edge: up to half-way to the nearest other
edge that crosses the same image line at the nominal pose (neighbouring scans then
never overlap, and the whole target may shift by that much before a strip holds two
edges), and never past the image border. Strips share one length L = 2 R + 1: R is
the longest reach any scan has on its shorter side (41-55 px at nominal, 55 with the
0.015 rad roll offset; a side with no edge beyond it, the target's outer sides, reaches
R, not the border: more would lengthen every strip and move no lock limit, since the
opposite scan of the same square meets its neighbour first). A scan that reaches
less on one side repeats its last pixel there (``reach_px`` says how far each side
really goes), so the sample coordinates stay ``start_px + step k``. An explicit
``scans.window_px`` (opt-in, absent by default) caps R further.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from star_twin.core.config import FlightConfig
from star_twin.core.errors import ConfigError
from star_twin.vision.camera import CameraModel
from star_twin.vision.target import R_aligned_to_nominal, target_edges


@dataclass(frozen=True)
class ScanTable:
    """Precomputed scans.

    Attributes
    ----------
    edge : np.ndarray
        Edge index (fig. A-1 order) of each scan, shape (N,), int.
    is_u : np.ndarray
        True for scans along u (image rows), shape (N,), bool.
    line_px : np.ndarray
        The fixed row (u scans) or column (v scans), shape (N,), int.
    nominal_px : np.ndarray
        Nominal crossing along the scan axis, shape (N,), px (sub-pixel).
    point_n : np.ndarray
        3-D point of the edge at the nominal crossing, nominal camera frame,
        shape (N, 3), m.
    tangent_px : np.ndarray
        Unit image direction of the edge at the crossing, shape (N, 2).
    flat_index : np.ndarray
        Row-major flat pixel index of each strip sample, shape (N, L), ordered
        dark -> bright; L = 2 R + 1 with R the longest reach (module docstring).
        Samples beyond a scan's own reach repeat the pixel at its end.
    start_px : np.ndarray
        Scan-axis coordinate of strip sample 0, shape (N,), px.
    step : np.ndarray
        +1 or -1: coordinate change per strip sample, shape (N,).
    reach_px : np.ndarray
        How far each scan reaches from its nominal sample (index R of the strip),
        toward the dark end and toward the bright end, shape (N, 2), int px.
    """

    edge: np.ndarray
    is_u: np.ndarray
    line_px: np.ndarray
    nominal_px: np.ndarray
    point_n: np.ndarray
    tangent_px: np.ndarray
    flat_index: np.ndarray
    start_px: np.ndarray
    step: np.ndarray
    reach_px: np.ndarray | None = None

    @property
    def n(self) -> int:
        """Number of scans N."""
        return len(self.edge)

    @property
    def length(self) -> int:
        """Samples per strip L."""
        return self.flat_index.shape[1]

    def strip_coords(self) -> np.ndarray:
        """Scan-axis coordinate of every strip sample, shape (N, L), px."""
        return self.start_px[:, None] + self.step[:, None] * np.arange(self.length)[None, :]


def _crossings(cam: CameraModel, segments: list[tuple[np.ndarray, np.ndarray]], ax: int,
               line: int) -> np.ndarray:
    """Where the image of each 3-D segment (a, b) crosses image line ``line`` (a row when
    ``ax`` = 0, a column when ``ax`` = 1): coordinates along axis ``ax``, px; segments
    parallel to the line or not reaching it are left out."""
    return _crossings_px(_projected(cam, segments), ax, line)


def _projected(cam: CameraModel, segments) -> np.ndarray:
    """The image of each segment's two ends, shape (S, 2, 2) px: [segment, end a/b, (u, v)]."""
    return cam.project(np.array([(a, b) for a, b in segments], float).reshape(-1, 2, 3))


def _crossings_px(ends_px: np.ndarray, ax: int, line: int) -> np.ndarray:
    """:func:`_crossings` from the segments' projected ends (:func:`_projected`): the same
    arithmetic, element by element, on all segments at once."""
    other = 1 - ax
    ua, ub = ends_px[:, 0], ends_px[:, 1]
    da, db = ua[:, other] - line, ub[:, other] - line
    keep = ~((da == db) | (da * db > 0))
    da, db, ua, ub = da[keep], db[keep], ua[keep], ub[keep]
    lam = da / (da - db)
    return ua[:, ax] + lam * (ub[:, ax] - ua[:, ax])


def geometric_reach(cam: CameraModel, segments, ax: int, line: int, nom: float, own: int,
                    sgn: int, ends_px: np.ndarray | None = None) -> tuple[int, int]:
    """(dark side, bright side) reach of one scan from its nominal sample, px.

    Half-way to the nearest other edge crossing the same line at the nominal pose, or
    to the image border; ``own`` is the index of the scan's own edge in ``segments``
    and ``sgn`` (+1 / -1) the direction of increasing brightness along axis ``ax``.
    ``ends_px``: the segments' projected ends (:func:`_projected`), when the caller has them.
    """
    c0 = int(np.rint(nom))
    ends_px = _projected(cam, segments) if ends_px is None else ends_px
    cross = _crossings_px(np.delete(ends_px, own, axis=0), ax, line)
    limit = (cam.cols if ax == 0 else cam.rows) - 1
    up = cross[cross > nom] - nom
    down = nom - cross[cross < nom]
    # short of the half-way point to a neighbour, so two neighbours never share a pixel
    r_up = min(int(np.ceil(nom + up.min() / 2 - c0)) - 1 if up.size else limit, limit - c0)
    r_down = min(int(np.ceil(c0 - (nom - down.min() / 2))) - 1 if down.size else limit, c0)
    return (r_down, r_up) if sgn > 0 else (r_up, r_down)


def build_scan_table(cfg: FlightConfig, cam: CameraModel | None = None) -> ScanTable:
    """Build the scan table for the configuration's nominal pose.

    Raises
    ------
    ConfigError
        When a scan cannot reach one pixel on either side of its nominal crossing.
    """
    cam = cam or CameraModel.from_config(cfg)
    R = R_aligned_to_nominal(cfg)
    n = cfg.samples_per_edge
    w = cfg.window_px                        # None: no cap beyond the geometry
    offs = np.linspace(-cfg.span_m / 2, cfg.span_m / 2, n) if n > 1 else np.zeros(1)
    rows = dict(edge=[], is_u=[], line=[], nom=[], pt=[], tan=[], c0=[], sgn=[], reach=[])
    edges = target_edges(cfg)
    segments = [(R @ e.a, R @ e.b) for e in edges]
    ends_px = _projected(cam, segments)      # every scan's reach looks at the other edges' images
    for k, e in enumerate(edges):
        a, b = segments[k]
        d3 = b - a
        mid = (a + b) / 2
        ua, ub = cam.project(a), cam.project(b)
        tan = (ub - ua) / np.linalg.norm(ub - ua)
        ax = 0 if e.axis == "u" else 1       # coordinate measured along the scan
        other = 1 - ax                       # coordinate fixed by the scan line
        f_other = cam.fv if other == 1 else cam.fu
        c_other = cam.v0 if other == 1 else cam.u0
        for s in offs:
            p = mid + s * d3 / np.linalg.norm(d3)
            line = int(np.rint(cam.project(p)[other]))
            # point of the 3-D edge whose image lies on the scan line:
            # (line - c) Z(lam) = f * P_other(lam), P(lam) = a + lam d3
            q = line - c_other
            lam = (f_other * a[other] - q * a[2]) / (q * d3[2] - f_other * d3[other])
            P = a + lam * d3
            nom = float(cam.project(P)[ax])
            sgn = 1 if e.rising else -1       # |nominal roll| <= 0.5 rad keeps polarity
            limit = cam.cols if ax == 0 else cam.rows
            c0 = int(np.rint(nom))
            r_dark, r_bright = geometric_reach(cam, segments, ax, line, nom, k, sgn, ends_px)
            if w is not None:
                r_dark, r_bright = min(r_dark, w), min(r_bright, w)
            if min(r_dark, r_bright) < 1 or not 0 <= c0 <= limit - 1:
                raise ConfigError(f"{cfg.source}: the scan of edge {e.name} at "
                                  f"{'row' if ax == 0 else 'column'} {line} cannot reach a pixel on "
                                  f"both sides of its edge (reach {r_dark}, {r_bright} px); allowed: "
                                  f"edges at least 2 px apart, inside the {cam.cols}x{cam.rows} image")
            rows["edge"].append(k)
            rows["is_u"].append(ax == 0)
            rows["line"].append(line)
            rows["nom"].append(nom)
            rows["pt"].append(P)
            rows["tan"].append(tan)
            rows["c0"].append(c0)
            rows["sgn"].append(sgn)
            rows["reach"].append((r_dark, r_bright))
    reach = np.array(rows["reach"], dtype=int)
    # strip half-length: the longest reach a scan has on its shorter side (module docstring)
    Rmax = int(reach.min(axis=1).max())
    reach = np.minimum(reach, Rmax)
    j = np.arange(2 * Rmax + 1) - Rmax                 # sample offset from the nominal sample
    idx = []
    for ax_u, line, c0, sgn, (r_dark, r_bright) in zip(rows["is_u"], rows["line"], rows["c0"],
                                                       rows["sgn"], reach):
        # samples beyond the scan's reach repeat its end pixel
        coords = c0 + sgn * np.clip(j, -r_dark, r_bright)
        idx.append(line * cam.cols + coords if ax_u else coords * cam.cols + line)
    sgn = np.array(rows["sgn"], float)
    return ScanTable(
        edge=np.array(rows["edge"]), is_u=np.array(rows["is_u"]), line_px=np.array(rows["line"]),
        nominal_px=np.array(rows["nom"]), point_n=np.array(rows["pt"]),
        tangent_px=np.array(rows["tan"]), flat_index=np.array(idx, dtype=np.intp),
        start_px=np.array(rows["c0"], float) - sgn * Rmax, step=sgn, reach_px=reach)
