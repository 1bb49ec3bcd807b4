"""Simulator wind: steady air velocity from a heading, and stationary gusts."""

from __future__ import annotations

import numpy as np
import pytest

from sysid.sim.wind import WindConfig, wind_series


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
