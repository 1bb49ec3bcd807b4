"""`sysid.control.disturbed`: adaptive MPC's plan model, a fitted model plus an external
acceleration, is a `DynamicsModel` that forwards every capability of the model it wraps."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

from sysid.control.disturbed import Disturbed, disturbed
from sysid.models import BansalNN, GreyBox, GreyBoxWind, model_inputs
from sysid.models.base import DynamicsModel
from sysid.models.capabilities import OnlinePredictor, OnlineWind, SmoothedJacobians
from sysid.sim.synthetic import synthetic_flight
from sysid.trajopt import TrackingProblem
from sysid.trajopt.lockstep import model_jacobians
from sysid.trajopt.solver import DEFAULT_SMOOTHING, SolveOptions, solve_steps

ACCEL = np.array([0.3, -0.2, 0.5])


@pytest.fixture(scope="module")
def flights():
    train = [synthetic_flight(n=1500, seed=s)[0] for s in (1, 2)]
    return train, synthetic_flight(n=600, seed=7)[0]


@pytest.fixture(scope="module")
def network(flights):
    train, _ = flights
    return BansalNN(hidden=(16,), max_epochs=5, n_threads=1).fit(train)


def _wrapped(model: DynamicsModel) -> Disturbed:
    plan = disturbed(model)
    plan.accel_m_s2 = ACCEL.copy()
    return plan


def _rows(model: DynamicsModel, held) -> tuple[np.ndarray, np.ndarray]:
    rows = np.arange(0, held.n_samples, 13)
    return held.states()[rows], model_inputs(model, held)[rows]


def _jacobian_sharpnesses(problem: TrackingProblem) -> list[float | None]:
    """The sharpness of each linearisation one SCP solve of `problem` asks for."""
    solve = solve_steps(problem, SolveOptions(max_iter=2))
    seen: list[float | None] = []
    try:
        request = next(solve)
        while True:
            if request.kind == "rollout":
                answer = problem.rollout(*request.arrays)
            elif request.kind == "defects":
                answer = problem.defects(*request.arrays)
            else:
                seen.append(request.sharpness)
                answer = model_jacobians(
                    problem.model, *request.arrays, sharpness=request.sharpness
                )
            request = solve.send(answer)
    except StopIteration:
        return seen


def test_a_wrapped_network_offers_its_smoothed_jacobians_to_scp(network, flights) -> None:
    plan = _wrapped(network)
    assert isinstance(plan, DynamicsModel) and isinstance(plan, SmoothedJacobians)
    s, u = _rows(network, flights[1])
    for sharpness in (3.0, 30.0):
        a, b = model_jacobians(plan, s, u, sharpness=sharpness)
        a_ref, b_ref = network.smoothed_jacobians(s, u, sharpness)
        np.testing.assert_array_equal(a, a_ref)
        np.testing.assert_array_equal(b, b_ref)
    # SCP linearises it smoothed, starting at its first stage's sharpness, as the network itself
    problem = TrackingProblem.from_flight(plan, flights[1], 100, 10)
    assert _jacobian_sharpnesses(problem)[0] == DEFAULT_SMOOTHING[0]


@pytest.mark.parametrize("n_rows", [5, 47])  # the scalar path of a horizon and the array path
def test_the_wrapper_is_the_model_plus_the_disturbance(network, flights, n_rows) -> None:
    plan = _wrapped(network)
    s, u = _rows(network, flights[1])
    s, u = s[:n_rows], u[:n_rows]
    expected = network.derivative(s, u)
    expected[:, 3:6] += ACCEL
    np.testing.assert_allclose(plan.derivative(s, u), expected, rtol=1e-12, atol=1e-12)
    one = network.derivative_one(s[0], u[0])
    one[3:6] += ACCEL
    np.testing.assert_array_equal(plan.derivative_one(s[0], u[0]), one)
    # a constant acceleration has no partials: the Jacobians are the model's, exact and smoothed
    for got, ref in zip(plan.jacobians(s, u), network.jacobians(s, u), strict=True):
        np.testing.assert_array_equal(got, ref)
    smoothed = plan.smoothed_jacobians(s, u, 10.0), network.smoothed_jacobians(s, u, 10.0)
    for got, ref in zip(*smoothed, strict=True):
        np.testing.assert_array_equal(got, ref)


def test_a_model_without_capabilities_is_wrapped_without_them(flights) -> None:
    train, held = flights
    plan = _wrapped(GreyBox().fit(train))
    assert type(plan) is Disturbed
    assert not isinstance(plan, SmoothedJacobians | OnlineWind | OnlinePredictor)
    problem = TrackingProblem.from_flight(plan, held, 100, 10)
    assert set(_jacobian_sharpnesses(problem)) == {None}


def test_a_wrapped_wind_model_forwards_its_wind_filter_and_online_predictions(flights) -> None:
    train, held = flights
    model = GreyBoxWind().fit(train)
    plan = _wrapped(copy.deepcopy(model))
    assert isinstance(plan, OnlineWind) and isinstance(plan, OnlinePredictor)
    plan.wind_m_s_ = np.array([1.0, 0.5, 0.0])
    np.testing.assert_array_equal(plan.model.wind_m_s_, [1.0, 0.5, 0.0])
    model.wind_m_s_ = np.array([1.0, 0.5, 0.0])
    s, u = _rows(model, held)
    measured = np.array([0.4, -0.1, 0.2])
    noise = np.full(3, 0.1)
    got = plan.update_wind(s[3], u[3], measured, dt_s=0.01, noise_m2_s4=noise)
    # the model is asked to explain what is left once the added acceleration is taken off
    ref = model.update_wind(s[3], u[3], measured - ACCEL, dt_s=0.01, noise_m2_s4=noise)
    np.testing.assert_array_equal(got, ref)
    np.testing.assert_array_equal(plan.wind_m_s_, model.wind_m_s_)
    online = plan.predict_online(held, from_s=2.0)
    expected = model.predict_online(held, from_s=2.0).derivatives
    expected[:, 3:6] += ACCEL
    np.testing.assert_array_equal(online.derivatives, expected)


def test_a_wrapper_survives_pickling_and_deep_copies_with_its_capabilities(network) -> None:
    plan = _wrapped(network)
    for other in (copy.deepcopy(plan), pickle.loads(pickle.dumps(plan))):
        assert type(other) is type(plan)
        np.testing.assert_array_equal(other.accel_m_s2, ACCEL)
        assert other.model is not network
