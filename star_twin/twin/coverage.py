"""Exact area coverage of pixels by polygons (no MuJoCo): pure functions on arrays.

Pixel (column i, row j) is the unit square [i - 0.5, i + 0.5] x [j - 0.5, j + 0.5]
(DESIGN.md's pixel convention: centred on (i, j)). The area of a polygon P inside a box
B = [x0, x1] x [y0, y1] follows from Green's theorem, edge by edge:

    area(P n B) = s * sum_e  integral over x in e, clipped to [x0, x1], of g(y_e(x)) dx

with g(y) = clip(y, y0, y1) - y0 and s = +-1 the polygon's orientation (the sign of
sum_e integral of y dx over the whole polygon). Each edge is one closed-form term, so
the whole computation is a handful of array operations over (pixels, edges), whatever
the polygon's shape or orientation (any simple polygon, convex or not).
"""
from __future__ import annotations

import functools

import numpy as np


def polygon_edges(polygons) -> tuple[np.ndarray, np.ndarray]:
    """Directed edges of closed polygons, with each polygon's orientation sign.

    Parameters
    ----------
    polygons : sequence of array_like
        Each of shape (V, 2): vertices (u, v), px, in order (either sense), V >= 3.

    Returns
    -------
    edges : np.ndarray
        Shape (E, 4): xa, ya, xb, yb of every edge, px.
    owner : np.ndarray
        Shape (E,), int: the polygon of each edge.
    sign : np.ndarray
        Shape (P,): +1 or -1 (0 for a degenerate polygon of no area), the orientation
        factor s above.
    """
    rows, owner, sign = [], [], []
    for p, poly in enumerate(polygons):
        a = np.asarray(poly, float).reshape(-1, 2)
        b = np.roll(a, -1, axis=0)
        rows.append(np.hstack([a, b]))
        owner.append(np.full(len(a), p))
        # integral of y dx around the polygon: -(signed area) in (x right, y up) terms
        sign.append(np.sign(np.sum((b[:, 0] - a[:, 0]) * (a[:, 1] + b[:, 1]) / 2.0)))
    if not rows:
        return np.zeros((0, 4)), np.zeros(0, int), np.zeros(0)
    return np.vstack(rows), np.concatenate(owner), np.asarray(sign, float)


def _G(t: np.ndarray) -> np.ndarray:
    """Antiderivative of g(y0 + t) = clip(t, 0, 1) in t, zero below 0."""
    tp = np.maximum(t, 0.0)
    return np.where(t < 1.0, 0.5 * tp * tp, t - 0.5)


