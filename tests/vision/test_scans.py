"""star_twin.vision.scans: the fixed scan table of sec. 3.4."""
from __future__ import annotations

import numpy as np
import pytest

from star_twin.core.config import load_config
from star_twin.twin.synth import render_target
from star_twin.vision.camera import CameraModel
from star_twin.vision.scans import build_scan_table
from star_twin.vision.target import EDGE_NAMES, R_aligned_to_nominal, target_edges

BASE = load_config()


@pytest.fixture(scope="module", params=[0.0, 0.015], ids=lambda r: f"roll{r}")
def setup(request):
    cfg = BASE.with_changes(nominal_roll_rad=request.param)
    cam = CameraModel.from_config(cfg)
    scans = build_scan_table(cfg, cam)
    return cfg, cam, scans, render_target(cfg)


def test_84_scans_7_per_edge(setup):
    _, _, scans, _ = setup
    assert scans.n == 84
    assert len(EDGE_NAMES) == 12
    assert np.bincount(scans.edge, minlength=12).tolist() == [7] * 12
    # fig. A-1 order: edges 0..5 vertical (u scans), 6..11 horizontal (v scans)
    assert scans.is_u.tolist() == [True] * 42 + [False] * 42
    assert list(scans.edge) == sorted(scans.edge)


def test_strips_inside_the_image_on_their_line(setup):
    cfg, cam, scans, _ = setup
    R = int(scans.reach_px.max())
    L = 2 * R + 1
    assert cfg.window_px is None                              # the default: no cap
    assert scans.flat_index.shape == (84, L) and scans.length == L
    assert scans.flat_index.min() >= 0
    assert scans.flat_index.max() < cam.rows * cam.cols
    r, c = np.unravel_index(scans.flat_index, (cam.rows, cam.cols))
    line = np.where(scans.is_u[:, None], r, c)                 # fixed coordinate
    along = np.where(scans.is_u[:, None], c, r)                # scan-axis coordinate
    assert np.all(line == scans.line_px[:, None])
    # within each scan's reach the samples are consecutive pixels; beyond it they
    # repeat the end pixel
    j = np.arange(L) - R
    inside = (j[None, :] >= -scans.reach_px[:, :1]) & (j[None, :] <= scans.reach_px[:, 1:])
    coords = scans.strip_coords()
    np.testing.assert_array_equal(along[inside], coords[inside])
    clipped = scans.start_px[:, None] + scans.step[:, None] * (
        R + np.clip(j[None, :], -scans.reach_px[:, :1], scans.reach_px[:, 1:]))
    np.testing.assert_array_equal(along, clipped)
    assert set(scans.step.tolist()) <= {1.0, -1.0}
    # strip centred on the nominal crossing (to the nearest pixel)
    centre = along[:, R]
    assert np.all(np.abs(centre - scans.nominal_px) <= 0.5 + 1e-9)


def test_scans_on_the_central_span_of_each_edge(setup):
    """Seven scans spread over the central 5 cm of the edge (rounding of the scan line
    to a whole pixel moves a scan by at most half a pixel, ~1 mm at 1 m)."""
    cfg, cam, scans, _ = setup
    R = R_aligned_to_nominal(cfg)
    edges = target_edges(cfg)
    for k in range(12):
        a, b = R @ edges[k].a, R @ edges[k].b
        d = (b - a) / np.linalg.norm(b - a)
        mid = (a + b) / 2
        pts = scans.point_n[scans.edge == k]
        along = (pts - mid) @ d
        off_line = np.linalg.norm((pts - mid) - along[:, None] * d, axis=1)
        assert off_line.max() < 1e-12                           # on the 3-D edge
        assert np.all(np.abs(along) <= cfg.span_m / 2 + 1.5e-3)
        assert along.max() - along.min() == pytest.approx(cfg.span_m, abs=3e-3)
        # the point projects onto the scan line at the nominal crossing
        uv = cam.project(pts)
        sel = scans.edge == k
        ax = 0 if scans.is_u[sel][0] else 1
        np.testing.assert_allclose(uv[:, 1 - ax], scans.line_px[sel], atol=1e-9)
        np.testing.assert_allclose(uv[:, ax], scans.nominal_px[sel], atol=1e-9)


