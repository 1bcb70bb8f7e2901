"""Run folders (issue 22, items 1 and 7): an atomic claim, and --force that removes exactly one run.

Real folders throughout: real runs beside each other, the user's notes and files of a
run's name, symbolic links (dangling ones included), HOME pointed at a folder of the test.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from star_twin.cli.main import main
from star_twin.core.config import REPO_ROOT
from star_twin.core.errors import UserError
from star_twin.session.rundir import (MARKER, add_sub_runs, mark_finished, prepare_run_dir, run_file,
                                      run_status)

RUN = ["--duration", "0.5", "--no-rrd"]


@pytest.fixture
def home(tmp_path, monkeypatch):
    h = tmp_path / "home"
    h.mkdir()
    monkeypatch.setenv("HOME", str(h))
    return h


def _tree(folder: Path) -> dict:
    """Every path under folder (links not followed) -> file bytes, link target or 'dir'."""
    out = {}
    for root, dirs, files in os.walk(folder):
        for n in dirs + files:
            p = Path(root) / n
            out[str(p.relative_to(folder))] = (f"-> {os.readlink(p)}" if p.is_symlink() else
                                               "dir" if p.is_dir() else p.read_bytes())
    return out


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def _fake_run(folder: Path, files=("log.csv", "metrics.json")) -> None:
    """A finished run as the code writes one: claimed, each file listed before it is written."""
    prepare_run_dir(folder, "fake")
    for f in files:
        run_file(folder, f).write_text(f"{f} of {folder.name}\n")
    mark_finished(folder)


def test_force_into_a_folder_of_runs_is_refused_and_removes_nothing(tmp_path, home, capsys):
    s = tmp_path / "S"
    assert main(["run", "x_step", *RUN, "--out", str(s / "a")]) == 0
    _fake_run(s / "b")                        # a second run, written as the code writes one
    (s / "notes.txt").write_text("mine")
    before = _tree(s)
    capsys.readouterr()
    assert main(["run", "x_step", *RUN, "--out", str(s), "--force"]) == 2      # S/a and S/b were lost
    line = _one_line(capsys)
    assert "holds other runs (a, b)" in line and str(s) in line, line
    assert _tree(s) == before
    # the same for a runs/ folder of timestamped runs, with or without --force
    for extra in ([], ["--force"]):
        assert main(["run", "x_step", *RUN, "--out", str(s), *extra]) == 2
        assert "other runs (a, b)" in _one_line(capsys)
    assert _tree(s) == before


def test_force_removes_only_what_the_runs_own_run_json_lists(tmp_path, home, capsys):
    out = tmp_path / "r"
    assert main(["run", "y_step", "--duration", "0.5", "--out", str(out)]) == 0       # with run.rrd
    listed = run_status(out)["files"]
    assert set(listed) >= {MARKER, "log.csv", "metrics.json", "run.rrd", "response.png", "thrust.png"}
    # listed as written; the recording's merge copy is listed before it is made, and gone
    # once it replaced run.rrd (a kill in between leaves it, and --force removes it)
    assert sorted(p.name for p in out.iterdir()) == sorted(set(listed) - {"run.rrd.optimizing"})
    assert "run.rrd.optimizing" in listed
    (out / "notes.txt").write_text("mine")
    (out / "sub").mkdir()
    (out / "sub" / "log.csv").write_text("a log of mine\n")                     # not a run: no run.json
    assert main(["run", "y_step", *RUN, "--out", str(out), "--force"]) == 0
    assert not (out / "run.rrd").exists()                                       # the old run's, gone
    assert (out / "notes.txt").read_text() == "mine"
    assert (out / "sub" / "log.csv").read_text() == "a log of mine\n"           # never recursed into
    assert "run.rrd" not in run_status(out)["files"] and run_status(out)["finished"] is True


def test_files_of_a_runs_name_that_no_run_json_lists_are_the_users(tmp_path, home, capsys):
    """Like --out $HOME --force: log.csv and report.md there are the user's, never a run's."""
    d = tmp_path / "mine"
    d.mkdir()
    (d / "log.csv").write_text("my own log\n")
    (d / "report.md").write_text("# my report\n")
    before = _tree(d)
    for extra in ([], ["--force"]):
        assert main(["run", "y_step", *RUN, "--out", str(d), *extra]) == 2
        line = _one_line(capsys)
        assert "log.csv, report.md" in line and "never replaced or removed" in line, line
    assert _tree(d) == before
    # a run's own folder with a user's report.md added beside it: refused before anything goes
    _fake_run(tmp_path / "r")
    (tmp_path / "r" / "report.md").write_text("# notes on this run\n")
    before = _tree(tmp_path / "r")
    with pytest.raises(UserError, match="report.md, which no run.json"):
        prepare_run_dir(tmp_path / "r", "x", force=True)
    assert _tree(tmp_path / "r") == before


def test_root_home_and_project_root_are_refused(tmp_path, home, capsys):
    (home / "log.csv").write_text("my own log\n")
    (home / "report.md").write_text("# mine\n")
    before = _tree(home)
    for folder, what in ((home, "the home folder"), (Path("/"), "the root folder"),
                         (REPO_ROOT, "the project root"), (home.parent, "a folder above the home folder")):
        for extra in ([], ["--force"]):
            assert main(["run", "y_step", *RUN, "--out", str(folder), *extra]) == 2
            line = _one_line(capsys)
            assert what in line and str(folder) in line, line
    assert _tree(home) == before
    for cmd in (["validate", "y_step", "--duration", "0.5"], ["errormap", "--points", "2"]):
        assert main([*cmd, "--out", str(home), "--force"]) == 2
        assert "the home folder" in _one_line(capsys)
    assert _tree(home) == before


def test_a_symlink_is_never_followed_nor_written_through(tmp_path, home, capsys):
    target = tmp_path / "elsewhere" / "precious.json"
    target.parent.mkdir()
    # a folder with a dangling metrics.json link and no run: refused, the target never made
    d = tmp_path / "d"
    d.mkdir()
    (d / "metrics.json").symlink_to(target)
    for extra in ([], ["--force"]):
        assert main(["run", "y_step", *RUN, "--out", str(d), *extra]) == 2
        assert "metrics.json" in _one_line(capsys)
    assert not target.exists() and (d / "metrics.json").is_symlink()
    # a run's folder whose listed metrics.json became a dangling link: --force refuses it
    _fake_run(tmp_path / "r")
    (tmp_path / "r" / "metrics.json").unlink()
    (tmp_path / "r" / "metrics.json").symlink_to(target)
    assert main(["run", "y_step", *RUN, "--out", str(tmp_path / "r"), "--force"]) == 2
    assert "metrics.json is now a link" in _one_line(capsys)
    assert not target.exists() and (tmp_path / "r" / "log.csv").exists()
    # a link planted while a run goes on is not written through either
    prepare_run_dir(tmp_path / "live", "x")
    (tmp_path / "live" / "metrics.json").symlink_to(target)
    with pytest.raises(UserError, match="is a link"):
        run_file(tmp_path / "live", "metrics.json")
    assert not target.exists()
    # the folder itself a link: refused
    (tmp_path / "link").symlink_to(tmp_path / "r", target_is_directory=True)
    with pytest.raises(UserError, match="is a link"):
        prepare_run_dir(tmp_path / "link", "x", force=True)


def test_a_suite_folder_force_removes_its_own_sub_runs_only(tmp_path, home):
    v = tmp_path / "V"
    prepare_run_dir(v, "validate")
    add_sub_runs(v, ["x_step", "y_step"])
    for n in ("x_step", "y_step"):
        _fake_run(v / n)
    run_file(v, "report.md").write_text("# suite\n")
    (v / "y_step" / "notes.txt").write_text("mine")
    prepare_run_dir(v, "validate", force=True)                # its own runs: removed
    assert sorted(p.name for p in v.iterdir()) == [MARKER, "y_step"]
    assert sorted(p.name for p in (v / "y_step").iterdir()) == ["notes.txt"]   # the note stays
    assert run_status(v)["files"] == [MARKER]
    _fake_run(v / "foreign")                                   # a run the manifest does not list
    with pytest.raises(UserError, match=r"holds other runs \(foreign\)"):
        prepare_run_dir(v, "validate", force=True)
    assert (v / "foreign" / "log.csv").exists()


def test_two_claims_of_one_folder_exactly_one_wins(tmp_path, home):
    """Threads released together on one folder, 20 times: one claim each time, the rest refused."""
    for k in range(20):
        out = tmp_path / f"race{k}"
        gate, results = threading.Barrier(6), []

        def claim():
            gate.wait()
            try:
                prepare_run_dir(out, "x")
                results.append("won")
            except UserError as e:
                results.append(str(e))

        threads = [threading.Thread(target=claim) for _ in range(6)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert results.count("won") == 1, results
        assert all("another run claimed" in r or "already holds a run" in r for r in results if r != "won")


def test_two_runs_started_into_one_folder_one_runs_one_is_refused(tmp_path, home):
    """Two real `star-twin run` processes at once (item 7): never a mixed folder."""
    out = tmp_path / "same"
    env = {**os.environ, "HOME": str(home)}
    procs = [subprocess.Popen([sys.executable, "-m", "star_twin.cli", "run", sc, *RUN, "--out", str(out)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
             for sc in ("x_step", "y_step")]
    res = [(p.wait(timeout=240), p.stderr.read()) for p in procs]
    codes = sorted(rc for rc, _ in res)
    assert codes == [0, 2], res
    err = [e for rc, e in res if rc == 2][0].strip().splitlines()
    assert len(err) == 1 and str(out) in err[0] and "Traceback" not in err[0], err
    doc = run_status(out)
    assert doc["finished"] is True
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["scenario"] == doc["scenario"]            # run.json and metrics.json: one run


def test_default_folders_of_runs_started_in_one_second_do_not_collide(tmp_path, home, monkeypatch):
    monkeypatch.chdir(tmp_path)
    got, gate = [], threading.Barrier(4)

    def claim():
        gate.wait()
        got.append(prepare_run_dir(None, "same"))

    threads = [threading.Thread(target=claim) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(got) == 4 and len(set(got)) == 4, got           # each its own runs/same-<time>[-k]
    assert all(p.parent == Path("runs") and (p / MARKER).is_file() for p in got)


def test_a_manifest_never_reaches_outside_its_folder(tmp_path, home):
    """run.json edited to list ../victim.txt and sub/log.csv: --force removes neither."""
    (tmp_path / "victim.txt").write_text("keep")
    r = tmp_path / "r"
    _fake_run(r, files=("metrics.json",))
    (r / "sub").mkdir()
    (r / "sub" / "log.csv").write_text("keep")
    doc = run_status(r)
    doc["files"] += ["../victim.txt", "sub/log.csv", "..", "/etc/hostname"]
    (r / MARKER).write_text(json.dumps(doc))
    prepare_run_dir(r, "x", force=True)
    assert (tmp_path / "victim.txt").read_text() == "keep"
    assert (r / "sub" / "log.csv").read_text() == "keep" and not (r / "metrics.json").exists()
