"""Memory benchmark: resident memory of a long `star-twin run` and of a campaign's workers.

Both are real processes, sampled from outside (/proc/PID/status VmRSS every
``--every`` seconds):

- **run**: ``star-twin run SCENARIO --duration D --no-rrd`` (default x_step, 3600 s
  simulated). Each sample is paired with the simulated time log.csv has reached (its
  last row), so the table gives the resident memory at 600 s and at the end of the
  flight, their difference (flat: the log is streamed, not held), and the process's
  peak (``ru_maxrss`` from wait4: the end included, where metrics.json and the plots
  read log.csv back). ``--rrd S`` adds a run of S s with run.rrd (images every 5th
  frame), RSS at S/6 and at S, and the same S s logged by ``RunRecorder`` alone in a
  fresh process (no twin, no flight code; RSS also after ``close()``): whose the growth is.
  A run of S s without run.rrd comes first, for the comparison at the same moment.
- **campaign**: ``star-twin sweep`` of ``--runs`` runs of ``--run-duration`` s on 2
  workers; the resident memory of every worker process against the runs finished
  (results.csv rows): its highest while the second quarter of the runs flew, and while
  the last quarter did.

Each part can be left out (``--duration 0``, ``--runs 0``, ``--rrd 0``). Prints the tables;
``--write`` puts each part's in docs/performance.md (sections ``memory-bench``: the long
run, ``memory-campaign``, ``memory-rrd``).
The machine is shared: the load average is in the machine line. A 3600 s run takes a few
minutes on a quiet machine (``nice -n 10`` makes it yield: on a loaded one it then takes many times longer).

    .venv/bin/python benchmarks/bench_memory.py [--duration 3600] [--runs 16] [--rrd 0] [--write]
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _doc import REPO, machine, write_section  # noqa: E402

SECTION, CAMPAIGN_SECTION, RRD_SECTION = "memory-bench", "memory-campaign", "memory-rrd"
STAR_TWIN = str(Path(sys.executable).with_name("star-twin"))
SWEEP = """
[sweep]
name = "memory"
scenarios = ["y_step"]
samples = {runs}
seed = 5
duration_s = {duration}
[[vary]]
field = "drag_diag"
dist = "uniform"
low = 0.7
high = 1.3
mode = "scale"
"""
MB = 1024 * 1024


def _last_t(log: Path) -> float:
    """Simulated time of the last complete row of a log.csv being written, s (0 before any)."""
    try:
        with open(log, "rb") as f:
            f.seek(max(0, os.path.getsize(log) - 4096))
            lines = f.read().split(b"\n")[:-1]         # the last piece may be a partial row
    except OSError:
        return 0.0
    for line in reversed(lines):
        try:
            return float(line.split(b",", 1)[0])
        except ValueError:
            continue
    return 0.0


def _rss(pid: int) -> int:
    """Resident set size of a process, bytes (0 when it is gone)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def _child_sigint() -> None:
    """In the child: SIGINT back to its default (a background shell starts us with it
    ignored), so that Python turns it into KeyboardInterrupt there."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def _spawn(cmd: list[str]) -> subprocess.Popen:
    return subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            preexec_fn=_child_sigint)


def _stop(p: subprocess.Popen) -> None:
    """SIGINT to a child still running (it stops its own workers), then wait."""
    if p.poll() is None:
        p.send_signal(signal.SIGINT)
        try:
            p.wait(30)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def measure_run(scenario: str, duration: float, tmp: Path, every: float, rrd: bool) -> dict:
    """One ``star-twin run``: [(t_sim, rss)], peak RSS and wall time."""
    out = tmp / f"run-{'rrd' if rrd else 'nrrd'}-{int(duration)}-{len(list(tmp.iterdir()))}"   # a new folder
    cmd = [STAR_TWIN, "run", scenario, "--duration", f"{duration:g}", "--out", str(out)]
    p = _spawn(cmd + ([] if rrd else ["--no-rrd"]))
    samples, t0, peak = [], time.perf_counter(), 0
    try:
        while True:
            pid, status, usage = os.wait4(p.pid, os.WNOHANG)
            if pid:
                p.returncode = os.waitstatus_to_exitcode(status)
                peak = usage.ru_maxrss * 1024
                break
            samples.append((_last_t(out / "log.csv"), _rss(p.pid)))
            time.sleep(every)
    finally:
        _stop(p)
    if p.returncode != 0:
        raise SystemExit(f"bench_memory: {' '.join(cmd)} exited {p.returncode}")
    return {"samples": samples, "peak": peak, "wall_s": time.perf_counter() - t0, "duration": duration}


#: RunRecorder alone, in a child process: what `run` logs per 0.1 s step (state, edges and
#: pose every step, a camera JPEG every 5th), no twin and no flight code; prints
#: "steps rss_bytes" every 100 steps, then "closed rss_bytes" after close().
RECORDER_ALONE = """
import sys, numpy as np
from star_twin.recording.recorder import RunRecorder
def rss():
    with open("/proc/self/status") as f:
        return next(int(l.split()[1]) * 1024 for l in f if l.startswith("VmRSS:"))
