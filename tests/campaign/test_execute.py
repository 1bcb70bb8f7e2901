"""Campaigns on Dask: a real local cluster, a real scheduler and worker on loopback, a kill."""
from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from star_twin.campaign.execute import run_campaign
from star_twin.campaign.spec import load_sweep

TINY = """
[sweep]
name = "tiny"
scenarios = ["y_step"]
samples = {n}
seed = 7
duration_s = 2.0
min_pass_probability = 0.5
[[vary]]
field = "drag_diag"
dist = "uniform"
low = 0.7
high = 1.3
mode = "scale"
[[vary]]
field = "thrust_gain"
dist = "choice"
values = [0.8, 1.0, 1.2]
"""
WALL = ("elapsed_s", "m:real_time_factor")        # wall-clock columns: differ run to run


def _sweep(tmp_path, n=4):
    p = tmp_path / "tiny.toml"
    p.write_text(TINY.format(n=n))
    return p


def _rows(path):
    with open(path, newline="") as fh:
        return sorted(({k: v for k, v in r.items() if k not in WALL} for r in csv.DictReader(fh)),
                      key=lambda r: int(r["index"]))


def _cli(args, **kw):
    return subprocess.run([sys.executable, "-m", "star_twin.cli", *args], capture_output=True,
                          text=True, **kw)


