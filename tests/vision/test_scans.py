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
    assert R <= cfg.window_px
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


def test_reach_follows_the_geometry():
    """Uncapped, each scan reaches half-way to the nearest other edge on its image line
    (or to the image border): the 83 px gap between squares gives 41 px, the outer
    squares' 91 px width 45 px, the L.left edge 75 px to the left border."""
    import dataclasses
    cfg = dataclasses.replace(BASE, window_px=10_000)           # no cap (bypasses the cap checks)
    scans = build_scan_table(cfg)
    cam = CameraModel.from_config(cfg)
    reach = scans.reach_px.reshape(12, 7, 2)
    assert np.all(reach == reach[:, :1])                       # the same along each edge
    # edge order of fig. A-1; (dark side, bright side)
    fu = cam.fu
    gap = fu * (cfg.square_pitch_m - cfg.square_width_m / 2) / cfg.range_m \
        - fu * (cfg.square_width_m / 2) / (cfg.range_m - cfg.centre_raise_m)
    assert abs(reach[1, 0, 0] - gap / 2) <= 1.5               # L.right: dark side is the gap
    assert abs(reach[0, 0, 1] - fu * cfg.square_width_m / cfg.range_m / 2) <= 1.5    # L.left inward
    left = scans.nominal_px[0]
    assert reach[0, 0, 0] == int(np.rint(left))                # L.left: out to column 0
    # no two scans along the same image line share a pixel, whatever the cap
    for sc in (scans, build_scan_table(BASE)):
        R = int(sc.reach_px.max())
        j = np.arange(sc.length) - R
        inside = (j[None, :] >= -sc.reach_px[:, :1]) & (j[None, :] <= sc.reach_px[:, 1:])
        for is_u in (True, False):
            rows = np.flatnonzero(sc.is_u == is_u)
            px = [set(sc.flat_index[i][inside[i]].tolist()) for i in rows]
            for a in range(len(rows)):
                for b in range(a + 1, len(rows)):
                    if sc.line_px[rows[a]] == sc.line_px[rows[b]]:
                        assert not px[a] & px[b], (rows[a], rows[b])


def test_reach_capped_by_window():
    scans = build_scan_table(BASE)
    assert scans.reach_px.max() == BASE.window_px
    assert scans.reach_px.min() >= 1


def test_target_shift_within_reach_keeps_lock():
    """A camera X or Y shift (body y, z) the reach allows keeps every edge; twice as much
    loses it."""
    from star_twin.vision.estimator import LinearEstimator
    est = LinearEstimator(BASE)
    r = BASE.window_px / est.cam.fu * (BASE.range_m - BASE.centre_raise_m)   # m at the centre square
    for d in (0, 1):
        for sign in (1, -1):
            x = np.zeros(6)
            x[d] = 0.8 * sign * r
            assert est.from_image(render_target(BASE, x)).locked, (d, sign)
            x[d] = 1.6 * sign * r
            assert not est.from_image(render_target(BASE, x)).locked, (d, sign)
