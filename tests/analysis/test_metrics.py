import numpy as np

from star_twin.analysis.metrics import dof_metrics


def _step_response(t, ts=1.0, size=0.1, tau=1.0):
    return np.where(t >= ts, size * (1 - np.exp(-(t - ts) / tau)), 0.0)


def test_settling_time_of_a_first_order_step():
    t = np.arange(0, 20, 0.1)
    ref = np.where(t >= 1.0, 0.1, 0.0)
    true = _step_response(t)
    m = dof_metrics(t, ref, true + 0.001, true, np.ones_like(t), (1.0, 0.1), 0.0)
    assert abs(m["settling_time_s"] - np.log(10)) <= 0.1      # 10 % band of tau = 1 s
    assert m["overshoot_frac"] == 0.0
    assert abs(m["noise_pp"]) < 1e-12                          # constant offset: no noise


def test_never_settles_and_run_ending_before_the_step_are_null():
    t = np.arange(0, 5, 0.1)
    ref = np.where(t >= 1.0, 0.1, 0.0)
    m = dof_metrics(t, ref, ref * 0, ref * 0, np.ones_like(t), (1.0, 0.1), 0.0)
    assert m["settling_time_s"] is None
    m = dof_metrics(t, ref * 0, ref * 0, ref * 0, np.ones_like(t), (10.0, 0.1), 0.0)
    assert m["settling_time_s"] is None and m["overshoot_frac"] is None


def test_overshoot_fraction():
    t = np.arange(0, 20, 0.1)
    ref = np.where(t >= 1.0, 0.1, 0.0)
    true = ref * (1 + 0.2 * np.exp(-(t - 1)) * (t >= 1))
    m = dof_metrics(t, ref, true, true, np.ones_like(t), (1.0, 0.1), 0.0)
    assert abs(m["overshoot_frac"] - 0.2) < 1e-9