@pytest.fixture
def loopback_cluster(tmp_path):
    """A real `dask scheduler` and `dask worker` on 127.0.0.1, started as a user would."""
    dask = Path(sys.executable).with_name("dask")
    sfile = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([str(dask), "scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--no-dashboard", "--scheduler-file", str(sfile)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        for _ in range(300):
            if sfile.exists() and sfile.stat().st_size > 0:
                break
            time.sleep(0.1)
        import json

        address = json.loads(sfile.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        procs.append(subprocess.Popen([str(dask), "worker", address, "--nworkers", "1", "--nthreads", "1",
                                       "--no-dashboard", "--host", "127.0.0.1"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        yield address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def test_same_seeds_same_numbers_on_a_local_cluster_and_on_a_loopback_scheduler(tmp_path, loopback_cluster):
    sweep_file = _sweep(tmp_path)
    local = run_campaign(load_sweep(sweep_file), tmp_path / "local", workers=2)
    assert local.ran == 4 and "local cluster of 2" in local.where
    p = _cli(["sweep", str(sweep_file), "--scheduler", loopback_cluster, "--out", str(tmp_path / "remote")],
             timeout=300)
    assert p.returncode in (0, 1, 3), p.stderr[-3000:]
    assert f"on scheduler {loopback_cluster}" in p.stdout
    a, b = _rows(tmp_path / "local" / "results.csv"), _rows(tmp_path / "remote" / "results.csv")
    assert len(a) == 4 and all(r["status"] == "ok" for r in a)
    assert a == b                                        # every metric, bit for bit
    assert len({r["m:y.max_abs_error"] for r in a}) == 4     # and the samples did differ
    for name in ("report.md", "report.html", "summary.json", "histograms.png"):
        assert (tmp_path / "remote" / name).stat().st_size > 100


def test_a_killed_campaign_loses_nothing_finished_and_resume_flies_the_rest(tmp_path):
    sweep_file = _sweep(tmp_path, n=8)
    out = tmp_path / "c"
    proc = subprocess.Popen([sys.executable, "-m", "star_twin.cli", "sweep", str(sweep_file), "--out",
                             str(out), "--workers", "1"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    table = out / "results.csv"
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline:
            if table.exists() and len(table.read_text().splitlines()) >= 3:      # header + 2 rows
                break
            assert proc.poll() is None, "the campaign ended before it could be killed"
            time.sleep(0.2)
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    kept = _rows(table)
    assert 2 <= len(kept) < 8
    p = _cli(["sweep", str(sweep_file), "--out", str(out)], timeout=300)
    assert p.returncode == 2 and "--resume" in p.stderr and len(p.stderr.strip().splitlines()) == 1
    p = _cli(["sweep", str(sweep_file), "--out", str(out), "--resume", "--workers", "2"], timeout=300)
    assert p.returncode in (0, 1, 3), p.stderr[-3000:]
    assert f"{8 - len(kept)} runs to fly ({len(kept)} already in" in p.stderr
    rows = _rows(table)
    assert [int(r["index"]) for r in rows] == list(range(8))
    assert [r for r in rows if int(r["index"]) in {int(k["index"]) for k in kept}] == kept
    # what resumed is what a clean campaign gives
    clean = run_campaign(load_sweep(sweep_file), tmp_path / "clean", workers=2)
    assert _rows(tmp_path / "clean" / "results.csv") == rows and clean.ran == 8


def test_refly_reproduces_a_row_with_a_recording(tmp_path):
    sweep_file = _sweep(tmp_path, n=3)
    run_campaign(load_sweep(sweep_file), tmp_path / "c", workers=1)
    row = _rows(tmp_path / "c" / "results.csv")[2]
    out = tmp_path / "again"
    p = _cli(["sweep", str(sweep_file), "--sample", "2", "--scenario", "y_step", "--out", str(out)],
             timeout=300)
    assert p.returncode == 0, p.stderr
    import json

    m = json.loads((out / "metrics.json").read_text())
    assert repr(m["dof"]["y"]["max_abs_error"]) == row["m:y.max_abs_error"]
    assert (out / "run.rrd").exists() and (out / "response.png").exists()


def test_sweep_exit_codes_follow_the_wilson_verdict(tmp_path):
    """0 PASS, 1 FAIL, 3 INCONCLUSIVE (too few samples), with the samples that would decide."""
    sweep_file = _sweep(tmp_path, n=2)
    strict = tmp_path / "strict.toml"
    strict.write_text(sweep_file.read_text().replace("duration_s = 2.0", "duration_s = 0.5"))
    p = _cli(["sweep", str(strict), "--out", str(tmp_path / "s"), "--workers", "1"], timeout=300)
    # a 0.5 s run ends before the y step is flown (vision is still calibrating): y_step's
    # final-error envelope fails in every sample; 0 of 2 (95 % CI 0-66 %) cannot tell a 50 %
    # minimum, 0 of 4 (0-49 %) can
    assert p.returncode == 3 and p.stdout.startswith("INCONCLUSIVE: too few samples"), p.stdout + p.stderr
    assert "--samples 4" in p.stdout and "INCONCLUSIVE y_step/y.steady_state_error" in p.stdout, p.stdout
    p = _cli(["sweep", str(strict), "--out", str(tmp_path / "s"), "--workers", "1", "--samples", "4",
              "--resume"], timeout=300)
    assert p.returncode == 1 and p.stdout.startswith("FAIL"), p.stdout + p.stderr
    assert "2 runs to fly (2 already in" in p.stderr
    assert any(ln.startswith("  FAIL y_step/") and "pass probability 0/4" in ln for ln in p.stdout.splitlines()), \
        p.stdout
    lax = tmp_path / "lax.toml"
    lax.write_text(strict.read_text().replace("min_pass_probability = 0.5", "min_pass_probability = 0.0"))
    p = _cli(["sweep", str(lax), "--out", str(tmp_path / "l"), "--workers", "1"], timeout=300)
    assert p.returncode == 0 and p.stdout.startswith("PASS"), p.stdout + p.stderr
    p = _cli(["sweep", str(lax), "--samples", "0"], timeout=60)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1


def test_ctrl_c_says_how_to_resume(tmp_path):
    sweep_file = _sweep(tmp_path, n=8)
    out = tmp_path / "c"
    proc = subprocess.Popen([sys.executable, "-m", "star_twin.cli", "sweep", str(sweep_file), "--out",
                             str(out), "--workers", "1", "--samples", "6"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    table = out / "results.csv"
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline:
            if table.exists() and len(table.read_text().splitlines()) >= 2:      # header + 1 row
                break
            assert proc.poll() is None, "the campaign ended before it could be interrupted"
            time.sleep(0.2)
        os.killpg(proc.pid, signal.SIGINT)                                     # Ctrl-C
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
    assert proc.returncode == 130, err[-2000:]
    hint = [ln for ln in err.splitlines() if "continue with:" in ln]
    assert len(hint) == 1 and f"star-twin sweep {sweep_file} --out {out} --resume --samples 6 --workers 1" \
        in hint[0], err[-2000:]


def test_a_worker_flies_a_run_without_importing_matplotlib_or_scipy_integrate(tmp_path):
    """A campaign worker pays for what its runs use: no plots (matplotlib, 0.5-0.7 s to
    import) and no hull derivation (scipy.integrate, 0.4 s) on the way to its first row."""
    sweep = _sweep(tmp_path, n=1)
    code = ("import sys\n"
            "from pathlib import Path\n"
            "from dataclasses import replace\n"
            "from star_twin.campaign.spec import load_sweep\n"
            "from star_twin.campaign.execute import fly_run, jobs_of\n"
            f"sw = replace(load_sweep({str(sweep)!r}), duration_s=0.5, camera='analytic')\n"
            f"row = fly_run(jobs_of(sw, Path({str(tmp_path / 'c')!r}))[0])\n"
            "assert row['status'] == 'ok', row\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'matplotlib' "
            "or m.startswith('scipy.integrate')))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
    assert (tmp_path / "c" / "runs" / "00000-y_step-g0" / "log.csv").is_file()


def test_dask_map_times_the_cluster_start_the_runs_and_the_close_apart():
    """bench_sweep reads a campaign's one-off cluster start and close apart from its runs
    (``timing``): three phases, in order, adding up to the call's own wall time."""
    import math

    from star_twin.campaign.execute import dask_map

    got, timing = [], {}
    t0 = time.monotonic()
    where = dask_map(math.sqrt, [1.0, 4.0, 9.0], workers=1, scheduler=None, on_result=got.append,
                     label="timing", timing=timing)
    wall = time.monotonic() - t0
    assert sorted(got) == [1.0, 2.0, 3.0] and "1 worker process" in where
    assert set(timing) == {"start_s", "runs_s", "close_s"}
    assert all(v > 0 for v in timing.values())
    assert sum(timing.values()) <= wall and sum(timing.values()) > 0.9 * wall


def test_a_worker_reads_the_files_again_for_each_campaign(tmp_path):
    """A worker of a remote cluster flies campaign after campaign: its caches of the gain
    file, scenario and configuration are keyed on the campaign, so a gain file edited
    between two campaigns is flown as edited (within one campaign it is read once)."""
    import shutil
    from dataclasses import replace

    from star_twin.campaign.execute import fly_run, jobs_of

    gains = tmp_path / "gains.toml"
    shutil.copy("config/gains.toml", gains)
    p = tmp_path / "s.toml"
    p.write_text(TINY.format(n=1).replace('scenarios = ["y_step"]', f'scenarios = ["y_step"]\ngains = ["{gains}"]'))
    sweep = replace(load_sweep(p), duration_s=6.0, camera="analytic")

    def fly(campaign, name):
        row = fly_run(jobs_of(sweep, tmp_path / name, campaign=campaign)[0])
        assert row["status"] == "ok", row["error"]
        return row["m:y.max_abs_error"]

    before = fly("one", "a")
    text = gains.read_text()
    assert "[translation.y]\nKp = 500.0" in text
    gains.write_text(text.replace("[translation.y]\nKp = 500.0", "[translation.y]\nKp = 50.0"))
    assert fly("one", "b") == before                 # the same campaign: read once
    after = fly("two", "c")                          # the next campaign: read again
    assert after != before and after > 2 * before    # a tenth of the Y stiffness: a larger Y error
    assert fly(None, "d") == after                   # as a fresh read gives
