"""The tracking estimator's array kernels against the straightforward forms they replace."""
from __future__ import annotations

import numpy as np
import pytest

from star_twin.core.config import load_config
from star_twin.core.frames import R_nc_from_angles, angles_from_R_nc, camera_state_from_body_state, mount_position
from star_twin.twin.synth import render_target
from star_twin.vision.camera import CameraModel, points_in_displaced_camera
from star_twin.vision.edgetrack import AxisScans, angles, edge_jacobian, median, predict, rotation, scan
from star_twin.vision.sensitivity import normal_condition, point_jacobian_px, scaled_condition, solve_normal
from star_twin.vision.tracking import TrackingEstimator

CFG = load_config()
CAM = CameraModel.from_config(CFG)


def test_rotation_and_angles_are_the_frames_ones():
    rng = np.random.default_rng(0)
    for a in rng.uniform(-0.6, 0.6, (50, 3)):
        R = rotation(*a)
        np.testing.assert_allclose(R, R_nc_from_angles(*a), atol=2e-16)
        np.testing.assert_allclose(angles(R), angles_from_R_nc(R), atol=1e-15)
        np.testing.assert_allclose(angles(R), a, atol=1e-14)


def test_predict_and_jacobian_match_projection_and_eq_2_9_to_2_15():
    tr = TrackingEstimator(CFG)
    rng = np.random.default_rng(1)
    for _ in range(10):
        x = np.r_[rng.uniform(-0.05, 0.05, 3), rng.uniform(-0.05, 0.05, 3)]
        p = predict(tr._PD_t, tr._orient, rotation(*x[3:]), x[:3], tr._f, tr._c)
        P_c = points_in_displaced_camera(tr.P_n, x)
        np.testing.assert_allclose(p.uv.T, CAM.project(P_c), atol=1e-9)
        # normals: perpendicular to the projected edge (finite difference along it), unit
        ahead = CAM.project(points_in_displaced_camera(tr.P_n + 1e-4 * tr._PD_t[:, tr.n:].T, x))
        t = ahead - p.uv.T
        np.testing.assert_allclose(np.einsum("nk,kn->n", t, p.n) / np.linalg.norm(t, axis=1), 0, atol=1e-6)
        np.testing.assert_allclose(np.hypot(*p.n), 1.0, atol=1e-12)
        A = edge_jacobian(p, tr._f, np.empty((6, tr.n)))
        ref = np.einsum("kn,nkj->jn", p.n, point_jacobian_px(P_c, CAM))
        np.testing.assert_allclose(A, ref, rtol=1e-9, atol=1e-9)


def _scan_reference(img, is_u, rising, reach, uv, threshold, subpixel):
    """One scan at a time, pixel by pixel: the nearest dark -> bright pair (by |s + 1/2|,
    the first in scan order on a tie), outside pixels never part of a pair."""
    rows, cols = img.shape

    def px(ui, vi, along_u, d):
        u, v = (ui + d, vi) if along_u else (ui, vi + d)
        return int(img[v, u]) if 0 <= u < cols and 0 <= v < rows else None

    m, found = np.rint(uv).astype(float), np.zeros(len(is_u), bool)
    for i in range(len(is_u)):
        ui, vi = int(np.rint(uv[0, i])), int(np.rint(uv[1, i]))
        best, step = None, int(rising[i])
        for s in range(-reach, reach):
            lo, hi = px(ui, vi, is_u[i], step * s), px(ui, vi, is_u[i], step * (s + 1))
            if lo is None or hi is None or not (lo < threshold <= hi):
                continue
            if best is None or abs(s + 0.5) < abs(best[0] + 0.5):
                frac = (threshold - lo) / (hi - lo) if subpixel else 0.5
                best = (s, s + frac)
        if best is not None:
            found[i] = True
            m[0 if is_u[i] else 1, i] += rising[i] * best[1]
    return m, found


