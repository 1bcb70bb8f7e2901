"""The modern profile's observers against simulated plants with known truth."""
from __future__ import annotations

import numpy as np

from star_twin.control.observer import AttitudeObserver, TranslationObserver, steady_kalman_gain


def test_steady_gain_of_a_random_walk_matches_the_closed_form():
    # x' = x + w (var q), y = x + v (var r): P = (q + sqrt(q^2 + 4 q r)) / 2, K = P / (P + r)
    q, r = 0.01, 1.0
    K = steady_kalman_gain(np.eye(1), np.ones((1, 1)), np.array([[q]]), r)
    P = (q + np.sqrt(q * q + 4 * q * r)) / 2
    assert abs(K[0] - P / (P + r)) < 1e-9


def test_velocity_from_vision_and_force_beats_the_backward_difference():
    m, d, T = np.array([500.0, 600.0, 700.0]), np.array([300.0, 400.0, 500.0]), 0.1
    rng = np.random.default_rng(0)
    obs = TranslationObserver(m, d, T, meas_std_m=1e-3, accel_std=0.01)
    p, v = np.zeros(3), np.zeros(3)
    F = np.zeros(3)
    e_obs, e_bd, p_prev = [], [], None
    for k in range(600):
        # truth: exact integration of m v' = F - d v with fine steps
        for _ in range(100):
            a = (F - d * v) / m
            p, v = p + v * T / 100, v + a * T / 100
        meas = p + rng.normal(0, 1e-3, 3)
        _, v_hat = obs.update(meas, F)
        if p_prev is not None and k > 50:
            e_obs.append(v_hat - v)
            e_bd.append((meas - p_prev) / T - v)
        p_prev = meas
        F = 40.0 * np.sin(0.3 * k * T + np.arange(3)) * np.ones(3)      # the next period's force
    rms_obs = np.sqrt(np.mean(np.square(e_obs), axis=0))
    rms_bd = np.sqrt(np.mean(np.square(e_bd), axis=0))
    assert np.all(rms_obs < 0.3 * rms_bd), (rms_obs, rms_bd)


def test_gyro_bias_is_tracked_in_flight():
    T = 0.1
    rng = np.random.default_rng(1)
    bias = np.array([0.01, -0.02, 0.005])
    obs = AttitudeObserver(T, meas_std_rad=2e-3, gyro_std=2e-3, bias_walk=2e-4, bias0=np.zeros(3))
    th = np.zeros(3)
    for k in range(1500):
        w = 0.05 * np.sin(0.2 * k * T + np.arange(3))
        th = th + w * T
        angle, rate = obs.update(th + rng.normal(0, 2e-3, 3), w + bias + rng.normal(0, 2e-3, 3))
    assert np.all(np.abs(obs.bias - bias) < 2e-3), obs.bias
    assert np.all(np.abs(rate - w) < 6e-3) and np.all(np.abs(angle - th) < 3e-3)


def test_a_constant_push_is_estimated_and_leaves_the_velocity_unbiased():
    m, d, T = np.full(3, 500.0), np.full(3, 400.0), 0.1
    rng = np.random.default_rng(2)
    obs = TranslationObserver(m, d, T, meas_std_m=1e-3, accel_std=0.01)
    push = np.array([0.0, 20.0, -53.4])
    p, v = np.zeros(3), np.zeros(3)
    for k in range(900):
        for _ in range(50):
            v = v + ((push - d * v) / m) * T / 50
            p = p + v * T / 50
        _, v_hat = obs.update(p + rng.normal(0, 1e-3, 3), np.zeros(3))   # commanded force: none
    np.testing.assert_allclose(obs.disturbance_n, push, atol=4.0)
    assert np.all(np.abs(v_hat - v) < 2e-3)
