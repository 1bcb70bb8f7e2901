"""Run folders: one run per folder, and a marker that says whether it finished.

A run folder holds the files of exactly one run (:data:`RUN_FILES`). Reusing a
folder that already holds a run is refused (one line, exit 2) unless ``force``
is given, which first removes those files (and nothing else). ``run.json`` is
written when a run starts, with ``"finished": false``, and rewritten with
``"finished": true`` when it ends normally: a run that was killed or crashed
leaves ``false`` behind, and readers (compare, validate) say so.

Imports: only the standard library and :mod:`star_twin.core.errors`.
"""
from __future__ import annotations

import json
import re
import sys
from datetime import datetime
from pathlib import Path

from star_twin.core.errors import UserError

#: Marker file of a run folder.
MARKER = "run.json"
#: Every file a run (sim, HIL, compare, validate) writes into its folder.
RUN_FILES = (MARKER, "log.csv", "metrics.json", "response.png", "thrust.png", "propeller.png",
             "run.rrd", "timing.csv", "error.txt", "compare.json", "compare.png", "fit.toml",
             "report.md", "report.html", "summary.json")


def safe_name(name: str) -> str:
    """A scenario name as one safe path component (no separators, no leading dots).

    ``"../../escaped"`` -> ``"escaped"``; an empty result -> ``"scenario"``.
    """
    s = re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._")
    return s or "scenario"


def default_run_dir(name: str) -> Path:
    """``runs/<safe name>-<YYYYmmdd-HHMMSS>``, always inside ``runs/``; ``-2``, ``-3``...
    appended when a run of the same name started in the same second."""
    base = Path("runs") / f"{safe_name(name)}-{datetime.now().strftime('%Y%m%d-%H%M%S')}"
    out, k = base, 2
    while out.exists():
        out, k = base.with_name(f"{base.name}-{k}"), k + 1
    return out


def held_run_files(folder: Path) -> list[str]:
    """The run files in ``folder`` and in those of its sub-folders that hold a run.

    Relative names. A sub-folder holds a run only when it has its own ``run.json``
    (a suite's scenario runs, compare's ``twin/``): other folders and their files
    are not a run's and are never touched.
    """
    found = [f for f in RUN_FILES if (folder / f).exists()]
    if folder.is_dir():
        for sub in sorted(p for p in folder.iterdir() if p.is_dir() and (p / MARKER).is_file()):
            found += [f"{sub.name}/{f}" for f in RUN_FILES if (sub / f).exists()]
    return found


def _clear(folder: Path, names: list[str]) -> None:
    for rel in names:
        p = folder / rel
        try:
            p.unlink()
        except OSError as e:
            raise UserError(f"--force: cannot remove {p} ({e.strerror})") from None
    for sub in {folder / rel.split("/")[0] for rel in names if "/" in rel}:
        for child in (sub / "twin", sub):           # compare's twin/ inside a suite run, then the run
            try:
                child.rmdir()                        # only if now empty
            except OSError:
                pass


def prepare_run_dir(out_dir, name: str, *, force: bool = False, option: str = "--out") -> Path:
    """Create the folder for one run; refuse one that already holds a run.

    Parameters
    ----------
    out_dir : str or Path or None
        The folder asked for; None gives :func:`default_run_dir`.
    name : str
        Scenario (or suite) name, for the default folder.
    force : bool
        Remove the run files already there (:func:`held_run_files`) instead of refusing.
    option : str
        The command-line option named in errors.

    Returns
    -------
    Path
        The folder, created, with no run files in it.

    Raises
    ------
    UserError
        Not a folder, cannot be created, or holds a run and ``force`` is False.
    """
    out = Path(out_dir) if out_dir else default_run_dir(name)
    if out.exists() and not out.is_dir():
        raise UserError(f"{option} {out}: exists and is not a folder; allowed: a new or empty folder")
    held = held_run_files(out) if out.is_dir() else []
    if held:
        if not force:
            shown = ", ".join(held[:4]) + (f" and {len(held) - 4} more" if len(held) > 4 else "")
            raise UserError(f"{option} {out}: already holds a run ({shown}); use another folder, "
                            "or --force to remove those files first")
        _clear(out, held)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"{option} {out}: cannot create the folder ({e.strerror})") from None
    return out


def mark_started(folder: Path, **info) -> None:
    """Write ``run.json`` with ``finished: false`` (plus ``info``, JSON-able)."""
    doc = {"finished": False, "started": datetime.now().isoformat(timespec="seconds"),
           "argv": sys.argv[1:], **info}
    try:
        (Path(folder) / MARKER).write_text(json.dumps(doc, indent=2))
    except OSError as e:
        raise UserError(f"{folder}: cannot write {MARKER} ({e.strerror})") from None


def mark_finished(folder: Path) -> None:
    """Rewrite ``run.json`` with ``finished: true`` and the end time."""
    doc = run_status(folder) or {}
    doc.update(finished=True, ended=datetime.now().isoformat(timespec="seconds"))
    try:
        (Path(folder) / MARKER).write_text(json.dumps(doc, indent=2))
    except OSError as e:
        raise UserError(f"{folder}: cannot write {MARKER} ({e.strerror})") from None


def run_status(folder) -> dict | None:
    """The folder's ``run.json`` as a dict, or None when there is none or it is unreadable."""
    p = Path(folder) / MARKER
    try:
        if not p.is_file() or p.stat().st_size > 1_000_000:
            return None
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    return doc if isinstance(doc, dict) else None


def unfinished(folder) -> bool:
    """True when the folder's ``run.json`` says the run did not finish."""
    doc = run_status(folder)
    return doc is not None and doc.get("finished") is False