@pytest.mark.parametrize("reach, rows, cols", [(6, 60, 80), (130, 300, 400)],
                         ids=["reach 6", "reach 130 (int32 priorities)"])
@pytest.mark.parametrize("subpixel", [True, False])
def test_axis_scan_equals_the_pixel_by_pixel_reference(subpixel, reach, rows, cols):
    """Random images (noise, several edges per scan) and scans, some reaching past the
    border: the same crossings, bit for bit. Reach 130 makes a scan 261 px long, past the
    priorities' 8-bit range."""
    rng = np.random.default_rng(2)
    n = 200
    is_u = rng.random(n) < 0.5
    rising = rng.choice([-1.0, 1.0], n)
    sc = AxisScans(is_u, rising, reach, cols)
    for k in range(20):
        img = (rng.random((rows, cols)) < 0.5).astype(np.uint8) * 200 + rng.integers(0, 50, (rows, cols)).astype(np.uint8)
        inner = k % 2 == 0                   # every other image: all scans inside (the fast path)
        lo = reach + 0.5 if inner else -3.0
        uv = np.vstack([rng.uniform(lo, cols - 1 - (lo if inner else -3.0), n),
                        rng.uniform(lo, rows - 1 - (lo if inner else -3.0), n)])
        m, found = scan(img.reshape(-1), rows, cols, sc, uv, 128, subpixel)
        m_ref, found_ref = _scan_reference(img, is_u, rising, reach, uv, 128, subpixel)
        np.testing.assert_array_equal(found, found_ref)
        np.testing.assert_array_equal(m, m_ref)


def test_median_solve_and_condition_match_numpy():
    rng = np.random.default_rng(3)
    for n in (1, 2, 7, 84):
        a = rng.normal(size=n)
        assert median(a.copy()) == np.median(a)
    H = rng.normal(size=(84, 6)) * [0.1, 1, 10, 1, 1, 100]
    N, g = H.T @ H, H.T @ rng.normal(size=84)
    np.testing.assert_allclose(solve_normal(N, g), np.linalg.solve(N, g), rtol=1e-10)
    sc = np.array([2.0] * 3 + [1.0] * 3)
    assert normal_condition(N, np.outer(sc, sc)) == pytest.approx(scaled_condition(H, 2.0), rel=1e-8)
    H[:, 5] = H[:, 4]                                                     # rank-deficient
    assert normal_condition(H.T @ H, np.outer(sc, sc)) > 1e6
    assert solve_normal(-N, g) is None                                    # not positive definite


def test_accuracy_at_least_the_normal_scan_trackers():
    """The axis scans' accuracy over the large-offset workspace: no worse than the normal
    (bilinear) scans they replaced, which gave 0.75 mm / 0.81 mrad at most on the tracking
    benchmark's 40 poses (0.46 mm / 0.53 mrad with axis scans)."""
    mount = mount_position(CFG.camera_body_m)
    rng = np.random.default_rng(0)
    worst = np.zeros(2)
    for k in range(12):
        x_c = camera_state_from_body_state(np.r_[rng.uniform(-0.06, 0.06, 3), rng.uniform(-0.06, 0.06, 3)], mount)
        e = TrackingEstimator(CFG).from_image(render_target(CFG, x_c, noise_std=2.0, rng=rng))
        assert e.locked, e.why
        err = np.abs(e.state_camera - x_c)
        worst = np.maximum(worst, [err[:3].max(), err[3:].max()])
    assert worst[0] < 0.75e-3 and worst[1] < 0.81e-3, worst


def test_corner_jacobian_is_eq_2_9_to_2_15():
    from star_twin.vision.acquire import _jacobian_coefficients, corner_jacobian

    P = np.random.default_rng(4).uniform(-0.3, 0.3, (12, 3)) + [0, 0, 1.2]
    np.testing.assert_allclose(corner_jacobian(P, _jacobian_coefficients(CAM)),
                               point_jacobian_px(P, CAM).reshape(-1, 6), rtol=1e-12, atol=1e-9)


