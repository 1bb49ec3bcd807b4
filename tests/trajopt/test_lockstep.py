"""Windows solved in lock step: batched evaluations change nothing, and converged means solved."""

from __future__ import annotations

import numpy as np
import pytest

from sysid.models import BansalNN
from sysid.models.nn import network_jacobians_per_row
from sysid.sim.synthetic import synthetic_flight
from sysid.trajopt import TrackingProblem, TrackingStatus
from sysid.trajopt.solver import DEFAULT_SMOOTHING, solve_tracking_many
from tests.trajopt.scp_fixtures import (  # one_blas_thread: autouse, module-wide
    one_blas_thread,  # noqa: F401
    simulated_flight,
    true_model_of,
)


@pytest.fixture(scope="module")
def flight():
    return simulated_flight()


@pytest.fixture(scope="module")
def network():
    train = [synthetic_flight(n=1500, seed=s)[0] for s in (1, 2)]
    model = BansalNN(hidden=(16,), max_epochs=30, n_threads=1).fit(train)
    held = synthetic_flight(n=600, seed=7)[0]
    return model, held


def test_batched_and_window_by_window_solves_agree(flight):
    model = true_model_of(flight)
    problems = [TrackingProblem.from_flight(model, flight[0], s, 20) for s in (50, 150, 250)]
    batched = solve_tracking_many(model, problems, batched=True)
    alone = solve_tracking_many(model, problems, batched=False)
    for a, b in zip(batched, alone, strict=True):
        assert a.status == b.status and a.iterations == b.iterations
        np.testing.assert_allclose(a.controls, b.controls, rtol=1e-6, atol=1e-9)
        assert a.cost == pytest.approx(b.cost, rel=1e-6, abs=1e-12)


def test_batched_network_jacobians_match_row_by_row_autograd(network):
    model, held = network
    from sysid.models.base import model_inputs

    s, u = held.states()[:40].copy(), model_inputs(model, held)[:40].copy()
    a, b = model.jacobians(s, u)
    a_ref, b_ref = network_jacobians_per_row(model, s, u)
    np.testing.assert_allclose(a, a_ref, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(b, b_ref, rtol=1e-10, atol=1e-12)


# Windows where the exact linearisation of this ReLU network stalls at creases of the cost
# (its "converged" solves ended 1.3 % and 2.7 % above the reference).
NETWORK_WINDOWS = (150, 450)


def test_a_converged_network_window_is_within_one_percent_of_a_reference_solve(network):
    model, held = network
    problems = [TrackingProblem.from_flight(model, held, s, 50) for s in NETWORK_WINDOWS]
    results = solve_tracking_many(model, problems)
    assert all(r.success for r in results)
    # The same SCP from the same starts, two sharper stages, tolerances 1e4-1e6 times tighter
    # and more linearisations (as tests/trajopt/test_real_convergence.py on real windows).
    references = solve_tracking_many(
        model,
        problems,
        smoothing=(*DEFAULT_SMOOTHING, 1000.0, 3000.0),
        max_iter=400,
        ftol=1e-10,
        stall_tol=1e-6,
    )
    for result, reference in zip(results, references, strict=True):
        assert result.cost <= 1.01 * reference.cost + 1e-12


def test_smoothed_network_jacobians_tend_to_the_exact_ones_and_leave_the_model_alone(network):
    model, held = network
    from sysid.models.base import model_inputs

    s, u = held.states()[:40].copy(), model_inputs(model, held)[:40].copy()
    before = model.derivative(s, u)
    a, b = model.jacobians(s, u)
    errors = []
    for sharpness in (3.0, 1e4):
        a_s, b_s = model.smoothed_jacobians(s, u, sharpness)
        errors.append(np.abs(b_s - b).max() / np.abs(b).max())
    assert errors[0] > 1e-2 and errors[1] < 1e-2  # smooth, then nearly exact
    np.testing.assert_array_equal(model.derivative(s, u), before)
    a_again, _ = model.jacobians(s, u)
    np.testing.assert_array_equal(a_again, a)
    with pytest.raises(ValueError, match="sharpness"):
        model.smoothed_jacobians(s, u, 0.0)


def test_a_collapse_in_the_last_smoothing_stage_after_steps_is_a_crease_not_a_failure(network):
    model, held = network
    problem = TrackingProblem.from_flight(model, held, 150, 50)
    # A large smallest radius and no stall test: the trust region "collapses" after some steps.
    options = {"min_radius": 1e-2, "stall_tol": None}
    smoothed = solve_tracking_many(model, [problem], smoothing=(10.0, 30.0), **options)[0]
    assert smoothed.status is TrackingStatus.CONVERGED_CREASE and smoothed.success
    assert "crease" in smoothed.message
    # One exact stage: a collapse is a linearisation at odds with the model, as before.
    exact = solve_tracking_many(model, [problem], smoothing=None, **options)[0]
    assert exact.status is TrackingStatus.TRUST_REGION_COLLAPSED and not exact.success
