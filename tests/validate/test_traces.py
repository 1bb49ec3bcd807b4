"""Traces for the report: predictions per flight, forward differences, one-step-only metrics."""

from __future__ import annotations

import numpy as np
import pytest

from sysid.dataset import DERIVATIVE_COLUMNS
from sysid.models import GreyBox
from sysid.prep.derivatives import forward_difference
from sysid.sim.synthetic import synthetic_flight
from sysid.sim.truth import greybox_parameters
from sysid.validate import naive_cv
from sysid.validate.scoring import one_step_rmse, predict_derivatives
from sysid.validate.traces import (
    DYNAMIC_TARGETS,
    ModelUnderTest,
    one_step_results,
)


@pytest.fixture(scope="module")
def flights():
    ds_a, params, _ = synthetic_flight(n=500, seed=3)
    ds_b, _, _ = synthetic_flight(n=300, seed=4)
    return [ds_a, ds_b], GreyBox.from_params(**greybox_parameters(params))


@pytest.fixture(scope="module")
def results(flights):
    datasets, model = flights
    models = [
        ModelUnderTest("truth", model, "greybox", path="models/truth", fit_time_s=0.5),
        ModelUnderTest("broken", None, "nn-deep", error="weights hash mismatch"),
    ]
    return one_step_results(models, datasets)


def test_one_step_metrics_are_those_of_validation(results, flights):
    datasets, model = flights
    scores = results.metrics.models
    assert list(scores) == ["truth", "broken", "naive-cv", "naive-ca"]
    assert scores["truth"].one_step_rmse == one_step_rmse(model, datasets)
    assert scores["naive-cv"].one_step_rmse == one_step_rmse(naive_cv, datasets)
    assert scores["truth"].fit_time_s == 0.5 and scores["truth"].path == "models/truth"
    assert scores["broken"].one_step_rmse is None and scores["broken"].family == "nn-deep"
    assert all(m.rollout is None and m.scp is None for m in scores.values())
    assert results.metrics.horizon_s is None and results.metrics.dt_s == datasets[0].dt_s
    assert results.problems == ["model broken could not be loaded: weights hash mismatch"]


def test_naive_cv_holds_the_attitude_euler_rates_zero(results, flights):
    # The one naive-cv, validation's: its one-step error on d_roll is the target itself.
    datasets, _ = flights
    d_roll = np.concatenate([ds.frame["d_roll"].to_numpy() for ds in datasets])
    rmse = results.metrics.models["naive-cv"].one_step_rmse
    assert rmse["d_roll"] == pytest.approx(np.sqrt(np.mean(d_roll**2)), rel=1e-12)


def test_traces_carry_the_predictions_targets_and_fd_difference(results, flights):
    datasets, model = flights
    for ds, traces in zip(datasets, results.flights, strict=True):
        assert traces.name == ds.name and traces.n_samples == ds.n_samples
        assert set(traces.predictions) == {"truth"}
        np.testing.assert_array_equal(traces.predictions["truth"], predict_derivatives(model, ds))
        np.testing.assert_array_equal(traces.targets, ds.derivatives())
        assert list(traces.target_minus_fd_rms) == list(DYNAMIC_TARGETS)
        j = DERIVATIVE_COLUMNS.index("d_vz")
        diff = ds.frame["d_vz"].to_numpy()[:-1] - forward_difference(ds.states(), ds.dt_s)[:-1, j]
        assert traces.target_minus_fd_rms["d_vz"] == pytest.approx(np.sqrt(np.mean(diff**2)))
