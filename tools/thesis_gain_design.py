"""Design the thesis profile's gains on a one-axis model of the physical plant, before flying the twin.

Each axis alone: (m + m_a) xdd = F - D_L xd - D_Q |xd| xd (Fossen's form, one DOF), with
F the thrust the loop commanded, sampled at the control period T, reaching the motors
``command_latency_s`` after the frame's exposure and following the LM629 loop's first
order lag (thrust from the speed reached, quadratic in RPM). The compensators are the
flight code's own (eq. 3.7's lead for translation, eq. 3.3's PD on gyro rates for
attitude) and the metrics are the twin's (star_twin.analysis.metrics.dof_metrics), so
the design numbers read like a twin run's. No vision noise, no coupling: the twin
confirms what this suggests (docs/thesis.md).

Usage: python tools/thesis_gain_design.py [GAINS.toml [PLANT.toml]]
(one row per axis: the gain file's settling and overshoot, and the same with Kd = 0)
"""
from __future__ import annotations

import sys

import numpy as np

from star_twin.analysis.metrics import dof_metrics
from star_twin.control.compensators import LeadCompensator
from star_twin.control.gains import load_gains
from star_twin.twin.params import PlantParams, load_overrides


def fly_axis(m, D_L, D_Q, law, step, T=0.1, latency=0.05, tau_motor=0.03, f_max=200.0,
             duration=45.0, t_step=5.0, dt=0.005, force=0.0, noise=0.0, rate_noise=0.0, seed=0):
    """One axis, a step of ``step`` (m or rad) at t_step; law(err, rate) -> force (N or N m).

    noise, rate_noise: white measurement noise std of the position (m or rad, vision)
    and of the rate (rad/s, gyro) the law sees. Returns (t, ref, true) sampled at T,
    shapes (K,).
    """
    rng = np.random.default_rng(seed)
    n_sub, n_lat = round(T / dt), round(latency / dt)
    x = v = 0.0
    f_now = f_cmd = 0.0
    pending = []                                    # (substep index, force)
    ts, refs, xs = [], [], []
    K = round(duration / T)
    for k in range(K):
        t = k * T
        ref = step if t >= t_step else 0.0
        ts.append(t), refs.append(ref), xs.append(x)
        x_meas, v_meas = x + noise * rng.standard_normal(), v + rate_noise * rng.standard_normal()
        pending.append((k * n_sub + n_lat, float(np.clip(law(ref - x_meas, -v_meas), -f_max, f_max))))
        for j in range(n_sub):
            i = k * n_sub + j
            while pending and pending[0][0] <= i:
                f_cmd = pending.pop(0)[1]
            # LM629 speed loop: first order on RPM; thrust ~ rpm |rpm|
            r_cmd = np.sign(f_cmd) * np.sqrt(abs(f_cmd))
            r_now = np.sign(f_now) * np.sqrt(abs(f_now))
            r_now = r_cmd + (r_now - r_cmd) * np.exp(-dt / tau_motor)
            f_now = r_now * abs(r_now)
            a = (f_now + force - D_L * v - D_Q * abs(v) * v) / m
            v += a * dt                              # semi-implicit Euler
            x += v * dt
    return np.array(ts), np.array(refs), np.array(xs)


def metrics(t, ref, true, step, t_step=5.0):
    return dof_metrics(t, ref, true, true, np.ones_like(t), (t_step, step), 0.0)


def lead_law(Kp, Kd, a):
    c = LeadCompensator([Kp] * 3, [Kd] * 3, [a] * 3)
    return lambda e, rate: float(c.step(np.array([e, 0.0, 0.0]))[0])


def pd_law(Kp, Kd):
    # eq. 3.3
    return lambda e, rate: Kp * e + Kd * rate


def main(argv):
    g = load_gains(argv[1] if len(argv) > 1 else None)
    p = load_overrides(argv[2]) if len(argv) > 2 else PlantParams()   # a plant file, e.g. config/plants/*.toml
    M = p.inertia_diag()                        # diag of M_RB + M_A: kg (x, y, z), kg m^2 (roll, pitch, yaw)
    D_L = np.diag(p.drag())
    D_Q = np.array(p.drag_quadratic_diag, float)
    steps = {"x": 0.02, "y": 0.01, "z": 0.015, "roll": 0.01, "pitch": 0.01, "yaw": 0.01}
    fmax = {"x": 200.0, "y": 100.0, "z": 100.0, "roll": 60.0, "pitch": 60.0, "yaw": 60.0}
    print(f"{'axis':6s} {'m/I':>7s} {'Kp':>7s} {'Kd':>7s} {'a':>4s} {'settle':>7s} {'over%':>6s} "
          f"{'sse':>8s} | Kd=0: {'settle':>7s} {'over%':>6s}")
    for i, d in enumerate(steps):
        trans = i < 3
        mm = M[i]
        rows = []
        for kd in ((g.Kd_t if trans else g.Kd_a)[i % 3], 0.0):
            law = (lead_law(g.Kp_t[i], kd, g.a_prime[i]) if trans else pd_law(g.Kp_a[i - 3], kd))
            t, r, x = fly_axis(mm, D_L[i], D_Q[i], law, steps[d], f_max=fmax[d],
                               duration=45.0 if trans else 15.0)
            rows.append(metrics(t, r, x, steps[d]))
        kp = (g.Kp_t if trans else g.Kp_a)[i % 3]
        kd = (g.Kd_t if trans else g.Kd_a)[i % 3]
        a = g.a_prime[i] if trans else 0.0
        f = lambda v, s="{:7.2f}": "   null" if v is None else s.format(v)  # noqa: E731
        print(f"{d:6s} {mm:7.1f} {kp:7.0f} {kd:7.0f} {a:4.2f} {f(rows[0]['settling_time_s'])} "
              f"{100 * rows[0]['overshoot_frac']:6.1f} {rows[0]['steady_state_error']:8.5f} | "
              f"      {f(rows[1]['settling_time_s'])} {100 * rows[1]['overshoot_frac']:6.1f}")


if __name__ == "__main__":
    main(sys.argv)
