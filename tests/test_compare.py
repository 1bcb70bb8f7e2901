"""``star-twin compare``: twin vs recorded run, and the drag fit of the replay model.

The fit test makes its "recorded" run with the twin itself, on a copy of y_step whose
[twin] drag is 1.3x the default, and fits it against the unmodified y_step (the fit
starts from the default drag): the identified drag of every excited axis must be
within 10 % of the truth.
"""
from __future__ import annotations

import argparse
import csv
import json
import re
from pathlib import Path

import numpy as np
import pytest

from star_twin.compare import (EXCITATION_MIN, add_compare_parser, compare_run, fit_plant,
                               read_recorded, recorded_state)
from star_twin.config import load_config
from star_twin.control.gains import load_gains
from star_twin.errors import InputError, UserError
from star_twin.runlog import COLUMNS, DOFS
from star_twin.runner import run_sim
from star_twin.scenario import SCENARIOS_DIR, load_scenario
from star_twin.twin.params import PlantParams, load_overrides

CFG = load_config()
DEFAULT_DRAG = np.array(PlantParams().drag_diag)
TRUE_DRAG = 1.3 * DEFAULT_DRAG


def _scenario_copy(path: Path, name: str, duration_s: float, twin_extra: str = "") -> Path:
    """y_step.toml with another name, duration and extra [twin] lines."""
    text = (SCENARIOS_DIR / "y_step.toml").read_text()
    text = re.sub(r'(?m)^name = .*$', f'name = "{name}"', text, count=1)
    text = re.sub(r'(?m)^duration_s = .*$', f"duration_s = {duration_s}", text, count=1)
    text = text.replace("[twin]\n", "[twin]\n" + twin_extra, 1)
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def drag_log(tmp_path_factory) -> Path:
    """A 15 s twin run of y_step with 1.3x drag: the 'recorded' run to fit."""
    d = tmp_path_factory.mktemp("drag13")
    drag = ", ".join(f"{v:.6g}" for v in TRUE_DRAG)
    sc = load_scenario(_scenario_copy(d / "y_step_drag13.toml", "y_step_drag13", 15.0,
                                      f"drag_diag = [{drag}]\n"))
    assert np.allclose(sc.params.drag_diag, TRUE_DRAG)
    res = run_sim(sc, CFG, load_gains(), d / "run", rrd=False, progress=False)
    return res.out_dir / "log.csv"


@pytest.fixture(scope="module")
def drag_log_subpixel(tmp_path_factory) -> Path:
    """The same run with sub-pixel edges: the vision-only fit needs their lower noise
    (from the thesis's integer edges, meas_* alone does not identify y)."""
    d = tmp_path_factory.mktemp("drag13sub")
    drag = ", ".join(f"{v:.6g}" for v in TRUE_DRAG)
    sc = load_scenario(_scenario_copy(d / "y_step_drag13.toml", "y_step_drag13", 15.0,
                                      f"drag_diag = [{drag}]\n"))
    res = run_sim(sc, CFG.with_changes(subpixel=True), load_gains(), d / "run", rrd=False, progress=False)
    return res.out_dir / "log.csv"


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="star-twin")
    add_compare_parser(p.add_subparsers(dest="command", required=True))
    return p


def test_fit_recovers_drag_within_10_percent(drag_log, tmp_path):
    res = compare_run(drag_log, "y_step", out_dir=tmp_path / "cmp", fit=True, progress=False)
    fit = res.fit
    excited = fit.identified
    # y is stepped, roll is driven by the 0.015 rad roll offset at engagement
    assert "y" in excited and "roll" in excited and len(excited) >= 2
    for a in fit.axes:
        j = DOFS.index(a.axis)
        if a.identified:
            assert a.excitation >= EXCITATION_MIN
            assert abs(a.drag_fit / TRUE_DRAG[j] - 1) < 0.10, (a.axis, a.drag_fit, TRUE_DRAG[j])
            assert fit.drag_diag[j] == a.drag_fit
            assert a.rms_fit < a.rms_prior           # the fit explains the log better
        else:
            assert fit.drag_diag[j] == DEFAULT_DRAG[j]   # unexcited axes keep the base
    assert fit.thrust_gain == 1.0 and fit.mode == "drag"
    # the override file reads back and a scenario can use it
    fitted = load_overrides(tmp_path / "cmp" / "fit.toml")
    assert np.allclose(fitted.drag_diag, fit.drag_diag, rtol=1e-5)
    assert fitted.thrust_gain == 1.0
    sc = load_scenario("y_step", base_params=fitted)
    assert np.allclose(sc.params.drag_diag, fit.drag_diag, rtol=1e-5)
    summary = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    assert summary["fit"]["identified_axes"] == excited
    assert (tmp_path / "cmp" / "compare.png").stat().st_size > 1000


