"""The MJCF files: named elements, agreement with the flight configuration, warnings."""
import numpy as np
import pytest

from star_twin.core.config import load_config
from star_twin.core.frames import mount_position
from star_twin.twin.model import (MODELS, REQUIRED, ModelError, check_names, compile_file, load_model,
                                  principal_pixel_mujoco)
from star_twin.twin.params import PlantParams

import mujoco


@pytest.fixture(scope="module")
def cfg():
    return load_config()


def test_files_agree_with_flight_configuration(cfg):
    """The model files as written hold the configuration's numbers (one source of truth)."""
    m = compile_file(MODELS / "scene.xml")
    cam = m.camera("nav_camera")
    np.testing.assert_allclose(m.cam_pos[cam.id], mount_position(cfg.camera_body_m))
    np.testing.assert_allclose(m.cam_resolution[cam.id], cfg.resolution_px)
    np.testing.assert_allclose(m.cam_sensorsize[cam.id], np.multiply(cfg.resolution_px, cfg.pixel_scale_m), rtol=1e-5)
    ppx, ppy = principal_pixel_mujoco(cfg)
    np.testing.assert_allclose(m.cam_intrinsic[cam.id],
                               [cfg.f_prime_m, cfg.f_prime_m, ppx * cfg.pixel_scale_m[0], ppy * cfg.pixel_scale_m[1]],
                               rtol=1e-5)
    for i in range(8):
        s = m.site(f"thruster_{i + 1}")
        np.testing.assert_allclose(m.site_pos[s.id], cfg.thruster_positions_body_m[i], atol=1e-9)
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, m.site_quat[s.id])
        np.testing.assert_allclose(R.reshape(3, 3)[:, 2], cfg.thruster_axes_body[i], atol=1e-9)
    h = cfg.square_width_m / 2
    for name, y, x_face in (("square_left", cfg.square_pitch_m, 0.0), ("square_right", -cfg.square_pitch_m, 0.0),
                            ("square_centre", 0.0, -cfg.centre_raise_m)):
        g = m.geom(name)
        np.testing.assert_allclose(m.geom_size[g.id][1:], [h, h])
        np.testing.assert_allclose(m.geom_pos[g.id][1:], [y, 0.0])
        assert m.geom_pos[g.id][0] - m.geom_size[g.id][0] == pytest.approx(x_face, abs=1e-9)
    b = m.body("star")
    p_nom = load_model(cfg).p_nom_w
    np.testing.assert_allclose(m.body_pos[b.id], p_nom, atol=1e-9)


def test_load_model_applies_a_changed_configuration(cfg):
    other = cfg.with_changes(camera_body_m=(0.4, 0.3, 0.35), principal_point_px=(320.0, 240.0))
    lm = load_model(other)
    cam = lm.model.camera(lm.names.camera)
    np.testing.assert_allclose(cam.pos, [0.4, 0.3, -0.35])
    assert lm.model.cam_intrinsic[cam.id][2] == pytest.approx((319.5 - 320.0) * other.pixel_scale_m[0])


@pytest.mark.parametrize("name", ["star.xml", "target.xml", "scene.xml"])
def test_every_scene_file_steps_one_second_without_warning(name):
    m = compile_file(MODELS / name)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    for _ in range(int(1.0 / m.opt.timestep)):
        if m.nu:
            d.ctrl[:8] = rng.normal(0.0, 30.0, 8)     # noisy thrust
        mujoco.mj_step(m, d)
    assert all(w.number == 0 for w in d.warning), [mujoco.mjtWarning(i).name for i, w in enumerate(d.warning) if w.number]
    assert np.all(np.isfinite(d.qpos))


def test_every_element_is_named():
    m = compile_file(MODELS / "scene.xml")
    for kind, n in (("body", m.nbody), ("geom", m.ngeom), ("site", m.nsite), ("actuator", m.nu),
                    ("sensor", m.nsensor), ("camera", m.ncam), ("light", m.nlight)):
        for i in range(1 if kind == "body" else 0, n):     # body 0 is the world
            assert getattr(m, kind)(i).name, f"unnamed {kind} {i}"


def test_malformed_model_names_the_file(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body name='x'><geom type='nonsense'/></body></worldbody></mujoco>")
    with pytest.raises(ModelError, match="bad.xml"):
        compile_file(bad)


def test_missing_named_element_is_named(tmp_path):
    m = compile_file(MODELS / "target.xml")
    with pytest.raises(ModelError, match="missing body named 'star'"):
        check_names(m, "target.xml", REQUIRED)


def test_control_period_must_be_a_multiple_of_the_physics_step(cfg):
    from star_twin.core.errors import ConfigError
    with pytest.raises(ConfigError, match="integer multiple"):
        load_model(cfg, PlantParams(physics_dt=0.003))
