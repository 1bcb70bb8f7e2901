"""The units that pictures for people show: mm and mrad, the scale of the thesis's bands.

Files and code stay SI (m, rad: log.csv, metrics.json). The PNG plots and the rerun
viewer's time series show the body state through :data:`DISPLAY_UNITS`, so a step of
0.02 m reads ``20 mm`` and a roll noise of 0.004 rad ``4 mrad``, with no ticks like
0.002. One table, used by :mod:`star_twin.analysis.plots` and
:mod:`star_twin.recording.recorder`.

Imports: nothing from star_twin.
"""
from __future__ import annotations

import numpy as np

#: dof -> (unit shown, factor from SI to it)
DISPLAY_UNITS: dict[str, tuple[str, float]] = {
    "x": ("mm", 1e3), "y": ("mm", 1e3), "z": ("mm", 1e3),
    "roll": ("mrad", 1e3), "pitch": ("mrad", 1e3), "yaw": ("mrad", 1e3),
}


def to_display(dof: str, value_si):
    """A body-state value or array of ``dof`` in SI (m or rad) -> its display unit (mm or mrad).

    Parameters
    ----------
    dof : str
        x, y, z, roll, pitch or yaw.
    value_si : float or np.ndarray
        Any shape, m or rad.

    Returns
    -------
    float or np.ndarray
        Same shape, mm or mrad.
    """
    factor = DISPLAY_UNITS[dof][1]
    return value_si * factor if isinstance(value_si, np.ndarray) else float(value_si) * factor


def axis_label(dof: str) -> str:
    """``"x (mm)"``, ``"roll (mrad)"``: a dof with its display unit."""
    return f"{dof} ({DISPLAY_UNITS[dof][0]})"