def test_strips_dark_to_bright_on_nominal_image(setup):
    cfg, _, scans, img = setup
    strips = np.take(img.reshape(-1), scans.flat_index).astype(int)
    assert np.all(strips[:, 0] < cfg.threshold)
    assert np.all(strips[:, -1] >= cfg.threshold)
    assert np.all(np.diff(strips, axis=1) >= 0)                  # monotone dark -> bright
    # well inside the black board and the white square at the strip ends
    assert strips[:, 0].max() <= 25 and strips[:, -1].min() >= 230


def test_polarity_from_edge_side(setup):
    _, _, scans, _ = setup
    edges = target_edges(BASE)
    for i in range(scans.n):
        e = edges[scans.edge[i]]
        assert scans.step[i] == (1.0 if e.rising else -1.0)
        # left / top edges of a white square rise along +u / +v
        assert e.rising == (e.name.endswith(".left") or e.name.endswith(".top"))


def _inside(sc):
    """Mask of the samples within each scan's own reach, shape (N, L)."""
    R = (sc.length - 1) // 2
    j = np.arange(sc.length) - R
    return (j[None, :] >= -sc.reach_px[:, :1]) & (j[None, :] <= sc.reach_px[:, 1:])


def test_reach_follows_the_geometry(setup):
    """Each scan reaches half-way to the nearest other edge on its image line: the 83 px
    gap between squares gives 41 px, the outer squares' 91 x 94 px 45 / 46 px, the raised
    centre square's 107 x 110 px 53-55 px. A side with no edge beyond it (the target's
    outer sides) reaches as far as the longest shorter side, R. So 41-55 px at nominal."""
    cfg, cam, scans, _ = setup
    reach = scans.reach_px.reshape(12, 7, 2)
    lo, hi = reach.min(), reach.max()
    assert (lo, hi) == ((41, 54) if cfg.nominal_roll_rad == 0 else (41, 55))
    R = (scans.length - 1) // 2
    assert hi == R == int(scans.reach_px.min(axis=1).max())   # strips as long as the reach, no longer
    fu, fv = cam.fu, cam.fv
    gap = fu * (cfg.square_pitch_m - cfg.square_width_m / 2) / cfg.range_m \
        - fu * (cfg.square_width_m / 2) / (cfg.range_m - cfg.centre_raise_m)
    # edge order of fig. A-1; (dark side, bright side)
    assert abs(reach[1, :, 0].min() - gap / 2) <= 1.5                              # L.right: the gap
    assert abs(reach[0, :, 1].min() - fu * cfg.square_width_m / cfg.range_m / 2) <= 1.5   # L.left inward
    assert abs(reach[10, :, 1].max() - fv * cfg.square_width_m / (cfg.range_m - cfg.centre_raise_m) / 2) <= 1.5
    assert reach[0, :, 0].min() == R                           # L.left outward: 75 px to the border, R used


def test_no_scan_meets_another_edge(setup):
    """Within its reach no scan holds a second edge at the nominal pose: each reach stops
    short of half-way to every other edge crossing its line, and no two scans along the
    same image line share a pixel."""
    from star_twin.vision.scans import _crossings
    cfg, cam, scans, _ = setup
    R = R_aligned_to_nominal(cfg)
    segs = [(R @ e.a, R @ e.b) for e in target_edges(cfg)]
    coords = scans.strip_coords()
    inside = _inside(scans)
    for i in range(scans.n):
        ax = 0 if scans.is_u[i] else 1
        others = _crossings(cam, [s for k, s in enumerate(segs) if k != scans.edge[i]], ax, int(scans.line_px[i]))
        span = coords[i][inside[i]]
        for c in others:                                       # half-way to it, exclusive
            mid = (c + scans.nominal_px[i]) / 2
            assert not (span.min() <= mid <= span.max()) and not (span.min() <= c <= span.max()), (i, c)
    px = [set(scans.flat_index[i][inside[i]].tolist()) for i in range(scans.n)]
    for a in range(scans.n):
        for b in range(a + 1, scans.n):
            if scans.is_u[a] == scans.is_u[b] and scans.line_px[a] == scans.line_px[b]:
                assert not px[a] & px[b], (a, b)


def test_window_px_is_an_opt_in_cap():
    capped = build_scan_table(BASE.with_changes(window_px=23))
    assert capped.reach_px.max() == 23 and capped.length == 47
    assert capped.reach_px.min() >= 1
    assert build_scan_table(BASE).length == 109                 # uncapped, roll 0: R = 54


