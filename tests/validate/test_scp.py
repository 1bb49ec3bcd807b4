"""Trajectory optimisation (eq. 11) by SCP on simulated flights with an exact 12-state plant."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sysid.models import GreyBox
from sysid.sim import NoiseConfig, simulate
from sysid.sim.truth import greybox_parameters
from sysid.validate.scp import (
    TrackingError,
    TrackingProblem,
    TrackingResult,
    TrackingStatus,
    scp_across_log,
    solve_tracking,
)

STEPS = 50
WINDOWS = 3


@pytest.fixture(scope="module")
def flight():
    # No motor lag and no noise: the simulator's plant is exactly the grey-box's 12-state model
    # (up to its RK4 steps and 500 Hz controller against the model's 100 Hz forward Euler).
    sim = simulate(
        trajectory="figure8", duration_s=4.0, noise=NoiseConfig.zero(), motor_lag=False, seed=3
    )
    return sim.dataset, sim.params


@pytest.fixture(scope="module")
def true_model(flight):
    return GreyBox.from_params(**greybox_parameters(flight[1]))


@pytest.fixture(scope="module")
def heavy_model(flight):
    # from_params divides the thrust map by the mass (thrust_coef_ is mass-normalised) and
    # multiplies the moment gains by it (m / J), so only the specific thrust is 20 % low.
    params = dict(flight[1])
    params["mass_kg"] = 1.2 * params["mass_kg"]
    return GreyBox.from_params(**greybox_parameters(params))


@pytest.fixture(scope="module")
def summaries(flight, true_model, heavy_model):
    ds = flight[0]
    return {
        name: scp_across_log(model, [ds], steps=STEPS, max_windows=WINDOWS)
        for name, model in (("true", true_model), ("heavy", heavy_model))
    }


def test_scp_with_the_true_model_converges_and_recovers_the_simulator_controls(summaries):
    true = summaries["true"]
    assert true["windows"] == WINDOWS
    assert true["converged_frac"] == 1.0
    assert true["control_rmse"] < 0.05  # of the command range
    assert true["pos_rmse_m"] < 0.01
    assert true["att_rmse_rad"] < 0.01


def test_scp_with_a_20_percent_wrong_mass_misses_the_controls_by_3_times_more(summaries):
    true, heavy = summaries["true"], summaries["heavy"]
    assert heavy["converged_frac"] == 1.0
    assert heavy["control_rmse"] >= 3.0 * true["control_rmse"]


def test_scp_across_log_summary_is_json_with_the_documented_keys(summaries):
    summary = summaries["true"]
    for key in ("windows", "converged_frac", "pos_rmse_m", "att_rmse_rad", "control_rmse"):
        assert key in summary
    assert 0 < summary["median_solve_s"] <= summary["p95_solve_s"]
    assert json.loads(json.dumps(summary, allow_nan=False)) == summary


def test_scp_across_log_without_a_window_reports_none(flight, true_model):
    summary = scp_across_log(true_model, [flight[0]], steps=flight[0].n_samples)
    assert summary["windows"] == 0
    assert summary["control_rmse"] is None


def test_tracking_result_fields_and_cost_history(flight, heavy_model):
    problem = TrackingProblem.from_flight(heavy_model, flight[0], 100, STEPS)
    res = solve_tracking(heavy_model, problem)
    assert isinstance(res, TrackingResult)
    assert res.success and res.status.converged
    assert "converged" in res.message
    assert res.states.shape == (STEPS + 1, 12)
    assert res.controls.shape == (STEPS, 4)
    assert res.control_columns == ("m1", "m2", "m3", "m4")
    assert res.cost_history.shape == (res.iterations + 1,)
    assert res.cost_history[0] == pytest.approx(problem.cost(problem.clip(problem.logged_controls)))
    assert res.cost == pytest.approx(problem.cost(res.controls))
    # Converged, the nodes obey the dynamics: the last merit is the rollout's cost.
    assert res.cost_history[-1] == pytest.approx(res.cost, rel=1e-4)
    assert res.cost < 1e-3 * res.cost_history[0]
    assert res.wall_time_s > 0


def test_tight_bounds_are_respected_and_the_subproblems_go_through_slsqp(flight, heavy_model):
    # The heavy model needs commands near 0.64; an upper bound of 0.6 makes it active.
    lower, upper = np.full(4, 0.5), np.full(4, 0.6)
    problem = TrackingProblem.from_flight(heavy_model, flight[0], 100, STEPS, bounds=(lower, upper))
    res = solve_tracking(heavy_model, problem)
    assert np.all(res.controls >= lower) and np.all(res.controls <= upper)
    assert np.isclose(res.controls.max(), 0.6)
    assert res.subproblem_iterations > 0
    assert res.cost < res.cost_history[0]


def test_default_bounds_widen_the_logged_range_within_the_command_range(flight, true_model):
    ds = flight[0]
    problem = TrackingProblem.from_flight(true_model, ds, 0, STEPS, widen=0.1)
    logged = ds.columns(["m1", "m2", "m3", "m4"])
    np.testing.assert_allclose(problem.lower, np.maximum(logged.min(axis=0) - 0.1, 0.0))
    np.testing.assert_allclose(problem.upper, np.minimum(logged.max(axis=0) + 0.1, 1.0))


def test_iteration_limit_is_reported_with_what_to_do(flight, heavy_model):
    problem = TrackingProblem.from_flight(heavy_model, flight[0], 100, STEPS)
    res = solve_tracking(heavy_model, problem, max_iter=1)
    assert not res.success
    assert res.status is TrackingStatus.MAX_ITERATIONS
    assert "raise max_iter" in res.message


class _WrongJacobians:
    """A model whose B matrix has the wrong sign: its linearisation predicts the wrong way."""

    def __init__(self, model: GreyBox) -> None:
        self.model = model
        self.input_columns = model.input_columns
        self.input_lag_s_ = model.input_lag_s_

    def derivative(self, s, u):
        return self.model.derivative(s, u)

    def derivative_one(self, s, u):
        return self.model.derivative_one(s, u)

    def jacobians(self, s, u):
        a, b = self.model.jacobians(s, u)
        return a, -b


def test_wrong_jacobians_collapse_the_trust_region_and_say_what_to_check(flight, heavy_model):
    model = _WrongJacobians(heavy_model)
    problem = TrackingProblem.from_flight(model, flight[0], 100, 20)
    res = solve_tracking(model, problem)
    assert not res.success
    assert res.status is TrackingStatus.TRUST_REGION_COLLAPSED
    assert "jacobians" in res.message
    # No step improved the rollout of the start, so the start is returned.
    assert res.cost == pytest.approx(res.cost_history[0])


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


def test_a_problem_for_another_model_is_refused(flight, true_model, heavy_model):
    problem = TrackingProblem.from_flight(true_model, flight[0], 0, 10)
    with pytest.raises(TrackingError, match="another model"):
        solve_tracking(heavy_model, problem)


def test_a_window_past_the_end_of_the_flight_is_refused(flight, true_model):
    ds = flight[0]
    with pytest.raises(TrackingError, match="does not fit"):
        TrackingProblem.from_flight(true_model, ds, ds.n_samples - 10, STEPS)


class _NanJacobians(_WrongJacobians):
    """A model whose linearisation is not finite: the subproblem cannot be solved."""

    def jacobians(self, s, u):
        a, b = self.model.jacobians(s, u)
        a[-1, 0, 0] = np.nan
        return a, b


def test_a_linearisation_that_is_not_finite_stops_the_solve(flight, heavy_model):
    model = _NanJacobians(heavy_model)
    problem = TrackingProblem.from_flight(model, flight[0], 100, 20)
    res = solve_tracking(model, problem)
    assert not res.success
    assert res.status is TrackingStatus.TRUST_REGION_COLLAPSED
    assert np.all(np.isfinite(res.controls))


@pytest.mark.parametrize("max_iter", [1, 2, 3])
def test_a_stopped_solve_returns_a_rollout_no_worse_than_its_start(flight, heavy_model, max_iter):
    # Stopped early, the nodes are off the dynamics: the result is the best rollout seen.
    problem = TrackingProblem.from_flight(heavy_model, flight[0], 100, STEPS)
    res = solve_tracking(heavy_model, problem, max_iter=max_iter)
    assert res.cost <= res.cost_history[0]
    assert res.cost == pytest.approx(problem.cost(res.controls))
    np.testing.assert_allclose(res.states, problem.rollout(res.controls)[0])