def edge_terms(edges: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Green's-theorem term of every edge for every pixel.

    Parameters
    ----------
    edges : np.ndarray
        Shape (E, 4), px (:func:`polygon_edges`).
    u, v : np.ndarray
        Pixel centres, shape (K,), px.

    Returns
    -------
    np.ndarray
        Shape (K, E), px^2: integral of clip(y, v - 0.5, v + 0.5) - (v - 0.5) dx along
        each edge, its x clipped to [u - 0.5, u + 0.5].
    """
    xa, ya, xb, yb = (edges[:, i][None, :] for i in range(4))
    dxe = xb - xa
    slope = np.divide(yb - ya, dxe, out=np.zeros_like(dxe), where=dxe != 0.0)
    x0 = (u - 0.5)[:, None]
    y0 = (v - 0.5)[:, None]
    xl = np.clip(xa, x0, x0 + 1.0)
    xr = np.clip(xb, x0, x0 + 1.0)
    tl = ya + (xl - xa) * slope - y0          # the edge's height in the box at its ends
    tr = ya + (xr - xa) * slope - y0
    dt = tr - tl
    flat = np.abs(dt) < 1e-9
    # mean of g over the clipped edge: (G(tr) - G(tl)) / (tr - tl), or g itself when level
    mean = np.where(flat, np.clip(0.5 * (tl + tr), 0.0, 1.0),
                    (_G(tr) - _G(tl)) / np.where(flat, 1.0, dt))
    return mean * (xr - xl)


def _convex(a: np.ndarray) -> bool:
    """True when the closed polygon ``a`` (V, 2) is convex (of either sense)."""
    d = np.roll(a, -1, axis=0) - a
    cross = d[:, 0] * np.roll(d, -1, axis=0)[:, 1] - d[:, 1] * np.roll(d, -1, axis=0)[:, 0]
    return bool(np.all(cross >= -1e-12) or np.all(cross <= 1e-12))


def _inward_lines(a: np.ndarray, sign: float) -> np.ndarray:
    """Edge lines of a convex polygon as (nx, ny, -c) rows, unit normals pointing inside.

    ``[u, v, 1] @ lines.T`` is each pixel centre's signed distance from each edge line, px
    (positive inside). Shape (V, 3).
    """
    d = np.roll(a, -1, axis=0) - a
    n = np.stack([-d[:, 1], d[:, 0]], axis=1) * -sign     # inward for either sense
    n /= np.maximum(np.hypot(n[:, 0], n[:, 1]), 1e-300)[:, None]
    return np.hstack([n, -np.sum(n * a, axis=1, keepdims=True)])


#: half a pixel's diagonal, px: a pixel whose centre is farther than this from every
#: edge line of a convex polygon lies wholly inside or wholly outside it
_HALF_DIAGONAL = 0.5 * np.sqrt(2.0) + 1e-9


def coverage(polygons, u, v) -> np.ndarray:
    """Fraction of each pixel that each polygon covers.

    Exact for every pixel. For convex polygons, pixels whose centre lies more than half
    a diagonal inside every edge line (1) or outside one (0) are decided by the signed
    distances alone; only the pixels an edge crosses take the Green's-theorem terms.

    Parameters
    ----------
    polygons : sequence of array_like
        Each (V, 2), px.
    u, v : array_like
        Pixel centres (column, row), shape (K,), px.

    Returns
    -------
    np.ndarray
        Shape (P, K), 0..1 (exact up to rounding).
    """
    polys = [np.asarray(p, float).reshape(-1, 2) for p in polygons]
    edges, owner, sign = polygon_edges(polys)
    u = np.asarray(u, float).ravel()
    v = np.asarray(v, float).ravel()
    out = np.zeros((len(polys), u.size))
    if u.size == 0 or not polys:
        return out
    pts = np.stack([u, v, np.ones_like(u)], axis=1)
    for p, a in enumerate(polys):
        mine = edges[owner == p]
        if sign[p] != 0 and _convex(a):
            d = (pts @ _inward_lines(a, sign[p]).T).min(axis=1)
            out[p] = d >= _HALF_DIAGONAL
            near = np.flatnonzero(np.abs(d) < _HALF_DIAGONAL)
        else:
            near = np.arange(u.size)
        if near.size:
            out[p, near] = sign[p] * edge_terms(mine, u[near], v[near]).sum(axis=1)
    return np.clip(out, 0.0, 1.0)


def polygon_edge_array(polygons) -> tuple[np.ndarray, np.ndarray]:
    """Directed edges of same-size polygons as one array, and their orientations.

    Parameters
    ----------
    polygons : array_like
        Shape (..., V, 2), px (vertices in order, either sense).

    Returns
    -------
    E : np.ndarray
        Shape (..., V, 4): xa, ya, xb, yb of each edge, px.
    sign : np.ndarray
        Shape (...,): the orientation s (module docstring), 0 for no area.
    """
    a = np.asarray(polygons, float)
    b = np.roll(a, -1, axis=-2)
    # s: the sign of the integral of y dx round each polygon
    sign = np.sign(np.sum((b[..., 0] - a[..., 0]) * (a[..., 1] + b[..., 1]), axis=-1))
    return np.concatenate([a, b], axis=-1), sign


#: rows of an edge table (:func:`edge_table`)
#: (the first five are what the extents read: :func:`run_pieces` gathers only those per pair)
_XA, _YA, _DXDY, _YLO, _YHI, _XB, _YB, _SLOPE, _SIGN = range(9)
_EXTENT_ROWS = 5


def edge_table(E: np.ndarray, sign: np.ndarray) -> np.ndarray:
    """Per-edge constants of K same-size convex polygons, for :func:`run_pieces`.

    Parameters
    ----------
    E : np.ndarray
        Edges, shape (..., V, 4), px (:func:`polygon_edge_array`); the leading axes are
        the polygons, K in all.
    sign : np.ndarray
        Their orientations, shape (...); 0 leaves a polygon out.

    Returns
    -------
    np.ndarray
        Shape (9, V, K): xa, ya (px); dx/dy (0 where the edge is level); the edge's
        lowest and highest y, px (+inf and -inf where it is level, or its polygon is left
        out: it crosses no row); xb, yb (px); dy/dx (0 where it is vertical); the
        polygon's orientation s (module docstring).
    """
    V = E.shape[-2]
    xa, ya, xb, yb = np.moveaxis(np.asarray(E, float).reshape(-1, V, 4), 2, 0)    # (K, V) each
    s = np.broadcast_to(np.asarray(sign, float).reshape(-1, 1), xa.shape)
    dx, dy = xb - xa, yb - ya
    level = (dy == 0.0) | (s == 0.0)
    dxdy = np.divide(dx, dy, out=np.zeros_like(dy), where=dy != 0.0)
    ylo = np.where(level, np.inf, np.minimum(ya, yb))
    yhi = np.where(level, -np.inf, np.maximum(ya, yb))
    slope = np.divide(dy, dx, out=np.zeros_like(dx), where=dx != 0.0)
    return np.ascontiguousarray(np.stack([xa, ya, dxdy, ylo, yhi, xb, yb, slope, s]).transpose(0, 2, 1))


#: (source, component) of every row of :func:`row_column_table` for runs along rows
#: (the polygons as they are) and along columns (u and v swapped); sources: 0 a (the
#: edge's start), 1 b (its end), 2 the ratios (dx/dy, dy/dx), 3 lowest, 4 highest
#: coordinate, 5 the orientation
_ROWS = ((0, 0), (0, 1), (2, 0), (3, 1), (4, 1), (1, 0), (1, 1), (2, 1), (5, 0))
_COLUMNS = ((0, 1), (0, 0), (2, 1), (3, 0), (4, 0), (1, 1), (1, 0), (2, 0), (5, 1))


@functools.lru_cache(maxsize=8)
def _row_column_index(P: int, V: int) -> tuple[np.ndarray, np.ndarray]:
    """Flat indices into the (6, P, V, 2) sources of :func:`row_column_table`, (9, V, 2 P),
    and each vertex's next one, (V,)."""
    src = np.arange(6 * P * V * 2).reshape(6, P, V, 2)
    rows = [np.concatenate([src[a, :, :, c].T, src[b, :, :, d].T], axis=1)
            for (a, c), (b, d) in zip(_ROWS, _COLUMNS)]
    out = np.stack(rows), np.roll(np.arange(V), -1)
    for a in out:
        a.setflags(write=False)
    return out


def row_column_table(polys: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """:func:`edge_table` of P convex polygons (P, V, 2) px, twice: first as they are (for
    runs along rows), then with u and v swapped (runs along columns); ``ok`` (P,) bool:
    False leaves a polygon out. Returns (9, V, 2 P); the same numbers as
    ``edge_table(*polygon_edge_array(np.stack([polys, polys[..., ::-1]])))`` with the
    orientations times ``ok``.
    """
    P, V, _ = polys.shape
    index, after = _row_column_index(P, V)
    src = np.empty((6, P, V, 2))
    a, b, ratio, low, high, s = src[0], src[1], src[2], src[3], src[4], src[5]
    a[...] = polys
    a.take(after, axis=1, out=b)
    d = b - a                                                    # (dx, dy) of every edge
    # the orientation: the sign of the integral of y dx round each polygon; swapped, of x dy
    np.multiply(np.sign(np.add.reduce(d * (a + b)[..., ::-1], axis=1)), ok[:, None], out=s[:, 0])
    s[:, 1:] = s[:, :1]
    zero = d == 0.0
    ratio[...] = 0.0
    np.divide(d, d[..., ::-1], out=ratio, where=~zero[..., ::-1])     # dx/dy and dy/dx
    level = zero                                                 # crosses no run (or left out)
    if not s[:, 0].all():
        level = zero | (s[:, :1] == 0.0)[..., ::-1]
    np.minimum(a, b, out=low)
    np.maximum(a, b, out=high)
    low[level] = np.inf
    high[level] = -np.inf
    return src.reshape(-1).take(index)


class RunTable:
    """The fixed part of :func:`run_pieces` for a set of runs (a scan table's: built once).

    Run r is the B pixels (first[r] + b, run_v[r]), b = 0..B-1, and meets the polygons
    ``kk[r]`` of an edge table.

    Parameters
    ----------
    kk : np.ndarray
        Each run's P polygons, indices into an edge table's K, shape (R, P), int.
    run_v : np.ndarray
        Row (pixel centre v) of each run, shape (R,), px.
    first : np.ndarray
        Column (pixel centre u) of each run's first pixel, shape (R,), px, int.
    B : int
        Pixels per run.
    """

    def __init__(self, kk: np.ndarray, run_v: np.ndarray, first: np.ndarray, B: int):
        kk = np.asarray(kk, np.intp)
        R, P = kk.shape
        self.R, self.P, self.B = R, P, int(B)
        # every array runs over the (polygon, run) pairs, flat (P R,): long inner loops
        self.kk = kk.T.reshape(-1)
        r = np.tile(np.arange(R), P)
        run_v = np.asarray(run_v, float).reshape(R)[r]
        first = np.asarray(first, float).reshape(R)[r]
        self.y = np.stack([run_v - 0.5, run_v + 0.5])[:, None, :]        # the band's edges (2, 1, P R)
        self.first = first
        # per piece of crossed pixels (the starts of [f1, t1), then of [t0, f0)): its
        # polygon, run's flat offset, first pixel's u and v
        self.pieces = np.tile(np.stack([self.kk, r * self.B, first, run_v]).astype(float), 2)


#: where the four extents (:func:`_extents`) put their pixel bounds, relative to the
#: run's first pixel x: b = ceil(x + 1/2) for f0 (the first pixel wholly inside) and t1
#: (past the last one touched), b = floor(x - 1/2) + 1 for f1 (past the last one wholly
#: inside) and t0 (the first one touched); pixel b is the box [b - 1/2, b + 1/2]
_HALF = np.array([-0.5, -0.5, 0.5, 0.5])[:, None]
#: far outside any run, px: an extent the band misses (finite, so that it casts to int)
_FAR = 1e9


def _extents(g: np.ndarray, y: np.ndarray) -> np.ndarray:
    """x-extents of each run's convex polygons in its row's band [v - 0.5, v + 0.5].

    g (5, V, Q): edge-table rows of the Q (polygon, run) pairs' polygons; y (2, 1, Q) the
    bands' edges, px. Returns (4, Q), px: the highest x where the polygon spans the band's
    whole height, the lowest x it reaches in the band (crossings of the band's edges, and
    its vertices inside), the highest x it reaches, the lowest x where it spans the whole
    height. Where the band misses it: +-_FAR (far outside, empty).
    """
    xa, ya = g[_XA], g[_YA]
    V, Q = xa.shape
    # the candidates: each edge's crossing of the band's two edges, and each vertex
    # (an edge's start) inside the band; (3, V, Q) values and whether each counts
    x = np.empty((3, V, Q))
    np.add(xa, (y - ya) * g[_DXDY], out=x[:2])
    x[2] = xa
    use = np.empty((3, V, Q), bool)
    np.logical_and(g[_YLO] <= y, y <= g[_YHI], out=use[:2])
    np.logical_and(ya >= y[0], ya <= y[1], out=use[2])
    lo = _min(np.where(use, x, _FAR), axis=1)                          # (3, Q)
    hi = _max(np.where(use, x, -_FAR), axis=1)
    out = np.empty((4, Q))
    np.minimum(hi[0], hi[1], out=out[0])
    _min(lo, axis=0, out=out[1])
    _max(hi, axis=0, out=out[2])
    np.maximum(lo[0], lo[1], out=out[3])
    return out


_min, _max = np.minimum.reduce, np.maximum.reduce


def _terms(g: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """:func:`edge_terms` of each pixel's own polygon, summed over its edges.

    g (9, V, M): the rows of :func:`edge_table` of each pixel's polygon; u, v (M,) pixel
    centres, px -> (M,), px^2 (the edges' terms summed in edge order).
    """
    x0 = u - 0.5
    xlr = np.minimum(np.maximum(g[_XA:_XB + 1:_XB - _XA], x0), x0 + 1.0)   # (2, V, M): the clipped ends
    tlr = g[_YA] + (xlr - g[_XA]) * g[_SLOPE] - (v - 0.5)              # the edge's height there
    tl, tr = tlr[0], tlr[1]
    dt = tr - tl
    flat = np.abs(dt) < 1e-9
    G = _G(tlr)
    # mean of g over the clipped edge: (G(tr) - G(tl)) / (tr - tl), or g itself when level
    mean = np.where(flat, np.minimum(np.maximum(0.5 * (tl + tr), 0.0), 1.0),
                    (G[1] - G[0]) / np.where(flat, 1.0, dt))
    return np.add.reduce(mean * (xlr[1] - xlr[0]), axis=0)


def run_pieces(tab: np.ndarray, runs: RunTable) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """White coverage of runs of pixels along rows, in pieces: wholly covered spans, and
    the exact area of each pixel an edge crosses.

    Per run and polygon, the polygon's x-extents on the run's upper and lower pixel
    boundary give the pixels it covers wholly (a span) and those it misses; only the
    pixels in between (about two per crossing edge) take the exact Green's-theorem terms.

    Parameters
    ----------
    tab : np.ndarray
        :func:`edge_table` (or :func:`row_column_table`) of K convex polygons, (9, V, K).
    runs : RunTable
        R runs of B pixels, P of the polygons each.

    Returns
    -------
    f0, f1 : np.ndarray
        The wholly covered span [f0, f1) of each polygon and run, shape (P, R), int.
    q : np.ndarray
        The crossed pixels, flat indices into (R, B), shape (M,), int (a pixel twice where
        two polygons cross it).
    c : np.ndarray
        Their coverage by that polygon, 0..1, shape (M,).
    """
    B = runs.B
    w = _extents(tab[:_EXTENT_ROWS].take(runs.kk, axis=2), runs.y)
    w -= runs.first
    w += _HALF
    np.floor(w[:2], out=w[:2])
    w[:2] += 1.0
    np.ceil(w[2:], out=w[2:])
    np.minimum(np.maximum(w[1:3], 0.0, out=w[1:3]), B, out=w[1:3])   # t0, t1 within the run
    T = w.astype(np.intp)
    f1, t0, t1, f0 = T[0], T[1], T[2], T[3]
    np.maximum(t1, t0, out=t1)                                        # empty: the band misses it
    np.minimum(np.maximum(f0, t0), t1, out=f0)
    np.minimum(np.maximum(f1, f0), t1, out=f1)
    # the pixels an edge crosses: [f1, t1) and [t0, f0) of each polygon and run
    n = (T[2:] - T[:2]).reshape(-1)
    end = np.add.accumulate(n)
    M = int(end[-1])
    f0, f1 = f0.reshape(runs.P, runs.R), f1.reshape(runs.P, runs.R)
    if M == 0:
        return f0, f1, np.zeros(0, np.intp), np.zeros(0)
    # each crossed pixel's piece (its polygon, run, first pixel), and its place in the piece
    pos = np.concatenate([runs.pieces, T[:2].reshape(1, -1) - (end - n)]).repeat(n, axis=1)
    b = pos[4] + np.arange(M)                                         # along the run, from its start
    g = tab.take(pos[0].astype(np.intp), axis=2)
    c = g[_SIGN, 0] * _terms(g, pos[2] + b, pos[3])
    return f0, f1, (pos[1] + b).astype(np.intp), np.minimum(np.maximum(c, 0.0), 1.0)


def paint_spans(f0: np.ndarray, f1: np.ndarray, B: int, vals: np.ndarray) -> np.ndarray:
    """Runs of B values: the union of each run's spans [f0, f1) (P, R) painted ``vals[1]``,
    the rest ``vals[0]``; ``vals`` from :func:`span_values`. Returns (R * B,), run r at r * B."""
    P, R = f0.shape
    # the spans in order along the run, each cut to what the ones before it leave uncovered
    key = f0 * (B + 1) + f1
    key.sort(axis=0)
    a, b = np.divmod(key, B + 1)
    ends = np.empty((2 * P + 2, R), np.intp)                          # 0, s_0, e_0, s_1, e_1 ..., B
    ends[0] = 0
    ends[-1] = B
    np.maximum.accumulate(b, axis=0, out=ends[2:-1:2])
    np.maximum(a, ends[0:-2:2], out=ends[1:-1:2])
    return vals.repeat((ends[1:] - ends[:-1]).T.reshape(-1))


def span_values(lo, hi, dtype, P: int, R: int) -> np.ndarray:
    """What :func:`paint_spans` repeats: lo, hi, lo, ... lo (2 P + 1 per run), R runs."""
    return np.tile(np.resize(np.array([lo, hi], dtype), 2 * P + 1), R)


def crossed_cover(q: np.ndarray, c: np.ndarray, size: int) -> np.ndarray:
    """Coverage of the crossed pixels ``q`` (M,) of :func:`run_pieces`: the sum of the
    polygons' ``c`` (M,) on each (in order), at most 1; shape (M,). ``size``: R * B."""
    # bincount sums each pixel's contributions in their order in q, from zero (polygon-major;
    # with the three separate squares no pixel has more than two, so the sum is exact either way)
    return np.minimum(np.bincount(q, c, size).take(q), 1.0)


def run_coverage(E: np.ndarray, sign: np.ndarray, run_v: np.ndarray, first: np.ndarray, B: int) -> np.ndarray:
    """White coverage of runs of pixels along rows: the sum over non-overlapping convex polygons.

    Run r is the B pixels (first[r] + b, run_v[r]), b = 0..B-1 (:func:`run_pieces`).
    Equals the sum of :func:`coverage` over the polygons (tested). A strip along a column
    is a run along a row with u and v swapped, in the polygons too; so each run carries
    its own polygons.

    Parameters
    ----------
    E : np.ndarray
        Each run's convex polygons' edges, shape (R, P, V, 4), px
        (:func:`polygon_edge_array`).
    sign : np.ndarray
        Their orientations, shape (R, P); 0 leaves a polygon out.
    run_v : np.ndarray
        Row (pixel centre v) of each run, shape (R,), px.
    first : np.ndarray
        Column (pixel centre u) of each run's first pixel, shape (R,), px, int.
    B : int
        Pixels per run.

    Returns
    -------
    np.ndarray
        Shape (R, B), 0..1 (clipped where polygons would overlap).
    """
    R, P = np.shape(sign)
    f0, f1, q, c = run_pieces(edge_table(E, sign), RunTable(np.arange(R * P).reshape(R, P), run_v, first, B))
    out = paint_spans(f0, f1, B, span_values(0.0, 1.0, float, P, R))
    if q.size:
        out[q] = np.maximum(out.take(q), crossed_cover(q, c, R * B))
    return out.reshape(R, B)
