"""star_twin.vision.edges: threshold search on strips (sec. 3.4), sub-pixel and integer."""
from __future__ import annotations

import numpy as np
import pytest

from star_twin.core.config import load_config
from star_twin.twin.synth import render_target
from star_twin.vision.camera import CameraModel
from star_twin.vision.edges import EdgeFinder
from star_twin.vision.scans import build_scan_table

CFG = load_config()
CAM = CameraModel.from_config(CFG)
SCANS = build_scan_table(CFG, CAM)
THR = CFG.threshold                 # 128
L = SCANS.length                    # 2 R + 1, R the longest reach
N = SCANS.n                         # 84
#: strip index of sample 23 - R: the ramps and steps below sit where they sat in the
#: +-23 px strips, inside every scan's reach (41 px at least)
C = (L - 1) // 2 - 23


@pytest.fixture(scope="module")
def images():
    rng = np.random.default_rng(7)
    poses = [np.zeros(6), np.array([0.004, -0.003, 0.006, 0.004, -0.005, 0.003])]
    imgs = [render_target(CFG, p) for p in poses]
    imgs.append(render_target(CFG, poses[1], noise_std=3.0, rng=rng))
    return imgs


def _gather_by_hand(img: np.ndarray) -> np.ndarray:
    """Strips read with explicit (row, column) indexing, independent of flat_index; past
    a scan's own reach a strip repeats the pixel at its end."""
    R = (L - 1) // 2
    j = np.clip(np.arange(L)[None, :] - R, -SCANS.reach_px[:, :1], SCANS.reach_px[:, 1:])
    coords = (SCANS.start_px[:, None] + SCANS.step[:, None] * (R + j)).astype(int)
    out = np.empty((N, L), np.uint8)
    for i in range(N):
        if SCANS.is_u[i]:
            out[i] = img[SCANS.line_px[i], coords[i]]
        else:
            out[i] = img[coords[i], SCANS.line_px[i]]
    return out


@pytest.mark.parametrize("subpixel", [True, False])
def test_strips_and_full_frames_identical(images, subpixel):
    f = EdgeFinder(SCANS, THR, subpixel)
    for img in images:
        strips = _gather_by_hand(img)
        np.testing.assert_array_equal(f.strips(img), strips)
        a, b = f.find_in_image(img), f.find(strips)
        np.testing.assert_array_equal(a.found, b.found)
        np.testing.assert_array_equal(a.position_px, b.position_px)   # NaN == NaN here
        assert a.all_found


def test_nominal_edges_at_nominal_positions(images):
    e = EdgeFinder(SCANS, THR, True).find_in_image(images[0])
    assert e.all_found
    # Area-sampled step edges: linear interpolation is biased by up to 0.086 px (see
    # test_subpixel_bias_bound_between); render_target's 8x8 supersampling puts the
    # rendered edge within 1/16 px of the true one; grey rounding and threshold 128 vs the
    # 127.5 mid level add < 0.01 px. Bound: 0.086 + 0.0625 + 0.01 < 0.16 px.
    assert np.abs(e.position_px - SCANS.nominal_px).max() < 0.16
    ei = EdgeFinder(SCANS, THR, False).find_in_image(images[0])
    # integer edges: up to 0.5 px, plus the render's 1/16 px
    assert np.abs(ei.position_px - SCANS.nominal_px).max() <= 0.5 + 0.0625 + 0.01
    assert np.all(np.mod(ei.position_px, 1.0) == 0.5)                 # between two pixels


@pytest.mark.parametrize("level", [0, 20, 127, 128, 235, 255])
def test_blank_image_nothing_found(level):
    img = np.full((CAM.rows, CAM.cols), level, np.uint8)
    for sub in (True, False):
        e = EdgeFinder(SCANS, THR, sub).find_in_image(img)
        assert not e.found.any()
        assert np.isnan(e.position_px).all()
        assert not e.all_found


