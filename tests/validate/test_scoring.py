"""One-step scoring in validation (seed eq. 7), which the fit summary uses too."""

from __future__ import annotations

import numpy as np
import pytest

from sysid.dataset import FlightDataset
from sysid.models import GreyBox
from sysid.sim.synthetic import synthetic_flight
from sysid.sim.truth import greybox_parameters
from sysid.validate import ValidationError
from sysid.validate.scoring import one_step_rmse, predict_derivatives, rmse_of_errors


@pytest.fixture(scope="module")
def flights():
    ds_a, params, _ = synthetic_flight(n=600, seed=1)
    ds_b, _, _ = synthetic_flight(n=400, seed=2)
    return [ds_a, ds_b], params


def test_rmse_pools_the_flights_and_aggregates_the_vectors():
    e1 = np.zeros((2, 12))
    e1[:, 3:6] = [[3.0, 0.0, 4.0], [0.0, 0.0, 0.0]]  # |e| = 5, then 0
    e2 = np.zeros((2, 12))
    e2[:, 9] = [1.0, 1.0]
    rmse = rmse_of_errors([e1, e2])
    assert rmse["accel"] == pytest.approx(np.sqrt(25 / 4))
    assert rmse["angular_accel"] == pytest.approx(np.sqrt(2 / 4))
    assert rmse["d_vx"] == pytest.approx(np.sqrt(9 / 4))
    assert rmse["d_x"] == 0.0


def test_one_step_rmse_is_the_rmse_of_the_predictions(flights):
    datasets, params = flights
    model = GreyBox.from_params(**greybox_parameters(params))
    errors = [predict_derivatives(model, ds) - ds.derivatives() for ds in datasets]
    assert one_step_rmse(model, datasets) == rmse_of_errors(errors)


def test_one_step_rmse_needs_flights_with_targets(flights):
    datasets, params = flights
    model = GreyBox.from_params(**greybox_parameters(params))
    with pytest.raises(ValidationError, match="at least one dataset"):
        one_step_rmse(model, [])
    bare = datasets[0].frame.drop(columns=[c for c in datasets[0].frame if c.startswith("d_")])
    with pytest.raises(ValidationError, match="no derivative targets"):
        one_step_rmse(model, [FlightDataset(bare, datasets[0].meta)])
