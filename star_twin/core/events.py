"""Typed events, faults and modes: a kind to match on, a text for people.

A :class:`FlightEvent` (of the flight computer) and a :class:`ThrusterFault` (reported
by the thrusters, ``ThrusterState.faults``) are each a ``str`` (the text, as logged in
metrics.json and run.rrd) that also carries its kind (:class:`EventKind`,
:class:`FaultKind`). Code that counts or reacts to them matches on ``.kind``, never on
the words, so rewording a message changes no metric and no safety reaction.
Imports: the standard library only.
"""
from __future__ import annotations

from enum import Enum, StrEnum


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


class Mode(StrEnum):
    """The flight computer's mode (a ``str``: its value is what logs and plots show)."""

    CALIBRATING = "calibrating"        # the still period: thrusters off, gyro bias measured
    ENGAGED = "engaged"                # closed-loop vision control
    LOST = "lost"                      # vision control off, thrusters reset


class FlightEvent(str):
    """An event's text (``str``) with its ``kind`` (:class:`EventKind`)."""

    kind: EventKind

    def __new__(cls, kind: EventKind, text: str) -> FlightEvent:
        obj = super().__new__(cls, text)
        obj.kind = kind
        return obj

    def __reduce__(self):                # pickles (process pools) keep the kind
        return (FlightEvent, (self.kind, str(self)))


class FaultKind(Enum):
    """What the thrusters reported."""

    LINK_LOST = "link_lost"            # the serial link to the bridge is gone (or was frozen)
    FAILSAFE = "failsafe"              # the bridge's watchdog stopped the motors
    AXIS = "axis"                      # an LM629 status fault on one axis (position error, ...)
    OVERSPEED = "overspeed"            # a speed read back beyond the hard limit
    REJECTED = "rejected"              # the bridge refused a velocity command

    @property
    def trips(self) -> bool:
        """The run must stop: the link is gone or the bridge has stopped the motors."""
        return self in (FaultKind.LINK_LOST, FaultKind.FAILSAFE)


class ThrusterFault(str):
    """A fault's text (``str``) with its ``kind`` (:class:`FaultKind`) and ``axis`` (0-7 or None)."""

    kind: FaultKind
    axis: int | None

    def __new__(cls, kind: FaultKind, text: str, axis: int | None = None) -> ThrusterFault:
        obj = super().__new__(cls, text)
        obj.kind = kind
        obj.axis = axis
        return obj

    def __reduce__(self):
        return (ThrusterFault, (self.kind, str(self), self.axis))


__all__ = ["EventKind", "FaultKind", "FlightEvent", "Mode", "ThrusterFault"]
