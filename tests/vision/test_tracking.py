"""The chapter-5 tracking estimator and whole-image acquisition (synthetic images)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from star_twin.core.config import load_config
from star_twin.core.frames import camera_state_from_body_state, mount_position
from star_twin.twin.synth import render_target
from star_twin.vision.acquire import acquire, find_squares
from star_twin.vision.camera import compose, points_in_displaced_camera
from star_twin.vision.estimator import ESTIMATORS, LinearEstimator
from star_twin.vision.tracking import TrackingEstimator

CFG = load_config()
MOUNT = mount_position(CFG.camera_body_m)


def _image(x_b, noise=2.0, seed=0):
    return render_target(CFG, camera_state_from_body_state(np.asarray(x_b, float), MOUNT),
                         noise_std=noise, rng=np.random.default_rng(seed))


def test_compose_is_a_displacement_of_the_current_camera():
    rng = np.random.default_rng(3)
    P = rng.uniform(-0.3, 0.3, (20, 3)) + [0, 0, 1.0]
    x, d = rng.uniform(-0.1, 0.1, 6), rng.uniform(-0.05, 0.05, 6)
    twice = points_in_displaced_camera(points_in_displaced_camera(P, x), d)
    np.testing.assert_allclose(points_in_displaced_camera(P, compose(x, d)), twice, atol=1e-12)


def test_accurate_over_the_large_offset_workspace_from_one_image_each():
    """+-6 cm, +-0.06 rad, video noise 2: acquire, then refine; within 2 mm and 2 mrad."""
    rng = np.random.default_rng(42)
    worst = np.zeros(2)
    for k in range(20):
        x_b = np.r_[rng.uniform(-0.06, 0.06, 3), rng.uniform(-0.06, 0.06, 3)]
        e = TrackingEstimator(CFG).from_image(_image(x_b, seed=k))
        assert e.locked and e.acquired, (x_b, e.why)
        err = np.abs(e.state_body - x_b)
        worst = np.maximum(worst, [err[:3].max(), err[3:].max()])
        assert e.edges_found >= 0.9 * e.edges_total and e.residual_px < 0.6
    assert worst[0] < 2e-3 and worst[1] < 2e-3, worst
    # the fixed scans cannot: most of these poses are outside their reach
    lost = sum(not LinearEstimator(CFG).from_image(_image(np.r_[rng.uniform(-0.06, 0.06, 3),
                                                               rng.uniform(-0.06, 0.06, 3)])).locked
               for _ in range(10))
    assert lost >= 5


def test_tracks_a_large_maneuver_image_to_image():
    est = TrackingEstimator(CFG)
    path = [np.array([0.0, 0.15 * s, 0.08 * s, 0, 0, 0.1 * s]) for s in np.linspace(0, 1, 31)]
    path += path[::-1]
    for k, x_b in enumerate(path):
        e = est.from_image(_image(x_b, seed=k))
        assert e.locked, (k, e.why)
        assert e.acquired == (k == 0)                  # acquired once, tracked after
        assert np.abs(e.state_body[:3] - x_b[:3]).max() < 4e-3    # up to 15 cm out: coarser


def test_partial_occlusion_keeps_lock():
    x_b = np.array([0.01, -0.01, 0.005, 0.0, 0.01, -0.01])
    est = TrackingEstimator(CFG)
    clean = est.from_image(_image(x_b))
    assert clean.locked
    # an arm over most of the right square's left edge (edge 2, "R.left"): a dark band
    n = CFG.samples_per_edge
    pts = clean.edges.points_px[2 * n:2 * n + 5]
    (u0, v0), (u1, v1) = pts.min(axis=0), pts.max(axis=0)
    img = _image(x_b, seed=1).copy()
    img[int(v0) - 3:int(v1) + 4, int(u0) - 6:int(u1) + 7] = 20
    e = est.from_image(img)
    assert e.locked, e.why
    assert not e.edges.found[2 * n:2 * n + 5].any()    # the covered scans were dropped
    assert e.edges.found[:2 * n].all()                 # and the others used
    assert np.abs(e.state_body - x_b).max() < 3e-3


def test_no_target_no_lock_and_reacquisition():
    est = TrackingEstimator(CFG)
    blank = np.full((480, 640), 20, np.uint8)
    e = est.from_image(blank)
    assert not e.locked and "acquisition" in e.why and np.all(np.isnan(e.state_body))
    assert acquire(CFG, blank)[0] is None and find_squares(blank, CFG.threshold)[0] is None
    e = est.from_image(_image([0.02, 0, 0, 0, 0, 0]))
    assert e.locked and e.acquired                     # found again with no prior


def test_needs_images_not_strips():
    with pytest.raises(ValueError, match="full images"):
        TrackingEstimator(CFG).from_strips(np.zeros((84, 41), np.uint8))


def test_registered_and_estimate_cli_json_matches_linear(tmp_path, capsys):
    import cv2

    from star_twin.cli import main

    assert ESTIMATORS["tracking"] is TrackingEstimator
    p = tmp_path / "img.png"
    cv2.imwrite(str(p), _image([0.003, 0, 0, 0, 0, 0], noise=0.0))
    rows = {}
    for name in ("linear", "tracking"):
        assert main(["estimate", str(p), "--estimator", name, "--json"]) == 0
        rows[name] = json.loads(capsys.readouterr().out)
    assert set(rows["tracking"]) == set(rows["linear"])
    assert rows["tracking"]["target_locked"] is True
    assert rows["tracking"]["state_body"][0] == pytest.approx(0.003, abs=1e-3)
