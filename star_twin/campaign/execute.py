"""Running a campaign on Dask, and the worker function each run is.

:func:`fly_run` is a pure function of its job (a small dict: paths, sample index,
overrides, seed): it flies one scenario in the twin, headless, checks the scenario's
envelopes and returns the results-table row. The same job gives the same row (but its
``elapsed_s`` and ``m:real_time_factor``) on any worker, local or remote.

:func:`run_campaign` submits the runs not yet in the table to a Dask cluster: by default
a ``distributed.LocalCluster`` of worker processes (one thread each: MuJoCo and its GL
context stay in one thread), or any running scheduler by address
(``tcp://host:8786``: SLURM via dask-jobqueue, Kubernetes via dask-kubernetes, ...).
Rows are streamed to ``results.csv`` as runs finish; Dask does the scheduling.
"""
from __future__ import annotations

import functools
import logging
import socket
import sys
import time
import uuid
from dataclasses import dataclass, field, replace
from pathlib import Path

from star_twin.campaign.spec import Sweep, draw_sample, overrides, vehicle_changes
from star_twin.campaign.table import ResultTable, columns, run_key
from star_twin.core.errors import UserError
from star_twin.core.processes import stop_processes
from star_twin.core.progress import Progress


def metric_keys() -> list[str]:
    """Every metric a run reports, as acceptance keys (``x.settling_time_s``, ``lock_lost``)."""
    from star_twin.recording.runlog import DOFS
    from star_twin.session.scenario import DOF_METRICS, RUN_METRICS

    return [f"{d}.{m}" for d in DOFS for m in DOF_METRICS] + list(RUN_METRICS)


def envelope_keys(sweep: Sweep, campaign: str | None = None) -> list[str]:
    """``<scenario>/<key>`` for every envelope of every scenario of the sweep."""
    keys = []
    for path in sweep.scenarios:
        sc = _scenario(path, campaign)
        keys += [f"{sc.name}/{k}" for k in sc.acceptance]
    return keys


def header(sweep: Sweep, campaign: str | None = None) -> list[str]:
    return columns(sweep.columns, envelope_keys(sweep, campaign), metric_keys())


# ------------------------------------------------------------------------------ worker
#: How many campaigns' files each worker process keeps. A worker of a remote cluster
#: lives on from campaign to campaign: the files are cached per campaign, so that a gain
#: file, scenario or configuration edited between two campaigns is read again, and within
#: one campaign each file is read once per process, however many it names.
CACHE_CAMPAIGNS = 4


@functools.lru_cache(maxsize=CACHE_CAMPAIGNS)
def _campaign_files(campaign: str) -> dict:
    """The files read so far for ``campaign`` in this process: (loader, path) -> object."""
    return {}


def _read(loader, path, campaign: str | None):
    """``loader(path)``, once per process and campaign (``campaign`` None: read now)."""
    if campaign is None:
        return loader(path)
    files = _campaign_files(campaign)
    if (loader, path) not in files:
        files[loader, path] = loader(path)
    return files[loader, path]


def _config(path: str | None, campaign: str | None = None):
    """The flight configuration at ``path`` (None: the default), as :func:`_read`."""
    from star_twin.core.config import load_config

    return _read(load_config, path, campaign)


def _gains(path: str, campaign: str | None = None):
    """The gain file at ``path``, as :func:`_read`."""
    from star_twin.control.gains import load_gains

    return _read(load_gains, path, campaign)


def _scenario(path: str, campaign: str | None = None):
    """The scenario at ``path``, as :func:`_read`."""
    from star_twin.session.scenario import load_scenario

    return _read(load_scenario, path, campaign)


def one_thread() -> None:
    """In a worker process: OpenCV on one thread (the worker processes share the cores)."""
    import cv2

    if cv2.getNumThreads() != 1:
        cv2.setNumThreads(1)


def margin(checks) -> float | None:
    """Smallest normalised distance to a bound over a run's checks (< 0: outside).

    Each bound contributes (max - v) / |max| or (v - min) / |min|. A bound of 0 (a
    count such as ``lock_lost <= 0``) has no scale: it contributes only when violated,
    by the raw amount (-1 per lock loss), so that passing runs are ranked by the
    envelopes that do have room. A check with no measured value counts as -1.
    None when no check contributes.
    """
    out = []
    for c in checks:
        if c.measured is None:
            out.append(-1.0)
            continue
        for bound, dist in ((c.max, None if c.max is None else c.max - c.measured),
                            (c.min, None if c.min is None else c.measured - c.min)):
            if bound is None:
                continue
            if abs(bound) > 1e-12:
                out.append(dist / abs(bound))
            elif dist < 0:
                out.append(dist)
    return min(out) if out else None


