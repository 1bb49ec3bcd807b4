"""Differentiation methods: accuracy on analytic signals, the rts smoother against filterpy,
noise estimation, recorded settings and errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from sysid.errors import SchemaError
from sysid.prep.derivatives import (
    DERIVATIVE_METHODS,
    RtsSmoother,
    differentiate,
    estimate_jerk_psd,
    estimate_measurement_std,
    estimate_spectral_noise,
    rts_reference,
)

DT_S = 0.01  # 100 Hz, the usual resampling rate
ALL_METHODS = tuple(DERIVATIVE_METHODS)


def sines(n_samples: int, freqs_hz: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Unit sines ``(n, c)`` of the given frequencies and their exact derivatives."""
    t_s = np.arange(n_samples)[:, None] * DT_S
    omega = 2.0 * np.pi * np.asarray(freqs_hz)
    return np.sin(omega * t_s), omega * np.cos(omega * t_s)


def white_jerk_track(
    n_samples: int, jerk_psd: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Position and velocity ``(n,)`` of the exactly discretised white-jerk model."""
    transition = np.array([[1.0, DT_S, DT_S**2 / 2], [0.0, 1.0, DT_S], [0.0, 0.0, 1.0]])
    d = DT_S
    process = jerk_psd * np.array(
        [[d**5 / 20, d**4 / 8, d**3 / 6], [d**4 / 8, d**3 / 3, d**2 / 2], [d**3 / 6, d**2 / 2, d]]
    )
    kicks = rng.standard_normal((n_samples, 3)) @ np.linalg.cholesky(process).T
    state = np.zeros(3)
    track = np.empty((n_samples, 3))
    for k in range(n_samples):
        state = transition @ state + kicks[k]
        track[k] = state
    return track[:, 0], track[:, 1]


def rmse(estimate: np.ndarray, truth: np.ndarray) -> float:
    return float(np.sqrt(np.nanmean((estimate - truth) ** 2)))


# ----------------------------------------------------------------------------------------
# Registry and finite differences


def test_registry_holds_the_four_cli_methods_each_with_a_differentiate_method():
    assert set(DERIVATIVE_METHODS) == {"fd", "central", "savgol", "rts"}
    for name, cls in DERIVATIVE_METHODS.items():
        assert cls.name == name
        assert callable(cls().differentiate)


def test_fd_is_the_forward_difference_and_leaves_exactly_the_last_row_nan():
    rng = np.random.default_rng(0)
    values = rng.standard_normal((50, 3))
    result = differentiate(values, DT_S, "fd")
    assert result.derivative.shape == (50, 3)
    assert np.isnan(result.derivative[-1]).all()
    assert np.isfinite(result.derivative[:-1]).all()
    np.testing.assert_allclose(result.derivative[:-1], (values[1:] - values[:-1]) / DT_S)
    assert result.settings == {"method": "fd"}


@pytest.mark.parametrize("method", ["central", "savgol"])
def test_second_order_methods_are_exact_on_quadratics_at_every_row(method):
    t_s = np.arange(200)[:, None] * DT_S
    values = np.hstack([3.0 - 2.0 * t_s + 0.7 * t_s**2, -1.5 * t_s**2])
    expected = np.hstack([-2.0 + 1.4 * t_s, -3.0 * t_s])
    result = differentiate(values, DT_S, method)
    np.testing.assert_allclose(result.derivative, expected, rtol=0, atol=1e-9)


def test_rts_is_exact_on_a_noise_free_quadratic_at_every_row():
    t_s = np.arange(1000)[:, None] * DT_S
    values = 2.0 + 0.5 * t_s - 1.2 * t_s**2
    result = differentiate(values, DT_S, "rts", measurement_std=0.01, jerk_psd=100.0)
    assert result.settings["start_samples_from_reversed_pass"][0] < 500
    np.testing.assert_allclose(result.derivative, 0.5 - 2.4 * t_s, rtol=0, atol=1e-9)


# Largest error on a noise-free 0.5 Hz unit sine at 100 Hz: truncation error of each scheme
# (fd: w^2 dt / 2 = 0.049; central: w^3 dt^2 / 3 at the ends; savgol: the end fits).
NOISE_FREE_SINE_TOLERANCE = {"fd": 0.05, "central": 1.1e-3, "savgol": 0.03, "rts": 1e-3}


@pytest.mark.parametrize("method", ALL_METHODS)
def test_each_method_differentiates_a_noise_free_sine_within_its_truncation_error(method):
    values, expected = sines(1000, (0.5,))
    derivative = differentiate(values, DT_S, method).derivative
    assert np.nanmax(np.abs(derivative - expected)) < NOISE_FREE_SINE_TOLERANCE[method]


# Derivative RMSE on a unit sine plus 1 cm noise: fd and central amplify the noise
# (sqrt(2) sigma / dt = 1.41 and sigma / (sqrt(2) dt) = 0.71 m/s), savgol over 11 samples
# sigma / (dt sqrt(110)) = 0.095 m/s, rts well below.
NOISY_SINE_TOLERANCE = {"fd": 1.6, "central": 0.8, "savgol": 0.11, "rts": 0.05}


@pytest.mark.parametrize("method", ALL_METHODS)
def test_each_method_differentiates_a_noisy_sine_within_its_noise_gain(method):
    rng = np.random.default_rng(1)
    clean, expected = sines(2000, (0.5,))
    values = clean + 0.01 * rng.standard_normal(clean.shape)
    derivative = differentiate(values, DT_S, method).derivative
    assert rmse(derivative, expected) < NOISY_SINE_TOLERANCE[method]


def test_rts_has_at_least_twice_lower_derivative_rmse_than_fd_on_a_noisy_sine():
    rng = np.random.default_rng(2)
    clean, expected = sines(3000, (0.3, 1.0, 2.0))
    values = clean + 0.005 * rng.standard_normal(clean.shape)
    fd_error = rmse(differentiate(values, DT_S, "fd").derivative, expected)
    rts_error = rmse(differentiate(values, DT_S, "rts").derivative, expected)
    assert rts_error < fd_error / 2.0


def test_savgol_records_its_window_in_seconds_and_samples():
    values, _ = sines(100, (1.0,))
    result = differentiate(values, DT_S, "savgol")
    assert result.settings == {
        "method": "savgol",
        "window_s": 0.11,
        "order": 2,
        "window_samples": 11,
        "mode": "interp",
    }
    wide = differentiate(values, DT_S, "savgol", window_s=0.2, order=3)
    assert wide.settings["window_samples"] == 21
    assert wide.settings["order"] == 3


def test_savgol_window_is_odd_and_at_least_order_plus_two_samples():
    values, _ = sines(100, (1.0,))
    assert differentiate(values, DT_S, "savgol", window_s=0.12).settings["window_samples"] == 13
    assert differentiate(values, DT_S, "savgol", window_s=0.001).settings["window_samples"] == 5


# ----------------------------------------------------------------------------------------
# The rts smoother against filterpy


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


# ----------------------------------------------------------------------------------------
# Noise estimation and recorded settings


@pytest.mark.parametrize("noise_std", [1e-4, 1e-3, 0.02])
def test_estimated_measurement_std_recovers_a_planted_noise_within_20_percent(noise_std):
    rng = np.random.default_rng(6)
    clean, _ = sines(6000, (0.2, 1.0, 3.0))
    track, _ = white_jerk_track(6000, 50.0, rng)
    values = np.column_stack([clean, track])
    values += noise_std * rng.standard_normal(values.shape)
    estimated = estimate_measurement_std(values)
    np.testing.assert_allclose(estimated, noise_std, rtol=0.2)


def test_estimated_jerk_psd_recovers_a_planted_white_jerk_within_20_percent():
    rng = np.random.default_rng(7)
    tracks = [white_jerk_track(8000, psd, rng)[0] for psd in (10.0, 1e3)]
    values = np.column_stack(tracks) + 1e-3 * rng.standard_normal((8000, 2))
    estimated = estimate_jerk_psd(values, DT_S, estimate_measurement_std(values))
    np.testing.assert_allclose(estimated, [10.0, 1e3], rtol=0.2)


@pytest.mark.parametrize("noise_std", [1e-4, 1e-3, 0.02])
def test_spectral_estimate_recovers_a_planted_white_noise_within_20_percent(noise_std):
    rng = np.random.default_rng(6)
    clean, _ = sines(6000, (0.2, 1.0, 3.0))
    track, _ = white_jerk_track(6000, 50.0, rng)
    values = np.column_stack([clean, track])
    values += noise_std * rng.standard_normal(values.shape)
    estimated = estimate_spectral_noise(values, DT_S)
    np.testing.assert_allclose(estimated.measurement_std, noise_std, rtol=0.2)
    assert estimated.floor == ["knee"] * 4


def test_spectral_crossover_of_a_planted_white_jerk_is_within_15_percent_of_its_wiener_one():
    # The crossover sets the smoothing; q = r^2 dt (2 pi f_c)^6 follows it to the sixth power.
    rng = np.random.default_rng(7)
    jerk_psd = np.array([10.0, 1e3])
    tracks = [white_jerk_track(8000, psd, rng)[0] for psd in jerk_psd]
    values = np.column_stack(tracks) + 1e-3 * rng.standard_normal((8000, 2))
    estimated = estimate_spectral_noise(values, DT_S)
    wiener_hz = (jerk_psd / (1e-3**2 * DT_S)) ** (1.0 / 6.0) / (2.0 * np.pi)
    np.testing.assert_allclose(estimated.crossover_hz, wiener_hz, rtol=0.15)
    np.testing.assert_allclose(
        estimated.jerk_psd,
        estimated.measurement_std**2 * DT_S * (2.0 * np.pi * estimated.crossover_hz) ** 6,
    )


def test_spectral_estimate_smooths_pure_noise_most_and_leaves_exact_data_alone():
    rng = np.random.default_rng(12)
    noise = 0.01 * rng.standard_normal((3000, 2)) + np.array([1.0, -2.0])
    estimated = estimate_spectral_noise(noise, DT_S)
    assert estimated.floor == ["white", "white"]
    # The lowest frequency resolved by the Welch segments.
    lowest_hz = 1.0 / (estimated.segment_samples * DT_S)
    np.testing.assert_allclose(estimated.crossover_hz, lowest_hz)
    np.testing.assert_allclose(estimated.measurement_std, 0.01, rtol=0.1)
    exact, _ = sines(3000, (0.5, 2.0))
    estimated = estimate_spectral_noise(exact, DT_S)
    assert estimated.floor == ["none", "none"]
    np.testing.assert_allclose(estimated.crossover_hz, 0.5 / DT_S)


def test_spectral_estimate_checks_its_input():
    with pytest.raises(SchemaError, match="estimate_spectral_noise: needs at least 16 samples"):
        estimate_spectral_noise(np.zeros((15, 1)), DT_S)
    with pytest.raises(SchemaError, match="dt_s must be positive"):
        estimate_spectral_noise(np.zeros((100, 1)), -0.01)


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


# ----------------------------------------------------------------------------------------
# Errors


def test_unknown_method_is_a_schema_error_listing_the_known_ones():
    with pytest.raises(SchemaError, match=r"unknown derivative method 'spline'.*fd, central"):
        differentiate(np.zeros((20, 1)), DT_S, "spline")


def test_unknown_option_is_a_schema_error_naming_it_and_the_valid_ones():
    with pytest.raises(SchemaError, match=r"unknown option window .*valid options: window_s"):
        differentiate(np.zeros((20, 1)), DT_S, "savgol", window=0.2)
    with pytest.raises(SchemaError, match=r"unknown option q .*measurement_std, jerk_psd"):
        differentiate(np.zeros((20, 1)), DT_S, "rts", q=1.0)
    with pytest.raises(SchemaError, match=r"unknown option order .*valid options: none"):
        differentiate(np.zeros((20, 1)), DT_S, "fd", order=2)


@pytest.mark.parametrize(
    ("method", "n_samples", "needed"),
    [("fd", 1, 2), ("central", 2, 3), ("savgol", 10, 11), ("rts", 15, 16)],
)
def test_too_few_samples_is_a_schema_error_saying_how_many_are_needed(method, n_samples, needed):
    with pytest.raises(SchemaError, match=rf"{method}: needs at least {needed} samples"):
        differentiate(np.zeros((n_samples, 2)), DT_S, method)


@pytest.mark.parametrize("method", ALL_METHODS)
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_input_is_a_schema_error_locating_the_sample(method, bad):
    values = np.zeros((50, 3))
    values[17, 2] = bad
    with pytest.raises(SchemaError, match=r"NaN or infinite samples \(first at row 17, channel 2"):
        differentiate(values, DT_S, method)


def test_bad_option_values_and_shapes_are_schema_errors():
    values = np.zeros((50, 3))
    with pytest.raises(SchemaError, match="option noise must be one of spectral, difference"):
        differentiate(values, DT_S, "rts", noise="mad")
    with pytest.raises(SchemaError, match="3 channels"):
        differentiate(values, DT_S, "rts", measurement_std=[0.1, 0.2])
    with pytest.raises(SchemaError, match="jerk_psd must be positive"):
        differentiate(values, DT_S, "rts", jerk_psd=0.0)
    with pytest.raises(SchemaError, match="order must be a positive integer"):
        differentiate(values, DT_S, "savgol", order=1.5)
    with pytest.raises(SchemaError, match="2-D array"):
        differentiate(np.zeros(50), DT_S, "fd")
    with pytest.raises(SchemaError, match="dt_s must be positive"):
        differentiate(values, 0.0, "central")


# ----------------------------------------------------------------------------------------
# Properties

# Fixed rts noise levels settle in about 300 samples; records of at least twice that take
# the steady-state path, which is exactly linear. (Shorter records use the time-varying
# filter from a broad prior, whose weight makes them linear only to about 1e-5.)
FIXED_OPTIONS = {"rts": {"measurement_std": 0.05, "jerk_psd": 1e7}}
PROPERTY_SAMPLES = {"rts": 600}


@settings(max_examples=40, deadline=None)
@given(
    method=st.sampled_from(ALL_METHODS),
    # Subnormal gains lose the relative precision the tolerance below assumes.
    gain=st.floats(-100.0, 100.0, allow_subnormal=False),
    offset=st.floats(-1e3, 1e3),
    seed=st.integers(0, 2**32 - 1),
)
def test_every_method_is_linear_and_ignores_offsets(method, gain, offset, seed):
    rng = np.random.default_rng(seed)
    values = rng.standard_normal((PROPERTY_SAMPLES.get(method, 120), 2)).cumsum(axis=0)
    options = FIXED_OPTIONS.get(method, {})
    base = differentiate(values, DT_S, method, **options).derivative
    mapped = differentiate(gain * values + offset, DT_S, method, **options).derivative
    # Rounding of gain * values + offset is of order eps * |offset|, amplified by 1 / dt.
    tolerance = 1e-9 * (abs(gain) * np.nanmax(np.abs(base)) + (abs(offset) + abs(gain)) / DT_S)
    np.testing.assert_allclose(mapped, gain * base, rtol=0, atol=tolerance)


@settings(max_examples=40, deadline=None)
@given(
    method=st.sampled_from(ALL_METHODS),
    slope=st.floats(-50.0, 50.0),
    intercept=st.floats(-1e3, 1e3),
    n_samples=st.integers(16, 200),
)
def test_every_method_is_exact_on_straight_lines(method, slope, intercept, n_samples):
    n_samples = max(n_samples, PROPERTY_SAMPLES.get(method, 0))
    t_s = np.arange(n_samples)[:, None] * DT_S
    values = intercept + slope * t_s
    derivative = differentiate(values, DT_S, method, **FIXED_OPTIONS.get(method, {})).derivative
    if method == "fd":
        derivative = derivative[:-1]
    tolerance = 1e-9 * (abs(slope) + abs(intercept) / DT_S + 1.0)
    np.testing.assert_allclose(derivative, slope, rtol=0, atol=tolerance)
