"""A campaign's folder: claimed like a run folder, with the campaign's fingerprint in run.json.

A fresh campaign claims its folder (:func:`star_twin.session.rundir.prepare_run_dir`:
atomic, never a folder that holds other runs or the user's files) and records its
:func:`~star_twin.campaign.fingerprint.fingerprint`. ``--resume`` goes on only in a
folder whose run.json is a campaign's with the same fingerprint; anything else is
refused (exit 2) with what changed.

Imports: core, session.rundir, campaign.fingerprint.
"""
from __future__ import annotations

import os
import socket
from pathlib import Path

from star_twin.campaign.fingerprint import differences, fingerprint
from star_twin.core.errors import UserError
from star_twin.session.rundir import MARKER, mark_started, prepare_run_dir, refuse_live, run_status

KIND = "sweep"


def open_campaign(out: Path, sweep, resume: bool) -> bool:
    """Claim ``out`` for ``sweep`` (or, with ``resume``, check it is this campaign's).

    Returns
    -------
    bool
        True when this call created the folder (a failure before any row may remove it).

    Raises
    ------
    UserError
        The folder is not free (see prepare_run_dir), or ``resume`` finds another
        campaign there: which file and key, or the code version, changed.
    """
    fp = fingerprint(sweep)
    if resume and os.path.lexists(out / MARKER):
        check_same(out, fp)
        mark_started(out, finished=False, pid=os.getpid(), host=socket.gethostname(), fingerprint=fp)
        return False
    if os.path.lexists(out / MARKER):
        raise UserError(f"--out {out}: a campaign's results are already there; use --resume to go on "
                        "with it, or another --out")
    created = not os.path.lexists(out)
    prepare_run_dir(out, sweep.name)
    mark_started(out, kind=KIND, sweep=sweep.name, sweep_file=str(sweep.path), fingerprint=fp)
    return created


def check_same(out: Path, fp: dict) -> None:
    """Refuse to resume a campaign folder whose fingerprint is not ``fp``."""
    doc = run_status(out)
    if doc is None or doc.get("kind") != KIND or not isinstance(doc.get("fingerprint"), dict):
        raise UserError(f"--resume {out}: its {MARKER} is not a campaign's (or has no fingerprint); "
                        "allowed: the --out of an earlier sweep of the same campaign")
    refuse_live(out, doc, "--resume")
    diff = differences(doc["fingerprint"], fp)
    if diff:
        raise UserError(f"--resume {out}: another campaign than the one flown there: "
                        + " | ".join(diff) + "; use another --out (the rows would mix two campaigns)")


__all__ = ["open_campaign", "check_same"]