def test_body_translation_from_the_matrix_is_body_state_from_camera_state():
    from star_twin.core.frames import body_state_from_camera_state, body_translation_from_camera_pose

    mount = mount_position(CFG.camera_body_m)
    for x in np.random.default_rng(5).uniform(-0.3, 0.3, (20, 6)):
        np.testing.assert_allclose(body_translation_from_camera_pose(rotation(*x[3:]), x[:3], mount),
                                   body_state_from_camera_state(x, mount)[:3], atol=1e-15)


def test_projector_pose_compose_and_state_are_camera_compose():
    """The tracker's pose matrix H: set from a camera state, composed with a displacement,
    read back as floats: camera.compose's state, the projection of the composed pose, and
    the returned t' (the divergence check's)."""
    from star_twin.vision.camera import compose
    from star_twin.vision.edgetrack import Projector, homogeneous

    tr = TrackingEstimator(CFG)
    pr = Projector(homogeneous(tr._PD_t), tr._orient, CAM.K)
    rng = np.random.default_rng(6)
    for _ in range(20):
        x, d = rng.uniform(-0.08, 0.08, 6), rng.uniform(-0.02, 0.02, 6)
        pr.set(x)
        t_new = pr.compose(d)
        want = compose(x, d)
        state, R = pr.state()
        np.testing.assert_allclose(state, want, atol=1e-14)
        np.testing.assert_allclose(t_new, want[:3], atol=1e-15)
        np.testing.assert_allclose(R, R_nc_from_angles(*want[3:]), atol=1e-15)
        p = pr.project(xy=True)
        np.testing.assert_allclose(p.uv.T, CAM.project(points_in_displaced_camera(tr.P_n, want)), atol=1e-9)


@pytest.mark.parametrize("pitch_deg", [0.0, 3.0])
def test_tracker_body_state_is_frames_body_state(pitch_deg):
    """The verdict's body state (on floats, from the pose matrix) equals
    frames.body_state_from_camera_state of its camera state: the thesis's mount and a
    camera pitched 3 degrees down (C_cb)."""
    from star_twin.core.frames import body_state_from_camera_state

    th = np.radians(pitch_deg)
    cfg = CFG if pitch_deg == 0 else load_config(
        vehicle=CFG.vehicle.with_changes(**{"camera.look_body": [float(np.cos(th)), 0.0, float(np.sin(th))]}))
    mount = mount_position(cfg.camera_body_m)
    rng = np.random.default_rng(7)
    for k in range(3):
        x_b = np.r_[rng.uniform(-0.02, 0.02, 3), rng.uniform(-0.02, 0.02, 3)]
        e = TrackingEstimator(cfg).from_image(render_target(cfg, camera_state_from_body_state(x_b, mount, cfg.C_cb),
                                                            noise_std=2.0, rng=rng))
        assert e.locked, e.why
        np.testing.assert_allclose(e.state_body, body_state_from_camera_state(e.state_camera, mount, cfg.C_cb),
                                   atol=1e-14)
        assert np.abs(e.state_body - x_b).max() < 2e-3


def test_a_copied_or_pickled_tracker_tracks_the_same():
    """The tracker's arrays made once (pose, projection rows, scan gather) and their views
    survive copy.deepcopy and pickle as one array each: the copy refines to the same state."""
    import copy
    import pickle

    x_c = camera_state_from_body_state(np.array([0.02, -0.01, 0.01, 0.01, -0.02, 0.02]), mount_position(CFG.camera_body_m))
    img = render_target(CFG, x_c, noise_std=2.0, rng=np.random.default_rng(8))
    tr = TrackingEstimator(CFG)
    want = tr.refine(img, x_c + 0.003)
    assert want.locked
    for other in (copy.deepcopy(tr), pickle.loads(pickle.dumps(tr))):
        got = other.refine(img, x_c + 0.003)
        np.testing.assert_array_equal(got.state_camera, want.state_camera)
        np.testing.assert_array_equal(got.edges.found, want.edges.found)
