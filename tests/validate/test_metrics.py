from __future__ import annotations

import json

import numpy as np
import pytest

from sysid.dataset import DERIVATIVE_COLUMNS, FlightDataset
from sysid.errors import SysidError
from sysid.models import GreyBox
from sysid.sim import NoiseConfig, simulate
from sysid.sim.truth import greybox_parameters
from sysid.validate import (
    FORMAT_VERSION,
    Metrics,
    ScpSummary,
    ValidationError,
    read_metrics,
    validate,
    validate_metrics,
    write_metrics,
)
from sysid.validate.metrics import DATA_KEYS, METRICS_KEYS, MODEL_KEYS, ROLLOUT_KEYS

HORIZON_S = 0.3


@pytest.fixture(scope="module")
def sim():
    return simulate(
        trajectory="circle", duration_s=5.0, noise=NoiseConfig.zero(), motor_lag=False, seed=2
    )


@pytest.fixture(scope="module")
def true_model(sim):
    return GreyBox.from_params(**greybox_parameters(sim.params))


@pytest.fixture(scope="module")
def metrics(sim, true_model):
    return validate(
        [true_model],
        [sim.truth],
        horizon_s=HORIZON_S,
        integrator="rk4",
        scp=lambda model, datasets: ScpSummary.from_json(
            {"windows": len(datasets), "family": model.name}
        ),
    )


def test_metrics_have_every_documented_key(metrics, sim):
    assert set(metrics) == set(METRICS_KEYS)
    assert metrics["derivative_method"] == "truth"
    assert metrics["integrator"] == "rk4"
    assert metrics["horizon_s"] == HORIZON_S
    assert metrics["dt_s"] == pytest.approx(0.01)
    (entry,) = metrics["data"]
    assert set(entry) == set(DATA_KEYS)
    assert entry["samples"] == sim.truth.n_samples
    assert entry["duration_s"] == pytest.approx(5.0)
    assert len(entry["sha256"]) == 64
    assert set(metrics["models"]) == {"greybox", "naive-cv", "naive-ca"}
    for name, model in metrics["models"].items():
        # a fitted model's entry says what online force it was scored with (none here)
        optional = {"online_force_s"} if name == "greybox" else set()
        assert set(model) == set(MODEL_KEYS) | optional, name
        assert model.get("online_force_s", 0.0) == 0.0
        assert set(model["one_step_rmse"]) == {*DERIVATIVE_COLUMNS, "accel", "angular_accel"}
        if name == "naive-ca":  # one-step only: it needs the targets' history
            assert model["rollout"] is None
            continue
        rollout = model["rollout"]
        assert set(rollout) == set(ROLLOUT_KEYS)
        n = round(HORIZON_S / metrics["dt_s"])
        for key in ("steps", "pos_err_m", "vel_err_m_s", "att_err_rad", "rate_err_rad_s"):
            assert len(rollout[key]) == n
        assert rollout["steps"][-1] == rollout["horizon_s"] == pytest.approx(HORIZON_S)
        assert rollout["diverged"] == 0 and rollout["starts"] > 100


def test_naive_cv_is_always_reported_without_fit_time_or_scp(metrics):
    cv, true = metrics["models"]["naive-cv"], metrics["models"]["greybox"]
    assert cv["family"] == "naive-cv"
    assert cv["fit_time_s"] is None and cv["scp"] is None
    assert true["scp"] == {"windows": 1, "family": "greybox"}
    assert cv["rollout"]["starts"] == true["rollout"]["starts"]
    assert cv["one_step_rmse"]["accel"] > 100 * true["one_step_rmse"]["accel"]
    assert cv["rollout"]["pos_err_m"][-1] > 10 * true["rollout"]["pos_err_m"][-1]


def test_metrics_round_trip_through_the_file(metrics, tmp_path):
    path = write_metrics(metrics, tmp_path / "out" / "metrics.json")
    assert read_metrics(path) == metrics
    assert not [p for p in path.parent.iterdir() if p.name != "metrics.json"]
    json.loads(path.read_text())  # strict JSON: no NaN or Infinity


def test_write_metrics_refuses_non_finite_values_and_keeps_the_old_file(metrics, tmp_path):
    path = write_metrics(metrics, tmp_path / "metrics.json")
    bad = {**metrics, "horizon_s": float("nan")}
    with pytest.raises(ValueError):
        write_metrics(bad, path)
    assert read_metrics(path) == metrics
    assert [p.name for p in tmp_path.iterdir()] == ["metrics.json"]


