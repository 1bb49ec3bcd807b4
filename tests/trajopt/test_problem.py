"""The tracking problem (`sysid.trajopt.problem`): windows, bounds, the input lag."""

from __future__ import annotations

import numpy as np
import pytest

from sysid.models import GreyBox
from sysid.sim.truth import greybox_parameters
from sysid.trajopt import TrackingError, TrackingProblem, solve_tracking
from sysid.trajopt.problem import sensitivity_gram
from tests.trajopt.scp_fixtures import simulated_flight, true_model_of

STEPS = 50


@pytest.fixture(scope="module")
def flight():
    return simulated_flight()


@pytest.fixture(scope="module")
def true_model(flight):
    return true_model_of(flight)


def test_default_bounds_widen_the_logged_range_within_the_command_range(flight, true_model):
    ds = flight[0]
    problem = TrackingProblem.from_flight(true_model, ds, 0, STEPS, widen=0.1)
    logged = ds.columns(["m1", "m2", "m3", "m4"])
    np.testing.assert_allclose(problem.lower, np.maximum(logged.min(axis=0) - 0.1, 0.0))
    np.testing.assert_allclose(problem.upper, np.minimum(logged.max(axis=0) + 0.1, 1.0))


def test_a_window_past_the_end_of_the_flight_is_refused(flight, true_model):
    ds = flight[0]
    with pytest.raises(TrackingError, match="does not fit"):
        TrackingProblem.from_flight(true_model, ds, ds.n_samples - 10, STEPS)


def test_input_lag_states_make_the_lagged_model_track_exactly_its_own_rollout(flight):
    # A model with a 30 ms lag tracks states it produced itself from known commands.
    params = dict(flight[1])
    params["motor_time_constant_s"] = 0.03
    model = GreyBox.from_params(**greybox_parameters(params))
    ds = flight[0]
    problem = TrackingProblem.from_flight(model, ds, 100, 30, rate_weight=0.0)
    rng = np.random.default_rng(7)
    wanted = problem.logged_controls + rng.normal(0.0, 0.005, problem.logged_controls.shape)
    states, _ = problem.rollout(wanted)
    problem.reference = states
    res = solve_tracking(model, problem)
    assert res.success
    # The last command only reaches the lag state at the end of the window, not a tracked
    # state, so it keeps its initial guess.
    assert np.sqrt(np.mean((res.controls[:-1] - wanted[:-1]) ** 2)) < 0.1 * 0.005


def test_the_sensitivity_gram_is_the_dense_product_and_uses_the_zero_blocks(flight, true_model):
    problem = TrackingProblem.from_flight(true_model, flight[0], 0, STEPS)
    states, model_u = problem.rollout(problem.logged_controls)
    g, _, _ = problem.linearisation(states, model_u, np.zeros_like(states[1:]))
    gs = g.reshape(STEPS * 12, -1)
    dense = gs.T @ gs
    for slabs in (1, 3, 4, STEPS + 5):
        np.testing.assert_allclose(sensitivity_gram(gs, STEPS, slabs), dense, rtol=1e-12, atol=0)
    # What the slabs leave out is zero: later controls do not act on earlier states.
    cols = 4 * np.arange(1, STEPS + 1)
    assert all(not gs[12 * n : 12 * (n + 1), cols[n] :].any() for n in range(STEPS))