def flown_scenario(job: dict):
    """The job's scenario with the sample's plant parameters and noise seed."""
    from star_twin.twin.params import apply_overrides

    from star_twin.session.scenario import with_camera

    sc = _scenario(job["scenario"], job.get("campaign"))
    params = apply_overrides(sc.params, job["overrides"], f"sample {job['index']}")
    if job.get("vehicle_changes"):
        base = _config(job["config"], job.get("campaign")).vehicle
        params = replanted(params, base, base.with_changes(**job["vehicle_changes"]))
    flown = replace(sc, params=params, seed=sc.seed if job["seed"] is None else job["seed"])
    return with_camera(flown, job.get("camera"), "camera")


def replanted(params, old_vehicle, new_vehicle):
    """``params`` with every field the vehicle file sets (PlantParams.of) that differs
    between the two vehicles taken from the new one; the rest (a scenario's [twin], the
    sample's plant overrides) kept."""
    from dataclasses import fields

    from star_twin.twin.params import PlantParams

    a, b = PlantParams.of(old_vehicle), PlantParams.of(new_vehicle)
    return replace(params, **{f.name: getattr(b, f.name) for f in fields(PlantParams)
                              if getattr(a, f.name) != getattr(b, f.name)})


def flight_config(job: dict):
    """The job's flight configuration: the campaign's, its vehicle with the sample's changes."""
    cfg = _config(job["config"], job.get("campaign"))
    if not job.get("vehicle_changes"):
        return cfg
    from star_twin.core.config import load_config

    return load_config(cfg.source, vehicle=cfg.vehicle.with_changes(**job["vehicle_changes"]))


def fly_run(job: dict) -> dict:
    """Fly one run of a campaign and return its results-table row.

    Parameters
    ----------
    job : dict
        index (int), scenario (path), gains (path), config (path or None),
        overrides ({PlantParams field: value}), seed (int or None: the scenario's),
        duration (s or None), out (run folder), params ({column: value}), campaign
        (str or None: the key of the files' per-process caches, :data:`CACHE_CAMPAIGNS`).

    Returns
    -------
    dict
        The row (:mod:`star_twin.campaign.table` columns); status ``error`` with the
        reason when the run failed.
    """
    from star_twin.session.runner import run_sim
    from star_twin.analysis.acceptance import check_acceptance, metric_value

    one_thread()
    t0 = time.monotonic()
    sc = _scenario(job["scenario"], job.get("campaign"))
    row = {"index": job["index"], "scenario": sc.name, "gains": job["gains"],
           "seed": sc.seed if job["seed"] is None else job["seed"], **job["params"]}
    try:
        flown = flown_scenario(job)
        res = run_sim(flown, flight_config(job), _gains(job["gains"], job.get("campaign")), Path(job["out"]),
                      job["duration"], rrd=False, progress=False, force=True, plots=False)
    except Exception as e:  # noqa: BLE001 - a failed run is a row of the table
        text = str(e).strip().splitlines()[0] if str(e).strip() else ""
        row.update(status="error", passed=False, error=f"{type(e).__name__}: {text}",
                   elapsed_s=time.monotonic() - t0)
        return row
    checks = check_acceptance(res.metrics, sc.acceptance, sc.reference)
    row.update(status="ok", passed=all(c.passed for c in checks), margin=margin(checks), error="",
               elapsed_s=time.monotonic() - t0)
    for c in checks:
        row[f"pass:{sc.name}/{c.key}"] = c.passed
    for k in metric_keys():
        v = metric_value(res.metrics, k)
        row[f"m:{k}"] = float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None
    return row


def error_row(job: dict, exc: BaseException) -> dict:
    """The row of a run whose task failed outside :func:`fly_run` (its worker died)."""
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    return {"index": job["index"], "scenario": _scenario(job["scenario"], job.get("campaign")).name,
            "gains": job["gains"],
            "seed": job["seed"], **job["params"], "status": "error", "passed": False,
            "error": f"{type(exc).__name__}: {text}"}


def jobs_of(sweep: Sweep, out: Path, done: set | frozenset = frozenset(),
            samples: list[int] | None = None, campaign: str | None = None) -> list[dict]:
    """The jobs of a campaign (each sample on each scenario and gain file), less ``done``;
    ``campaign``: the key its files are cached under (:func:`fly_run`)."""
    jobs = []
    config = None if sweep.config is None else str(sweep.config)
    for i in (range(sweep.n_samples) if samples is None else samples):
        s = draw_sample(sweep, i)
        vch = vehicle_changes(_config(config, campaign).vehicle, sweep, s)
        for path in sweep.scenarios:
            sc = _scenario(path, campaign)
            ov = overrides(sc.params, sweep, s)
            for k, g in enumerate(sweep.gains):
                if (i, sc.name, str(g)) in done:
                    continue
                jobs.append({"index": i, "scenario": path, "gains": str(g),
                             "config": None if sweep.config is None else str(sweep.config),
                             "overrides": ov, "vehicle_changes": vch, "seed": s.seed,
                             "duration": sweep.duration_s,
                             "params": dict(zip(sweep.columns, s.values)), "camera": sweep.camera, "campaign": campaign,
                             "out": str(out / "runs" / f"{i:05d}-{sc.name}-g{k}")})
    return jobs


