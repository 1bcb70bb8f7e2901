"""star_twin.analysis.plots: what is drawn of a long series (the min/max envelope)."""
from __future__ import annotations

import numpy as np

from star_twin.analysis.plots import envelope


def test_short_series_drawn_as_is():
    t = np.arange(100) * 0.1
    y = np.sin(t)
    te, ye = envelope(t, y, max_points=100)
    assert np.array_equal(te, t) and np.array_equal(ye, y)


def test_long_series_keeps_every_bucket_extreme_and_gaps():
    rng = np.random.default_rng(4)
    n = 10_001
    t = np.arange(n) * 0.1
    y = rng.normal(size=n)
    y[5000] = 40.0                                   # a spike
    y[7000:7400] = np.nan                            # a lost stretch
    te, ye = envelope(t, y, max_points=1000)
    assert te.size <= 1000 and np.all(np.diff(te) >= 0)
    assert 40.0 in ye and np.nanmin(ye) == np.nanmin(y) and np.nanmax(ye) == np.nanmax(y)
    # the drawn points are samples of the series, at their own times
    k = np.rint(te / 0.1).astype(int)
    assert np.array_equal(ye, y[k], equal_nan=True)
    # a bucket inside the lost stretch is drawn as a gap
    assert np.isnan(ye[(te > 705) & (te < 735)]).all()
