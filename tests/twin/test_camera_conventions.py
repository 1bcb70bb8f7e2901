"""MuJoCo's camera against the flight camera model: measured, not assumed."""
import numpy as np
import pytest

from star_twin.core.config import load_config
from star_twin.core.frames import camera_state_from_body_state, mount_position
from star_twin.twin.devices import SimCamera
from star_twin.twin.plant import Twin
from star_twin.vision.camera import points_in_displaced_camera
from star_twin.vision.estimator import LinearEstimator


@pytest.fixture(scope="module")
def rig():
    cfg = load_config()
    tw = Twin(cfg)
    return cfg, tw, SimCamera(tw), LinearEstimator(cfg, subpixel=True)   # conventions to 0.15 px need sub-pixel edges


def analytic_crossings(est, x_c):
    """Exact crossing of each displaced, projected 3-D edge with its fixed scan line."""
    from star_twin.vision.target import R_aligned_to_nominal, target_edges
    cfg = est.cfg
    R = R_aligned_to_nominal(cfg)
    edges = target_edges(cfg)
    out = np.empty(est.scans.n)
    for i in range(est.scans.n):
        e = edges[est.scans.edge[i]]
        a, b = est.cam.project(points_in_displaced_camera(np.stack([R @ e.a, R @ e.b]), x_c))
        line = est.scans.line_px[i]
        if est.scans.is_u[i]:
            out[i] = a[0] + (line - a[1]) * (b[0] - a[0]) / (b[1] - a[1])
        else:
            out[i] = a[1] + (line - a[0]) * (b[1] - a[1]) / (b[0] - a[0])
    return out


def test_mujoco_edges_match_the_analytic_projection(rig):
    cfg, tw, cam, est = rig
    rng = np.random.default_rng(42)
    mount = mount_position(cfg.camera_body_m)
    res = []
    for i in range(21):
        x_b = np.zeros(6) if i == 0 else np.concatenate([rng.uniform(-0.005, 0.005, 3), rng.uniform(-0.005, 0.005, 3)])
        tw.set_body_state(x_b)
        e = est.finder.find_in_image(cam.render_gray())
        assert e.all_found, i
        res.append(e.position_px - analytic_crossings(est, camera_state_from_body_state(x_b, mount)))
    rms = float(np.sqrt(np.mean(np.square(res))))
    assert rms <= 0.15, rms


def test_principal_point_sign_is_what_the_model_says(rig):
    """Shifting the configured principal point moves the MuJoCo image the same way."""
    cfg, _, _, est = rig
    moved = cfg.with_changes(principal_point_px=(cfg.principal_point_px[0] + 4.0, cfg.principal_point_px[1] - 3.0))
    tw = Twin(moved)
    cam = SimCamera(tw)
    e_moved = LinearEstimator(moved, subpixel=True).finder.find_in_image(cam.render_gray())
    e_nom = est.finder.find_in_image(SimCamera(Twin(cfg)).render_gray())
    du = np.mean((e_moved.position_px - e_nom.position_px)[est.scans.is_u])
    dv = np.mean((e_moved.position_px - e_nom.position_px)[~est.scans.is_u])
    assert du == pytest.approx(4.0, abs=0.15) and dv == pytest.approx(-3.0, abs=0.15)


def test_estimator_recovers_body_offsets_from_mujoco_renders(rig):
    cfg, tw, cam, est = rig
    rng = np.random.default_rng(7)
    for _ in range(8):
        x_b = np.concatenate([rng.uniform(-0.005, 0.005, 3), rng.uniform(-0.005, 0.005, 3)])
        tw.set_body_state(x_b)
        e = est.from_image(cam.render_gray())
        assert e.locked
        np.testing.assert_allclose(e.state_body[:3], x_b[:3], atol=1.5e-3)
        np.testing.assert_allclose(e.state_body[3:], x_b[3:], atol=1.5e-3)