# ------------------------------------------------------------------------------ driver
@dataclass
class CampaignResult:
    """What :func:`run_campaign` did. ``timing``: :func:`dask_map`'s phases (empty when
    nothing was left to fly)."""

    out_dir: Path
    rows: list[dict]
    ran: int
    wall_s: float
    where: str
    timing: dict = field(default_factory=dict)


def probe_scheduler(scheduler: str | None, timeout_s: float = 5.0) -> None:
    """Refuse at once a ``tcp://host:port`` where nothing listens (before any folder is made).

    A plain TCP connect, ``timeout_s`` s at most: Dask's own client would retry for its
    20 s timeout. Other schemes (tls://, ...) are left to Dask.
    """
    if not scheduler or not scheduler.startswith("tcp://"):
        return
    host, _, port = scheduler[len("tcp://"):].rstrip("/").rpartition(":")
    try:
        with socket.create_connection((host.strip("[]") or "127.0.0.1", int(port)), timeout=timeout_s):
            pass
    except (OSError, ValueError) as e:
        why = e.strerror if isinstance(e, OSError) and e.strerror else str(e) or type(e).__name__
        raise UserError(f"--scheduler {scheduler}: cannot connect ({why}); allowed: the address of "
                        "a running Dask scheduler, tcp://host:port") from None


def _client(workers: int, scheduler: str | None):
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler, timeout="20s"), None, f"scheduler {scheduler}"
        except (OSError, TimeoutError, ValueError) as e:
            raise UserError(f"--scheduler {scheduler}: cannot connect ({str(e).splitlines()[0]}); "
                            "allowed: the address of a running Dask scheduler, tcp://host:port") from None
    cluster = None
    try:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.ERROR,
                               preload=["star_twin.campaign.worker_setup"],   # workers ignore SIGINT
                               # the scheduler's HTTP server (health routes) on a free loopback
                               # port: with no address it takes :8787, and warns if that is taken
                               scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})
        client = Client(cluster)
    except BaseException:                  # e.g. SIGINT while the cluster starts: nothing left
        _silence_dask()
        _kill_local(cluster)
        if cluster is not None:
            try:
                cluster.close(timeout=1)
            except Exception:  # noqa: BLE001 - its processes are gone already
                pass
        raise
    return client, cluster, f"local cluster of {workers} worker process{'es' * (workers != 1)}"


def dask_map(fn, jobs: list, *, workers: int, scheduler: str | None, on_result, label: str,
             stream=None, on_error=None, timing: dict | None = None) -> str:
    """Run ``fn(job)`` for every job on Dask; call ``on_result(result)`` as each comes back.

    A task that raised, or whose worker died, gives ``on_result(on_error(job, exc))``;
    without ``on_error`` its exception propagates. The one place this project schedules work: a ``distributed.LocalCluster`` of
    ``workers`` processes (one thread each), or the scheduler at ``scheduler``. Results
    arrive in completion order; on any exception (Ctrl-C included) the remaining tasks
    are cancelled and the cluster is closed before it propagates.

    ``timing``, when given, receives the phases' wall times, s (``time.monotonic``):
    ``start_s`` (Dask imported, the cluster started or the scheduler reached, the client ready),
    ``runs_s`` (from then to the last result handled) and ``close_s`` (the client and
    a local cluster closed).

    Returns
    -------
    str
        Where the jobs ran, in words.
    """
    t0 = time.monotonic()
    from distributed import as_completed

    client, cluster, where = _client(workers, scheduler)
    t_ready = time.monotonic()
    stream = stream or sys.stderr
    tag = uuid.uuid4().hex[:8]
    futures = []
    try:
        futures = [client.submit(fn, j, key=f"star-twin-{label}-{tag}-{i}", pure=False)
                   for i, j in enumerate(jobs)]
        job_of = {f.key: j for f, j in zip(futures, jobs)}
        for fut in as_completed(futures):
            try:
                res = fut.result()
            except Exception as exc:  # noqa: BLE001 - a task error or a worker death
                if on_error is None:
                    raise
                res = on_error(job_of[fut.key], exc)
            on_result(res)
    except BaseException:                  # SIGINT / SIGTERM (or an error): stop now, quietly
        _stop_local(client, cluster)
        raise
    t_last = time.monotonic()
    for f in futures:
        f.cancel()
    client.close()
    if cluster is not None:
        cluster.close()
    if timing is not None:
        timing.update(start_s=t_ready - t0, runs_s=t_last - t_ready, close_s=time.monotonic() - t_last)
    return where


