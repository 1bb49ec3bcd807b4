"""Typed results: JSON round trips, tolerance of older and batch files, the horizon lookup."""

from __future__ import annotations

import copy
import json

import pytest

from sysid.validate.results import (
    FORMAT_VERSION,
    Metrics,
    ModelScores,
    RolloutCurve,
    ScpSummary,
)

DT = 0.01


def rollout_json(n: int = 100, dt: float = DT) -> dict:
    steps = [round(dt * (k + 1), 9) for k in range(n)]
    return {
        "horizon_s": steps[-1],
        "steps": steps,
        "pos_err_m": [0.1 * s for s in steps],
        "vel_err_m_s": [0.2 * s for s in steps],
        "att_err_rad": [0.3 * s for s in steps],
        "rate_err_rad_s": [0.4 * s for s in steps],
        "alive": [40] * n,
        "diverged": 0,
        "starts": 40,
    }


def scp_json() -> dict:
    # The dict sysid.validate.scp.scp_across_log returns.
    return {
        "steps": 20,
        "every": 500,
        "windows": 4,
        "converged_frac": 1.0,
        "pos_rmse_m": 0.0065,
        "att_rmse_rad": 0.0069,
        "control_rmse": 0.134,
        "median_solve_s": 0.22,
        "p95_solve_s": 0.25,
        "median_iterations": 4.0,
    }


def metrics_json() -> dict:
    one = {"d_x": 0.1, "d_wz": 0.2, "accel": 0.3, "angular_accel": 0.4}
    return {
        "format_version": FORMAT_VERSION,
        "sysid_version": "0.1.0",
        "data": [
            {
                "flight": "sine_yz_px4",
                "segment": 0,
                "path": "val/part-0.parquet",
                "sha256": "ab" * 32,
                "hash_of": "source",
                "samples": 2400,
                "duration_s": 23.99,
            }
        ],
        "derivative_method": "rts",
        "horizon_s": 1.0,
        "integrator": "rk4",
        "dt_s": DT,
        "models": {
            "greybox": {
                "family": "greybox",
                "path": "models/greybox",
                "fit_time_s": 1.5,
                "one_step_rmse": one,
                "rollout": rollout_json(),
                "scp": scp_json(),
            },
            "naive-cv": {
                "family": "naive-cv",
                "path": None,
                "fit_time_s": None,
                "one_step_rmse": one,
                "rollout": rollout_json(),
                "scp": None,
            },
        },
    }


def test_metrics_round_trip_through_json_text():
    record = metrics_json()
    metrics = Metrics.from_json(record)
    assert isinstance(metrics.models["greybox"], ModelScores)
    assert isinstance(metrics.models["greybox"].rollout, RolloutCurve)
    assert isinstance(metrics.models["greybox"].scp, ScpSummary)
    assert metrics.models["naive-cv"].scp is None
    assert metrics.to_json() == record
    again = Metrics.from_json(json.loads(json.dumps(metrics.to_json())))
    assert again == metrics


@pytest.mark.parametrize(
    ("cls", "record"),
    [(RolloutCurve, rollout_json()), (ScpSummary, scp_json())],
)
def test_parts_round_trip(cls, record):
    assert cls.from_json(record).to_json() == record


def test_model_scores_round_trip():
    record = metrics_json()["models"]["greybox"]
    scores = ModelScores.from_json(record)
    assert scores.fit_time_s == 1.5 and scores.family == "greybox"
    assert scores.to_json() == record


def test_unknown_keys_are_kept_on_the_round_trip():
    record = metrics_json()
    record["horizon_shortened_from_s"] = 2.0  # what the batch pipeline adds
    record["models"]["greybox"]["note"] = "kept"
    record["models"]["greybox"]["rollout"]["per_flight"] = {"a": [1, 2]}
    record["models"]["greybox"]["scp"]["series"] = [{"u": [[0.5]], "u_logged": [[0.4]]}]
    record["models"]["greybox"]["scp"]["solver"] = "SLSQP"
    metrics = Metrics.from_json(record)
    assert metrics.extra == {"horizon_shortened_from_s": 2.0}
    assert metrics.models["greybox"].scp.series == [{"u": [[0.5]], "u_logged": [[0.4]]}]
    assert metrics.to_json() == record


