"""`star-twin render`: the twin's camera image at a body offset."""
import numpy as np

from star_twin.cli import main
from star_twin.core.config import load_config
from star_twin.core.imageio import load_gray8
from star_twin.vision.estimator import LinearEstimator


def test_render_writes_an_8_bit_image_the_estimator_reads_back(tmp_path, capsys):
    out = tmp_path / "view.png"
    offset = ["0.004", "-0.003", "0.002", "0.002", "0.0", "-0.002"]
    assert main(["render", "--state-body", *offset, "--out", str(out)]) == 0
    cfg = load_config()
    img = load_gray8(out, cfg.resolution_px)
    assert img.dtype == np.uint8 and img.shape == (480, 640)
    e = LinearEstimator(cfg, subpixel=True).from_image(img)
    assert e.locked
    np.testing.assert_allclose(e.state_body, np.array(offset, float), atol=1e-3)


def test_render_noise_is_off_unless_asked(tmp_path):
    a, b, c = (tmp_path / f"{n}.png" for n in "abc")
    assert main(["render", "--out", str(a)]) == 0
    assert main(["render", "--out", str(b)]) == 0
    assert main(["render", "--noise", "3", "--out", str(c)]) == 0
    cfg = load_config()
    ia, ib, ic = (load_gray8(p, cfg.resolution_px) for p in (a, b, c))
    np.testing.assert_array_equal(ia, ib)
    assert np.abs(ia.astype(int) - ic).mean() > 1.0


def test_render_rejects_a_far_offset(tmp_path, capsys):
    assert main(["render", "--state-body", "2", "0", "0", "0", "0", "0", "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--state-body" in err[0]