def _silence_dask() -> None:
    """No more log lines from Dask: what follows (workers killed) is expected. Its exit hook
    that closes the clusters still open is dropped too: a cluster stopped half-built would
    fail its close with a traceback, and this process has killed its workers itself."""
    import atexit

    from distributed.deploy import spec

    for name in ("distributed", "tornado", "asyncio"):
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)
    hook = getattr(spec, "close_clusters", None)
    if hook is not None:
        atexit.unregister(hook)


def _kill_local(cluster) -> None:
    """Kill the local cluster's worker processes (this process's multiprocessing children;
    the nannies run in this process), after telling each nanny not to restart its worker."""
    import multiprocessing as mp

    for nanny in list(getattr(cluster, "workers", {}).values()):
        close = getattr(nanny, "close_gracefully", None)
        if close is not None:
            close()
    stop_processes(mp.active_children(), grace_s=0.0)      # their runs are lost anyway: at once


def _stop_local(client, cluster) -> None:
    """Stop a campaign at once: kill the local workers (their runs are lost anyway), then close.

    A remote cluster keeps its workers; the client only cancels this campaign's tasks.
    """
    _silence_dask()
    if cluster is not None:
        _kill_local(cluster)
    for close in (client.close, *(() if cluster is None else (cluster.close,))):
        try:
            close(timeout=1)
        except Exception:  # noqa: BLE001 - the processes are gone already; nothing to report
            pass


def run_campaign(sweep: Sweep, out: str | Path, *, workers: int = 2, scheduler: str | None = None,
                 resume: bool = False, stream=None) -> CampaignResult:
    """Fly every run of the campaign that the table lacks, on Dask, streaming the rows.

    Parameters
    ----------
    sweep : Sweep
    out : str or Path
        Campaign folder: ``results.csv``, ``runs/<index>-<scenario>-g<k>/``.
    workers : int
        Worker processes of the local cluster (ignored with ``scheduler``).
    scheduler : str, optional
        Address of a running Dask scheduler.
    resume : bool
        Keep the complete rows of an existing ``results.csv`` and fly the rest.
    stream : file, optional
        Progress lines (default stderr).

    Returns
    -------
    CampaignResult

    Raises
    ------
    KeyboardInterrupt
        SIGINT / SIGTERM: the workers are stopped, ``results.csv`` holds every row that
        finished, and the exception's ``rows`` attribute lists them (for a partial report).
    """
    from star_twin.campaign.folder import open_campaign
    from star_twin.session.rundir import release, run_file

    out = Path(out)
    probe_scheduler(scheduler)
    created = open_campaign(out, sweep, resume)      # claimed; --resume: the same campaign only
    campaign = uuid.uuid4().hex                      # its files are read once per process
    try:
        table = ResultTable.open(run_file(out, "results.csv"), header(sweep, campaign), resume)
    except UserError:
        if not resume:
            release(out, created)
        raise
    done = {run_key(r) for r in table.rows}
    jobs = jobs_of(sweep, out, done, campaign=campaign)
    stream = stream or sys.stderr
    t0 = time.monotonic()
    where = "nothing left to fly"
    timing: dict = {}
    try:
        if jobs:
            print(f"sweep {sweep.name}: {len(jobs)} runs to fly ({len(done)} already in {table.path})",
                  file=stream, flush=True)
            bar = Progress("sweep", len(jobs), stream=stream, unit="runs")

            def keep(row: dict) -> None:
                table.add(row)
                bar.add(failed=row.get("status") == "ok" and not row.get("passed"),
                        error=row.get("status") == "error")

            try:
                where = dask_map(fly_run, jobs, workers=workers, scheduler=scheduler, on_result=keep,
                                 label="sweep", stream=stream, on_error=error_row, timing=timing)
            except UserError:                       # e.g. no scheduler there: leave nothing behind
                if not resume and not table.rows:
                    table.close()
                    release(out, created)
                raise
            finally:
                bar.close()
    except KeyboardInterrupt as err:       # SIGINT / SIGTERM: the rows so far, for a partial report
        table.close()
        err.rows = table.rows
        raise
    finally:
        table.close()
    return CampaignResult(out, table.rows, len(jobs), time.monotonic() - t0, where, timing)


__all__ = ["fly_run", "jobs_of", "run_campaign", "dask_map", "CampaignResult", "header",
           "metric_keys", "envelope_keys", "margin"]