def test_target_shift_within_reach_keeps_lock():
    """A camera X or Y shift (body y, z) the reach allows keeps every edge; twice as much
    loses it."""
    from star_twin.vision.estimator import LinearEstimator
    est = LinearEstimator(BASE)
    r = 41 / est.cam.fu * (BASE.range_m - BASE.centre_raise_m)   # m: the shortest reach, at the centre square
    for d in (0, 1):
        for sign in (1, -1):
            x = np.zeros(6)
            x[d] = 0.8 * sign * r
            assert est.from_image(render_target(BASE, x)).locked, (d, sign)
            x[d] = 1.6 * sign * r
            assert not est.from_image(render_target(BASE, x)).locked, (d, sign)


def _crossings_one_by_one(cam, segments, ax, line):
    """The reach's crossings as first written: each segment projected and tested on its own."""
    other, out = 1 - ax, []
    for a, b in segments:
        ua, ub = cam.project(a), cam.project(b)
        da, db = ua[other] - line, ub[other] - line
        if da == db or da * db > 0:
            continue
        lam = da / (da - db)
        out.append(ua[ax] + lam * (ub[ax] - ua[ax]))
    return np.array(out)


def test_crossings_of_all_segments_at_once_equal_one_by_one_bit_for_bit(setup):
    """The scan table projects every edge once and crosses all of them per scan line
    (3x faster table, built for every run of a campaign): the same numbers, bit for bit,
    on random segments through the image, parallel, touching and missing ones included."""
    from star_twin.vision.scans import _crossings
    cfg, cam, scans, _ = setup
    rng = np.random.default_rng(5)
    segs = [(np.array([*rng.uniform(-0.5, 0.5, 2), rng.uniform(0.8, 1.2)]),
             np.array([*rng.uniform(-0.5, 0.5, 2), rng.uniform(0.8, 1.2)])) for _ in range(40)]
    segs.append((np.array([0.1, 0.0, 1.0]), np.array([-0.1, 0.0, 1.0])))     # along row v0
    found = 0
    for ax in (0, 1):
        for line in list(range(0, 480, 7)) + [278]:
            want = _crossings_one_by_one(cam, segs, ax, line)
            got = _crossings(cam, segs, ax, line)
            assert got.shape == want.shape and got.tobytes() == want.tobytes(), (ax, line)
            found += want.size
    assert found > 1000                       # most lines cross many of the segments


def _reach_one_by_one(cam, segments, ax, line, nom, own, sgn):
    """One scan's reach as first written (a scalar per scan), for the test below."""
    c0 = int(np.rint(nom))
    cross = _crossings_one_by_one(cam, [s for k, s in enumerate(segments) if k != own], ax, line)
    limit = (cam.cols if ax == 0 else cam.rows) - 1
    up = cross[cross > nom] - nom
    down = nom - cross[cross < nom]
    r_up = min(int(np.ceil(nom + up.min() / 2 - c0)) - 1 if up.size else limit, limit - c0)
    r_down = min(int(np.ceil(c0 - (nom - down.min() / 2))) - 1 if down.size else limit, c0)
    return (r_down, r_up) if sgn > 0 else (r_up, r_down)


@pytest.mark.parametrize("changes", [{}, {"nominal_roll_rad": 0.45}, {"range_m": 6.0}], ids=["nominal", "roll0.45", "far"])
def test_reaches_of_an_edges_scans_at_once_equal_one_scan_at_a_time(changes):
    """The table computes the 7 scans of an edge together: every reach equals the
    scan-by-scan computation (then capped at R, as the table does)."""
    cfg = BASE.with_changes(**changes)
    cam = CameraModel.from_config(cfg)
    scans = build_scan_table(cfg, cam)
    R = R_aligned_to_nominal(cfg)
    edges = target_edges(cfg)
    segs = [(R @ e.a, R @ e.b) for e in edges]
    Rmax = (scans.length - 1) // 2
    for i in range(scans.n):
        e = edges[scans.edge[i]]
        want = _reach_one_by_one(cam, segs, 0 if scans.is_u[i] else 1, int(scans.line_px[i]),
                                 float(scans.nominal_px[i]), int(scans.edge[i]), 1 if e.rising else -1)
        assert tuple(min(r, Rmax) for r in want) == tuple(scans.reach_px[i]), i
