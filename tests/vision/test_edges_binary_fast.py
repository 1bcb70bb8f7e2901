"""The table-walk binary search (star_twin.vision.edges.SearchTree) equals the thesis's
iterative search it replaced, bit for bit, on random strips of any reach."""
from __future__ import annotations

import numpy as np

from star_twin.core.config import load_config
from star_twin.twin.synth import render_target
from star_twin.vision.edges import EdgeFinder
from star_twin.vision.scans import ScanTable, build_scan_table

THR = 128


def _reference_binary(strips, lo0, hi0, nominal, probes, start, step, thr):
    """The iterative search of sec. 3.4 as it was before the table walk (kept verbatim as
    the reference): positions (N,) px with NaN where not found, and found (N,) bool."""
    flat = strips.reshape(-1)
    base = np.arange(strips.shape[0]) * strips.shape[1]
    lo, hi = lo0.copy(), hi0.copy()
    found = (flat.take(base + lo) < thr) & (flat.take(base + hi) >= thr)
    mid = np.full_like(lo, nominal)
    for _ in range(probes + 1):
        open_ = hi - lo > 1
        if not open_.any():
            break
        b = flat.take(base + mid) >= thr
        hi = np.where(open_ & b, mid, hi)
        lo = np.where(open_ & ~b, mid, lo)
        mid = (lo + hi) // 2
    pos = start + step * (hi - 0.5)
    if not found.all():
        pos = np.where(found, pos, np.nan)
    return pos, found


def _table(rng, n: int, R: int) -> ScanTable:
    """A scan table of n scans, strips of 2 R + 1 samples, random reaches 0..R each side."""
    L = 2 * R + 1
    reach = rng.integers(0, R + 1, (n, 2))
    reach[rng.random(n) < 0.1] = R                       # some reach the whole strip
    z = np.zeros(n)
    return ScanTable(edge=np.zeros(n, int), is_u=np.ones(n, bool), line_px=np.zeros(n, int),
                     nominal_px=z, point_n=np.zeros((n, 3)), tangent_px=np.zeros((n, 2)),
                     flat_index=np.zeros((n, L), np.intp),
                     start_px=rng.uniform(-50.0, 640.0, n).round(rng.integers(0, 3)),
                     step=rng.choice([-1, 1], n), reach_px=reach)


def _strips(rng, n: int, L: int) -> np.ndarray:
    """Clean steps at random places, noisy steps, several edges, pure noise, flat strips."""
    k = np.arange(L)[None, :]
    kind = rng.integers(0, 5, n)[:, None]
    edge = rng.integers(-2, L + 2, (n, 1))
    step = np.where(k >= edge, 220, 30)
    noisy = np.clip(step + rng.normal(0, rng.uniform(5, 90, (n, 1)), (n, L)), 0, 255)
    cuts = np.sort(rng.integers(0, L, (n, 4)), axis=1)            # dark/bright bands
    multi = np.where((k >= cuts[:, :1]) ^ (k >= cuts[:, 1:2]) ^ (k >= cuts[:, 2:3]) ^ (k >= cuts[:, 3:]),
                     200, 40)
    noise = rng.integers(0, 256, (n, L))
    flat = np.broadcast_to(rng.integers(0, 256, (n, 1)), (n, L))
    out = np.select([kind == 0, kind == 1, kind == 2, kind == 3], [step, noisy, multi, noise], flat)
    return out.astype(np.uint8)


def _assert_same(e, pos, found):
    np.testing.assert_array_equal(e.found, found)
    # bit for bit: the same float64 words, NaN where not found
    assert e.position_px.dtype == pos.dtype == np.float64
    assert np.array_equal(e.position_px.view(np.int64), pos.view(np.int64))
    assert e.all_found == bool(found.all())


def test_table_walk_equals_iterative_search_bit_for_bit():
    """10,800 random strips (clean, noisy, multi-edge, noise, flat), reaches 0..60 px."""
    rng = np.random.default_rng(2912)
    total, found_any = 0, 0
    for R in (1, 2, 3, 7, 16, 23, 41, 55, 60):
        sc = _table(rng, 120, R)
        f = EdgeFinder(sc, THR, subpixel=False)
        for _ in range(10):
            strips = _strips(rng, sc.n, sc.length)
            pos, found = _reference_binary(strips, f._lo0, f._hi0, f._nominal, f._probes,
                                           sc.start_px, sc.step, THR)
            _assert_same(f.find(strips), pos, found)
            total += sc.n
            found_any += int(found.sum())
    assert total >= 10_000
    assert 0.2 * total < found_any < 0.9 * total          # both outcomes well represented


def test_full_frame_probes_equal_the_strips():
    """On the configuration's scan table, the walk straight on the frame (find_in_image)
    equals the walk on the gathered strips and the iterative search, noisy frames included."""
    cfg = load_config()
    sc = build_scan_table(cfg)
    f = EdgeFinder(sc, cfg.threshold, subpixel=False)
    rng = np.random.default_rng(29)
    for noise in (0.0, 30.0, 90.0):
        x = np.r_[rng.uniform(-0.02, 0.02, 3), rng.uniform(-0.02, 0.02, 3)]
        img = render_target(cfg, x, noise_std=noise, rng=rng)
        strips = f.strips(img)
        pos, found = _reference_binary(strips, f._lo0, f._hi0, f._nominal, f._probes,
                                       sc.start_px, sc.step, cfg.threshold)
        _assert_same(f.find_in_image(img), pos, found)
        _assert_same(f.find(strips), pos, found)
