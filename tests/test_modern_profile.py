"""The modern profile in closed loop: integral action nulls the drift the thesis lives with."""
from __future__ import annotations

from star_twin.core.config import REPO_ROOT, load_config
from star_twin.control.gains import load_gains
from star_twin.session.runner import run_sim
from star_twin.session.scenario import load_scenario


def test_modern_profile_nulls_the_12lb_drift_the_thesis_profile_keeps(tmp_path):
    sc = load_scenario("disturbance_12lb")
    cfg = load_config()
    runs = {}
    for name, gains in (("thesis", load_gains()), ("modern", load_gains(REPO_ROOT / "config" / "modern_gains.toml"))):
        runs[name] = run_sim(sc, cfg, gains, tmp_path / name, rrd=False, progress=False, plots=False).metrics
        assert runs[name]["lock_lost"] == 0
    drift = {k: max(abs(m["dof"][d]["steady_state_error"]) for d in "xyz") for k, m in runs.items()}
    assert drift["modern"] < 1e-3                         # close to zero under 12 lb
    assert drift["modern"] < 0.2 * drift["thesis"], drift
    # judged by requirements only: the modern set meets every [acceptance] envelope, and
    # misses the thesis's [character] (R8: "drifts a few cm") for being better
    from star_twin.analysis.acceptance import check_acceptance
    acc = check_acceptance(runs["modern"], sc.acceptance, sc.reference)
    assert all(c.passed for c in acc), [c for c in acc if not c.passed]
    (ch,) = check_acceptance(runs["modern"], sc.character, sc.reference, "character")
    assert ch.key == "z.max_abs_error" and not ch.passed and ch.measured < ch.min
    assert all(c.passed for c in check_acceptance(runs["thesis"], sc.character, sc.reference))
