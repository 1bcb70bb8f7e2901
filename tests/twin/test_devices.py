"""The twin's camera: strips drawn as a band equal a full render's; full images on a schedule."""
import numpy as np
import pytest

from star_twin.core.config import load_config
from star_twin.twin.devices import SimCamera
from star_twin.twin.params import PlantParams
from star_twin.twin.plant import Twin
from star_twin.vision.scans import build_scan_table


@pytest.fixture(scope="module")
def cfg():
    return load_config()


def _poses(n, seed=3):
    rng = np.random.default_rng(seed)
    return [np.concatenate([rng.uniform(-0.02, 0.02, 3), rng.uniform(-0.02, 0.02, 3)]) for _ in range(n)]


@pytest.mark.parametrize("blur", [0.0, 1.5])
def test_band_strips_equal_full_image_strips(cfg, blur):
    tw = Twin(cfg, PlantParams(video_blur_px=blur))
    band, full = SimCamera(tw, full_every=0), SimCamera(tw, full_every=1)
    flat = build_scan_table(cfg).flat_index
    band.set_scan_table(flat)
    full.set_scan_table(flat)
    c0, r0, c1, r1 = band._region
    assert (c1 - c0) * (r1 - r0) < 0.5 * 640 * 480          # the band is the smaller draw
    for x_b in [np.zeros(6)] + _poses(6):
        tw.set_body_state(x_b)
        fb, ff = band.grab(), full.grab()
        assert fb.image is None and ff.image is not None
        np.testing.assert_array_equal(fb.strips, np.take(ff.image.reshape(-1), flat))
        np.testing.assert_array_equal(fb.strips, ff.strips)
        assert 0 < fb.strips.min() < 60 and fb.strips.max() > 180   # black board and white squares seen


def test_with_video_noise_the_same_seed_gives_the_same_strips_either_way(cfg):
    """Noise is drawn for the whole image in both modes: a run is the same with or
    without full images (star-twin run with and without run.rrd)."""
    flat = build_scan_table(cfg).flat_index
    params = PlantParams(video_noise_std=2.0)
    strips = {}
    for n in (0, 1, 3):
        tw = Twin(cfg, params, seed=5)
        cam = SimCamera(tw, full_every=n)
        cam.set_scan_table(flat)
        frames = []
        for x_b in _poses(4, seed=11):
            tw.set_body_state(x_b)
            frames.append(cam.grab().strips)
        strips[n] = np.array(frames)
    np.testing.assert_array_equal(strips[0], strips[1])
    np.testing.assert_array_equal(strips[0], strips[3])
    assert len(np.unique(strips[0][0] - strips[0][0].min())) > 30           # noise there


def test_region_render_equals_the_crop_of_the_full_render(cfg):
    tw = Twin(cfg)
    cam = SimCamera(tw)
    tw.set_body_state(_poses(1, seed=9)[0])
    img = cam.render_gray()
    for region in [(0, 0, 640, 480), (100, 50, 101, 51), (300, 200, 640, 480), (0, 400, 37, 480)]:
        c0, r0, c1, r1 = region
        np.testing.assert_array_equal(cam.render_gray(region), img[r0:r1, c0:c1])
    for bad in [(0, 0, 641, 480), (10, 10, 10, 20), (-1, 0, 5, 5)]:
        with pytest.raises(ValueError, match="region"):
            cam.render_gray(bad)


def test_full_images_come_on_schedule(cfg):
    tw = Twin(cfg)
    flat = build_scan_table(cfg).flat_index
    for n, expect in [(1, [1, 1, 1, 1, 1, 1]), (3, [1, 0, 0, 1, 0, 0]), (0, [0] * 6)]:
        cam = SimCamera(tw, full_every=n)
        cam.set_scan_table(flat)
        frames = [cam.grab() for _ in range(6)]
        assert [int(f.image is not None) for f in frames] == expect
        assert all(f.strips.shape == flat.shape for f in frames)
        assert [f.counter for f in frames] == [1, 2, 3, 4, 5, 6]
    no_table = SimCamera(tw, full_every=0).grab()
    assert no_table.image is not None and no_table.strips is None


def test_bad_arguments_are_refused(cfg):
    tw = Twin(cfg)
    with pytest.raises(ValueError, match="full_every"):
        SimCamera(tw, full_every=-1)
    cam = SimCamera(tw)
    with pytest.raises(ValueError, match="scan table"):
        cam.set_scan_table(np.array([[0, 640 * 480]]))


