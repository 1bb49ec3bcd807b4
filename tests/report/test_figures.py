"""Figures draw what validation computed: traces and typed results, value for value."""

from __future__ import annotations

import numpy as np
import pytest

from sysid.dataset import DERIVATIVE_COLUMNS
from sysid.models import GreyBox
from sysid.report import figures
from sysid.sim.synthetic import synthetic_flight
from sysid.sim.truth import greybox_parameters
from sysid.validate.results import RolloutCurve, ScpSummary
from sysid.validate.traces import ModelUnderTest, one_step_results


@pytest.fixture(scope="module")
def traces():
    ds, params, _ = synthetic_flight(n=400, seed=5)
    model = GreyBox.from_params(**greybox_parameters(params))
    return one_step_results([ModelUnderTest("truth", model, "greybox")], [ds]).flights[0]


def test_derivative_comparison_draws_the_traces_forward_difference_and_targets(traces):
    fig = figures.derivative_comparison(traces, columns=("d_vz",))
    rows = figures.display_window(traces, 4.0)
    j = DERIVATIVE_COLUMNS.index("d_vz")
    fd, target = fig.data
    np.testing.assert_array_equal(fd.y, traces.forward_difference[rows, j].astype(np.float32))
    np.testing.assert_array_equal(target.y, traces.targets[rows, j].astype(np.float32))


def test_measured_vs_predicted_draws_the_traces_predictions(traces):
    fig = figures.measured_vs_predicted(traces, traces.predictions, {}, ("d_wx",))
    measured, predicted = fig.data
    rows = figures.display_window(traces)
    j = DERIVATIVE_COLUMNS.index("d_wx")
    assert predicted.name == "truth"
    np.testing.assert_array_equal(
        predicted.y, traces.predictions["truth"][rows, j].astype(np.float32)
    )
    np.testing.assert_array_equal(measured.y, traces.targets[rows, j].astype(np.float32))


def test_rollout_and_scp_figures_draw_the_typed_results():
    steps = [0.1, 0.2, 0.3]
    curve = RolloutCurve(
        horizon_s=0.3,
        steps=tuple(steps),
        pos_err_m=(0.1, 0.2, 0.4),
        vel_err_m_s=(0.0,) * 3,
        att_err_rad=(0.01, 0.02, 0.03),
        rate_err_rad_s=(0.0,) * 3,
    )
    fig = figures.rollout_errors({"m": curve}, {"m": "#000000"})
    pos, att = fig.data
    np.testing.assert_allclose(pos.y, curve.pos_err_m, rtol=1e-6)
    np.testing.assert_allclose(att.y, curve.att_err_rad, rtol=1e-6)
    scp = {"m": ScpSummary(pos_rmse_m=0.5, converged_frac=1.0), "n": ScpSummary(pos_rmse_m=0.25)}
    bars = figures.scp_summary(scp, {})
    assert list(bars.data[0].y) == [0.5, 0.25]
    assert np.isnan(bars.data[3].y[1])  # n has no converged fraction
