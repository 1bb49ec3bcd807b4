"""Simulator wind: steady air velocity from a heading, and stationary gusts."""

from __future__ import annotations

import numpy as np
import pytest

from sysid.sim import NoiseConfig, simulate
from sysid.sim.wind import (
    WindConfig,
    WindError,
    airspeed_thrust_factor,
    dryden_scales,
    wind_series,
)


def test_wind_from_the_north_blows_towards_the_south():
    cfg = WindConfig.of_speed(5.0, gust_fraction=0.0)
    assert cfg.steady_m_s == pytest.approx((-5.0, 0.0, 0.0))
    series = wind_series(cfg, 10, 0.01, np.random.default_rng(0))
    np.testing.assert_allclose(series, np.tile([-5.0, 0.0, 0.0], (10, 1)))


def test_gusts_have_the_standard_deviation_asked_for():
    cfg = WindConfig(
        steady_m_s=(1.0, 2.0, 0.0), gust_std_m_s=(0.5, 0.5, 0.25), gust_time_constant_s=0.2
    )
    series = wind_series(cfg, 200_000, 0.01, np.random.default_rng(1))
    np.testing.assert_allclose(series.mean(axis=0), [1.0, 2.0, 0.0], atol=0.02)
    np.testing.assert_allclose(series.std(axis=0), [0.5, 0.5, 0.25], rtol=0.05)


def test_the_sinusoidal_profile_varies_the_speed_along_the_mean_direction():
    cfg = WindConfig.of_speed(8.5, gust_fraction=0.0, profile="sinusoidal", sin_amplitude_m_s=2.4)
    t_s = 0.01 * np.arange(1000)
    series = wind_series(cfg, 1000, 0.01, np.random.default_rng(0))
    np.testing.assert_allclose(series[:, 0], -(8.5 + 2.4 * np.sin(t_s)), atol=1e-12)
    np.testing.assert_allclose(series[:, 1:], 0.0, atol=1e-12)


def test_dryden_turbulence_has_the_mil_spec_intensities_and_vanishes_without_wind():
    cfg = WindConfig.of_speed(8.0, profile="dryden", from_heading_rad=np.pi / 2)
    series = wind_series(cfg, 400_000, 0.01, np.random.default_rng(2))
    sigma = dryden_scales(8.0, cfg.altitude_m, cfg.turbulence_intensity)["sigma_m_s"]
    # from the east: the mean blows west (-y), longitudinal turbulence on y, lateral on x
    np.testing.assert_allclose(series.mean(axis=0), [0.0, -8.0, 0.0], atol=0.25)
    np.testing.assert_allclose(series.std(axis=0), [sigma[1], sigma[0], sigma[2]], rtol=0.1)
    calm = wind_series(WindConfig(profile="dryden"), 1000, 0.005, np.random.default_rng(2))
    assert not calm.any()


def test_an_unknown_profile_is_a_clear_error():
    with pytest.raises(WindError, match="unknown wind profile 'gale'; use one of steady"):
        WindConfig(profile="gale")


def test_air_speed_raises_the_thrust_with_translational_lift_and_inflow_from_below():
    hover = [0.0] * 12
    gains = (0.02, 0.05)
    assert airspeed_thrust_factor(hover, [0.0, 0.0, 0.0], gains) == 1.0
    head_wind = airspeed_thrust_factor(hover, [-8.0, 0.0, 0.0], gains)
    assert head_wind == pytest.approx(1.0 + 0.02 * 8.0)
    descending = list(hover)
    descending[5] = 2.0  # NED: moving down through still air, air meets the rotors from below
    assert airspeed_thrust_factor(descending, [0.0, 0.0, 0.0], gains) == pytest.approx(1.1)
    assert airspeed_thrust_factor(hover, [0.0, 0.0, 100.0], gains) == 0.5  # clipped


def test_translational_lift_lets_the_vehicle_hold_hover_in_wind_on_less_command():
    def mean_command(gains):
        result = simulate(
            trajectory="hover",
            duration_s=6.0,
            wind=WindConfig.of_speed(8.0, gust_fraction=0.0),
            airspeed_thrust_gain_s_m=gains,
            noise=NoiseConfig.zero(),
            seed=1,
        )
        u = result.dataset.controls()
        return float(u[len(u) // 2 :].mean()), result.params

    plain, _ = mean_command((0.0, 0.0))
    lifted, params = mean_command((0.03, 0.0))
    assert lifted < plain
    assert params["airspeed_thrust_gain_s_m"] == [0.03, 0.0]
    assert params["wind"]["profile"] == "steady"
