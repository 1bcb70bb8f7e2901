"""Plain JSON values from run results: numpy scalars as Python numbers, NaN and inf as null.

Imports: the standard library only.
"""
from __future__ import annotations

import math


def jsonable(o):
    """``o`` with every numpy scalar (anything with ``.item()``) a Python value, and every
    non-finite float None, through dicts, lists, tuples and arrays (all become lists)."""
    if isinstance(o, dict):
        return {k: jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [jsonable(v) for v in o]
    if getattr(o, "ndim", 0) > 0 and hasattr(o, "tolist"):     # numpy arrays
        return jsonable(o.tolist())
    if hasattr(o, "item") and not isinstance(o, (str, bytes)):
        return jsonable(o.item())
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    return o
