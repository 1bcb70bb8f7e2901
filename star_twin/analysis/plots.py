"""PNG plots of a run in the manner of thesis figures 4-2 to 4-14.

matplotlib (Agg, no display) is a project dependency for these: lab engineers read a
step response faster from a plot than from a CSV.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from star_twin.recording.runlog import DOFS  # noqa: E402

_UNITS = {"x": ("m", 1.0), "y": ("m", 1.0), "z": ("m", 1.0),
          "roll": ("rad", 1.0), "pitch": ("rad", 1.0), "yaw": ("rad", 1.0)}


#: Longest series drawn point for point; longer ones are drawn as their per-bucket
#: minimum and maximum (an hour's run is 36,000 points for about 1,000 pixel columns).
MAX_POINTS = 4000


def envelope(t: np.ndarray, y: np.ndarray, max_points: int = MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """What is drawn of a series: (t, y) unchanged up to ``max_points`` points, else the
    minimum and the maximum of each of ``max_points // 2`` buckets, in time order (peaks
    and spikes stay; a bucket that is all NaN stays a gap). Shapes (n,) -> (m,)."""
    t, y = np.asarray(t, float), np.asarray(y, float)
    n = y.size
    if n <= max_points:
        return t, y
    k = -(-n // (max_points // 2))                         # points per bucket
    pad = (-n) % k
    yy = np.concatenate([y, np.full(pad, np.nan)]).reshape(-1, k)
    lo = np.where(np.isnan(yy), np.inf, yy).argmin(axis=1)
    hi = np.where(np.isnan(yy), -np.inf, yy).argmax(axis=1)
    base = np.arange(yy.shape[0]) * k
    idx = np.sort(np.stack([base + lo, base + hi], axis=1), axis=1).reshape(-1)
    idx = idx[idx < n]
    return t[idx], y[idx]


def _save(fig, path, title: str) -> Path:
    """Title, layout, PNG at 90 dpi, figure closed; the path written."""
    fig.suptitle(title)
    fig.tight_layout()
    p = Path(path)
    fig.savefig(p, dpi=90)
    plt.close(fig)
    return p


def plot_response(log: dict, path: str | Path, title: str) -> Path:
    """State and command against time per axis (fig. 4-2, 4-4..4-13)."""
    t = log["t"]
    fig, axes = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    for ax, d in zip(axes.T.ravel(), DOFS):
        unit, _ = _UNITS[d]
        ax.plot(*envelope(t, log[f"ref_{d}"]), "k-", lw=1.5, label="command")
        ax.plot(*envelope(t, log[f"meas_{d}"]), "-", color="tab:blue", lw=0.8, label="measured (vision)")
        if np.isfinite(log[f"true_{d}"]).any():
            ax.plot(*envelope(t, log[f"true_{d}"]), "--", color="tab:orange", lw=1.0, label="true (twin)")
        ax.set_ylabel(f"{d} ({unit})")
        ax.grid(alpha=0.3)
    lost = log["locked"] < 0.5
    if lost.any():
        for ax in axes.ravel():
            ax.fill_between(t, 0, 1, where=lost, transform=ax.get_xaxis_transform(),
                            color="red", alpha=0.08, lw=0)
    axes[0, 0].legend(loc="best", fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    return _save(fig, path, title)


def plot_thrust(log: dict, path: str | Path, title: str) -> Path:
    """Thrust commands, thruster speeds and propeller stress against time (fig. 4-3,
    4-14): the bottom panel is |delta RPM| per control step of each thruster, with its
    RMS and 99th percentile (star_twin.analysis.metrics.propeller_stress) in the legend."""
    from star_twin.analysis.metrics import propeller_stress

    t = log["t"]
    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(11, 8), sharex=True)
    rpm = np.stack([log[f"rpm_{i}"] for i in range(1, 9)], axis=1)
    engaged = t[log["locked"] > 0.5]
    ps = propeller_stress(t, rpm, float(engaged[0]) if engaged.size else None)
    for i in range(1, 9):
        a1.plot(*envelope(t, log[f"thrust_cmd_{i}"]), lw=0.8, label=f"T{i}")
        a2.plot(*envelope(t, log[f"rpm_{i}"]), lw=0.8, label=f"T{i}")
        lab = f"T{i}"
        if ps["rpm_slew_rms"] is not None:
            lab += f" rms {ps['rpm_slew_rms'][i - 1]:.0f}, p99 {ps['rpm_slew_p99'][i - 1]:.0f}"
        a3.plot(*envelope(t[1:], np.abs(np.diff(log[f"rpm_{i}"]))), lw=0.6, label=lab)
    a1.set_ylabel("thrust command (N)")
    a2.set_ylabel("speed reached (rev/min)")
    a3.set_ylabel("|dRPM| per step")
    a3.set_xlabel("time (s)")
    a1.legend(ncol=8, fontsize=7, loc="upper right")
    a3.legend(ncol=4, fontsize=6, loc="upper right")
    for a in (a1, a2, a3):
        a.grid(alpha=0.3)
    return _save(fig, path, title)
