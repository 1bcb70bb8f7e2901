"""A flight's log never depends on what is recorded or shown about it (issue 25, item 1).

``star-twin run`` with and without run.rrd and with another ``--image-every``,
``validate``'s and ``sweep``'s flights of the same scenario and seed give the same
log.csv, byte for byte.

- x_step for 39.5 s, ``run`` with and without run.rrd: before the fix these diverged at
  t = 39.0 s (issue 25), where a band render and a full render of the frame differ by
  one grey level on a scan pixel (the strips came from the full render when the
  recording wanted one; tests/twin/test_devices.py has that pose).
- y_step for 4 s: ``run --no-rrd``, ``run --image-every 1`` (every frame drawn in full),
  ``validate`` and ``sweep`` (one sample that varies nothing, the scenario's seed).
"""
from __future__ import annotations

from pathlib import Path

import pytest

from star_twin.cli.main import main

SCENARIO, DURATION = "y_step", "4"

SWEEP = """
[sweep]
name = "same"
scenarios = ["y_step"]
samples = 1
seed = 3
duration_s = 4.0
vary_seed = false
[[vary]]
field = "drag_diag"
dist = "choice"
values = [1.0]
mode = "scale"
"""


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, bytes]:
    d = tmp_path_factory.mktemp("determinism")
    out = {}
    for tag, extra in (("no-rrd", ["--no-rrd"]), ("rrd-every-1", ["--image-every", "1"])):
        assert main(["run", SCENARIO, "--duration", DURATION, "--out", str(d / tag), *extra]) == 0
        out[tag] = (d / tag / "log.csv").read_bytes()
    assert (d / "rrd-every-1" / "run.rrd").stat().st_size > 0
    assert not (d / "no-rrd" / "run.rrd").exists()
    main(["validate", SCENARIO, "--duration", DURATION, "--jobs", "1", "--out", str(d / "validate")])
    out["validate"] = (d / "validate" / SCENARIO / "log.csv").read_bytes()
    from star_twin.campaign.execute import fly_run, jobs_of
    from star_twin.campaign.spec import load_sweep

    (d / "same.toml").write_text(SWEEP)
    (job,) = jobs_of(load_sweep(d / "same.toml"), d / "sweep")
    assert fly_run(job)["status"] == "ok"
    out["sweep"] = (Path(job["out"]) / "log.csv").read_bytes()
    return out


def _same(base: bytes, other: bytes, tag: str, rows: int) -> None:
    a, b = base.splitlines(), other.splitlines()
    assert len(a) == rows + 1 and len(b) == len(a)                # header + one row per control step
    first = next((k for k, (x, y) in enumerate(zip(a, b)) if x != y), None)
    assert first is None, f"{tag}: log.csv differs from --no-rrd first at row {first}: {b[first][:80]!r}"
    assert base == other


@pytest.mark.parametrize("tag", ["rrd-every-1", "validate", "sweep"])
def test_the_log_is_the_same_whatever_is_recorded(logs, tag):
    _same(logs["no-rrd"], logs[tag], tag, 40)


def test_x_step_with_and_without_its_recording_past_39_s(tmp_path):
    for tag, extra in (("no-rrd", ["--no-rrd"]), ("rrd", [])):
        assert main(["run", "x_step", "--duration", "39.5", "--out", str(tmp_path / tag), *extra]) == 0
    _same((tmp_path / "no-rrd" / "log.csv").read_bytes(), (tmp_path / "rrd" / "log.csv").read_bytes(),
          "x_step with run.rrd", 395)