def test_a_file_without_format_version_is_version_1_and_gains_the_key():
    record = metrics_json()
    del record["format_version"]
    metrics = Metrics.from_json(record)
    assert metrics.format_version == 1
    assert metrics.to_json() == {**record, "format_version": FORMAT_VERSION}


def test_partial_records_are_read_and_written_back_without_the_missing_keys():
    # An scp callable's own dict, a rollout without `alive` (as hand-made files have).
    scp = ScpSummary.from_json({"windows": 1, "family": "greybox"})
    assert scp.windows == 1 and scp.pos_rmse_m is None
    assert scp.to_json() == {"windows": 1, "family": "greybox"}
    roll = rollout_json()
    del roll["alive"]
    assert RolloutCurve.from_json(roll).to_json() == roll


def test_batch_comparison_layout_reads_per_group():
    comparison = metrics_json()
    batch = {
        "pipeline": "demo",
        "groups": {
            "generic_x": {"models_dir": "models/generic_x", "comparison": comparison},
            "crazyflie21": {"models_dir": "models/cf", "comparison": None},
        },
        "logs": {},
    }
    groups = Metrics.from_batch(copy.deepcopy(batch))
    assert list(groups) == ["generic_x"]
    assert groups["generic_x"].to_json() == comparison


def test_metrics_reads_like_the_plain_dict_it_replaces():
    record = metrics_json()
    metrics = Metrics.from_json(record)
    assert metrics == record
    assert set(metrics) == set(record)
    assert metrics["models"]["greybox"]["scp"]["windows"] == 4


# -- RolloutCurve.at: the one "error at horizon h" ------------------------------------------


def test_at_reads_the_exact_step_round_h_over_dt():
    curve = RolloutCurve.from_json(rollout_json(n=100, dt=0.01))
    assert curve.dt_s == 0.01
    assert curve.at(0.1) == pytest.approx(0.1 * 0.1)  # step 10, not a neighbour
    assert curve.at(0.5, "att_err_rad") == pytest.approx(0.3 * 0.5)
    assert curve.at(1.0, "rate_err_rad_s") == pytest.approx(0.4 * 1.0)  # the last step
    assert curve.at(0.1004) == curve.at(0.1)  # nearest step, within half a step
    assert curve.at(0.1051) == pytest.approx(0.1 * 0.11)
    assert curve.step_at(0.5) == pytest.approx(0.5)


def test_at_is_none_outside_the_curve():
    curve = RolloutCurve.from_json(rollout_json(n=50, dt=0.01))  # a 0.5 s horizon
    assert curve.at(0.5) == pytest.approx(0.05)
    assert curve.at(1.0) is None  # past the horizon: not the last value
    assert curve.at(0.504) == curve.at(0.5)  # rounds back on to the curve
    assert curve.at(0.004) is None  # less than half a step: no step 0
    assert curve.step_at(1.0) is None
    empty = RolloutCurve.from_json({"steps": [], "pos_err_m": []})
    assert empty.at(0.1) is None and empty.dt_s is None


def test_at_on_a_coarse_curve_and_an_unknown_group():
    curve = RolloutCurve.from_json(rollout_json(n=4, dt=0.25))
    assert curve.at(0.1) is None  # round(0.4) = 0
    assert curve.at(0.5) == pytest.approx(0.05)
    assert curve.at(0.6) == pytest.approx(0.05)  # round(2.4) = 2
    with pytest.raises(KeyError, match="unknown rollout group"):
        curve.at(0.5, "pos")


def test_a_file_with_one_online_force_length_gives_it_to_each_fitted_model():
    from sysid.validate.results import Metrics

    record = {
        "models": {"greybox": {"family": "greybox"}, "naive-cv": {"family": "naive-cv"}},
        "online_force_s": 0.1,  # as validate --online-force-s wrote it before the per-model key
    }
    metrics = Metrics.from_json(record)
    assert metrics.models["greybox"].online_force_s == 0.1
    assert metrics.models["naive-cv"].online_force_s is None
    assert metrics.online_force_s == 0.1
