"""Pose estimators: image -> edges -> delta e -> camera and body state.

:class:`LinearEstimator` is the thesis's main method: delta x_c = H_pinv delta e
(eq. 2.20) and delta x_b = M delta e (eq. 2.23). :class:`DirectEstimator` is the
preliminary method of appendix A (eq. A.1-A.6): averages of edge motions, each
scaled so that a pure motion along its own degree of freedom reads true.

Any scan without its edge means target lost (sec. 3.4): the estimate is then NaN
and ``locked`` is False; nothing is raised. A scan whose strip never arrived (a
corrupted serial message, ``Frame.strips_valid``) is left out instead: the estimate
is then the least-squares one over the scans present (eq. 2.20 on those rows of H),
as long as they still tell the six degrees of freedom apart (condition number of
their H at most ``MAX_CONDITION``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from star_twin.core.config import FlightConfig
from star_twin.vision.camera import CameraModel
from star_twin.vision.edges import EdgeCounts, EdgeFinder, EdgeResult
from star_twin.vision.scans import ScanTable, build_scan_table
from star_twin.vision.sensitivity import (MAX_CONDITION, Sensitivity, compute_sensitivity,
                                         scaled_condition, subset_pinv)
from star_twin.vision.target import EDGE_NAMES

@dataclass(frozen=True)
class Estimate(EdgeCounts):
    """One frame's estimate.

    Attributes
    ----------
    state_camera : np.ndarray
        [X, Y, Z, alpha, beta, gamma], shape (6,), m and rad; NaN when not locked.
    state_body : np.ndarray
        [x, y, z, roll, pitch, yaw], shape (6,), m and rad; NaN when not locked.
    edges : EdgeResult
    locked : bool
        Every scan present found its edge, and the scans present determine the pose.
    missing : int
        Scans whose strip did not arrive (left out), 0 on a whole frame.
    why : str
        Why not locked ("" when locked).
    """

    state_camera: np.ndarray
    state_body: np.ndarray
    edges: EdgeResult
    locked: bool
    missing: int = 0
    why: str = ""


class LinearEstimator:
    """delta x = M delta e with the constant matrices of sec. 2.3.3 and 2.4.2.

    Parameters
    ----------
    cfg : FlightConfig
    subpixel : bool, optional
        Overrides ``cfg.subpixel``.
    """

    name = "linear"
    #: fixed scans: the flight computer may hand it scan strips alone
    needs_image = False

    def __init__(self, cfg: FlightConfig, subpixel: bool | None = None):
        self.cfg = cfg
        self.cam = CameraModel.from_config(cfg)
        self.scans: ScanTable = build_scan_table(cfg, self.cam)
        self.sens: Sensitivity = compute_sensitivity(cfg, self.scans, self.cam)
        self.finder = EdgeFinder(self.scans, cfg.threshold,
                                 cfg.subpixel if subpixel is None else subpixel)
        self.e0 = self.scans.nominal_px
        self._to_camera, self._to_body = self._matrices()
        self._both = np.vstack([self._to_camera, self._to_body])   # one product per frame

    def _matrices(self) -> tuple[np.ndarray, np.ndarray]:
        return self.sens.H_pinv, self.sens.M

    def overlay(self, edges) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For display: edge points (N, 2) px (the nominal edge where none was found),
        found flags (N,) and the scan segments (N, 2, 2) px, (u, v) image coordinates."""
        sc = self.scans
        pos = np.where(edges.found, edges.position_px, sc.nominal_px)
        pts = np.where(sc.is_u[:, None], np.stack([pos, sc.line_px], 1), np.stack([sc.line_px, pos], 1))
        end = sc.start_px + sc.step * (sc.length - 1)
        a = np.where(sc.is_u[:, None], np.stack([sc.start_px, sc.line_px], 1), np.stack([sc.line_px, sc.start_px], 1))
        b = np.where(sc.is_u[:, None], np.stack([end, sc.line_px], 1), np.stack([sc.line_px, end], 1))
        return pts.astype(float), edges.found.copy(), np.stack([a, b], 1).astype(float)

    def _unusable(self, present: np.ndarray) -> str:
        """Why the scans ``present`` (bool (N,)) cannot give a pose; "" when they can."""
        cond = scaled_condition(self.sens.H[present], self.cfg.range_m)
        return "" if cond <= MAX_CONDITION else f"their H has condition number {cond:.3g} > {MAX_CONDITION:g}"

    def _subset_matrices(self, present: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """[to camera; to body] over the scans ``present`` (bool (N,)), shapes (6, n_S)."""
        H_pinv_S = subset_pinv(self.sens.H, present)
        # eq. 2.23 over the present scans
        return H_pinv_S, self.sens.T @ H_pinv_S

    def from_strips(self, strips: np.ndarray, valid: np.ndarray | None = None) -> Estimate:
        """Estimate from scan strips, shape (N, L) uint8.

        ``valid`` (bool, shape (N,)) marks the strips that arrived; the others are left
        out (module docstring). None: all arrived.
        """
        return self._from_edges(self.finder.find(strips), valid)

    def _from_edges(self, edges, valid: np.ndarray | None = None) -> Estimate:
        """The estimate from the edges found on the strips (``valid``: as :meth:`from_strips`)."""
        nan = np.full(6, np.nan)
        if valid is None or bool(np.all(valid)):
            if not edges.all_found:
                return Estimate(nan, nan, edges, False,
                                why=f"{edges.found.size - int(edges.found.sum())} of {edges.found.size} "
                                    "scans found no edge")
            # eq. 2.16: edge deviations from their nominal positions
            delta_e = edges.position_px - self.e0
            # eq. 2.20 and eq. 2.23, stacked: [H_pinv; M] delta_e
            x = self._both @ delta_e
            return Estimate(x[:6], x[6:], edges, True)
        present = np.asarray(valid, bool).reshape(-1)
        if present.shape != edges.found.shape:
            raise ValueError(f"valid: expected shape {edges.found.shape}, got {np.shape(valid)}")
        missing = int(present.size - present.sum())
        lost = present & ~edges.found
        if lost.any():
            return Estimate(nan, nan, edges, False, missing,
                            f"{int(lost.sum())} of {int(present.sum())} scans present found no edge")
        why = self._unusable(present)
        if why:
            return Estimate(nan, nan, edges, False, missing,
                            f"only {present.size - missing} of {present.size} scan strips arrived ({why})")
        to_camera, to_body = self._subset_matrices(present)
        # eq. 2.16 over the present scans
        delta_e = edges.position_px[present] - self.e0[present]
        return Estimate(to_camera @ delta_e, to_body @ delta_e, edges, True, missing)

    def from_image(self, image: np.ndarray) -> Estimate:
        """Estimate from a full frame, shape (rows, cols) uint8."""
        return self._from_edges(self.finder.find_in_image(image))


# Appendix A sums: for each body DOF, each edge's weight (fig. A-1 order, edges 0..11 =
# e_1..n, e_n+1..2n, ...): the sign printed in eq. A.1-A.6 over the size of its group
# (the /4n and /2n averages; n scans per edge are averaged on top).
_q, _h = 1 / 4, 1 / 2
_APPENDIX_A = {
    # eq. A.4: size changes of the L, R and C squares (L and R negated as printed), each /4n
    "x": [+_q, -_q, +_q, -_q, -_q, +_q, +_q, -_q, +_q, -_q, -_q, +_q],
    # eq. A.5: outer vertical edges (negated) /4n, centre vertical edges /2n
    "y": [+_q, +_q, +_q, +_q, -_h, -_h, 0, 0, 0, 0, 0, 0],
    # eq. A.6: outer horizontal edges (negated) /4n, centre horizontal edges /2n
    "z": [0, 0, 0, 0, 0, 0, +_q, +_q, +_q, +_q, -_h, -_h],
    # eq. A.1: left square's horizontal edges minus the right square's, /4n
    "roll": [0, 0, 0, 0, 0, 0, +_q, +_q, -_q, -_q, 0, 0],
    # eq. A.2: centre square's horizontal edges, /2n
    "pitch": [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, +_h, +_h],
    # eq. A.3: centre square's vertical edges, negated, /2n
    "yaw": [0, 0, 0, 0, -_h, -_h, 0, 0, 0, 0, 0, 0],
}


class DirectEstimator(LinearEstimator):
    """Appendix A: each body DOF from a signed average of edge motions.

    The thesis gives the sums up to a proportionality constant; here each constant
    is chosen so that a pure unit motion along that degree of freedom reads 1
    (first order, from H and T). Cross-coupling is what the method ignores.
    """

    name = "direct"

    def _matrices(self) -> tuple[np.ndarray, np.ndarray]:
        return self._subset_matrices(np.ones(self.scans.n, bool))

    def _unusable(self, present: np.ndarray) -> str:
        gone = [EDGE_NAMES[k] for k in range(len(EDGE_NAMES)) if not present[self.scans.edge == k].any()]
        return f"no scan left on edge {', '.join(gone)}" if gone else super()._unusable(present)

    def _subset_matrices(self, present: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The sums over the scans present (each edge averaged over its present scans)."""
        edge = self.scans.edge[present]
        counts = np.bincount(edge, minlength=len(EDGE_NAMES))
        H_b = self.sens.H[present] @ np.linalg.inv(self.sens.T)   # edge px per body unit
        W = np.zeros((6, edge.size))
        for i, weights in enumerate(_APPENDIX_A.values()):
            row = np.array(weights, float)[edge] / counts[edge]   # the /4n, /2n averages
            W[i] = row / (row @ H_b[:, i])                        # proportionality constant
        return np.linalg.inv(self.sens.T) @ W, W


from star_twin.vision.tracking import TrackingEstimator  # noqa: E402  (chapter 5; needs images)

ESTIMATORS = {"linear": LinearEstimator, "direct": DirectEstimator, "tracking": TrackingEstimator}
#: The fixed-scan estimators of the thesis (they work from scan strips alone).
FIXED_SCAN = ("linear", "direct")
