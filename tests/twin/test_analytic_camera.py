"""The analytic strip camera against the MuJoCo render (noise off: the comparison is geometric)."""
import itertools
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from star_twin.core.config import load_config
from star_twin.core.errors import UserError
from star_twin.core.frames import camera_state_from_body_state, mount_position
from star_twin.twin.analytic_camera import AnalyticCamera, cannot_draw
from star_twin.twin.devices import SimCamera
from star_twin.twin.params import PlantParams
from star_twin.twin.plant import Twin
from star_twin.vision.estimator import LinearEstimator
from tests.twin.test_camera_conventions import analytic_crossings

DATA = Path(__file__).parent / "data"

#: 5 x 5 x 3 body offsets: y and z over +-1.5 cm, three attitudes (roll offset, pitch, yaw)
#: and x. Wider, a scan near a corner runs along the square's other edge, where no edge
#: position is defined (a grey ramp over many pixels, in either camera).
GRID = [np.array([x, y, z, *att]) for y, z, (x, *att) in itertools.product(
    np.linspace(-0.015, 0.015, 5), np.linspace(-0.015, 0.015, 5),
    [(0.0, 0.015, 0.0, 0.0), (0.02, 0.0, 0.01, -0.01), (-0.02, -0.01, -0.01, 0.01)])]


def pair(params=None):
    cfg = load_config()
    tw = Twin(cfg, params or PlantParams())
    return cfg, tw, SimCamera(tw, full_every=0), AnalyticCamera(tw, full_every=0)


def edges_both(tw, sim, ana, finder, x_b):
    tw.set_body_state(x_b)
    return finder.find(sim.grab().strips), finder.find(ana.grab().strips)


def test_edges_match_the_render_over_a_pose_grid():
    cfg, tw, sim, ana = pair()
    sub = LinearEstimator(cfg, subpixel=True).finder
    thesis = LinearEstimator(cfg, subpixel=False).finder
    for cam in (sim, ana):
        cam.set_scan_table(sub.scans.flat_index)
    d, same, n = [], 0, 0
    for x_b in GRID:
        m, a = edges_both(tw, sim, ana, sub, x_b)
        assert np.array_equal(m.found, a.found)
        d.extend((a.position_px - m.position_px)[a.found])
        tw.set_body_state(x_b)                       # the integer (thesis) edges, same frames
        mi, ai = thesis.find(sim.grab().strips), thesis.find(ana.grab().strips)
        assert np.array_equal(mi.found, ai.found)
        di = ai.position_px[ai.found] - mi.position_px[mi.found]
        assert np.abs(di).max() <= 1.0                 # a pixel near 50 % coverage may flip
        same += np.count_nonzero(di == 0)
        n += np.count_nonzero(mi.found)
    rms = float(np.sqrt(np.mean(np.square(d))))
    print(f"analytic - MuJoCo sub-pixel edges over {len(GRID)} poses: rms {rms:.3f} px; "
          f"integer edges identical {same}/{n}")
    assert len(d) >= 0.9 * len(GRID) * sub.scans.n
    assert rms < 0.1
    # MuJoCo's multisampling (4 samples on llvmpipe) rounds a pixel's coverage to
    # quarters: a pixel the edge splits near half-and-half reads either side of the
    # threshold; measured 88 % identical (5555/6300)
    assert same >= 0.85 * n
    sim.close()


