"""``star-twin validate``: fly the acceptance suite in the twin and write a report.

Every scenario (all of ``scenarios/`` by default) is flown with one gain file in
parallel worker processes (``spawn`` context: MuJoCo and the EGL renderer live only
in the workers), each into DIR/<scenario>/ (log.csv, metrics.json, response.png,
thrust.png; no run.rrd). Each run's metrics are checked against the scenario's
``[acceptance]`` envelopes; DIR/report.md, DIR/report.html and DIR/summary.json say
what passed, with the gain file's sha256 and full text.

Exit code: 0 when every scenario passes, 1 when any fails (a worker error counts as a
failure; the suite goes on), 2 on bad input, found before any run starts.
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import html
import json
import math
import multiprocessing as mp
import os
import platform
import subprocess
import sys
import time
import traceback
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

from star_twin.errors import ConfigError, UserError
from star_twin.argtypes import duration_arg, positive_int
from star_twin.rundir import prepare_run_dir, safe_name, unfinished

_REPO = Path(__file__).resolve().parent.parent
_DEFAULT_JOBS = max(1, min(2, os.cpu_count() or 1))


# ------------------------------------------------------------------------- checks
@dataclass
class Check:
    """One acceptance check.

    Attributes
    ----------
    key : str
        Metric key (``"x.settling_time_s"``, ``"lock_lost"``).
    measured : float or None
        The run's value (None: not computed, e.g. never settled).
    min, max : float or None
        The envelope.
    passed : bool
    note : str
        Why a check failed ("above max", "null: did not settle", ...).
    """

    key: str
    measured: float | None
    min: float | None
    max: float | None
    passed: bool
    note: str = ""

    def bound_text(self) -> str:
        return format_bound(self.min, self.max)


def metric_value(metrics: dict, key: str):
    """The value a metric key names: ``"d.m"`` -> metrics["dof"][d][m], else metrics[key].

    Returns None when the run did not compute it.
    """
    if "." in key:
        d, m = key.split(".", 1)
        return (metrics.get("dof") or {}).get(d, {}).get(m)
    return metrics.get(key)


def _null_note(key: str) -> str:
    if key.endswith("settling_time_s"):
        return "null: did not settle within the run"
    if key == "end_effector_std_m":
        return "null: not computed (no [end_effector] or too few samples)"
    return "null: not computed for this run"


_STEP_METRICS = ("settling_time_s", "overshoot_frac")


def check_acceptance(metrics: dict, acceptance: dict, reference=None) -> list[Check]:
    """Check a run's metrics against a scenario's envelopes.

    Parameters
    ----------
    metrics : dict
        ``metrics.json`` content (``run_sim(...).metrics``).
    acceptance : dict
        ``Scenario.acceptance``: key -> {"min": float|None, "max": float|None}.
    reference : Reference, optional
        The scenario's reference: a step metric (settling time, overshoot) of a step
        at or after the end of the run (``metrics["duration_s"]``, e.g. a short
        ``--duration``) counts as not measured.

    Returns
    -------
    list of Check
        In the order of ``acceptance``. A null (or non-finite) measured value fails
        every bound.
    """
    out = []
    dur = metrics.get("duration_s")
    for key, b in acceptance.items():
        lo, hi = b.get("min"), b.get("max")
        v = metric_value(metrics, key)
        if reference is not None and dur is not None and "." in key:
            d, m = key.split(".", 1)
            st = reference.step_of(d) if m in _STEP_METRICS else None
            if st is not None and st[0] >= dur:
                out.append(Check(key, None, lo, hi, False,
                                 f"not measured: the run ({dur:g} s) ends before the {d} step "
                                 f"at {st[0]:g} s"))
                continue
        if v is None or isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            note = _null_note(key) if v is None else f"not a finite number: {v!r}"
            out.append(Check(key, None, lo, hi, False, note))
            continue
        notes = []
        if lo is not None and v < lo:
            notes.append(f"below min by {lo - v:.4g}")
        if hi is not None and v > hi:
            notes.append(f"above max by {v - hi:.4g}")
        out.append(Check(key, v, lo, hi, not notes, "; ".join(notes)))
    return out


def format_bound(lo: float | None, hi: float | None) -> str:
    """``"<= 20"``, ``">= 0.002"`` or ``"0.1 .. 2"``."""
    if lo is not None and hi is not None:
        return f"{lo:g} .. {hi:g}"
    if hi is not None:
        return f"<= {hi:g}"
    return f">= {lo:g}"


def format_value(v) -> str:
    if v is None:
        return "null"
    if isinstance(v, int) or (isinstance(v, float) and v.is_integer() and abs(v) < 1e9):
        return f"{int(v)}"
    return f"{v:.4g}"


# ------------------------------------------------------------------------- worker
def _run_one(job: dict) -> dict:
    """Worker: fly one scenario (in a fresh process) and return JSON-able results.

    Parameters
    ----------
    job : dict
        scenario (path), config (path or None), gains (path or None), out (folder),
        duration (s or None).

    Returns
    -------
    dict
        ok, metrics, plots, elapsed_s; or ok False with error and traceback (also
        written to OUT/error.txt).
    """
    t0 = time.monotonic()
    out = Path(job["out"])
    try:
        from star_twin.config import load_config
        from star_twin.control.gains import load_gains
        from star_twin.runner import run_sim
        from star_twin.scenario import load_scenario

        cfg = load_config(job["config"])
        gains = load_gains(job["gains"])
        from star_twin.twin.params import load_overrides

        base = load_overrides(job["params"]) if job.get("params") else None
        sc = load_scenario(job["scenario"], base_params=base)
        res = run_sim(sc, cfg, gains, out, job["duration"], rrd=False, progress=False)
        return {"ok": True, "metrics": _jsonable(res.metrics), "plots": [str(p) for p in res.plots],
                "elapsed_s": time.monotonic() - t0}
    except BaseException as e:  # noqa: BLE001 - everything goes into the report
        tb = traceback.format_exc()
        try:
            out.mkdir(parents=True, exist_ok=True)
            (out / "error.txt").write_text(tb)
        except OSError:
            pass
        text = str(e).strip().splitlines()[0] if str(e).strip() else ""
        return {"ok": False, "error": f"{type(e).__name__}: {text}" if text else type(e).__name__,
                "traceback": tb, "elapsed_s": time.monotonic() - t0}


def _jsonable(o):
    if isinstance(o, dict):
        return {k: _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if hasattr(o, "item") and not isinstance(o, (str, bytes)):
        return _jsonable(o.item())
    return o


# -------------------------------------------------------------------------- suite
@dataclass
class ScenarioResult:
    """One scenario of the suite.

    Attributes
    ----------
    name : str
    path : Path
        The scenario file.
    out_dir : Path
        Its run folder.
    checks : list of Check
    error : str or None
        Worker error (the run failed): one line; ``traceback`` holds the rest.
    elapsed_s : float
        Wall time of the run in its worker, s.
    metrics : dict or None
    plots : list of Path
    """

    name: str
    path: Path
    out_dir: Path
    checks: list = field(default_factory=list)
    error: str | None = None
    traceback: str = ""
    elapsed_s: float = 0.0
    metrics: dict | None = None
    plots: list = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return self.error is None and all(c.passed for c in self.checks)


@dataclass
class SuiteResult:
    """The whole validation.

    Attributes
    ----------
    out_dir : Path
    results : list of ScenarioResult
        In the order the scenarios were given.
    gains_path, config_path : str
    gains_sha256, gains_text : str
    config_sha256 : str
    started, finished : datetime
    jobs : int
    duration_s : float or None
        The --duration override.
    params_path : str or None
        The --params plant file (None: each scenario's own plant).
    report_md, report_html : Path or None
    """

    out_dir: Path
    results: list
    gains_path: str
    gains_sha256: str
    gains_text: str
    config_path: str
    config_sha256: str
    started: datetime
    finished: datetime | None = None
    jobs: int = 1
    duration_s: float | None = None
    params_path: str | None = None
    report_md: Path | None = None
    report_html: Path | None = None

    @property
    def passed(self) -> bool:
        return all(r.passed for r in self.results)

    @property
    def exit_code(self) -> int:
        return 0 if self.passed else 1



def _prepare(scenarios, gains, config, params=None):
    """Load and cross-check every input before any run (UserError on the first problem)."""
    import hashlib

    from star_twin.config import DEFAULT_CONFIG, load_config
    from star_twin.control.gains import load_gains
    from star_twin.control.mixer import Mixer
    from star_twin.scenario import all_scenarios, load_scenario

    cfg = load_config(config)
    g = load_gains(gains)
    Mixer(cfg, g.weights, g.source)                  # weights vs thruster layout
    names = list(scenarios) if scenarios else all_scenarios()
    if not names:
        raise ConfigError("no scenario given and none found in scenarios/")
    from star_twin.twin.params import load_overrides

    base = load_overrides(params) if params is not None else None
    loaded = [load_scenario(n, base_params=base) for n in names]
    seen: dict[str, Path] = {}
    for sc in loaded:
        if sc.name in seen:
            raise ConfigError(f"{sc.path}: scenario name {sc.name!r} is also used by {seen[sc.name]}; "
                              f"each run needs its own folder: give each scenario once, with a unique name")
        seen[sc.name] = sc.path
        n = cfg.period_s / sc.params.physics_dt
        if abs(n - round(n)) > 1e-9 or round(n) < 1:
            raise ConfigError(f"{sc.path}: twin.physics_dt = {sc.params.physics_dt:g} s does not "
                              f"divide control.period_s = {cfg.period_s:g} s of {cfg.source}")
    cpath = Path(config) if config is not None else DEFAULT_CONFIG
    csha = hashlib.sha256(cpath.read_bytes()).hexdigest()
    return cfg, g, loaded, str(cpath), csha


def run_suite(scenarios=None, gains=None, config=None, out_dir=None, jobs: int | None = None,
              duration_s: float | None = None, stream=None, force: bool = False,
              params=None) -> SuiteResult:
    """Fly the acceptance suite and write the reports.

    Parameters
    ----------
    scenarios : list of str or Path, optional
        Names (scenarios/) or .toml paths; every scenario in scenarios/ by default.
    gains, config : str or Path, optional
        Gain file and flight configuration (repository defaults when omitted).
    out_dir : str or Path, optional
        Report folder, default ``runs/validate-<timestamp>/``.
    jobs : int, optional
        Worker processes, default min(2, cpu count).
    duration_s : float, optional
        Fly every scenario for this long instead of its own duration_s, s.
    stream : file, optional
        Progress lines (default stderr).
    force : bool
        Replace a suite or run already in ``out_dir`` (else that is refused).
    params : str or Path, optional
        Parameter override file (``[twin]``, e.g. compare --fit's fit.toml): the base
        plant of every scenario (a scenario's own [twin] keys still apply on top).

    Returns
    -------
    SuiteResult

    Raises
    ------
    UserError
        Unknown scenario, bad gain/configuration/scenario file, bad option, all
        before any run starts.
    """
    stream = stream or sys.stderr
    if jobs is not None and jobs < 1:
        raise UserError(f"--jobs {jobs}: allowed: an integer >= 1")
    cfg, g, loaded, cpath, csha = _prepare(scenarios, gains, config, params)
    from star_twin.scenario import run_duration

    for sc in loaded:                              # the same duration rule as `run`, before any run
        run_duration(sc, duration_s, cfg.period_s)
    out = prepare_run_dir(out_dir, "validate", force=force)
    _check_writable(out)
    jobs = min(jobs or _DEFAULT_JOBS, len(loaded))
    results, used = [], set()
    for sc in loaded:
        d = safe_name(sc.name)
        k = 2
        while d in used:
            d, k = f"{safe_name(sc.name)}-{k}", k + 1
        used.add(d)
        results.append(ScenarioResult(sc.name, sc.path, out / d))
    suite = SuiteResult(out, results, g.source, g.sha256, g.text, cpath, csha, datetime.now(),
                        jobs=jobs, duration_s=duration_s,
                        params_path=None if params is None else str(params))
    job_of = [{"scenario": str(sc.path), "config": None if config is None else str(config),
               "gains": None if gains is None else str(gains), "out": str(r.out_dir),
               "duration": duration_s, "params": None if params is None else str(params)}
              for sc, r in zip(loaded, results)]
    print(f"validate: {len(loaded)} scenario{'s' * (len(loaded) != 1)} on {jobs} process"
          f"{'es' * (jobs != 1)}, gains {g.source} (sha256 {g.sha256[:12]}), "
          f"{'duration ' + format(duration_s, 'g') + ' s, ' if duration_s else ''}"
          f"{'plant ' + str(params) + ', ' if params is not None else ''}-> {out}/",
          file=stream, flush=True)
    t0 = time.monotonic()
    done = [0]

    def finish(i: int, r: dict) -> None:
        res = results[i]
        res.elapsed_s = float(r.get("elapsed_s") or 0.0)
        if r.get("ok"):
            res.metrics = r["metrics"]
            res.plots = [Path(p) for p in r["plots"]]
            res.checks = check_acceptance(res.metrics, loaded[i].acceptance, loaded[i].reference)
        else:
            res.error = r.get("error") or "unknown error"
            if unfinished(res.out_dir):
                res.error += " (run unfinished: its partial log.csv is kept, run.json says finished false)"
            res.traceback = r.get("traceback", "")
        done[0] += 1
        n_bad = sum(not c.passed for c in res.checks)
        why = (f": {res.error}" if res.error else
               f": {n_bad} of {len(res.checks)} checks failed" if n_bad else
               "" if res.checks else " (no acceptance checks)")
        print(f"[{done[0]:{len(str(len(results)))}d}/{len(results)}] "
              f"{'PASS' if res.passed else 'FAIL'}  {res.name}  {res.elapsed_s:.1f} s{why}",
              file=stream, flush=True)

    broken = _run_pool(job_of, jobs, finish)
    for i in broken:                               # a process died: retry each alone
        _run_pool([job_of[i]], 1, lambda _j, r, i=i: finish(i, r), retry=False)
    suite.finished = datetime.now()
    print(f"validate: {sum(r.passed for r in results)}/{len(results)} passed in "
          f"{time.monotonic() - t0:.1f} s", file=stream, flush=True)
    suite.report_md, suite.report_html = write_reports(suite)
    return suite


def _check_writable(out: Path) -> None:
    """Refuse, before any run, a report folder that cannot be written to."""
    probe = out / ".write-test"
    try:
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise UserError(f"--out {out}: cannot write there ({e.strerror})") from None


def _run_pool(jobs_list: list, n: int, finish, retry: bool = True) -> list[int]:
    """Run jobs in a spawn pool; call finish(i, result). Returns indices to retry."""
    ctx = mp.get_context("spawn")
    broken = []
    ex = cf.ProcessPoolExecutor(max_workers=n, mp_context=ctx)
    try:
        futs = {ex.submit(_run_one, j): i for i, j in enumerate(jobs_list)}
        for f in cf.as_completed(futs):
            i = futs[f]
            try:
                r = f.result()
            except cf.process.BrokenProcessPool as e:
                if retry:
                    broken.append(i)
                    continue
                r = {"ok": False, "error": f"worker process died ({e})", "traceback": "",
                     "elapsed_s": 0.0}
            except Exception as e:  # noqa: BLE001 - e.g. a result that does not unpickle
                r = {"ok": False, "error": f"{type(e).__name__}: {e}",
                     "traceback": traceback.format_exc(), "elapsed_s": 0.0}
            finish(i, r)
    except BaseException:                          # Ctrl-C: stop the workers we started
        ex.shutdown(wait=False, cancel_futures=True)
        for proc in list((getattr(ex, "_processes", None) or {}).values()):
            proc.terminate()
        raise
    ex.shutdown(wait=True)
    return sorted(broken)


# ------------------------------------------------------------------------ reports
def _machine() -> dict:
    info = {"host": platform.node(), "platform": platform.platform(),
            "python": platform.python_version(), "cpus": os.cpu_count()}
    try:                                           # no MuJoCo import in the parent
        from importlib.metadata import version
        info["mujoco"] = version("mujoco")
    except Exception:  # noqa: BLE001
        pass
    try:
        from star_twin import __version__
        info["star_twin"] = __version__
    except Exception:  # noqa: BLE001
        pass
    try:
        rev = subprocess.run(["git", "-C", str(_REPO), "rev-parse", "--short", "HEAD"],
                             capture_output=True, text=True, timeout=5)
        if rev.returncode == 0:
            dirty = subprocess.run(["git", "-C", str(_REPO), "status", "--porcelain"],
                                   capture_output=True, text=True, timeout=5)
            info["git"] = rev.stdout.strip() + (" (uncommitted changes)" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        pass
    return info


def _rel(p: Path, base: Path) -> str:
    try:
        return os.path.relpath(p, base).replace(os.sep, "/")
    except ValueError:
        return str(p)


def write_reports(suite: SuiteResult) -> tuple[Path, Path]:
    """Write DIR/report.md, DIR/report.html and DIR/summary.json.

    Returns
    -------
    (Path, Path)
        The Markdown and HTML reports.
    """
    out = suite.out_dir
    mach = _machine()
    verdict = "PASS" if suite.passed else "FAIL"
    n_pass = sum(r.passed for r in suite.results)
    head = [("result", f"{verdict}: {n_pass}/{len(suite.results)} scenarios passed"),
            ("date", suite.started.isoformat(timespec="seconds")),
            ("gain file", suite.gains_path), ("gain sha256", suite.gains_sha256),
            ("configuration", suite.config_path), ("configuration sha256", suite.config_sha256),
            ("duration", "each scenario's own" if suite.duration_s is None
             else f"{suite.duration_s:g} s for every scenario (--duration)"),
            ("plant", "each scenario's own" if suite.params_path is None
             else f"{suite.params_path} under each scenario's [twin] (--params)"),
            ("processes", str(suite.jobs)),
            ("machine", ", ".join(f"{k} {v}" for k, v in mach.items()))]

    # ---- Markdown
    md = [f"# star-twin validate: {verdict}", ""]
    md += [f"- **{k}**: {v}" for k, v in head] + [""]
    md += ["## Summary", "", "| scenario | result | checks passed | wall time | run folder |",
           "|---|---|---|---|---|"]
    for r in suite.results:
        checks = "-" if r.error else f"{sum(c.passed for c in r.checks)}/{len(r.checks)}"
        md.append(f"| {r.name} | {'PASS' if r.passed else 'FAIL'} | {checks} | {r.elapsed_s:.1f} s "
                  f"| [{_rel(r.out_dir, out)}/]({_rel(r.out_dir, out)}/) |")
    md.append("")
    for r in suite.results:
        md += [f"## {r.name}: {'PASS' if r.passed else 'FAIL'}", "",
               f"Scenario file `{r.path}`, run folder `{_rel(r.out_dir, out)}/`.", ""]
        if r.error:
            md += [f"**FAILED: the run raised an error**: `{r.error}`", ""]
            if r.traceback:
                md += ["```", r.traceback.rstrip(), "```", ""]
            md += [f"Reproduce: `{rerun_command(suite, r)}`", ""]
            continue
        if r.checks:
            md += ["| metric | measured | bound | result | note |", "|---|---|---|---|---|"]
            for c in r.checks:
                md.append(f"| `{c.key}` | {format_value(c.measured)} | {c.bound_text()} | "
                          f"{'PASS' if c.passed else 'FAIL'} | {c.note} |")
            md.append("")
        else:
            md += ["No [acceptance] envelopes in this scenario: passes when the run completes.", ""]
        md += _md_extra(r, suite)
        for p in r.plots:
            md += [f"![{r.name} {p.stem}]({_rel(p, out)})", ""]
    md += ["## Gain file", "", f"`{suite.gains_path}`, sha256 `{suite.gains_sha256}`", "",
           "```toml", suite.gains_text.rstrip(), "```", ""]
    md_path = out / "report.md"
    md_path.write_text("\n".join(md))

    # ---- HTML
    e = html.escape
    h = ["<!DOCTYPE html>", "<html><head><meta charset='utf-8'>",
         f"<title>star-twin validate: {verdict}</title>", "<style>",
         "body{font-family:sans-serif;margin:2em;max-width:1200px}",
         "table{border-collapse:collapse;margin:0.5em 0}",
         "td,th{border:1px solid #bbb;padding:3px 8px;text-align:left}",
         ".PASS{background:#d8f5d8}.FAIL{background:#f8d0d0}",
         "pre{background:#f4f4f4;padding:8px;overflow:auto}img{max-width:100%}",
         "</style></head><body>",
         f"<h1>star-twin validate: <span class='{verdict}'>{verdict}</span></h1>", "<table>"]
    h += [f"<tr><th>{e(k)}</th><td>{e(str(v))}</td></tr>" for k, v in head] + ["</table>"]
    h += ["<h2>Summary</h2><table><tr><th>scenario</th><th>result</th><th>checks passed</th>"
          "<th>wall time</th><th>run folder</th></tr>"]
    for r in suite.results:
        res = "PASS" if r.passed else "FAIL"
        checks = "-" if r.error else f"{sum(c.passed for c in r.checks)}/{len(r.checks)}"
        rel = _rel(r.out_dir, out)
        h.append(f"<tr><td><a href='#{e(safe_name(r.name))}'>{e(r.name)}</a></td><td class='{res}'>{res}"
                 f"</td><td>{checks}</td><td>{r.elapsed_s:.1f} s</td>"
                 f"<td><a href='{e(rel)}/'>{e(rel)}/</a></td></tr>")
    h.append("</table>")
    for r in suite.results:
        res = "PASS" if r.passed else "FAIL"
        h += [f"<h2 id='{e(safe_name(r.name))}'>{e(r.name)}: <span class='{res}'>{res}</span></h2>",
              f"<p>Scenario file <code>{e(str(r.path))}</code>, run folder "
              f"<code>{e(_rel(r.out_dir, out))}/</code>.</p>"]
        if r.error:
            h.append(f"<p class='FAIL'><b>FAILED: the run raised an error</b>: <code>{e(r.error)}</code></p>")
            if r.traceback:
                h.append(f"<pre>{e(r.traceback)}</pre>")
            h.append(f"<p>Reproduce: <code>{e(rerun_command(suite, r))}</code></p>")
            continue
        if r.checks:
            h.append("<table><tr><th>metric</th><th>measured</th><th>bound</th><th>result</th>"
                     "<th>note</th></tr>")
            for c in r.checks:
                cr = "PASS" if c.passed else "FAIL"
                h.append(f"<tr><td><code>{e(c.key)}</code></td><td>{e(format_value(c.measured))}</td>"
                         f"<td>{e(c.bound_text())}</td><td class='{cr}'>{cr}</td><td>{e(c.note)}</td></tr>")
            h.append("</table>")
        else:
            h.append("<p>No [acceptance] envelopes in this scenario: passes when the run completes.</p>")
        for line in _md_extra(r, suite):
            if line:
                h.append(f"<p>{e(line.lstrip('- ').replace('`', ''))}</p>")
        for p in r.plots:
            h.append(f"<p><img src='{e(_rel(p, out))}' alt='{e(r.name)} {e(p.stem)}'></p>")
    h += ["<h2>Gain file</h2>", f"<p><code>{e(suite.gains_path)}</code>, sha256 "
          f"<code>{e(suite.gains_sha256)}</code></p>", f"<pre>{e(suite.gains_text)}</pre>",
          "</body></html>"]
    html_path = out / "report.html"
    html_path.write_text("\n".join(h))

    # ---- JSON
    summ = {"passed": suite.passed, "exit_code": suite.exit_code,
            "date": suite.started.isoformat(timespec="seconds"),
            "gains": suite.gains_path, "gains_sha256": suite.gains_sha256,
            "config": suite.config_path, "config_sha256": suite.config_sha256,
            "duration_s": suite.duration_s, "jobs": suite.jobs, "machine": mach,
            "params": suite.params_path,
            "scenarios": [{"name": r.name, "path": str(r.path), "out_dir": str(r.out_dir),
                           "passed": r.passed, "error": r.error, "elapsed_s": r.elapsed_s,
                           "checks": [{"key": c.key, "measured": c.measured, "min": c.min,
                                       "max": c.max, "passed": c.passed, "note": c.note}
                                      for c in r.checks]} for r in suite.results]}
    (out / "summary.json").write_text(json.dumps(_jsonable(summ), indent=2, allow_nan=False))
    return md_path, html_path


def rerun_command(suite: SuiteResult, r: ScenarioResult) -> str:
    """The ``star-twin run`` line that re-flies a scenario with a recording (run.rrd)."""
    import shlex

    parts = ["star-twin", "run", str(r.path), "--gains", suite.gains_path]
    if suite.config_path != str(_REPO / "config" / "flight.toml"):
        parts += ["--config", suite.config_path]
    if suite.duration_s is not None:
        parts += ["--duration", f"{suite.duration_s:g}"]
    rec = r.out_dir / "rerun"
    parts += ["--out", str(rec)]
    replay = f"star-twin replay {shlex.quote(str(rec / 'run.rrd'))}"
    return " ".join(shlex.quote(x) for x in parts) + " && " + replay


def _md_extra(r: ScenarioResult, suite: SuiteResult | None = None) -> list[str]:
    """Run facts worth a line: how to inspect a failure, warnings, events, real-time factor."""
    m = r.metrics or {}
    lines = []
    if suite is not None and not r.passed:
        lines.append(f"- to inspect in the rerun viewer (validate writes no run.rrd): "
                     f"`{rerun_command(suite, r)}`")
    if m.get("warnings"):
        lines.append(f"- MuJoCo warnings: {m['warnings']}")
    ev = m.get("events") or []
    if ev:
        shown = "; ".join(f"{x['t']:.1f} s {x['text']}" for x in ev[:8])
        lines.append(f"- events ({len(ev)}): {shown}{' ...' if len(ev) > 8 else ''}")
    if m.get("real_time_factor"):
        lines.append(f"- real-time factor {m['real_time_factor']:.1f}x, "
                     f"duration {m.get('duration_s', 0):g} s")
    return lines + ([""] if lines else [])


# ---------------------------------------------------------------------------- CLI
def cmd_validate(args) -> int:
    """``star-twin validate``: 0 all pass, 1 any fail (UserError -> 2 through the CLI)."""
    suite = run_suite(args.scenarios or None, args.gains, args.config, args.out, args.jobs,
                      args.duration, force=args.force, params=args.params)
    print(f"{'PASS' if suite.passed else 'FAIL'}: {sum(r.passed for r in suite.results)}/"
          f"{len(suite.results)} scenarios passed; report {suite.report_md} and {suite.report_html}")
    for r in suite.results:
        if not r.passed:
            why = r.error or ", ".join(f"{c.key} = {format_value(c.measured)} (bound {c.bound_text()})"
                                      for c in r.checks if not c.passed)
            print(f"  FAIL {r.name}: {why}")
    return suite.exit_code


def add_validate_parser(sub) -> argparse.ArgumentParser:
    """Add the ``validate`` subcommand to an argparse subparsers object."""
    v = sub.add_parser("validate", help="fly the acceptance suite in the twin and write a report")
    v.add_argument("scenarios", nargs="*", metavar="SCENARIO",
                   help="scenario names or .toml paths (default: every scenario in scenarios/)")
    v.add_argument("--gains", help="gain file (default config/gains.toml)")
    v.add_argument("--config", help="flight configuration (default config/flight.toml)")
    v.add_argument("--out", help="report folder (default runs/validate-<timestamp>/)")
    v.add_argument("--jobs", type=positive_int, default=None, metavar="N",
                   help=f"parallel processes (default min(2, CPUs) = {_DEFAULT_JOBS})")
    v.add_argument("--duration", type=duration_arg, default=None, metavar="S",
                   help="fly every scenario for S seconds instead of its own duration (<= 3600)")
    v.add_argument("--force", action="store_true",
                   help="replace the suite already in --out (its reports and run files)")
    v.add_argument("--params", metavar="FILE", help="parameter override file ([twin]) for the "
                   "twin, e.g. compare --fit's fit.toml: fly the identified vehicle")
    v.set_defaults(func=cmd_validate)
    return v


__all__ = ["Check", "ScenarioResult", "SuiteResult", "metric_value", "check_acceptance",
           "format_bound", "run_suite", "write_reports", "cmd_validate", "add_validate_parser"]
