"""Campaign throughput: runs per hour on 1 and 2 local Dask workers, and with each camera, in the same run.

Flies the same small campaign (the y_step scenario, ``--runs`` samples of ``--duration``
seconds each, drag and thrust gain varied) on a LocalCluster of 1 worker and then of 2
with the MuJoCo camera, and on 2 workers with the analytic strip camera (``--camera
analytic``), taking turns ``--rounds`` times so all see the same machine, and writes the
``sweep-bench`` section of docs/performance.md:

- runs per hour for each, the speed-up of 2 workers over 1 (goal: >= 1.7x on 2 cores), and
  of the analytic camera over the MuJoCo one on 2 workers (goal, issue 29: >= 5x);
- where a campaign's wall time goes, from the campaign's own clock
  (``CampaignResult.timing``): the one-off cluster start and close, and the runs phase
  in between (first task to last result), split into the runs' own worker time (each
  row's ``elapsed_s``) and the rest per run: the workers' first-task imports, Dask's
  scheduling and result transfer, and workers idle at the end;
- runs per hour of the runs phase alone (what a long campaign approaches once the
  start is paid) and the estimate for N workers: N * 3600 / (cost + overhead), while N
  <= cores.

The default campaign is quick (8 runs of 10 s: the one-off start weighs heavily); a
campaign of the size users fly before a pool day (issue 29: 150 runs) is

    python benchmarks/bench_sweep.py --runs 150 --rounds 1 --cases 2:mujoco,2:analytic --no-doc

    python benchmarks/bench_sweep.py [--runs 8] [--duration 10] [--rounds 2] [--cases ...] [--no-doc]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _doc import machine, write_section  # noqa: E402

SECTION = "sweep-bench"
SWEEP = """
[sweep]
name = "bench"
scenarios = ["y_step"]
samples = {runs}
seed = 3
duration_s = {duration}
[[vary]]
field = "drag_diag"
dist = "uniform"
low = 0.7
high = 1.3
mode = "scale"
[[vary]]
field = "thrust_gain"
dist = "uniform"
low = 0.8
high = 1.2
"""


CASES = ((1, "mujoco"), (2, "mujoco"), (2, "analytic"))


def one(sweep, workers: int, tmp: Path, camera: str = "mujoco") -> dict:
    """Fly the campaign once; its throughput and where its wall time went (s)."""
    from dataclasses import replace

    from star_twin.campaign.execute import run_campaign

    sweep = replace(sweep, camera=camera)
    out = tmp / f"w{workers}-{camera}-{time.monotonic_ns()}"
    t0 = time.perf_counter()
    with open("/dev/null", "w") as null:
        res = run_campaign(sweep, out, workers=workers, stream=null)
    wall = time.perf_counter() - t0
    cost = [float(r["elapsed_s"]) for r in res.rows]
    assert all(r["status"] == "ok" for r in res.rows), [r["error"] for r in res.rows]
    n, tm = len(res.rows), res.timing
    return {"workers": workers, "wall_s": wall, "runs": n, "runs_per_h": n / wall * 3600,
            "cost_s": statistics.median(cost), "mean_cost_s": sum(cost) / n,
            "start_s": tm["start_s"], "close_s": tm["close_s"], "runs_s": tm["runs_s"],
            "steady_per_h": n / tm["runs_s"] * 3600,
            "overhead_s": (tm["runs_s"] * workers - sum(cost)) / n,
            # the old figure (before the phases were timed): everything but the runs, per run
            "all_overhead_s": (wall * workers - sum(cost)) / n}


def cases_arg(text: str) -> tuple:
    """``--cases 1:mujoco,2:analytic`` -> ((1, "mujoco"), (2, "analytic"))."""
    out = []
    for item in text.split(","):
        w, _, cam = item.strip().partition(":")
        if not w.isdigit() or int(w) < 1 or cam not in ("mujoco", "analytic"):
            raise argparse.ArgumentTypeError(f"--cases {text}: {item!r}; allowed: WORKERS:CAMERA items, "
                                             "camera mujoco or analytic, e.g. 2:mujoco,2:analytic")
        out.append((int(w), cam))
    return tuple(dict.fromkeys(out))


def _med(res, c, key):
    return statistics.median(x[key] for x in res[c])


def report(res: dict, a) -> str:
    """The sweep-bench section (Markdown) from every case's rounds."""
    cases = list(res)
    med = {c: _med(res, c, "runs_per_h") for c in cases}
    lines = ["## Campaigns: runs per hour on local Dask workers (benchmarks/bench_sweep.py)", "",
             f"Machine: {machine()}.", "",
             f"Campaign: y_step, {a.runs} runs of {a.duration:g} s each (strips only, no "
             f"plots, no run.rrd), {a.rounds} round{'s' * (a.rounds != 1)} taking turns. Phases from the campaign's own "
             "clock: the cluster's start and close are paid once per campaign; the runs phase is "
             "first task to last result.", "",
             "| workers | camera | runs per hour (median) | every round | runs phase alone, runs per hour "
             "| cluster start | runs phase | close | worker time per run | other per run |",
             "|---|---|---:|---|---:|---:|---:|---:|---:|---:|"]
    for c in cases:
        lines.append(f"| {c[0]} | {c[1]} | {med[c]:.0f} | " + ", ".join(f"{x['runs_per_h']:.0f}" for x in res[c])
                     + f" | {_med(res, c, 'steady_per_h'):.0f} | {_med(res, c, 'start_s'):.2f} s"
                     f" | {_med(res, c, 'runs_s'):.2f} s | {_med(res, c, 'close_s'):.2f} s"
                     f" | {_med(res, c, 'cost_s'):.2f} s | {_med(res, c, 'overhead_s'):.2f} s |")
    lines.append("")
    if (1, "mujoco") in res and (2, "mujoco") in res:
        lines.append(f"- 2 workers against 1, same run: **{med[(2, 'mujoco')] / med[(1, 'mujoco')]:.2f}x** "
                     "(goal >= 1.7x on 2 cores).")
    if (2, "mujoco") in res and (2, "analytic") in res:
        fast = med[(2, "analytic")] / med[(2, "mujoco")]
        steady = _med(res, (2, "analytic"), "steady_per_h") / _med(res, (2, "mujoco"), "steady_per_h")
        lines.append(f"- Analytic strip camera against the MuJoCo camera, 2 workers, same run: **{fast:.2f}x** "
                     f"(goal >= 5x: {'met' if fast >= 5 else '**not met**'}); the runs phase alone {steady:.2f}x; "
                     f"per run {_med(res, (2, 'analytic'), 'cost_s'):.2f} s of worker time against "
                     f"{_med(res, (2, 'mujoco'), 'cost_s'):.2f} s.")
    for c in cases:
        cost, over = _med(res, c, "cost_s"), max(_med(res, c, "overhead_s"), 0.0)
        lines.append(f"- {c[1]} camera, {c[0]} worker{'s' * (c[0] != 1)}: per run {cost:.2f} s of worker time "
                     f"(median; mean {_med(res, c, 'mean_cost_s'):.2f} s with each worker's first run) for "
                     f"{a.duration:g} s simulated and {over:.2f} s of the runs phase besides; once per campaign "
                     f"{_med(res, c, 'start_s'):.2f} s to start the cluster and {_med(res, c, 'close_s'):.2f} s "
                     f"to close it (all but the runs, per run, as this section gave before: "
                     f"{_med(res, c, 'all_overhead_s'):.2f} s). Estimate for N workers on N free cores: "
                     f"N x 3600 / ({cost:.2f} + {over:.2f}) = {3600 / (cost + over):.0f} N runs per hour "
                     "of this length, the start aside.")
    lines.append("- A run's cost scales with its simulated length (the twin runs at a fixed real-time "
                 "factor); the start and close do not.")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=8, help="runs per campaign (issue 29's pre-pool campaign: 150)")
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds per run")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--cases", type=cases_arg, default=CASES,
                    help="WORKERS:CAMERA,... (default 1:mujoco,2:mujoco,2:analytic)")
    ap.add_argument("--no-doc", action="store_true")
    a = ap.parse_args(argv)
    from star_twin.campaign.spec import load_sweep

    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        f = tmp / "bench.toml"
        f.write_text(SWEEP.format(runs=a.runs, duration=a.duration))
        sweep = load_sweep(f)
        res = {c: [] for c in a.cases}
        for r in range(a.rounds):
            for c in (a.cases if r % 2 == 0 else a.cases[::-1]):
                x = one(sweep, c[0], tmp, c[1])
                res[c].append(x)
                print(f"round {r + 1}: {c[0]} worker(s), {c[1]} camera: {x['runs_per_h']:.0f} runs/h "
                      f"(wall {x['wall_s']:.1f} s: start {x['start_s']:.2f}, runs {x['runs_s']:.2f}, "
                      f"close {x['close_s']:.2f}; per run {x['cost_s']:.3f} s + {x['overhead_s']:.3f} s)",
                      flush=True)
    text = report(res, a)
    print(text)
    if not a.no_doc:
        write_section(SECTION, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
