"""Exact pixel coverage (star_twin.twin.coverage) against brute-force supersampling."""
import numpy as np
import pytest

from star_twin.twin.coverage import coverage, edge_table, polygon_edge_array, row_column_table, run_coverage


def supersampled(poly, u, v, n=64):
    """Fraction of n x n sub-pixel centres of pixel (u, v) inside the polygon."""
    from matplotlib.path import Path

    g = (np.arange(n) + 0.5) / n - 0.5
    X, Y = np.meshgrid(u + g, v + g)
    return Path(poly).contains_points(np.c_[X.ravel(), Y.ravel()]).mean()


def random_quad(rng, centre, size):
    ang = np.sort(rng.uniform(0, 2 * np.pi, 4))
    r = size * rng.uniform(0.6, 1.0, 4)
    return centre + np.stack([r * np.cos(ang), r * np.sin(ang)], axis=1)


def test_coverage_is_the_area_and_matches_supersampling():
    rng = np.random.default_rng(0)
    for k in range(6):          # convex ones (the fast path) and any simple ones
        q = (convex_quad if k % 2 else random_quad)(rng, np.array([20.3, 15.7]), 9.0)
        area = 0.5 * abs(np.sum(q[:, 0] * np.roll(q[:, 1], -1) - np.roll(q[:, 0], -1) * q[:, 1]))
        u, v = np.meshgrid(np.arange(45), np.arange(35))
        c = coverage([q], u.ravel(), v.ravel())[0]
        assert c.sum() == pytest.approx(area, rel=1e-12)            # Green's theorem: exact
        assert np.all((c >= 0) & (c <= 1))
        edge = np.flatnonzero((c > 0) & (c < 1))[::7]
        ss = np.array([supersampled(q, u.ravel()[k], v.ravel()[k]) for k in edge])
        assert np.abs(c[edge] - ss).max() < 2.5 / 64                  # supersampling's own error
        # the polygon's sense does not matter
        np.testing.assert_allclose(coverage([q[::-1]], u.ravel(), v.ravel())[0], c, atol=1e-12)


def convex_quad(rng, centre, size):
    ang = np.sort(rng.uniform(0, 2 * np.pi, 4))
    return centre + size * np.stack([np.cos(ang), np.sin(ang)], axis=1)     # on a circle: convex


def test_runs_equal_the_general_coverage():
    rng = np.random.default_rng(1)
    quads = np.stack([convex_quad(rng, np.array([30.0 + 25 * k, 20.0]), 10.0) for k in range(3)])
    R, B = 60, 30
    run_v = rng.integers(5, 36, R).astype(float)
    first = rng.integers(-5, 60, R)
    E, sign = polygon_edge_array(quads)
    sign = np.broadcast_to(sign, (R, 3)).copy()
    sign[::5, 1] = 0                                                  # a polygon left out
    got = run_coverage(np.broadcast_to(E, (R,) + E.shape), sign, run_v, first, B)
    u = first[:, None] + np.arange(B)[None, :]
    per = coverage(list(quads), u.ravel(), np.repeat(run_v, B)).reshape(3, R, B)
    want = np.where(sign.T[:, :, None] != 0, per, 0.0).sum(axis=0)
    np.testing.assert_allclose(got, want, atol=1e-12)
    assert np.count_nonzero((want > 0) & (want < 1)) > 20            # edges were crossed
    assert np.count_nonzero(want == 1) > 100                          # and spans covered


def test_overlapping_polygons_clip_to_one():
    """Spans painted as their union and crossed pixels summed: the coverage of two
    overlapping squares is min(1, the sum of their coverages), pixel for pixel."""
    rng = np.random.default_rng(3)
    quads = np.stack([convex_quad(rng, np.array([30.0, 20.0]), 9.0),
                      convex_quad(rng, np.array([33.0, 21.0]), 8.0)])
    R, B = 40, 50
    run_v = np.arange(R, dtype=float)
    first = np.full(R, 5)
    E, sign = polygon_edge_array(quads)
    got = run_coverage(np.broadcast_to(E, (R,) + E.shape), np.broadcast_to(sign, (R, 2)), run_v, first, B)
    u = first[:, None] + np.arange(B)[None, :]
    per = coverage(list(quads), u.ravel(), np.repeat(run_v, B)).reshape(2, R, B)
    np.testing.assert_allclose(got, np.minimum(per.sum(axis=0), 1.0), atol=1e-12)
    both = per.sum(axis=0) > 1
    assert np.count_nonzero(np.all(per > 0, axis=0)) > 25            # they do overlap
    assert np.count_nonzero(both & (got == 1.0)) > 20                 # a span over the other's
    assert np.count_nonzero(both & (per.max(axis=0) < 1)) > 0         # two crossings summed


def test_row_column_table_is_both_orientations_edge_table():
    """The camera's per-frame table equals edge_table of the polygons as they are and with
    u and v swapped, the orientations times ok (a face left out: its sign 0)."""
    rng = np.random.default_rng(4)
    polys = np.stack([convex_quad(rng, np.array([30.0 + 25 * k, 20.0]), 10.0) for k in range(3)])
    polys[1, 2] = polys[1, 1] + [0.0, 3.0]                            # a vertical edge
    polys[2, 3, 1] = polys[2, 2, 1]                                   # a level edge
    for ok in (np.ones(3, bool), np.array([True, False, True])):
        E, sign = polygon_edge_array(np.stack([polys, polys[..., ::-1]]))
        want = edge_table(E, sign * ok[None, :])
        got = row_column_table(polys, ok)
        assert got.shape == want.shape == (9, 4, 6)
        assert np.array_equal(got, want)                              # the same numbers
