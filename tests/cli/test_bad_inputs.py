"""The README's promise for bad input: one line on stderr, exit code 2, no traceback.

Each case runs the real console command in a subprocess (a fresh interpreter, so
nothing from the test process leaks in) and checks the exit code, that stderr is
exactly one line, that no traceback was printed, and that the line names the file
or option and the problem.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]


def _cli(args, cwd, timeout=120, env=None):
    return subprocess.run([sys.executable, "-m", "star_twin.cli", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout, env=env)


def _png(tmp_path: Path) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".png", np.zeros((480, 640), np.uint8))
    assert ok
    return buf.tobytes()


def _setup(case: str, tmp: Path) -> tuple[list[str], list[str]]:
    """Make the case's files in tmp; return (argv, words the one stderr line must hold)."""
    if case == "validate-out-proc":
        return ["validate", "y_step", "--out", "/proc/x"], ["--out /proc/x", "cannot create"]
    if case == "config-dev-zero":
        return ["sensitivity", "--config", "/dev/zero"], ["/dev/zero", "not a regular file"]
    if case == "config-fifo":
        fifo = tmp / "cfg.fifo"
        os.mkfifo(fifo)
        return ["sensitivity", "--config", str(fifo)], [str(fifo), "not a regular file"]
    if case == "config-huge":
        big = tmp / "big.toml"
        big.write_bytes(b"# " + b"x" * 2_000_000 + b"\n")
        return ["sensitivity", "--config", str(big)], [str(big), "at most"]
    if case == "config-deep":
        deep = tmp / "deep.toml"
        deep.write_text("a = " + "[" * 100_000 + "]" * 100_000)
        return ["sensitivity", "--config", str(deep)], [str(deep), "nested too deeply"]
    if case == "run-duration-huge":
        return ["run", "y_step", "--duration", "1e9", "--out", str(tmp / "r")], ["--duration", "3600"]
    if case == "validate-duration-huge":
        return ["validate", "y_step", "--duration", "1e9", "--out", str(tmp / "v")], ["--duration", "3600"]
    if case == "hil-duration-huge":
        return (["hil", "y_step", "--frame-grabber", "/dev/null", "--bridge", "/dev/null", "--duration", "1e9"],
                ["--duration", "3600"])
    if case == "run-duration-tiny":
        return ["run", "y_step", "--duration", "1e-3", "--out", str(tmp / "r")], ["--duration", "control period"]
    if case == "validate-duration-tiny":
        return (["validate", "y_step", "--duration", "1e-3", "--out", str(tmp / "v")],
                ["--duration", "control period"])
    if case == "replay-folder":
        (tmp / "empty").mkdir()
        return ["replay", str(tmp / "empty")], [str(tmp / "empty"), "no run.rrd"]
    if case == "estimate-cut-png":
        cut = tmp / "cut.png"
        cut.write_bytes(_png(tmp)[:40])               # signature and IHDR, then cut
        return ["estimate", str(cut)], [str(cut), "truncated PNG"]
    if case == "estimate-garbled-png":
        data = bytearray(_png(tmp))
        for i in range(45, 120):
            data[i] ^= 0x5A                           # chunk lengths whole, compressed data garbled
        bad = tmp / "garbled.png"
        bad.write_bytes(bytes(data))
        return ["estimate", str(bad)], [str(bad), "not a readable image"]
    if case == "estimate-dev-zero":
        return ["estimate", "/dev/zero"], ["/dev/zero", "not a regular file"]
    if case == "render-out-not-png":
        toml = tmp / "flight.toml"
        shutil.copy(REPO / "config" / "flight.toml", toml)
        return ["render", "--out", str(toml)], [str(toml), ".png"]
    if case == "run-folder-holds-a-run":
        (tmp / "r").mkdir()
        (tmp / "r" / "log.csv").write_text("t\n")
        return ["run", "y_step", "--out", str(tmp / "r")], [str(tmp / "r"), "already holds a run", "--force"]
    if case == "validate-folder-holds-a-run":
        (tmp / "v" / "y_step").mkdir(parents=True)
        (tmp / "v" / "report.md").write_text("# old\n")
        return ["validate", "y_step", "--out", str(tmp / "v")], [str(tmp / "v"), "already holds a run"]
    if case == "validate-k-no-match":
        return (["validate", "-k", "no_such", "--out", str(tmp / "v")],
                ["-k no_such", "no scenario matches", "x_step"])
    if case == "validate-baseline-missing":
        return (["validate", "y_step", "--baseline", str(tmp), "--out", str(tmp / "v")],
                [f"--baseline {tmp}", "no summary.json"])
    if case == "validate-junit-no-folder":
        return (["validate", "y_step", "--junit", str(tmp / "nope" / "j.xml"), "--out", str(tmp / "v")],
                ["--junit", "does not exist"])
    raise AssertionError(case)


CASES = ["validate-out-proc", "config-dev-zero", "config-fifo", "config-huge", "config-deep",
         "run-duration-huge", "validate-duration-huge", "hil-duration-huge", "run-duration-tiny", "validate-duration-tiny",
         "replay-folder", "estimate-cut-png", "estimate-garbled-png", "estimate-dev-zero",
         "render-out-not-png", "run-folder-holds-a-run", "validate-folder-holds-a-run",
         "validate-k-no-match", "validate-baseline-missing", "validate-junit-no-folder"]


@pytest.mark.parametrize("case", CASES)
def test_bad_input_is_one_line_and_exit_2(case, tmp_path):
    argv, words = _setup(case, tmp_path)
    before = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*") if p.is_file()}
    p = _cli(argv, cwd=tmp_path)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2, (case, p.returncode, p.stderr[-2000:])
    assert len(lines) == 1, (case, p.stderr)
    assert "Traceback" not in p.stderr
    for w in words:
        assert w in lines[0], (case, w, lines[0])
    # Refused input changes nothing: no file written, none overwritten, no MuJoCo log left here.
    after = {q: q.stat().st_mtime_ns for q in tmp_path.rglob("*") if q.is_file()}
    assert after == before, case


_BROKEN = {
    "not-well-formed": ('<compiler angle="radian"/>', '<compiler angle="radian"/><body'),
    "bad-attribute": ('timestep="0.005"', 'timestep="abc"'),
    "unknown-element": ('<mujoco model="star">', '<mujoco model="star"><foo/>'),
}


@pytest.mark.parametrize("how", sorted(_BROKEN))
def test_a_broken_star_xml_is_named_with_its_reason(how, tmp_path):
    """A broken models/star.xml is reported as star.xml (not scene.xml), with the whole reason."""
    models = tmp_path / "models"
    shutil.copytree(REPO / "models", models)
    old, new = _BROKEN[how]
    text = (models / "star.xml").read_text()
    assert old in text
    (models / "star.xml").write_text(text.replace(old, new, 1))
    code = ("import sys; from pathlib import Path; import star_twin.twin.model as m; "
            f"m.SCENE = Path({str(models / 'scene.xml')!r}); import star_twin.twin.plant as pl; "
            "pl.SCENE = m.SCENE; from star_twin.cli import main; "
            f"sys.exit(main(['render', '--out', {str(tmp_path / 'x.png')!r}]))")
    p = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True,
                       timeout=120)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    assert f"{models / 'star.xml'}:" in lines[0] and "scene.xml" not in lines[0]
    reason = {"not-well-formed": "not well-formed XML (line", "bad-attribute": "attribute 'timestep'",
              "unknown-element": "Element 'foo'"}[how]
    assert reason in lines[0]
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists() and not (tmp_path / "x.png").exists()
