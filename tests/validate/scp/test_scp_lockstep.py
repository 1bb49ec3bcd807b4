"""Windows solved in lock step: batched evaluations change nothing, and converged means solved."""

from __future__ import annotations

import numpy as np
import pytest
from _scp_fixtures import simulated_flight, true_model_of

from sysid.models import BansalNN
from sysid.models.nn import network_jacobians_per_row
from sysid.sim.synthetic import synthetic_flight
from sysid.validate.scp import TrackingProblem, solve_tracking
from sysid.validate.scp.solver import solve_tracking_many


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


def test_a_converged_network_window_is_within_one_percent_of_a_reference_solve(network):
    model, held = network
    starts = (100, 300)
    problems = [TrackingProblem.from_flight(model, held, s, 20) for s in starts]
    results = solve_tracking_many(model, problems)
    assert any(r.success for r in results)
    for problem, result in zip(problems, results, strict=True):
        if not result.success:
            continue
        # The same SCP from the same start without the stall test, to a tight tolerance.
        reference = solve_tracking(model, problem, max_iter=150, ftol=1e-9, stall_tol=None)
        assert result.cost <= 1.01 * reference.cost + 1e-12