def test_read_metrics_names_the_file_when_it_is_not_a_metrics_file(tmp_path):
    with pytest.raises(ValidationError, match="no such metrics file"):
        read_metrics(tmp_path / "absent.json")
    other = tmp_path / "other.json"
    other.write_text('{"a": 1}')
    with pytest.raises(ValidationError, match="other.json: not a sysid metrics file"):
        read_metrics(other)


def test_model_folders_are_named_by_family_or_by_folder_when_shared(sim, true_model, tmp_path):
    true_model.save(tmp_path / "runs" / "greybox")
    true_model.save(tmp_path / "tuned")
    data = tmp_path / "held-out.parquet"
    sim.truth.write_parquet(data)
    one = validate(tmp_path / "runs", data, horizon_s=0.1)  # a folder of model folders
    assert set(one["models"]) == {"greybox", "naive-cv", "naive-ca"}
    assert one["models"]["greybox"]["path"] == str(tmp_path / "runs" / "greybox")
    assert one["data"][0]["path"] == str(data)
    two = validate([tmp_path / "runs" / "greybox", tmp_path / "tuned"], [data], horizon_s=0.1)
    assert set(two["models"]) == {"greybox", "tuned", "naive-cv", "naive-ca"}
    assert two["models"]["tuned"]["family"] == "greybox"
    assert two["models"]["tuned"]["rollout"] == two["models"]["greybox"]["rollout"]
    with pytest.raises(ValidationError, match="not a model folder"):
        validate(tmp_path / "nowhere", data, horizon_s=0.1)


def test_fit_time_comes_from_model_json(sim, true_model, tmp_path):
    true_model.fit_time_s_ = 1.25
    try:
        true_model.save(tmp_path / "gb")
    finally:
        del true_model.fit_time_s_
    out = validate(tmp_path / "gb", [sim.truth], horizon_s=0.1)
    assert out["models"]["greybox"]["fit_time_s"] == 1.25


def test_diverging_model_is_reported_with_finite_numbers(sim, tmp_path):
    class Unstable:
        name = "unstable"
        input_columns = ()

        def derivative(self, s, u):
            return 50.0 * np.asarray(s)

    out = validate([Unstable()], [sim.truth], horizon_s=0.5)
    rollout = out["models"]["unstable"]["rollout"]
    assert rollout["diverged"] == rollout["starts"]
    write_metrics(out, tmp_path / "m.json")  # allow_nan=False: raises on any NaN or inf


def _without_controls(ds: FlightDataset) -> FlightDataset:
    meta = ds.meta.replace(controls={"kind": "none", "columns": []})
    return FlightDataset(ds.frame.drop(columns=list(ds.control_columns)), meta)


def test_flights_without_controls_or_derivatives_are_refused(sim, true_model):
    with pytest.raises(SysidError, match="control kind 'none'.*--controls"):
        validate([true_model], [_without_controls(sim.truth)])
    with pytest.raises(SysidError, match="no derivative targets.*--deriv"):
        validate([true_model], [sim.dataset])


def test_model_of_another_control_kind_is_refused_naming_both(sim):
    class WrenchModel:
        name = "wrench-model"
        input_columns = ("u1", "u2", "u3", "u4")
        control_kind_ = "wrench_si"

        def derivative(self, s, u):
            return np.zeros_like(s)

    with pytest.raises(SysidError, match="control kind 'wrench_si'.*has 'motors'"):
        validate([WrenchModel()], [sim.truth])


def test_read_metrics_returns_the_typed_metrics_and_the_file_has_its_version(metrics, tmp_path):
    path = write_metrics(metrics, tmp_path / "metrics.json")
    typed = read_metrics(path)
    assert isinstance(typed, Metrics)
    assert json.loads(path.read_text())["format_version"] == FORMAT_VERSION
    assert (
        typed.models["greybox"].rollout.at(HORIZON_S)
        == metrics["models"]["greybox"]["rollout"]["pos_err_m"][-1]
    )
    assert read_metrics(write_metrics(typed, tmp_path / "again.json")) == typed


def test_a_metrics_file_from_before_format_version_still_reads(metrics, tmp_path):
    old = {k: v for k, v in metrics.items() if k != "format_version"}
    path = tmp_path / "old.json"
    path.write_text(json.dumps(old))
    typed = read_metrics(path)
    assert typed.format_version == 1
    assert typed.to_json() == {**old, "format_version": FORMAT_VERSION}


def test_validate_is_the_json_of_validate_metrics(sim, true_model, metrics):
    typed = validate_metrics(
        [true_model],
        [sim.truth],
        horizon_s=HORIZON_S,
        integrator="rk4",
        scp=lambda model, datasets: ScpSummary.from_json(
            {"windows": len(datasets), "family": model.name}
        ),
    )
    assert isinstance(typed, Metrics)
    assert typed.to_json() == metrics
