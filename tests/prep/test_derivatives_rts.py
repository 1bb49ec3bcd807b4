"""`sysid.prep.derivatives.rts`: the rts smoother against filterpy and scipy, and its
recorded settings."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.linalg
from derivative_signals import DT_S, rmse, sines

from sysid.prep.derivatives import (
    RtsSmoother,
    differentiate,
    estimate_jerk_psd,
    estimate_measurement_std,
    rts_reference,
)


def test_rts_is_exact_on_a_noise_free_quadratic_at_every_row():
    t_s = np.arange(1000)[:, None] * DT_S
    values = 2.0 + 0.5 * t_s - 1.2 * t_s**2
    result = differentiate(values, DT_S, "rts", measurement_std=0.01, jerk_psd=100.0)
    assert result.settings["start_samples_from_reversed_pass"][0] < 500
    np.testing.assert_allclose(result.derivative, 0.5 - 2.4 * t_s, rtol=0, atol=1e-9)


def test_rts_has_at_least_twice_lower_derivative_rmse_than_fd_on_a_noisy_sine():
    rng = np.random.default_rng(2)
    clean, expected = sines(3000, (0.3, 1.0, 2.0))
    values = clean + 0.005 * rng.standard_normal(clean.shape)
    fd_error = rmse(differentiate(values, DT_S, "fd").derivative, expected)
    rts_error = rmse(differentiate(values, DT_S, "rts").derivative, expected)
    assert rts_error < fd_error / 2.0


def test_rts_matches_the_filterpy_reference_on_noisy_sines_for_position_and_velocity():
    rng = np.random.default_rng(3)
    clean, _ = sines(2000, (0.5, 1.3, 0.2))
    values = clean + np.array([0.01, 0.03, 0.002]) * rng.standard_normal(clean.shape)
    fast = RtsSmoother().smooth(values, DT_S)
    reference = rts_reference(
        values, DT_S, fast.settings["measurement_std"], fast.settings["jerk_psd"]
    )
    # After the first 5 % the two agree to rounding. In the first samples the reference's
    # covariance update from its broad prior loses digits (3e-3 m/s where the noise is
    # 3 cm), while the time-reversed pass of the fast smoother has no prior to lose them.
    after = len(values) // 20
    np.testing.assert_allclose(fast.states[after:, :, 0], reference[after:, :, 0], atol=1e-9)
    np.testing.assert_allclose(fast.states[after:, :, 1], reference[after:, :, 1], atol=1e-8)
    np.testing.assert_allclose(fast.states[:, :, 0], reference[:, :, 0], atol=1e-4)
    np.testing.assert_allclose(fast.states[:, :, 1], reference[:, :, 1], atol=1e-2)


def test_rts_on_records_shorter_than_its_settling_matches_the_reference_everywhere():
    rng = np.random.default_rng(10)
    clean, _ = sines(150, (0.5, 1.3))
    values = clean + np.array([0.01, 0.03]) * rng.standard_normal(clean.shape)
    fast = RtsSmoother(measurement_std=[0.01, 0.03], jerk_psd=100.0).smooth(values, DT_S)
    assert fast.settings["gains"] == ["time_varying", "time_varying"]
    reference = rts_reference(values, DT_S, [0.01, 0.03], 100.0)
    np.testing.assert_allclose(fast.states[:, :, :2], reference[:, :, :2], rtol=0, atol=1e-8)


def test_rts_derivative_is_the_smoothed_velocity():
    rng = np.random.default_rng(4)
    values = rng.standard_normal((300, 2)).cumsum(axis=0)
    smoother = RtsSmoother(measurement_std=0.5, jerk_psd=[1e3, 1e5])
    derivative = smoother.differentiate(values, DT_S).derivative
    np.testing.assert_array_equal(derivative, smoother.smooth(values, DT_S).states[:, :, 1])


@pytest.mark.parametrize("ratio", [1e-9, 1e-6, 1.0, 1e6])
def test_rts_equals_the_steady_state_filter_and_smoother_of_scipy_riccati_solution(ratio):
    # With dt = 1 s and r = 1 the ratio q dt^5 / r^2 is q itself; a plain per-sample loop
    # with scipy's DARE gains must give the same smoothed states, away from the start.
    # The record is long enough for the steady-state path at every ratio here.
    rng = np.random.default_rng(5)
    n_samples = 5000
    values = rng.standard_normal(n_samples).cumsum().cumsum()[:, None] * 1e-3
    values += rng.standard_normal((n_samples, 1))
    result = RtsSmoother(measurement_std=1.0, jerk_psd=ratio).smooth(values, 1.0)
    assert result.settings["gains"] == ["steady_state"]
    smoothed = result.states[:, 0]
    transition = np.array([[1.0, 1.0, 0.5], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
    process = ratio * np.array([[1 / 20, 1 / 8, 1 / 6], [1 / 8, 1 / 3, 1 / 2], [1 / 6, 1 / 2, 1]])
    measurement = np.array([[1.0, 0.0, 0.0]])
    predicted = scipy.linalg.solve_discrete_are(transition.T, measurement.T, process, np.eye(1))
    gain = predicted @ measurement.T / (predicted[0, 0] + 1.0)
    updated = (np.eye(3) - gain @ measurement) @ predicted
    smoother_gain = updated @ transition.T @ np.linalg.inv(predicted)
    state = np.array([values[0, 0], 0.0, 0.0])
    filtered = np.empty((n_samples, 3))
    for k in range(n_samples):
        prior = transition @ state
        state = prior + gain[:, 0] * (values[k, 0] - prior[0])
        filtered[k] = state
    expected = filtered.copy()
    for k in range(n_samples - 2, -1, -1):
        expected[k] = filtered[k] + smoother_gain @ (expected[k + 1] - transition @ filtered[k])
    settled = n_samples // 2 if ratio < 1e-7 else n_samples // 10
    scale = np.max(np.abs(expected[settled:]), axis=0)
    np.testing.assert_allclose(
        smoothed[settled:] / scale, expected[settled:] / scale, rtol=0, atol=1e-6
    )


def test_rts_records_estimated_noise_levels_per_channel_as_json():
    rng = np.random.default_rng(8)
    clean, _ = sines(1000, (0.5, 2.0))
    values = clean + np.array([0.01, 0.001]) * rng.standard_normal(clean.shape)
    recorded = differentiate(values, DT_S, "rts").settings
    assert recorded["method"] == "rts"
    assert recorded["measurement_std_estimated"] and recorded["jerk_psd_estimated"]
    assert len(recorded["measurement_std"]) == 2 and len(recorded["jerk_psd"]) == 2
    np.testing.assert_allclose(recorded["measurement_std"], [0.01, 0.001], rtol=0.2)
    assert all(psd > 0 for psd in recorded["jerk_psd"])
    # The default spectral estimator and its intermediate values, per channel.
    assert recorded["noise_estimator"] == "spectral"
    assert len(recorded["crossover_hz"]) == 2
    assert all(0.0 < f_hz <= 0.5 / DT_S for f_hz in recorded["crossover_hz"])
    # The smoother's crossover is the estimated one: (q dt^5 / r^2)^(1/6) / (2 pi dt).
    ratio = np.array(recorded["process_noise_ratio"])
    np.testing.assert_allclose(
        ratio ** (1.0 / 6.0) / (2.0 * np.pi * DT_S), recorded["crossover_hz"], rtol=1e-9
    )
    assert recorded["noise_floor"] == ["knee", "knee"]
    assert recorded["spectral_segment_samples"] > 0
    assert json.loads(json.dumps(recorded)) == recorded


def test_rts_with_the_difference_estimator_records_its_difference_order():
    rng = np.random.default_rng(8)
    clean, _ = sines(1000, (0.5, 2.0))
    values = clean + np.array([0.01, 0.001]) * rng.standard_normal(clean.shape)
    recorded = differentiate(values, DT_S, "rts", noise="difference").settings
    assert recorded["noise_estimator"] == "difference"
    assert recorded["noise_difference_order"] == 6
    assert "crossover_hz" not in recorded
    np.testing.assert_allclose(recorded["measurement_std"], estimate_measurement_std(values))
    np.testing.assert_allclose(
        recorded["jerk_psd"],
        estimate_jerk_psd(values, DT_S, estimate_measurement_std(values)),
    )


def test_rts_records_given_noise_levels_as_used_per_channel():
    values, _ = sines(100, (0.5, 2.0))
    recorded = differentiate(
        values, DT_S, "rts", measurement_std=[0.01, 0.02], jerk_psd=5.0
    ).settings
    assert recorded["measurement_std"] == [0.01, 0.02]
    assert recorded["jerk_psd"] == [5.0, 5.0]
    assert not recorded["measurement_std_estimated"]
    assert not recorded["jerk_psd_estimated"]
    json.dumps(recorded)


def test_rts_estimates_only_the_noise_level_not_given():
    rng = np.random.default_rng(9)
    clean, _ = sines(1000, (0.5,))
    values = clean + 0.01 * rng.standard_normal(clean.shape)
    recorded = differentiate(values, DT_S, "rts", measurement_std=0.01).settings
    assert recorded["measurement_std"] == [0.01]
    assert not recorded["measurement_std_estimated"] and recorded["jerk_psd_estimated"]


@pytest.mark.parametrize("noise", ["spectral", "difference"])
def test_rts_given_a_larger_measurement_std_smooths_more(noise):
    rng = np.random.default_rng(9)
    clean, _ = sines(1000, (0.5,))
    values = clean + 0.01 * rng.standard_normal(clean.shape)
    ratios = [
        differentiate(values, DT_S, "rts", measurement_std=std, noise=noise).settings[
            "process_noise_ratio"
        ][0]
        for std in (0.01, 0.1)
    ]
    assert ratios[1] < ratios[0] / 10.0
    if noise == "spectral":
        # Its q is the signal's, estimated apart from r: the ratio q dt^5 / r^2 scales as 1/r^2.
        np.testing.assert_allclose(ratios[1], ratios[0] / 100.0, rtol=1e-9)


def test_rts_keeps_a_constant_channel_constant_with_zero_derivative():
    values = np.full((200, 2), 7.5)
    values[:, 1] = 0.0
    smoothed = RtsSmoother().smooth(values, DT_S).states
    np.testing.assert_array_equal(smoothed[:, :, 0], values)
    np.testing.assert_array_equal(smoothed[:, :, 1], 0.0)
