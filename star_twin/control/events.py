"""Typed events of the flight computer: a kind to match on, a text for people.

A :class:`FlightEvent` is a ``str`` (its text, as logged in metrics.json and run.rrd)
that also carries its :class:`EventKind`. Code that counts or reacts to events matches
on ``event.kind``, never on the words, so rewording a message changes no metric.
Imports: the standard library only.
"""
from __future__ import annotations

from enum import Enum


class EventKind(Enum):
    """What happened."""

    GYRO_BIAS = "gyro_bias"            # the still period ended: gyro bias measured
    ENGAGED = "engaged"                # vision control engaged (or re-engaged)
    TARGET_LOST = "target_lost"        # a scan found no edge / the tracker lost the target
    STALE_FRAME = "stale_frame"        # the frame grabber delivered no new image
    THRUSTER_FAULT = "thruster_fault"  # the thrusters reported a fault (link lost, ...)

    @property
    def lost(self) -> bool:
        """Vision control went off (thrusters reset)."""
        return self in (EventKind.TARGET_LOST, EventKind.STALE_FRAME, EventKind.THRUSTER_FAULT)


class FlightEvent(str):
    """An event's text (``str``) with its ``kind`` (:class:`EventKind`)."""

    kind: EventKind

    def __new__(cls, kind: EventKind, text: str) -> FlightEvent:
        obj = super().__new__(cls, text)
        obj.kind = kind
        return obj

    def __reduce__(self):                # pickles (process pools) keep the kind
        return (FlightEvent, (self.kind, str(self)))


__all__ = ["EventKind", "FlightEvent"]