def test_fit_thrust_gain_sees_the_ratio(drag_log):
    """Drag held at the default: the gain comes out as default/true drag = 1/1.3."""
    fit = fit_plant(read_recorded(drag_log), CFG, PlantParams(), fit_thrust_gain=True)
    assert fit.mode == "thrust_gain" and "y" in fit.identified
    assert abs(fit.thrust_gain * 1.3 - 1) < 0.10
    assert np.allclose(fit.drag_diag, DEFAULT_DRAG)


def test_fit_from_vision_only(drag_log_subpixel):
    """A pool log has no true_* columns: the fit uses meas_* and flags weak axes."""
    log = read_recorded(drag_log_subpixel)
    for d in DOFS:
        log[f"true_{d}"] = np.full(len(log["t"]), np.nan)
    assert recorded_state(log)[1] == ["meas"] * 6
    fit = fit_plant(log, CFG, PlantParams())
    assert "y" in fit.identified
    for a in fit.axes:
        j = DOFS.index(a.axis)
        if a.identified:
            assert abs(a.drag_fit / TRUE_DRAG[j] - 1) < 0.10, a
        else:
            assert fit.drag_diag[j] == DEFAULT_DRAG[j]


def test_cli_compare_short_run(tmp_path, capsys):
    log = run_sim(load_scenario("y_step"), CFG, load_gains(), tmp_path / "rec", 3.0,
                  rrd=False, progress=False).out_dir / "log.csv"
    out = tmp_path / "cmp"
    args = _parser().parse_args(["compare", str(log), "y_step", "--out", str(out)])
    assert args.func(args) == 0
    text = capsys.readouterr().out
    assert "rms error" in text and "yaw" in text
    s = json.loads((out / "compare.json").read_text())
    assert {"log", "scenario", "duration_s", "axes", "twin_dir", "gains_sha256", "fit",
            "notes", "plot"} <= set(s)
    assert s["scenario"] == "y_step" and s["fit"] is None
    assert s["duration_s"] == pytest.approx(3.0)
    assert set(s["axes"]) == set(DOFS)
    for a in s["axes"].values():
        assert {"source", "rms_error", "recorded_pp", "twin_pp", "unit"} <= set(a)
        assert a["source"] == "true"
        assert a["rms_error"] < 1e-6            # same scenario, same seed: the same flight
    assert (out / "compare.png").exists() and (out / "twin" / "log.csv").exists()
    assert not (out / "fit.toml").exists()


def test_missing_log(tmp_path):
    with pytest.raises(UserError, match="not found"):
        compare_run(tmp_path / "nope.csv", "y_step", out_dir=tmp_path / "o", progress=False)
    assert not (tmp_path / "o").exists()


def test_log_with_wrong_columns(tmp_path):
    p = tmp_path / "bad.csv"
    with p.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([c for c in COLUMNS if c != "rpm_3"])
        for k in range(5):
            w.writerow([k * 0.1] + [0.0] * (len(COLUMNS) - 2))
    with pytest.raises(InputError, match="rpm_3") as err:
        compare_run(p, "y_step", out_dir=tmp_path / "o", progress=False)
    assert "\n" not in str(err.value)
    assert not (tmp_path / "o").exists()


def test_log_too_short_and_unknown_scenario(tmp_path, drag_log):
    p = tmp_path / "short.csv"
    p.write_text("\n".join(drag_log.read_text().splitlines()[:3]) + "\n")
    with pytest.raises(UserError, match="at least 3"):
        compare_run(p, "y_step", out_dir=tmp_path / "o", progress=False)
    with pytest.raises(UserError, match="scenario not found"):
        compare_run(drag_log, "no_such_scenario", out_dir=tmp_path / "o", progress=False)
    assert not (tmp_path / "o").exists()
