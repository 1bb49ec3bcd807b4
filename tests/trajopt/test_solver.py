"""The SCP iteration (`sysid.trajopt.solver`) on a simulated flight, exact 12-state plant."""

from __future__ import annotations

import numpy as np
import pytest

from sysid.models import GreyBox
from sysid.trajopt import (
    TrackingError,
    TrackingProblem,
    TrackingResult,
    TrackingStatus,
    solve_tracking,
)
from tests.trajopt.scp_fixtures import heavy_model_of, simulated_flight, true_model_of

STEPS = 50


@pytest.fixture(scope="module")
def flight():
    return simulated_flight()


@pytest.fixture(scope="module")
def true_model(flight):
    return true_model_of(flight)


@pytest.fixture(scope="module")
def heavy_model(flight):
    return heavy_model_of(flight)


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


def test_tight_bounds_are_respected_and_the_subproblems_go_through_the_qp(flight, heavy_model):
    # The heavy model needs commands near 0.64; an upper bound of 0.6 makes it active.
    lower, upper = np.full(4, 0.5), np.full(4, 0.6)
    problem = TrackingProblem.from_flight(heavy_model, flight[0], 100, STEPS, bounds=(lower, upper))
    res = solve_tracking(heavy_model, problem)
    assert np.all(res.controls >= lower) and np.all(res.controls <= upper)
    assert np.isclose(res.controls.max(), 0.6)
    assert res.subproblem_iterations > 0
    assert res.cost < res.cost_history[0]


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


def test_a_problem_for_another_model_is_refused(flight, true_model, heavy_model):
    problem = TrackingProblem.from_flight(true_model, flight[0], 0, 10)
    with pytest.raises(TrackingError, match="another model"):
        solve_tracking(heavy_model, problem)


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


@pytest.mark.parametrize("bounds", [None, (np.full(4, 0.5), np.full(4, 0.6))])
def test_the_structured_qp_and_slsqp_subproblems_reach_the_same_cost(flight, heavy_model, bounds):
    problem = TrackingProblem.from_flight(heavy_model, flight[0], 100, STEPS, bounds=bounds)
    qp = solve_tracking(heavy_model, problem, solver="qp")
    slsqp = solve_tracking(heavy_model, problem, solver="slsqp")
    assert qp.success and slsqp.success
    assert qp.cost == pytest.approx(slsqp.cost, rel=1e-3, abs=1e-12)


def test_an_unknown_subproblem_solver_is_refused_with_the_choices(flight, heavy_model):
    problem = TrackingProblem.from_flight(heavy_model, flight[0], 100, 10)
    with pytest.raises(TrackingError, match="slsqp"):
        solve_tracking(heavy_model, problem, solver="osqp")


def test_the_command_line_lists_the_solvers_that_trajopt_has():
    from sysid.trajopt.solver import DEFAULT_SOLVER, SOLVERS
    from sysid.validate.settings import DEFAULT_SCP_SOLVER, SCP_SOLVERS

    assert SCP_SOLVERS == SOLVERS and DEFAULT_SCP_SOLVER == DEFAULT_SOLVER
