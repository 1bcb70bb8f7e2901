import json
import math

import numpy as np

from star_twin.core.jsonable import jsonable


def test_numpy_values_become_python_and_non_finite_become_null():
    o = {"a": np.float64(1.5), "b": np.int32(3), "c": np.bool_(True), "d": [np.nan, math.inf, 2.0],
         "e": (1, np.float32(0.5)), "f": np.array([[1.0, np.nan]])}
    out = jsonable(o)
    assert out == {"a": 1.5, "b": 3, "c": True, "d": [None, None, 2.0], "e": [1, 0.5], "f": [[1.0, None]]}
    assert type(out["b"]) is int and type(out["c"]) is bool
    json.dumps(out, allow_nan=False)
