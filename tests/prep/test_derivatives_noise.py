"""`sysid.prep.derivatives.noise`: the noise estimators of the rts smoother."""

from __future__ import annotations

import numpy as np
import pytest
from derivative_signals import DT_S, sines, white_jerk_track

from sysid.errors import SchemaError
from sysid.prep.derivatives import (
    estimate_jerk_psd,
    estimate_measurement_std,
    estimate_spectral_noise,
)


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
