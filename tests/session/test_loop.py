"""The one session loop and its two clocks."""
from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np
import pytest

from star_twin.session.loop import LockstepClock, WallClock, fly


class _Plant:
    def __init__(self):
        self.advanced = 0

    def advance(self):
        self.advanced += 1


class _Loop:
    """Records the times it was stepped at; stop() counts."""

    def __init__(self, work_s=0.0):
        self.ts, self.stops, self.work_s = [], 0, work_s

    def step(self, t):
        self.ts.append(t)
        if self.work_s:
            time.sleep(self.work_s)
        return SimpleNamespace(t=t)

    def stop(self):
        self.stops += 1


class _Book:
    def __init__(self):
        self.rows = []

    def add(self, r, truth):
        self.rows.append((r.t, None if truth is None else truth.copy()))


def test_lockstep_flies_every_step_at_exact_times_and_advances_the_plant_after_each():
    plant, loop, book = _Plant(), _Loop(), _Book()
    truth = iter(np.arange(25, dtype=float))
    why = fly(loop, book, LockstepClock(plant), 25, 0.1, truth=lambda: np.full(6, next(truth)))
    assert why is None
    assert loop.ts == [k * 0.1 for k in range(25)]        # k * period, no accumulated round-off
    assert plant.advanced == 25
    assert [row[1][0] for row in book.rows] == list(range(25))  # truth read before each step, logged


def test_stop_if_stops_the_thrusters_and_returns_the_reason():
    plant, loop, book = _Plant(), _Loop(), _Book()
    seen = []
    why = fly(loop, book, LockstepClock(plant), 100, 0.1,
              after_step=lambda k, t, r: seen.append(k),
              stop_if=lambda r, t: "link lost" if t >= 0.45 else None)
    assert why == "link lost" and loop.stops == 1
    assert seen == [0, 1, 2, 3, 4, 5] and len(book.rows) == 6   # the failing step is logged first
    assert plant.advanced == 5                                  # no advance after the stop


class _SimTime:
    """A simulated monotonic clock: sleep() moves it; work() spends time."""

    def __init__(self, t=100.0):
        self.t = t

    def now(self):
        return self.t

    def sleep(self, dt):
        assert dt > 0
        self.t += dt


def test_wall_clock_keeps_the_schedule_and_skips_overrun_slots():
    P, st = 0.1, _SimTime()
    t0 = st.t + 0.05
    deadlines = []
    clock = WallClock(P, lambda: t0, deadlines.append, now=st.now, sleep=st.sleep)
    loop = _Loop()

    def after(k, t, r):
        st.t += 0.01 if k != 3 else 2.5 * P           # step 3 ends 2.5 periods late

    fly(loop, _Book(), clock, 10, P, after_step=after)
    ks = [round(t / P) for t in loop.ts]
    assert ks == [0, 1, 2, 3, 5, 6, 7, 8, 9]            # slot 4 lost; 5 starts late, then on time
    assert clock.misses == 2                             # step 3 overran the slots of 4 and 5
    assert deadlines == pytest.approx([t0 + k * P for k in ks])
    assert clock.starts[:4] == pytest.approx([t0 + k * P for k in range(4)])   # on time, never early
    assert clock.starts[4] == pytest.approx(t0 + 3 * P + 2.5 * P)              # 5 started late


def test_wall_clock_on_the_real_monotonic_clock_never_starts_early():
    P = 0.02
    t0 = time.monotonic() + 0.01
    clock = WallClock(P, lambda: t0)
    fly(_Loop(), _Book(), clock, 5, P)
    assert all(s >= t0 + k * P - 1e-4 for k, s in enumerate(clock.starts))


def test_an_exception_propagates_to_the_caller():
    class Boom(_Loop):
        def step(self, t):
            raise RuntimeError("camera unplugged")

    with pytest.raises(RuntimeError, match="camera unplugged"):
        fly(Boom(), _Book(), LockstepClock(_Plant()), 3, 0.1)
