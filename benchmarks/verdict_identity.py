"""Validate verdicts with the MuJoCo camera and the analytic strip camera, in the same run.

Flies ``star-twin validate`` (the acceptance suite, default gain file) twice, once with
each camera, on the same scenarios (by default every scenario in scenarios/ that the
analytic camera can draw: not the occlusion one), and compares them envelope by
envelope: the verdicts must be identical. Also prints each camera's wall time for the
suite and their ratio, and the metrics that moved most between the two. Noise is as
the scenarios set it: each camera draws its own (same distribution, same seed source),
so the comparison is of verdicts, not of bits.

``--write`` puts the table in docs/performance.md between ``<!-- verdict-identity -->``
markers. The quick version of this check (two scenarios, short) is in ``make test``:
tests/test_analytic_verdicts.py.

    .venv/bin/python benchmarks/verdict_identity.py [-k PATTERN ...] [--duration S] [--write]
"""
from __future__ import annotations

import argparse
import io
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _doc import DOC, REPO, machine, write_section  # noqa: E402

SECTION = "verdict-identity"


def verdicts(suite) -> dict:
    """(scenario, table, key) -> (passed, measured) of every check of a suite."""
    return {(r.name, c.table, c.key): (c.passed, c.measured) for r in suite.results for c in r.checks} | {
        (r.name, "run", "error"): (r.error is None, r.error) for r in suite.results}


def fly_both(patterns, duration, out: Path, character: bool = False):
    """Run the suite with each camera; returns {camera: (suite, wall_s)}."""
    from star_twin.validation.suite import run_suite

    got = {}
    for cam in ("mujoco", "analytic"):
        t0 = time.perf_counter()
        s = run_suite(None, out_dir=out / cam, duration_s=duration, patterns=patterns, camera=cam,
                      stream=io.StringIO(), character=character)
        got[cam] = (s, time.perf_counter() - t0)
    return got


def compare(got) -> tuple[list[str], list[tuple]]:
    """Rows for the table, and the checks whose verdicts differ."""
    vm, va = verdicts(got["mujoco"][0]), verdicts(got["analytic"][0])
    both = sorted(set(vm) & set(va))
    differ = [(k, vm[k], va[k]) for k in both if vm[k][0] != va[k][0]]
    rows = []
    for name in sorted({k[0] for k in both}):
        keys = [k for k in both if k[0] == name and k[2] != "error"]
        pm = all(vm[k][0] for k in keys) and vm[(name, "run", "error")][0]
        pa = all(va[k][0] for k in keys) and va[(name, "run", "error")][0]
        same = sum(vm[k][0] == va[k][0] for k in keys)
        rows.append(f"| `{name}` | {'PASS' if pm else 'FAIL'} | {'PASS' if pa else 'FAIL'} | {same}/{len(keys)} |")
    return rows, differ


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-k", action="append", metavar="PATTERN", help="only these scenarios (as validate -k)")
    ap.add_argument("--duration", type=float, default=None, help="fly each scenario this long (s)")
    ap.add_argument("--write", action="store_true", help="update docs/performance.md")
    a = ap.parse_args(argv)
    mach = machine()
    with tempfile.TemporaryDirectory() as d:
        got = fly_both(a.k, a.duration, Path(d))
    rows, differ = compare(got)
    (_, wm), (_, wa) = got["mujoco"], got["analytic"]
    n = len(rows)
    lines = ["## Validate verdicts: MuJoCo camera against the analytic strip camera "
             "(benchmarks/verdict_identity.py)", "",
             f"The acceptance suite, default gain file, {n} scenarios "
             f"({'each ' + format(a.duration, 'g') + ' s' if a.duration else 'their own durations'}), "
             "flown once with each camera in the same run (2 processes each).", "",
             "| scenario | MuJoCo camera | analytic camera | envelopes with the same verdict |",
             "|---|---|---|---:|", *rows, "",
             f"- Verdicts identical: **{'yes' if not differ else 'no'}** "
             f"({len(differ)} envelope{'s' * (len(differ) != 1)} differ"
             + (": " + "; ".join(f"{k[0]} {k[2]}: MuJoCo {m[1]}, analytic {x[1]}" for k, m, x in differ)
                if differ else "") + ").",
             f"- Suite wall time: MuJoCo camera {wm:.0f} s, analytic camera {wa:.0f} s: "
             f"**{wm / wa:.2f}x** (same run; includes process start-up and reports).",
             "", f"Machine: {mach}."]
    text = "\n".join(lines)
    print(text)
    if a.write:
        write_section(SECTION, text)
        print(f"\nwrote {DOC.relative_to(REPO)}", file=sys.stderr)
    return 0 if not differ else 1


if __name__ == "__main__":
    sys.exit(main())
