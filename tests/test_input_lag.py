"""The first-order input lag: exact discretisation, linearity, pass-through."""

from __future__ import annotations

import numpy as np

from sysid.input_lag import apply_input_lag, lag_discretisation


def test_step_response_is_the_exact_exponential_at_the_samples() -> None:
    dt, tau = 0.01, 0.05
    u = np.zeros((50, 1))
    u[1:] = 1.0  # step held from t = dt on
    y = apply_input_lag(u, dt, [tau])
    t_since_step = np.arange(50) * dt - dt
    expected = np.where(t_since_step > 0, 1.0 - np.exp(-t_since_step / tau), 0.0)
    np.testing.assert_allclose(y[:, 0], expected, atol=1e-12)


def test_lag_starts_at_rest_on_the_first_sample() -> None:
    u = np.full((5, 2), 3.0)
    np.testing.assert_allclose(apply_input_lag(u, 0.01, [0.02, 0.1]), u)


def test_lag_is_linear_in_the_inputs() -> None:
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(200, 3)), rng.normal(size=(200, 3))
    lag = [0.03, 0.0, 0.2]
    lhs = apply_input_lag(2.0 * a - 0.5 * b, 0.01, lag)
    rhs = 2.0 * apply_input_lag(a, 0.01, lag) - 0.5 * apply_input_lag(b, 0.01, lag)
    np.testing.assert_allclose(lhs, rhs, atol=1e-12)


def test_zero_lag_and_no_lag_pass_inputs_through() -> None:
    u = np.random.default_rng(1).normal(size=(20, 2))
    np.testing.assert_array_equal(apply_input_lag(u, 0.01, [0.0, 0.0]), u)
    np.testing.assert_array_equal(apply_input_lag(u, 0.01, None), u)


def test_discretisation_gives_the_recursion_pole() -> None:
    a = lag_discretisation(0.01, [0.05, 0.0])
    np.testing.assert_allclose(a, [np.exp(-0.2), 0.0])
    u = np.random.default_rng(2).normal(size=(30, 1))
    y = apply_input_lag(u, 0.01, [0.05])
    np.testing.assert_allclose(y[1:, 0], a[0] * y[:-1, 0] + (1 - a[0]) * u[:-1, 0])
