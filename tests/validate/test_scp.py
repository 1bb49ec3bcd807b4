"""Windows along a held-out flight (`sysid.validate.scp`) and their summary."""

from __future__ import annotations

import json

import pytest

from sysid.validate.results import SCP_KEYS, ScpSummary
from sysid.validate.scp import scp_across_log
from tests.trajopt.scp_fixtures import heavy_model_of, simulated_flight, true_model_of

STEPS = 50
WINDOWS = 3


@pytest.fixture(scope="module")
def flight():
    return simulated_flight()


@pytest.fixture(scope="module")
def true_model(flight):
    return true_model_of(flight)


@pytest.fixture(scope="module")
def heavy_model(flight):
    return heavy_model_of(flight)


@pytest.fixture(scope="module")
def summaries(flight, true_model, heavy_model):
    ds = flight[0]
    return {
        name: scp_across_log(model, [ds], steps=STEPS, max_windows=WINDOWS)
        for name, model in (("true", true_model), ("heavy", heavy_model))
    }


def test_scp_with_the_true_model_converges_and_recovers_the_simulator_controls(summaries):
    true = summaries["true"]
    assert true.windows == WINDOWS
    assert true.converged_frac == 1.0
    assert true.control_rmse < 0.05  # of the command range
    assert true.pos_rmse_m < 0.01
    assert true.att_rmse_rad < 0.01


def test_scp_with_a_20_percent_wrong_mass_misses_the_controls_by_3_times_more(summaries):
    true, heavy = summaries["true"], summaries["heavy"]
    assert heavy.converged_frac == 1.0
    assert heavy.control_rmse >= 3.0 * true.control_rmse


def test_scp_across_log_summary_is_json_with_the_documented_keys(summaries):
    summary = summaries["true"]
    assert isinstance(summary, ScpSummary)
    record = summary.to_json()
    assert set(record) == set(SCP_KEYS)
    assert 0 < summary.median_solve_s <= summary.p95_solve_s
    assert json.loads(json.dumps(record, allow_nan=False)) == record
    assert ScpSummary.from_json(record) == summary


def test_scp_across_log_without_a_window_reports_none(flight, true_model):
    summary = scp_across_log(true_model, [flight[0]], steps=flight[0].n_samples)
    assert summary.windows == 0
    assert summary.control_rmse is None
