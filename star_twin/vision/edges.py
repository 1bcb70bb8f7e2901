"""Fixed-threshold edge search along the scan strips (sec. 3.4).

The same function serves full frames (strips gathered with the scan table) and the
strips a serial frame grabber sends, so both give identical edges.

Each strip is ordered dark -> bright (see :mod:`star_twin.vision.scans`). Two searches:

- **thesis** (``subpixel=False``, the default profile): "a very fast binary search for
  the current position of the edge between the black and white region ... done from
  the nominal edge position" (sec. 3.4). The first probe is the nominal sample; each
  probe that reads bright moves the bright end to it, dark moves the dark end, until
  the two ends are neighbours. The edge is the boundary between them, an integer
  pixel boundary. A scan finds its edge when its dark end (at its reach) reads dark
  and its bright end reads bright; like the thesis's search it does not look at the
  pixels it skips, so noise near the edge moves the result by whole pixels.
- **sub-pixel** (``subpixel=True``, opt-in): the thresholded strip must be a single
  step from dark to bright (exactly one transition); the crossing is interpolated
  linearly between the two samples that bracket the threshold.

Anything else (all dark, all bright, wrong ends; for sub-pixel also several
crossings) is "not found"; it is reported, never raised.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from star_twin.vision.binsearch import SearchTables
from star_twin.vision.scans import ScanTable


class EdgeCounts:
    """``edges_found`` and ``edges_total`` of an estimate whose ``edges`` has ``found`` (bool (N,))."""

    @property
    def edges_found(self) -> int:
        return int(np.count_nonzero(self.edges.found))

    @property
    def edges_total(self) -> int:
        return int(self.edges.found.size)


@dataclass(frozen=True)
class EdgeResult:
    """Edges found on one frame.

    Attributes
    ----------
    position_px : np.ndarray
        Crossing along each scan axis, shape (N,), px; NaN where not found.
    found : np.ndarray
        Shape (N,), bool.
    all_found : bool
        Every scan found its edge.
    """

    position_px: np.ndarray
    found: np.ndarray
    all_found: bool


class EdgeFinder:
    """Threshold search over the strips of a scan table.

    Parameters
    ----------
    scans : ScanTable
    threshold : int
        Brightness threshold, 0..255; a sample >= threshold is bright.
    subpixel : bool
        True: single-step check and linear interpolation between the two samples
        that bracket the threshold; False: the thesis's binary search from the
        nominal edge position, integer result (module docstring).
    """

    def __init__(self, scans: ScanTable, threshold: int, subpixel: bool = True):
        self.scans = scans
        self.threshold = int(threshold)
        self.subpixel = bool(subpixel)
        self._flat = scans.flat_index
        self._L = scans.length
        self._row_base = np.arange(scans.n) * scans.length   # flat index of each strip's sample 0
        self._start = scans.start_px
        self._step = scans.step
        # binary search ends: the samples at each scan's reach (strip index R is nominal)
        R = (scans.length - 1) // 2
        reach = scans.reach_px if scans.reach_px is not None else np.full((scans.n, 2), R)
        self._nominal = R
        self._lo0 = R - reach[:, 0]
        self._hi0 = R + reach[:, 1]
        self._probes = int(np.ceil(np.log2(max(2, scans.length))))
        self._tables: SearchTables | None = None       # built on the first binary search

    @property
    def tables(self) -> SearchTables:
        """The binary search's look-up tables (:mod:`star_twin.vision.binsearch`)."""
        if self._tables is None:
            sc = self.scans
            self._tables = SearchTables.build(self._lo0, self._hi0, self._nominal, self._probes + 1,
                                              self._start, self._step, sc.length, sc.flat_index)
        return self._tables

    def strips(self, image: np.ndarray) -> np.ndarray:
        """Gather the strips from a full frame: shape (rows, cols) uint8 -> (N, L) uint8."""
        return np.take(image.reshape(-1), self._flat)

    def find(self, strips: np.ndarray) -> EdgeResult:
        """Find the crossing on every strip, shape (N, L) uint8."""
        if not self.subpixel:
            return self._binary(strips.reshape(-1))
        bright = strips >= self.threshold
        k = bright.argmax(axis=1)                     # first bright sample (0 if none)
        r = bright[:, ::-1].argmin(axis=1)            # samples after the last dark one
        # one dark->bright step: the last dark sample (L - 1 - r) is k - 1. This also
        # rejects k = 0 (a strip that starts bright, or has no bright sample).
        found = (r + k) == self._L
        flat = strips.reshape(-1)
        idx = self._row_base + k
        hi = flat.take(idx).astype(np.float64)
        lo = flat.take(idx - 1).astype(np.float64)    # masked by `found` where k = 0
        # lo < threshold <= hi wherever found; the tiny term keeps the rest finite
        s = k + ((self.threshold - lo) / (hi - lo + 1e-12) - 1.0)
        pos = self._start + self._step * s
        all_found = bool(found.all())
        if not all_found:
            pos = np.where(found, pos, np.nan)
        return EdgeResult(pos, found, all_found)

    def _binary(self, flat: np.ndarray, image: bool = False) -> EdgeResult:
        """The thesis's binary search (sec. 3.4) on every scan at once, by table look-ups
        (:mod:`star_twin.vision.binsearch`); ``flat``: the strips (N, L) or, with
        ``image``, the full frame, flattened uint8."""
        pos, found = self.tables.walk(flat, self.threshold, image)
        all_found = bool(found.all())
        if not all_found:
            pos = np.where(found, pos, np.nan)
        return EdgeResult(pos, found, all_found)

    def find_in_image(self, image: np.ndarray) -> EdgeResult:
        """:meth:`find` on the strips of a full frame, shape (rows, cols) uint8 (the
        binary search reads its probes straight from the frame: the same pixels)."""
        if not self.subpixel:
            return self._binary(image.reshape(-1), image=True)
        return self.find(self.strips(image))