def test_analytic_strips_hold_the_exact_projection():
    """Area coverage is exact: along a strip that crosses one straight edge, the bright
    area (the sum of the coverages) puts the edge where the projection does, to rounding."""
    cfg, tw, sim, ana = pair(PlantParams(video_gain=1.0, video_offset=0.0))
    est = LinearEstimator(cfg, subpixel=True)
    sc = est.scans
    ana.set_scan_table(sc.flat_index)
    errs = []
    for x_b in GRID[::6]:
        tw.set_body_state(x_b)
        cover = ana.grab().strips.astype(float) / 255.0
        want = analytic_crossings(est, camera_state_from_body_state(x_b, mount_position(cfg.camera_body_m)))
        pos = np.where(sc.is_u[:, None], sc.flat_index % cfg.resolution_px[0], sc.flat_index // cfg.resolution_px[0])
        for i in range(sc.n):
            k = np.unique(pos[i], return_index=True)[1]          # repeated end pixels once
            c = cover[i, k]
            if np.count_nonzero((c > 0.002) & (c < 0.998)) > 2:  # a corner: more than one edge
                continue
            bright = c.sum()
            e = pos[i, k].max() + 0.5 - bright if sc.step[i] > 0 else pos[i, k].min() - 0.5 + bright
            errs.append(e - want[i])
    assert len(errs) > 0.9 * sc.n * len(GRID[::6])
    assert np.abs(errs).max() < 0.01, np.abs(errs).max()     # rounding to grey levels only
    sim.close()


def test_levels_and_full_image_match_the_render():
    cfg, tw, sim, ana = pair(PlantParams(video_gain=1.0, video_offset=0.0))
    tw.set_body_state([0.0, 0.01, -0.005, 0.015, 0.0, 0.0])
    m, a = sim.render_gray().astype(int), ana.render_gray().astype(int)
    assert (ana.white, ana.black) == (pytest.approx(255.0), pytest.approx(0.0))
    assert set(np.unique(m)) >= {0, 255}
    assert np.mean(m != a) < 0.01                    # only edge pixels differ
    assert np.abs(m - a).max() <= 64                 # one of the 4 multisamples (llvmpipe), at most
    sim.close()


@pytest.mark.parametrize("params", [PlantParams(video_blur_px=1.2),
                                    PlantParams(refraction="snell"),
                                    PlantParams(refraction="snell", video_blur_px=0.8)],
                         ids=["blur", "snell", "snell+blur"])
def test_blur_and_refraction_through_the_shared_chain(params):
    cfg, tw, sim, ana = pair(params)
    fi = LinearEstimator(cfg, subpixel=True).finder
    for cam in (sim, ana):
        cam.set_scan_table(fi.scans.flat_index)
    d = []
    for x_b in GRID[::12]:
        m, a = edges_both(tw, sim, ana, fi, x_b)
        assert np.array_equal(m.found, a.found)
        d.extend((a.position_px - m.position_px)[a.found])
    rms = float(np.sqrt(np.mean(np.square(d))))
    assert rms < 0.1, rms
    # and the strips equal a full image's (the band layout of the blur is exact)
    img = ana.render_gray()
    s = ana.grab().strips.astype(int)
    assert np.abs(np.take(img.reshape(-1), fi.scans.flat_index).astype(int) - s).max() <= 1
    sim.close()


def test_it_refuses_what_it_cannot_draw():
    cfg = load_config()
    tw = Twin(cfg)
    tw.set_occluder_path(np.array([[0.0, 0.0, 0.0], [10.0, 0.1, 0.0]]))
    with pytest.raises(UserError, match="occluder"):
        AnalyticCamera(tw)
    from star_twin.session.scenario import load_scenario

    assert "occluder" in cannot_draw(load_scenario("occlusion"))
    assert cannot_draw(load_scenario("x_step")) is None
    # the optics tables of issue 28: water, the lamp, the day pool's caustics
    for name in ("murky", "night_pool", "day_pool"):
        assert "water_" in cannot_draw(load_scenario(name))
    for field, value in (("light_lamp", 1.4), ("light_caustic_contrast", 0.25), ("lens_vignetting", 4.0),
                         ("lens_distortion", (-0.05, 0, 0, 0, 0)), ("camera_agc_target", 128.0)):
        sc = SimpleNamespace(occluder=np.zeros((0, 3)), params=PlantParams(**{field: value}))
        assert field in cannot_draw(sc)


#: Poses (body offsets) and plant variants of the golden images below
GOLDEN_POSES = np.array([[0, 0, 0, 0, 0, 0], [0.04, -0.03, 0.02, 0.03, -0.02, 0.04],
                         [-0.05, 0.05, -0.04, -0.05, 0.04, -0.03], [0.3, 0.1, -0.08, 0.0, 0.06, 0.02]])
GOLDEN_VARIANTS = {"plain": {}, "noise": {"video_noise_std": 2.0}, "blur": {"video_blur_px": 1.2},
                   "snell": {"refraction": "snell"},
                   "gain": {"video_gain": 0.8, "video_offset": 12.0, "video_noise_std": 3.0}}


def test_the_analytic_camera_draws_what_it_drew_before_it_was_made_faster():
    """Issue 29's faster strips change no pixel: the strips (and, plain and blurred, the
    full images) at four poses and five plant variants (noise, blur, flat-port refraction,
    gain and offset) equal, bit for bit, what this same code drew at b02de5f, before the
    rewrite of twin/coverage.py and twin/analytic_camera.py
    (tests/twin/data/analytic_camera_b02de5f.npz, written there)."""
    ref = np.load(DATA / "analytic_camera_b02de5f.npz")
    cfg = load_config()
    est = LinearEstimator(cfg)
    seen = set()
    for name, changes in GOLDEN_VARIANTS.items():
        tw = Twin(cfg, replace(PlantParams.of(cfg.vehicle), **changes), seed=4)
        cam = AnalyticCamera(tw, full_every=1 if name in ("plain", "blur") else 0)
        cam.set_scan_table(est.scans.flat_index)
        for k, x in enumerate(GOLDEN_POSES):
            tw.set_body_state(x)
            frame = cam.grab()
            got = {f"{name}_{k}_strips": frame.strips}
            if frame.image is not None:
                got[f"{name}_{k}_image"] = frame.image
            for key, arr in got.items():
                np.testing.assert_array_equal(arr, ref[key], err_msg=key)
                seen.add(key)
        cam.close()
    assert seen == set(ref.files)
