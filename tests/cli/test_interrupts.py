"""SIGINT and SIGTERM stop every long command at once, leave no process behind, and keep
what finished (issue 22, finding 2).

Each command is started as a user would (``python -m star_twin.cli``), in a session of its
own, and signalled once it is busy: SIGINT to its process group (Ctrl-C in a terminal),
SIGTERM to the process alone (``kill PID``). Then: the exit code (128 + the signal; the
bench, whose normal stop this is, 0), one line on stderr, no live process left in the
session (read from /proc: the orphans of the issue, workers or a resource tracker left to
init, keep the session id), and the partial outputs that say they are partial. The 10 s
bound is a failure guard only; the target is 3 s (docs/validation.md, exit codes).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
STOP_GUARD_S = 10.0

TINY_SWEEP = """
[sweep]
name = "tiny"
scenarios = ["y_step"]
samples = 40
seed = 7
duration_s = 3.0
[[vary]]
field = "thrust_gain"
dist = "uniform"
low = 0.8
high = 1.2
"""


def _session_pids(sid: int) -> list[tuple[int, str, str]]:
    """(pid, state, command) of every live process of session ``sid`` (zombies left out:
    they have exited, and init reaps them)."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()     # after "pid (comm) "
        state, session = fields[0], int(fields[3])
        if session == sid and state != "Z":
            out.append((int(d.name), state, cmd[:120]))
    return out


def _children(pid: int) -> int:
    return sum(1 for p, _, _ in _session_pids(pid) if p != pid)


def _workers_ignore_sigint(pid: int, n: int) -> bool:
    """``n`` spawned workers of session ``pid`` are up far enough to ignore SIGINT (a Dask
    worker's preload; a Ctrl-C in the first second of a worker's interpreter start-up is
    a known window: docs/validation.md)."""
    k = 0
    for p, _, cmd in _session_pids(pid):
        if "spawn_main" in cmd:
            try:
                ign = int(next(ln for ln in Path(f"/proc/{p}/status").read_text().splitlines()
                               if ln.startswith("SigIgn:")).split()[1], 16)
            except (OSError, StopIteration):
                continue
            k += bool(ign & (1 << (signal.SIGINT - 1)))
    return k >= n


def _wait(cond, timeout: float, proc, what: str) -> None:
    end = time.monotonic() + timeout
    while not cond():
        if proc.poll() is not None:
            raise AssertionError(f"{what}: the command ended first: {proc.communicate()[1][-2000:]}")
        assert time.monotonic() < end, f"{what}: not within {timeout} s"
        time.sleep(0.1)


def _start(args, cwd: Path):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "star_twin.cli", *args], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    """A bench in a session of its own, for the hil cases."""
    d = tmp_path_factory.mktemp("bench")
    ports = d / "ports.json"
    proc = subprocess.Popen([sys.executable, "-m", "star_twin.cli", "bench", "--ports-file", str(ports),
                             "--scenario", "y_step"], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        _wait(ports.exists, 60, proc, "bench ports file")
        yield json.loads(ports.read_text())
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=30)


def _case(command: str, tmp: Path, request):
    """(argv, busy(proc) -> bool, check(tmp) after the stop) for one command."""
    out = tmp / "out"
    if command == "validate":
        argv = ["validate", "y_step", "z_step", "x_step", "--duration", "20", "--jobs", "2", "--out", str(out)]

        def check():
            rep = (out / "report.md").read_text()
            assert "PARTIAL: interrupted by" in rep and "(partial)" in rep.splitlines()[0]
            s = json.loads((out / "summary.json").read_text())
            assert s["partial"] and not s["passed"]
        return argv, lambda p: _children(p.pid) >= 2 and any(out.glob("*/log.csv")), check
    if command == "sweep":
        (tmp / "tiny.toml").write_text(TINY_SWEEP)
        argv = ["sweep", str(tmp / "tiny.toml"), "--out", str(out), "--workers", "2"]

        def check():
            assert (out / "results.csv").exists()
            assert "PARTIAL: interrupted by" in (out / "report.md").read_text()
            assert json.loads((out / "summary.json").read_text())["partial"] is True
        return argv, lambda p: _children(p.pid) >= 2 and any(out.glob("runs/*/log.csv")), check
    if command == "errormap":
        argv = ["errormap", "--estimator", "linear", "--points", "5", "--out", str(out)]

        def check():
            assert (out / "errormap.partial.csv").exists() and not (out / "errormap.csv").exists()
        return argv, lambda p: _workers_ignore_sigint(p.pid, 2), check
    if command == "run":
        argv = ["run", "y_step", "--no-rrd", "--out", str(out)]

        def check():
            m = json.loads((out / "metrics.json").read_text())
            assert m["stopped"].startswith("interrupted (SIG") and m["partial"] is True
            assert not json.loads((out / "run.json").read_text())["finished"]
        return argv, lambda p: (out / "log.csv").exists() and (out / "log.csv").stat().st_size > 2000, check
    if command == "hil":
        p = request.getfixturevalue("bench")
        argv = ["hil", "y_step", "--frame-grabber", p["frame_grabber"], "--bridge", p["bridge"],
                "--no-rrd", "--out", str(out)]

        def check():
            m = json.loads((out / "metrics.json").read_text())
            assert m["stopped"].startswith("interrupted (SIG")
        return argv, lambda _p: (out / "timing.csv").exists(), check
    assert command == "bench"
    ports = tmp / "ports.json"

    def check():
        assert not ports.exists()                       # removed on a clean stop
    return ["bench", "--ports-file", str(ports)], lambda _p: ports.exists(), check


@pytest.mark.parametrize("sig,to_group", [(signal.SIGINT, True), (signal.SIGTERM, False)],
                         ids=["SIGINT-group", "SIGTERM-process"])
@pytest.mark.parametrize("command", ["validate", "sweep", "errormap", "run", "hil", "bench"])
def test_a_signal_stops_the_command_at_once_with_nothing_left(command, sig, to_group, tmp_path, request):
    argv, busy, check = _case(command, tmp_path, request)
    proc = _start(argv, REPO)
    try:
        _wait(lambda: busy(proc), 120, proc, f"{command} busy")
        t0 = time.monotonic()
        os.killpg(proc.pid, sig) if to_group else proc.send_signal(sig)
        _, err = proc.communicate(timeout=STOP_GUARD_S)
        stop_s = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    print(f"{command} {signal.Signals(sig).name} to {'group' if to_group else 'process'}: "
          f"exit {proc.returncode} after {stop_s:.2f} s (load {os.getloadavg()[0]:.1f})")
    want = 0 if command == "bench" else 128 + sig
    assert proc.returncode == want, err[-3000:]
    assert stop_s < STOP_GUARD_S
    if command != "bench":
        lines = [ln for ln in err.splitlines() if "interrupted" in ln or "Traceback" in ln]
        assert lines == [ln for ln in lines if ln.startswith(f"star-twin {command}: interrupted "
                                                           f"({signal.Signals(sig).name})")], err[-3000:]
        assert len(lines) == 1, err[-3000:]
    end = time.monotonic() + 3.0                # a child may take a moment to exit after its parent
    while _session_pids(proc.pid) and time.monotonic() < end:
        time.sleep(0.1)
    assert _session_pids(proc.pid) == []
    check()