def test_snell_refraction_is_an_option_with_the_documented_bias():
    """Exact flat-port refraction (PlantParams.refraction = "snell"): the paraxial flight
    code sees the outer edges about 13.7 px further out at the nominal pose and reads a
    false x of about 44 mm toward the target (docs/vision.md sec. 12)."""
    from star_twin.twin.devices import snell_remap
    from star_twin.twin.params import PlantParams
    from star_twin.vision.estimator import LinearEstimator

    cfg = load_config()
    mu, mv = snell_remap(cfg, *cfg.resolution_px)
    u, v = np.meshgrid(np.arange(640.0), np.arange(480.0))
    u0, v0 = cfg.principal_point_px
    r_out, r_src = np.hypot(u - u0, v - v0), np.hypot(mu - u0, mv - v0)
    assert np.all(r_src <= r_out + 1e-3)                   # samples inside the paraxial render
    assert r_src[int(v0), int(u0)] == pytest.approx(0.0, abs=1e-3)
    est = LinearEstimator(cfg, subpixel=True)
    out = {}
    for refr in ("paraxial", "snell"):
        tw = Twin(cfg, PlantParams(refraction=refr))
        cam = SimCamera(tw)
        try:
            img = cam.render_gray()
            band = cam.render_gray((0, 200, 640, 360))
        finally:
            cam.close()
        np.testing.assert_array_equal(band, img[200:360])   # a region is the full image's cut
        out[refr] = (est.finder.find_in_image(img), est.from_image(img))
    (e_p, s_p), (e_s, s_s) = out["paraxial"], out["snell"]
    assert s_p.locked and s_s.locked
    shift = e_s.position_px - e_p.position_px
    left = est.scans.edge == 0                              # L.left, 228 px from u0: moves left
    assert np.mean(shift[left]) == pytest.approx(-13.7, abs=0.7)
    assert abs(s_p.state_body[0]) < 2e-3
    assert s_s.state_body[0] == pytest.approx(0.044, abs=0.004)
    assert np.abs(s_s.state_body[1:]).max() < 1e-3         # symmetric: no lateral bias at nominal


def test_snell_with_a_taught_nominal_still_misscales_y_and_couples_z_into_pitch():
    """Teaching e0 from a frame at the nominal pose (the flight code's own edge search)
    removes the 44 mm x bias, but the paraxial H stays the wrong slope for an exact
    flat-port image: about the thesis's 0.015 rad roll offset a true y moves the estimate
    by about a third, and a true z reads partly as pitch (docs/thesis.md, conflicts B, D).
    Held to its estimate, a 10 mm Y step then lands about 50 % long, a 15 mm Z step about
    25 % long, and a 10 mrad pitch step at about 6.5 mrad with z about -4.5 mm: outside
    R2's and R3's 10 % settling bands, which is why the thesis profile renders paraxially."""
    from star_twin.vision.estimator import LinearEstimator

    cfg = load_config()
    tw = Twin(cfg, PlantParams(refraction="snell"))
    cam = SimCamera(tw)
    est = LinearEstimator(cfg, subpixel=True)

    def body(xb):
        tw.set_body_state(np.asarray(xb, float))
        e = est.from_image(cam.render_gray())
        assert e.locked
        return e.state_body

    try:
        tw.set_body_state(np.zeros(6))
        est.e0 = est.finder.find_in_image(cam.render_gray()).position_px.copy()   # taught
        assert np.abs(body(np.zeros(6))).max() < 1e-9
        base = np.array([0.0, 0.0, 0.0, 0.015, 0.0, 0.0])
        h = np.array([0.004, 0.003, 0.004, 0.003, 0.003, 0.002])
        A = np.zeros((6, 6))
        for j in range(6):
            d = np.zeros(6)
            d[j] = h[j]
            A[:, j] = (body(base + d) - body(base - d)) / (2 * h[j])
    finally:
        cam.close()
    assert 0.2 < A[1, 1] < 0.5                     # d est y / d true y
    assert -0.3 < A[4, 2] < -0.1                   # d est pitch / d true z, rad/m
    held = np.linalg.solve(A, np.eye(6))           # true pose that reads a unit command
    assert held[1, 1] > 1.3 and held[2, 2] > 1.15  # Y, Z steps land outside the 10 % band
    assert held[4, 4] < 0.8 and held[2, 4] < -0.2  # pitch short, paid for by a Z error


def _pose_where_band_and_full_renders_differ():
    """Pose 65 of this stream: on llvmpipe (Mesa) the band render and the full render of it
    differ by one grey level on a scan pixel (the band's narrower frustum rounds
    differently); found by searching 400 random poses. x_step met such a frame at 39.0 s."""
    rng = np.random.default_rng(1)
    poses = [np.concatenate([rng.uniform(-0.02, 0.02, 3), rng.uniform(-0.02, 0.02, 3)]) for _ in range(66)]
    return poses[65]


def test_the_strips_do_not_depend_on_whether_a_full_image_is_drawn(cfg):
    """Issue 25: with run.rrd the strips came from the full image, without it from the band;
    where those two renders differ the flight diverged. Now the strips are always the band's."""
    flat = build_scan_table(cfg).flat_index
    poses = [np.zeros(6), _pose_where_band_and_full_renders_differ()]
    strips, images = {}, {}
    for n in (0, 1):
        tw = Twin(cfg, PlantParams(video_noise_std=2.0), seed=5)
        cam = SimCamera(tw, full_every=n)
        cam.set_scan_table(flat)
        frames = []
        for x_b in poses:
            tw.set_body_state(x_b)
            frames.append(cam.grab())
        strips[n] = np.array([f.strips for f in frames])
        images[n] = [f.image for f in frames]
    np.testing.assert_array_equal(strips[0], strips[1])
    assert images[0] == [None, None] and all(im is not None for im in images[1])
