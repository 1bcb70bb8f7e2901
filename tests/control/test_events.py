"""Typed flight events: matched on their kind, never on their words."""
from __future__ import annotations

import json
import pickle

from star_twin.control.events import EventKind, FlightEvent


def test_an_event_is_its_text_with_a_kind_that_survives_pickling_and_json():
    ev = FlightEvent(EventKind.TARGET_LOST, "target lost: 3 of 84 scans found no edge")
    assert ev == "target lost: 3 of 84 scans found no edge" and ev.kind is EventKind.TARGET_LOST
    back = pickle.loads(pickle.dumps(ev))
    assert back == ev and back.kind is EventKind.TARGET_LOST
    assert json.loads(json.dumps({"text": ev})) == {"text": str(ev)}
    assert EventKind.STALE_FRAME.lost and EventKind.THRUSTER_FAULT.lost and not EventKind.ENGAGED.lost


def test_the_run_book_counts_losses_by_kind_whatever_the_words():
    from types import SimpleNamespace

    import numpy as np

    from star_twin.runner import RunBook

    class _FC:
        mixer = SimpleNamespace(rpm_limit=3200.0)
        est = None

    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        book = RunBook(Path(d), _FC(), rrd=False)
        out = SimpleNamespace(meas=np.zeros(6), rates=np.zeros(3), thrust=np.zeros(8), locked=False,
                              mode="lost", saturated=np.zeros(6, bool), rpm=np.zeros(8),
                              events=(FlightEvent(EventKind.TARGET_LOST, "reworded: the squares went away"),
                                      FlightEvent(EventKind.ENGAGED, "target lost (not really)")))
        rec = SimpleNamespace(t=0.0, ref=np.zeros(6), out=out, thrusters=SimpleNamespace(rpm=np.zeros(8), faults=()),
                              frame=None)
        book.add(rec, np.zeros(6))
        book.abort()
    assert book.lock_lost == 1
