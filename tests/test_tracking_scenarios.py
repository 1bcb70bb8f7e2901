"""Beyond the thesis: the tracking estimator in closed loop (large maneuver, reacquisition)."""
from __future__ import annotations

from dataclasses import replace

import pytest

from star_twin.core.config import load_config
from star_twin.control.gains import load_gains
from star_twin.session.runner import run_sim
from star_twin.session.scenario import load_scenario
from star_twin.twin.params import PlantParams
from star_twin.analysis.acceptance import check_acceptance


def _fly(sc, tmp_path, name):
    return run_sim(sc, load_config(), load_gains(), tmp_path / name, rrd=False, progress=False,
                   plots=False).metrics


def test_large_maneuver_tracking_holds_lock_and_fixed_scans_lose_it(tmp_path):
    sc = load_scenario("large_maneuver")
    assert sc.estimator == "tracking"
    m = _fly(sc, tmp_path, "tracking")
    failed = [c for c in check_acceptance(m, sc.acceptance, sc.reference) if not c.passed]
    assert m["lock_lost"] == 0 and not failed, failed
    thesis = _fly(replace(sc, estimator="linear", subpixel=False), tmp_path, "linear")
    assert thesis["lock_lost"] >= 1


def test_reacquire_loses_the_target_finds_it_again_and_reengages(tmp_path):
    sc = load_scenario("reacquire")
    m = _fly(sc, tmp_path, "reacquire")
    failed = [c for c in check_acceptance(m, sc.acceptance, sc.reference) if not c.passed]
    assert not failed, failed
    from star_twin.recording.runlog import read_log

    locked = read_log(tmp_path / "reacquire" / "log.csv")["locked"]
    drops = [k for k in range(1, len(locked)) if locked[k - 1] == 1 and locked[k] == 0]
    assert m["lock_lost"] >= 1 and drops                       # the target was lost...
    assert locked[drops[0]:].max() == 1 and locked[-50:].min() == 1   # ...found again, and held
    # back where it held before the push: nominal, off by the residual force's F / Kp_y
    held = PlantParams().residual_force_fixed_n[1] / load_gains().Kp_t[1]
    assert m["dof"]["y"]["steady_state_error"] == pytest.approx(held, abs=3e-3)


def test_occlusion_tracking_drops_covered_scans_fixed_scans_lose_the_target(tmp_path):
    sc = load_scenario("occlusion")
    assert len(sc.occluder) == 2
    m = _fly(sc, tmp_path, "tracking")
    failed = [c for c in check_acceptance(m, sc.acceptance, sc.reference) if not c.passed]
    assert m["lock_lost"] == 0 and not failed, failed
    thesis = _fly(replace(sc, estimator="linear", subpixel=False), tmp_path, "linear")
    assert thesis["lock_lost"] >= 1


def test_the_occluder_hides_pixels_where_the_path_puts_it():
    import numpy as np

    from star_twin.twin.devices import SimCamera
    from star_twin.twin.plant import Twin

    tw = Twin(load_config())
    cam = SimCamera(tw)
    clean = cam.render_gray().astype(int)
    tw.set_occluder_path(np.array([[0.0, -0.15, 0.0]]))        # over the left square's right edge
    hidden = cam.render_gray().astype(int)
    changed = np.abs(hidden - clean) > 100
    cols = np.flatnonzero(changed.any(axis=0))
    assert changed.sum() > 1000 and cols.max() < 320           # left half of the image only
    tw.set_occluder_path(np.zeros((0, 3)))                      # parked: out of view again
    assert np.array_equal(cam.render_gray(), clean.astype(np.uint8))
    cam.close()
    assert tw.warnings() == {}