steps, path = int(sys.argv[1]), sys.argv[2]
rec = RunRecorder(path, image_every=5, optimize=False)
yy, xx = np.mgrid[0:480, 0:640]
img = np.where((abs(xx - 320) < 60) & (abs(yy - 240) < 60), 235, 20).astype(np.uint8)
pts, found, x6, th = np.full((84, 2), 300.0), np.ones(84, bool), np.zeros(6), np.zeros(8)
q = np.array([1.0, 0.0, 0.0, 0.0])
for k in range(steps):
    t = 0.1 * k
    rec.log_state(t, x6, x6, x6, th, th, True)
    rec.log_camera(t, img, pts, found)
    rec.log_pose(t, np.zeros(3), q, np.zeros(3), q, np.zeros((8, 3)))
    if k % 100 == 0:
        print(k, rss(), flush=True)
rec.close(optimize=False)
print("closed", rss(), flush=True)
"""


def measure_recorder(duration: float, tmp: Path) -> dict:
    """RunRecorder alone for ``duration`` simulated s (RECORDER_ALONE): [(t_sim, rss)], RSS after close."""
    steps = int(round(duration / 0.1))
    out = subprocess.run([sys.executable, "-c", RECORDER_ALONE, str(steps), str(tmp / "alone.rrd")], cwd=REPO,
                         capture_output=True, text=True, preexec_fn=_child_sigint, check=False)
    if out.returncode != 0:
        raise SystemExit(f"bench_memory: the recorder alone exited {out.returncode}: {out.stderr.strip()[-300:]}")
    rows = [line.split() for line in out.stdout.splitlines()]
    samples = [(0.1 * int(k), int(r)) for k, r in rows if k != "closed"]
    closed = next(int(r) for k, r in rows if k == "closed")
    return {"samples": samples, "closed": closed, "duration": duration}


def _per_s(samples, D: float) -> tuple[float, int, float, int, float]:
    """RSS at D/6 and at the end: (t_a, a, t_b, b, growth in MB per simulated s)."""
    t_a, a = rss_at(samples, D / 6)
    t_b, b = rss_at(samples, D - 1.0)
    return t_a, a, t_b, b, (b - a) / MB / max(t_b - t_a, 1e-9)


def rss_at(samples: list[tuple[float, int]], t: float) -> tuple[float, int]:
    """The first sample at or after simulated time t (the last one if none): (t_sim, rss)."""
    for s in samples:
        if s[0] >= t:
            return s
    return samples[-1]


def measure_campaign(runs: int, duration: float, tmp: Path, every: float) -> dict:
    """A ``star-twin sweep`` on 2 workers: per process, RSS after a quarter and after all runs."""
    f = tmp / "memory.toml"
    f.write_text(SWEEP.format(runs=runs, duration=duration))
    out = tmp / "campaign"
    p = _spawn([STAR_TWIN, "sweep", str(f), "--workers", "2", "--out", str(out)])
    series: dict[int, list[tuple[int, int]]] = {}
    t0 = time.perf_counter()
    try:
        proc = psutil.Process(p.pid)
        while p.poll() is None:
            try:
                rows = max(0, len((out / "results.csv").read_text().splitlines()) - 1)
            except OSError:
                rows = 0
            try:
                kids = proc.children(recursive=True)
            except psutil.Error:
                kids = []
            for k in [proc] + kids:
                series.setdefault(k.pid, []).append((rows, _rss(k.pid)))
            time.sleep(every)
    finally:
        _stop(p)
    if p.returncode not in (0, 1, 3):                  # 1 FAIL, 3 INCONCLUSIVE: flown all the same
        raise SystemExit(f"bench_memory: star-twin sweep exited {p.returncode}")
    procs = []
    for pid, s in series.items():
        # the highest RSS while the second quarter of the runs flew, and while the last did
        # (a worker's RSS swings within each run; one sample would catch a phase)
        quarter = max((r for n, r in s if runs // 4 <= n < runs // 2), default=0)
        done = max((r for n, r in s if 3 * runs // 4 <= n < runs), default=0)
        procs.append({"pid": pid, "main": pid == p.pid, "quarter": quarter, "all": done,
                      "peak": max(r for _, r in s)})
    # the workers: the largest children (they import the twin); the rest are helpers
    workers = sorted((q for q in procs if not q["main"]), key=lambda q: -q["peak"])[:2]
    main = next(q for q in procs if q["main"])
    return {"runs": runs, "duration": duration, "workers": workers, "main": main,
            "wall_s": time.perf_counter() - t0}


def _flat(a: int, b: int) -> bool:
    """Growth under 5 MB or 3 %: flat (allocator noise)."""
    return b - a <= max(5 * MB, 0.03 * a)


def _run_row(r: dict) -> str:
    D = r["duration"]
    t_a, a, t_b, b, per_s = _per_s(r["samples"], D)
    kind = "--no-rrd" if not r.get("rrd") else "with run.rrd (image every 5th frame)"
    return (f"| {D:g} s, {kind} | {a / MB:.1f} MB at {t_a:.0f} s | {b / MB:.1f} MB at {t_b:.0f} s "
            f"| {(b - a) / MB:+.1f} MB, {per_s:+.3f} MB/s ({'flat' if _flat(a, b) else 'GROWS'}) | "
            f"{r['peak'] / MB:.1f} MB | {r['wall_s']:.0f} s |")


_RUN_HEAD = ["| run | RSS early | RSS at the end of the flight | growth | peak (whole process) | wall |",
             "|---|---:|---:|---:|---:|---:|"]
_FLAT = "Flat: growth under 5 MB or 3 % (allocator noise)."


def table_run(run: dict, scenario: str) -> str:
    """Section memory-bench: the long run without a recording."""
    return "\n".join(["## Memory: resident set of a long run (benchmarks/bench_memory.py)", "",
                      f"Machine: {machine()}.", "",
                      f"`star-twin run {scenario}` sampled every second from outside (VmRSS), against the "
                      "simulated time log.csv has reached; peak: the process's ru_maxrss, its end included "
                      "(metrics.json and the plots read log.csv back).", ""] + _RUN_HEAD + [_run_row(run), "", _FLAT])


def table_campaign(camp: dict) -> str:
    """Section memory-campaign: the campaign's processes."""
    lines = ["## Memory: a campaign's workers (benchmarks/bench_memory.py)", "", f"Machine: {machine()}.", "",
             f"`star-twin sweep`, y_step, {camp['runs']} runs of {camp['duration']:g} s on 2 "
             f"workers ({camp['wall_s']:.0f} s wall); the highest RSS of each process while the second "
             "quarter of the runs flew, and while the last quarter did.", "",
             "| process | 2nd quarter of the runs | last quarter | growth | peak |", "|---|---:|---:|---:|---:|"]
    for name, q in [(f"worker {i + 1}", w) for i, w in enumerate(camp["workers"])] + [("sweep (client, "
                                                                                      "scheduler)", camp["main"])]:
        lines.append(f"| {name} | {q['quarter'] / MB:.1f} MB | {q['all'] / MB:.1f} MB | "
                     f"{(q['all'] - q['quarter']) / MB:+.1f} MB ({'flat' if _flat(q['quarter'], q['all']) else 'GROWS'})"
                     f" | {q['peak'] / MB:.1f} MB |")
    return "\n".join(lines + ["", _FLAT])


