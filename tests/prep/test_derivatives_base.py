"""The contract every method shares through `DerivativeMethod`: input checks done once,
accuracy on analytic signals, linearity and exactness on straight lines."""

from __future__ import annotations

import numpy as np
import pytest
from derivative_signals import ALL_METHODS, DT_S, rmse, sines
from hypothesis import given, settings
from hypothesis import strategies as st

from sysid.errors import SchemaError
from sysid.prep.derivatives import (
    differentiate,
)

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