def _strips(rows: list[list[int]]) -> np.ndarray:
    s = np.zeros((N, L), np.uint8)
    s[:] = [0] * (L // 2) + [255] * (L - L // 2)           # a clean step everywhere
    for i, r in enumerate(rows):
        s[i] = r
    return s


def _binary_by_hand(strip, lo: int, hi: int, nominal: int, thr: int = THR):
    """Sec. 3.4's binary search on one strip, scalar: strip index of the first bright
    sample, or None when the ends do not read dark and bright."""
    if not (strip[lo] < thr <= strip[hi]):
        return None
    mid = nominal
    while hi - lo > 1:
        if strip[mid] >= thr:
            hi = mid
        else:
            lo = mid
        mid = (lo + hi) // 2
    return hi


def test_two_crossings_not_found():
    dark, bright = 10, 240
    pad = L - 33                                                         # patterns drawn for L = 33
    two = [dark] * 8 + [bright] * 5 + [dark] * 6 + [bright] * (14 + pad)  # dark-bright-dark-bright
    spike = [dark] * 20 + [bright] + [dark] * 5 + [bright] * (7 + pad)   # a bright spike before the edge
    dip = [dark] * 10 + [bright] * 10 + [dark] + [bright] * (12 + pad)    # a dark dip after the edge
    inverted = [bright] * 16 + [dark] * (17 + pad)                        # bright -> dark
    starts_bright = [bright] * L
    ends_dark = [dark] * L
    rows = [two, spike, dip, inverted, starts_bright, ends_dark]
    assert all(len(r) == L for r in rows)
    e = EdgeFinder(SCANS, THR, True).find(_strips(rows))
    assert not e.found[:len(rows)].any()
    assert np.isnan(e.position_px[:len(rows)]).all()
    assert e.found[len(rows):].all()                               # the clean steps are found
    # the thesis's binary search reads only its probes: wrong ends are "not found", but
    # several crossings give whichever boundary the probes land on (as on STAR)
    eb = EdgeFinder(SCANS, THR, False).find(_strips(rows))
    assert not eb.found[3:6].any() and np.isnan(eb.position_px[3:6]).all()
    assert eb.found[:3].all() and eb.found[len(rows):].all()
    R = (L - 1) // 2
    for i, r in enumerate(rows[:3]):
        lo, hi = R - SCANS.reach_px[i, 0], R + SCANS.reach_px[i, 1]
        k = _binary_by_hand(np.array(r), lo, hi, R)
        assert _pos_to_s(i, eb.position_px[i]) == k - 0.5


def test_binary_search_matches_scalar_search_on_noisy_images():
    """The vectorised search equals the scalar one of sec. 3.4 on every scan, noise or not,
    and reads from the nominal edge position: a clean step there is found exactly."""
    from star_twin.twin.synth import render_target
    rng = np.random.default_rng(11)
    f = EdgeFinder(SCANS, THR, False)
    R = (L - 1) // 2
    for pose in (np.zeros(6), np.array([0.01, -0.02, 0.015, 0.01, -0.005, 0.008])):
        img = render_target(CFG, pose, noise_std=25.0, rng=rng)
        strips = f.strips(img)
        e = f.find(strips)
        for i in range(N):
            lo, hi = R - SCANS.reach_px[i, 0], R + SCANS.reach_px[i, 1]
            k = _binary_by_hand(strips[i], lo, hi, R)
            if k is None:
                assert not e.found[i]
            else:
                assert e.found[i] and _pos_to_s(i, e.position_px[i]) == k - 0.5


def test_binary_search_probes_only_log2_samples():
    """A strip that is wrong everywhere except the probed samples still gives the
    probed answer: the search looks at ceil(log2 L) + 2 samples, not the whole strip."""
    R = (L - 1) // 2
    target = R + 3                                 # first bright sample
    probes = []
    lo, hi, mid = R - SCANS.reach_px[0, 0], R + SCANS.reach_px[0, 1], R
    probes += [lo, hi]
    while hi - lo > 1:
        probes.append(mid)
        if mid >= target:
            hi = mid
        else:
            lo = mid
        mid = (lo + hi) // 2
    assert len(probes) <= int(np.ceil(np.log2(L))) + 3
    s = np.full((N, L), 128, np.uint8)              # bright everywhere ...
    s[:] = [0] * (L // 2) + [255] * (L - L // 2)
    s[0, :] = 200                                   # scan 0: bright everywhere ...
    for p in probes:                                # ... except where it probes
        s[0, p] = 0 if p < target else 255
    e = EdgeFinder(SCANS, THR, False).find(s)
    assert e.found[0] and _pos_to_s(0, e.position_px[0]) == target - 0.5


def _pos_to_s(i: int, pos: float) -> float:
    """Scan-axis coordinate -> strip sample index."""
    return (pos - SCANS.start_px[i]) / SCANS.step[i]


@pytest.mark.parametrize("slope,crossing", [(16.0, 10.0), (16.0, 10.25), (8.0, 15.625), (20.0, 12.1),
                                            (25.0, 20.88), (10.0, 7.7)])
def test_subpixel_exact_on_linear_ramp(slope, crossing):
    """A brightness ramp linear across the bracketing samples: interpolation is exact."""
    crossing += C
    k = np.arange(L)
    ramp = np.clip(THR + slope * (k - crossing), 0, 255)
    assert np.allclose(ramp, np.rint(ramp), atol=1e-9), "choose ramps with integer samples"
    strips = np.tile(np.rint(ramp).astype(np.uint8), (N, 1))
    e = EdgeFinder(SCANS, THR, True).find(strips)
    assert e.all_found
    for i in range(N):
        assert _pos_to_s(i, e.position_px[i]) == pytest.approx(crossing, abs=1e-12)
    # integer mode: the boundary between the last dark and the first bright pixel
    ei = EdgeFinder(SCANS, THR, False).find(strips)
    k_first = int(np.ceil(crossing))
    for i in range(N):
        assert _pos_to_s(i, ei.position_px[i]) == k_first - 0.5


def _area_sampled_step(p: float, black: int = 28, white: int = 228) -> np.ndarray:
    """An ideal step at strip coordinate p, area-sampled: sample k covers [k-1/2, k+1/2]."""
    k = np.arange(L)
    cover = np.clip(k + 0.5 - p, 0.0, 1.0)
    return black + (white - black) * cover


@pytest.mark.parametrize("p", [10.0, 10.5, 14.0, 17.5, 20.0])
def test_subpixel_exact_for_step_at_centre_or_boundary(p):
    """Black 28, white 228, threshold 128 = mid level: a step on a pixel centre or on a
    pixel boundary gives integer samples and the exact position."""
    p += C
    strip = _area_sampled_step(p)
    assert np.all(strip == np.rint(strip))
    strips = np.tile(strip.astype(np.uint8), (N, 1))
    e = EdgeFinder(SCANS, 128, True).find(strips)
    assert e.all_found
    for i in range(N):
        assert _pos_to_s(i, e.position_px[i]) == pytest.approx(p, abs=1e-12)
    ei = EdgeFinder(SCANS, 128, False).find(strips)
    s_int = _pos_to_s(0, ei.position_px[0])
    assert s_int == (p if p % 1 == 0.5 else p - 0.5)          # integer mode: exact only on boundaries


def test_subpixel_bias_bound_between():
    """Between those points the bias of linear interpolation on an area-sampled step is
    t + 1/(2t) - 3/2 for t = covered fraction of the bright pixel: at most
    sqrt(2) - 3/2 = -0.086 px. Integer edges err by up to 0.5 px."""
    bound = 1.5 - np.sqrt(2.0)
    worst_sub, worst_int = 0.0, 0.0
    f, fi = EdgeFinder(SCANS, 128, True), EdgeFinder(SCANS, 128, False)
    for p in np.linspace(10.0, 11.0, 201) + C:
        # float strips, levels 0 and 256: threshold 128 is the exact mid level, no rounding
        strip = np.tile(_area_sampled_step(p, 0, 256), (N, 1))
        worst_sub = max(worst_sub, abs(_pos_to_s(0, f.find(strip).position_px[0]) - p))
        worst_int = max(worst_int, abs(_pos_to_s(0, fi.find(strip).position_px[0]) - p))
    assert worst_sub == pytest.approx(bound, abs=2e-3)
    assert worst_sub <= bound + 1e-12
    assert worst_int == pytest.approx(0.5, abs=1e-9)
