"""Beyond the thesis: the tracking estimator in closed loop (large maneuver, reacquisition)."""
from __future__ import annotations

from dataclasses import replace

import pytest

from star_twin.config import load_config
from star_twin.control.gains import load_gains
from star_twin.runner import run_sim
from star_twin.scenario import load_scenario
from star_twin.validate import check_acceptance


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
    from star_twin.runlog import read_log

    locked = read_log(tmp_path / "reacquire" / "log.csv")["locked"]
    drops = [k for k in range(1, len(locked)) if locked[k - 1] == 1 and locked[k] == 0]
    assert m["lock_lost"] >= 1 and drops                       # the target was lost...
    assert locked[drops[0]:].max() == 1 and locked[-50:].min() == 1   # ...found again, and held
    assert m["dof"]["y"]["steady_state_error"] == pytest.approx(0.0, abs=3e-3)