def table_rrd(runs: list[dict], alone: dict, scenario: str) -> str:
    """Section memory-rrd: the same run with and without run.rrd, and the recorder alone."""
    D = alone["duration"]
    t_a, a, t_b, b, per_s = _per_s(alone["samples"], D)
    lines = ["## Memory: what a recording costs (benchmarks/bench_memory.py --rrd)", "", f"Machine: {machine()}.", "",
             f"`star-twin run {scenario}` for {D:g} simulated s without and with run.rrd, one after the other, "
             "sampled as above.", ""] + _RUN_HEAD + [_run_row(r) for r in runs]
    lines += ["", f"`RunRecorder` alone in a fresh process (no twin, no flight code), logging what `run` logs "
              f"per 0.1 s step for {D:g} simulated s (state, edges and pose every step, a camera JPEG every "
              "5th; bench_memory.RECORDER_ALONE): a growth here is the rerun SDK's or the recorder's, not the "
              "twin's or the flight code's.", "",
              "| recorder alone | RSS early | RSS at the end | growth | after close() |", "|---|---:|---:|---:|---:|",
              f"| {D:g} s | {a / MB:.1f} MB at {t_a:.0f} s | {b / MB:.1f} MB at {t_b:.0f} s | {(b - a) / MB:+.1f} MB, "
              f"{per_s:+.3f} MB/s ({'flat' if _flat(a, b) else 'GROWS'}) | {alone['closed'] / MB:.1f} MB |", "", _FLAT]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="x_step")
    ap.add_argument("--duration", type=float, default=3600.0, help="simulated s of the --no-rrd run (0: none)")
    ap.add_argument("--rrd", type=float, default=0.0,
                    help="simulated s of a run with run.rrd, one without, and the recorder alone (0: none)")
    ap.add_argument("--runs", type=int, default=16, help="runs of the campaign (0: none)")
    ap.add_argument("--run-duration", type=float, default=30.0)
    ap.add_argument("--every", type=float, default=1.0, help="sampling interval, s")
    ap.add_argument("--write", action="store_true")
    a = ap.parse_args(argv)
    # SIGINT and SIGTERM stop the child and remove the temporary folder (finally blocks)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _interrupt)
    texts = []
    with tempfile.TemporaryDirectory(prefix="bench-memory-") as d:
        tmp = Path(d)
        if a.runs > 0:
            texts.append((CAMPAIGN_SECTION, table_campaign(measure_campaign(a.runs, a.run_duration, tmp,
                                                                            min(a.every, 0.5)))))
        if a.duration > 0:
            texts.append((SECTION, table_run(measure_run(a.scenario, a.duration, tmp, a.every, rrd=False),
                                             a.scenario)))
        if a.rrd > 0:
            runs = [measure_run(a.scenario, a.rrd, tmp, a.every, rrd=False),
                    dict(measure_run(a.scenario, a.rrd, tmp, a.every, rrd=True), rrd=True)]
            texts.append((RRD_SECTION, table_rrd(runs, measure_recorder(a.rrd, tmp), a.scenario)))
    for name, text in texts:
        print(text + "\n")
        if a.write:
            write_section(name, text)
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt as e:
        print(f"bench_memory: stopped ({e or 'interrupted'}); children stopped, temporary folder removed",
              file=sys.stderr)
        sys.exit(130)
