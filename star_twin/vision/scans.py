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
    cross, keep = _line_crossings(_projected(cam, segments), ax, np.array([line]))
    return cross[0][keep[0]]


def _projected(cam: CameraModel, segments) -> np.ndarray:
    """The image of each segment's two ends, shape (S, 2, 2) px: [segment, end a/b, (u, v)]."""
    return cam.project(np.array([(a, b) for a, b in segments], float).reshape(-1, 2, 3))


def _line_crossings(ends_px: np.ndarray, ax: int, lines: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Crossings of the segments' images (projected ends, :func:`_projected`, (S, 2, 2))
    with the image lines ``lines`` (n,) int: along axis ``ax``, px, shape (n, S), and
    whether the segment reaches the line at all (not parallel to it), (n, S) bool."""
    other = 1 - ax
    ua, ub = ends_px[None, :, 0], ends_px[None, :, 1]                 # (1, S, 2)
    da, db = ua[..., other] - lines[:, None], ub[..., other] - lines[:, None]     # (n, S)
    keep = ~((da == db) | (da * db > 0))
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = da / (da - db)
    return ua[..., ax] + lam * (ub[..., ax] - ua[..., ax]), keep


def _reaches(cam: CameraModel, ends_px: np.ndarray, own: int, ax: int, lines: np.ndarray,
             noms: np.ndarray, sgn: int) -> np.ndarray:
    """(dark side, bright side) reaches of scans of one edge from their nominal samples,
    px: scan lines ``lines`` (n,) int, nominal crossings ``noms`` (n,) px -> (n, 2) int.

    Half-way to the nearest other edge crossing the same line at the nominal pose, or to
    the image border; ``own`` is the index of the scans' own edge among the segments
    (``ends_px``, :func:`_projected`) and ``sgn`` (+1 / -1) the direction of increasing
    brightness along axis ``ax``.
    """
    cross, keep = _line_crossings(np.delete(ends_px, own, axis=0), ax, lines)
    nom = noms[:, None]
    up = np.where(keep & (cross > nom), cross - nom, np.inf).min(axis=1)
    down = np.where(keep & (cross < nom), nom - cross, np.inf).min(axis=1)
    c0 = np.rint(noms).astype(int)
    limit = (cam.cols if ax == 0 else cam.rows) - 1
    with np.errstate(invalid="ignore"):
        # short of the half-way point to a neighbour, so two neighbours never share a pixel
        r_up = np.where(np.isfinite(up), np.ceil(noms + up / 2 - c0), limit + 1.0).astype(int) - 1
        r_down = np.where(np.isfinite(down), np.ceil(c0 - (noms - down / 2)), limit + 1.0).astype(int) - 1
    r_up, r_down = np.minimum(r_up, limit - c0), np.minimum(r_down, c0)
    return np.stack([r_down, r_up] if sgn > 0 else [r_up, r_down], axis=1)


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
        # the edge's n scans at once (element by element the arithmetic of one scan)
        ps = mid + offs[:, None] * d3 / np.linalg.norm(d3)
        lines = np.rint(cam.project(ps)[:, other]).astype(int)
        # point of the 3-D edge whose image lies on the scan line:
        # (line - c) Z(lam) = f * P_other(lam), P(lam) = a + lam d3
        q = lines - c_other
        lam = (f_other * a[other] - q * a[2]) / (q * d3[2] - f_other * d3[other])
        Ps = a + lam[:, None] * d3
        noms = cam.project(Ps)[:, ax]
        sgn = 1 if e.rising else -1           # |nominal roll| <= 0.5 rad keeps polarity
        limit = cam.cols if ax == 0 else cam.rows
        for line, nom, P, (r_dark, r_bright) in zip(lines.tolist(), noms.tolist(), Ps,
                                                     _reaches(cam, ends_px, k, ax, lines, noms, sgn).tolist()):
            c0 = int(np.rint(nom))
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
    is_u, line, c0 = np.array(rows["is_u"]), np.array(rows["line"]), np.array(rows["c0"])
    # samples beyond the scan's reach repeat its end pixel
    coords = c0[:, None] + np.array(rows["sgn"])[:, None] * np.clip(j[None, :], -reach[:, :1], reach[:, 1:])
    idx = np.where(is_u[:, None], line[:, None] * cam.cols + coords, coords * cam.cols + line[:, None])
    sgn = np.array(rows["sgn"], float)
    return ScanTable(
        edge=np.array(rows["edge"]), is_u=is_u, line_px=line,
        nominal_px=np.array(rows["nom"]), point_n=np.array(rows["pt"]),
        tangent_px=np.array(rows["tan"]), flat_index=idx.astype(np.intp),
        start_px=np.array(rows["c0"], float) - sgn * Rmax, step=sgn, reach_px=reach)
