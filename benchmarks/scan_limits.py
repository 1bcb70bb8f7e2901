"""How far may STAR move along / about each body axis before a fixed scan loses its edge?

For each body degree of freedom and each sign, the vehicle is displaced from the nominal
pose by a pure body motion (exact conversion ``camera_state_from_body_state`` with the
configured mount), the target is rendered analytically (``star_twin.twin.synth.render_target``,
area-sampled) and ``LinearEstimator.from_image`` is asked for a lock. The motion grows on
a grid (0.25 mm / 0.25 mrad) until the lock is lost, then a bisection finds the limit to
1 um / 1 urad. The table also gives the first-order prediction from H (the motion at which
the first scan's predicted crossing reaches the end of its reach), the edge that
goes first, and the estimate of that DOF at the last locked pose.

    .venv/bin/python benchmarks/scan_limits.py [--config F] [--roll RAD] [--write]

``--write`` puts the table in docs/vision.md between ``<!-- scan-limits -->`` and
``<!-- /scan-limits -->``.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from star_twin.core.config import load_config
from star_twin.core.frames import camera_state_from_body_state, mount_position
from star_twin.twin.synth import render_target
from star_twin.vision.estimator import LinearEstimator
from star_twin.vision.target import EDGE_NAMES

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _doc import REPO, write_section  # noqa: E402

DOC = REPO / "docs" / "vision.md"
SECTION = "scan-limits"
NAMES = ("x (forward)", "y (right)", "z (down)", "roll", "pitch", "yaw")
GRID = 2.5e-4            # m or rad
TOL = 1e-6
MAX = 0.3


class Probe:
    def __init__(self, cfg):
        self.cfg = cfg
        self.est = LinearEstimator(cfg)
        self.mount = mount_position(cfg.camera_body_m)
        self.renders = 0

    def at(self, dof: int, value: float):
        x_b = np.zeros(6)
        x_b[dof] = value
        self.renders += 1
        img = render_target(self.cfg, camera_state_from_body_state(x_b, self.mount))
        return self.est.from_image(img)


def first_order_limit(est: LinearEstimator, mount, dof: int, sign: int) -> tuple[float, str]:
    """Smallest motion at which a scan's linearised crossing leaves its strip."""
    sc = est.scans
    # d(crossing)/d(body DOF) through the exact conversion's first-order form
    h = 1e-7
    d = np.zeros(6)
    d[dof] = h
    dx_c = (camera_state_from_body_state(d, mount) - camera_state_from_body_state(-d, mount)) / (2 * h)
    rate = sign * (est.sens.H @ dx_c)                      # px per unit motion, (N,)
    R = (sc.length - 1) // 2
    c0 = sc.start_px + sc.step * R                         # nominal sample, px
    # reach toward increasing / decreasing image coordinate (reach_px is dark, bright side)
    up = np.where(sc.step > 0, sc.reach_px[:, 1], sc.reach_px[:, 0])
    down = np.where(sc.step > 0, sc.reach_px[:, 0], sc.reach_px[:, 1])
    # found while c0 - down < crossing <= c0 + up (threshold at the mid grey level)
    with np.errstate(divide="ignore"):
        room = np.where(rate > 0, (c0 + up - sc.nominal_px) / rate,
                        np.where(rate < 0, (sc.nominal_px - (c0 - down)) / -rate, np.inf))
    i = int(np.argmin(room))
    return float(room[i]), EDGE_NAMES[sc.edge[i]]


def limit(probe: Probe, dof: int, sign: int) -> dict:
    lo, hi = 0.0, None
    v = GRID
    while v <= MAX:
        if probe.at(dof, sign * v).locked:
            lo = v
            v += GRID
        else:
            hi = v
            break
    if hi is None:
        return dict(limit=float("inf"), lost=[], read=float("nan"), n_lost=0)
    while hi - lo > TOL:
        mid = 0.5 * (lo + hi)
        if probe.at(dof, sign * mid).locked:
            lo = mid
        else:
            hi = mid
    lost = probe.at(dof, sign * hi)
    names = sorted({EDGE_NAMES[k] for k in probe.est.scans.edge[~lost.edges.found]})
    last = probe.at(dof, sign * lo)
    return dict(limit=lo, lost=names, read=float(last.state_body[dof]),
                n_lost=int((~lost.edges.found).sum()))


def compute(cfg) -> list[dict]:
    probe = Probe(cfg)
    rows = []
    for dof in range(6):
        for sign in (+1, -1):
            r = limit(probe, dof, sign)
            pred, pred_edge = first_order_limit(probe.est, probe.mount, dof, sign)
            rows.append(dict(dof=dof, sign=sign, pred=pred, pred_edge=pred_edge, **r))
    return rows


def reach_text(cfg) -> str:
    """The scans' reach, as the table header says it."""
    from star_twin.vision.scans import build_scan_table
    r = build_scan_table(cfg).reach_px
    cap = "geometric" if cfg.window_px is None else f"capped at {cfg.window_px} px (scans.window_px)"
    return f"Reach {r.min()}-{r.max()} px ({cap}; strips of L = {2 * r.max() + 1})"


def table(rows: list[dict], cfg) -> str:
    out = [
        f"{reach_text(cfg)}, nominal roll {cfg.nominal_roll_rad:g} rad, mount "
        f"(Lx, Ly, Lz) = {tuple(cfg.camera_body_m)} m, range {cfg.range_m:g} m; computed by "
        "`benchmarks/scan_limits.py` on analytic renders (limit to 1 um / 1 urad).",
        "",
        "| body DOF | direction | limit (exact render) | first-order prediction | first edge lost "
        "| estimate at the limit |",
        "|---|---|---:|---:|---|---:|",
    ]
    for r in rows:
        ang = r["dof"] >= 3
        unit, k = ("mrad", 1e3) if ang else ("mm", 1e3)
        read = r["read"]
        pct = f" ({100 * (read / (r['sign'] * r['limit']) - 1):+.0f} %)" if np.isfinite(read) else ""
        out.append(
            f"| {NAMES[r['dof']]} | {'+' if r['sign'] > 0 else '-'} "
            f"| {r['limit'] * k:.2f} {unit} | {r['pred'] * k:.2f} {unit} "
            f"| {', '.join(r['lost'])} ({r['n_lost']} scan{'s' if r['n_lost'] != 1 else ''}) "
            f"| {read * k:+.2f} {unit}{pct} |")
    return "\n".join(out)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", help="flight configuration TOML (default config/flight.toml)")
    p.add_argument("--roll", type=float, help="override nominal.roll_rad")
    p.add_argument("--write", action="store_true", help="update docs/vision.md")
    a = p.parse_args(argv)
    cfg = load_config(a.config)
    if a.roll is not None:
        cfg = cfg.with_changes(nominal_roll_rad=a.roll)
    t = table(compute(cfg), cfg)
    print(t)
    if a.write:
        write_section(SECTION, t, DOC)
        print(f"\nwrote {DOC.relative_to(REPO)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
