"""The model contract, run over every family of ALL_MODELS."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sysid.dataset import FlightDataset
from sysid.errors import FitError
from sysid.models import (
    ALL_MODELS,
    DynamicsModel,
    ModelFileError,
    ModelInputError,
    NotFittedError,
    load_model,
    model_inputs,
)
from sysid.sim.synthetic import synthetic_flight

# Small nets and few epochs: the contract is about shapes, storage and errors, not accuracy.
# The networks keep a short multi-step stage (their default has one) so it is covered too.
ROLLOUT = {"rollout_steps": 4, "rollout_epochs": 2}
FAST = {
    "linear": {},
    "greybox": {},
    "nn-bansal": {"hidden": [16], "max_epochs": 5, "n_threads": 1, **ROLLOUT},
    "nn-deep": {"hidden": [16, 16], "max_epochs": 5, "n_threads": 1, **ROLLOUT},
    "hybrid": {"hidden": [8], "max_epochs": 5, "n_threads": 1, **ROLLOUT},
    "greybox-wind": {},
    "nn-adaptive": {"hidden": [8], "n_basis": 4, "max_epochs": 5, "n_threads": 1},
}
FAMILIES = list(ALL_MODELS)
NETWORKS = [name for name in FAMILIES if name.startswith("nn-") or name == "hybrid"]


def make(name: str, **overrides: object) -> DynamicsModel:
    return ALL_MODELS[name](**{**FAST[name], **overrides})


@pytest.fixture(scope="module")
def flights() -> list[FlightDataset]:
    return [synthetic_flight(n=600, seed=seed)[0] for seed in (1, 2)]


@pytest.fixture(scope="module")
def fitted(flights: list[FlightDataset]) -> dict[str, DynamicsModel]:
    return {name: make(name).fit(flights) for name in FAMILIES}


def with_frame(ds: FlightDataset, frame: pd.DataFrame, **meta: object) -> FlightDataset:
    return FlightDataset(frame, ds.meta.replace(**meta))


def test_every_family_is_registered_under_its_own_name() -> None:
    assert FAMILIES == [
        "linear", "greybox", "nn-bansal", "nn-deep", "hybrid", "greybox-wind", "nn-adaptive"
    ]  # fmt: skip
    for name, cls in ALL_MODELS.items():
        assert cls.name == name
        assert issubclass(cls, DynamicsModel)


@pytest.mark.parametrize("name", FAMILIES)
def test_constructor_stores_hyperparameters_as_given(name: str) -> None:
    model = make(name)
    params = model.get_params()
    for key, value in FAST[name].items():
        assert params[key] == value
    assert not model.is_fitted


@pytest.mark.parametrize("name", FAMILIES)
def test_fit_returns_the_model_with_inputs_in_control_order(
    name: str, fitted: dict[str, DynamicsModel], flights: list[FlightDataset]
) -> None:
    model = fitted[name]
    assert model.input_columns == ("m1", "m2", "m3", "m4")
    assert model.control_kind_ == "motors"
    assert len(model.training_data_) == 2
    assert all(len(entry["sha256"]) == 64 for entry in model.training_data_)
    fresh = make(name)
    assert fresh.fit(flights) is fresh


@pytest.mark.parametrize("name", FAMILIES)
def test_derivative_maps_n_states_and_inputs_to_n_by_12(
    name: str, fitted: dict[str, DynamicsModel], flights: list[FlightDataset]
) -> None:
    model, ds = fitted[name], flights[0]
    out = model.derivative(ds.states(), model_inputs(model, ds))
    assert out.shape == (ds.n_samples, 12)
    assert np.isfinite(out).all()
    # position rates are kinematics in every family
    np.testing.assert_allclose(out[:, 0:3], ds.states()[:, 3:6], atol=1e-9)


@pytest.mark.parametrize("name", FAMILIES)
def test_derivative_one_equals_a_row_of_derivative(
    name: str, fitted: dict[str, DynamicsModel], flights: list[FlightDataset]
) -> None:
    model, ds = fitted[name], flights[1]
    s, u = ds.states()[::101], model_inputs(model, ds)[::101]
    rows = np.array([model.derivative_one(si, ui) for si, ui in zip(s, u, strict=True)])
    np.testing.assert_allclose(rows, model.derivative(s, u), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", ["nn-bansal", "nn-deep", "hybrid"])
def test_a_network_steps_one_row_in_numpy_and_after_loading_too(
    name: str, fitted: dict[str, DynamicsModel], flights: list[FlightDataset], tmp_path: Path
) -> None:
    # the nets' one-row path skips torch's modules (`NetworkModel.derivative_one`): it must
    # be taken, on a loaded model too, and agree with the array path
    model, ds = fitted[name], flights[1]
    s, u = ds.states()[5], model_inputs(model, ds)[5]
    model.save(tmp_path / name)
    for m in (model, load_model(tmp_path / name)):
        m.net_.forward = None  # the torch forward may not run on this path
        try:
            one = m.derivative_one(s, u)
        finally:
            del m.net_.forward
        assert m._layers_np is not None
        np.testing.assert_allclose(one, m.derivative(s[None], u[None])[0], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", FAMILIES)
def test_jacobians_match_central_differences_of_derivative(
    name: str, fitted: dict[str, DynamicsModel], flights: list[FlightDataset]
) -> None:
    model, ds = fitted[name], flights[1]
    rows = np.arange(0, ds.n_samples, 97)[:6]
    s, u = ds.states()[rows], model_inputs(model, ds)[rows]
    a, b = model.jacobians(s, u)
    assert a.shape == (len(rows), 12, 12)
    assert b.shape == (len(rows), 12, 4)
    for x, jac, other, first in ((s, a, u, True), (u, b, s, False)):
        h = 1e-6 * np.maximum(np.abs(x).max(axis=0), 1.0)
        fd = np.zeros_like(jac)
        for k in range(x.shape[1]):
            step = np.zeros(x.shape[1])
            step[k] = h[k]
            args_p = (x + step, other) if first else (other, x + step)
            args_m = (x - step, other) if first else (other, x - step)
            fd[:, :, k] = (model.derivative(*args_p) - model.derivative(*args_m)) / (2 * h[k])
        scale = np.abs(fd).max() + 1.0
        np.testing.assert_allclose(jac, fd, rtol=1e-5, atol=1e-6 * scale)


@pytest.mark.parametrize("name", FAMILIES)
def test_save_then_load_gives_identical_outputs(
    name: str, fitted: dict[str, DynamicsModel], flights: list[FlightDataset], tmp_path: Path
) -> None:
    model, ds = fitted[name], flights[0]
    model.save(tmp_path / name)
    loaded = load_model(tmp_path / name)
    assert type(loaded) is type(model)
    assert loaded.input_columns == model.input_columns
    s, u = ds.states(), model_inputs(model, ds)
    np.testing.assert_array_equal(loaded.derivative(s, u), model.derivative(s, u))
    np.testing.assert_array_equal(model_inputs(loaded, ds), u)
    for got, want in zip(
        loaded.jacobians(s[:3], u[:3]), model.jacobians(s[:3], u[:3]), strict=True
    ):
        np.testing.assert_array_equal(got, want)
    assert type(model).load(tmp_path / name).get_params() == loaded.get_params()


@pytest.mark.parametrize("name", FAMILIES)
def test_model_json_records_the_documented_fields(
    name: str, fitted: dict[str, DynamicsModel], tmp_path: Path
) -> None:
    fitted[name].save(tmp_path)
    record = json.loads((tmp_path / "model.json").read_text())
    for key in (
        "family",
        "hyperparameters",
        "input_columns",
        "coefficients",
        "normalisation",
        "training_curve",
        "fit_time_s",
        "training_data",
        "weights",
        "stderr_method",
    ):
        assert key in record
    assert record["family"] == name
    assert record["fit_time_s"] > 0
    if name in NETWORKS:
        assert record["weights"]["file"] == "weights.safetensors"
        assert len(record["weights"]["sha256"]) == 64
        assert record["training_curve"]["val_loss"]
        assert set(record["normalisation"]) >= {"feature_mean", "target_std"}
        assert not list(tmp_path.glob("*.pt")) and not list(tmp_path.glob("*.pkl"))
    else:
        assert record["weights"] is None
    if name in ("greybox", "hybrid", "linear"):
        for entry in record["coefficients"].values():
            assert {"value", "stderr", "unit"} <= set(entry)
        assert "effective sample size" in record["stderr_method"]


@pytest.mark.parametrize("name", FAMILIES)
def test_unfitted_model_raises_a_clear_error(name: str) -> None:
    model = make(name)
    with pytest.raises(NotFittedError, match="not fitted yet; call fit"):
        model.derivative(np.zeros((1, 12)), np.zeros((1, 4)))
    with pytest.raises(NotFittedError, match="not fitted"):
        model.jacobians(np.zeros((1, 12)), np.zeros((1, 4)))
    with pytest.raises(NotFittedError, match="not fitted"):
        model.save(Path("never-written"))


@pytest.mark.parametrize("name", FAMILIES)
def test_wrong_array_shapes_are_rejected(name: str, fitted: dict[str, DynamicsModel]) -> None:
    model = fitted[name]
    with pytest.raises(ModelInputError, match=r"inputs must be \(n, 4\)"):
        model.derivative(np.zeros((3, 12)), np.zeros((3, 5)))
    with pytest.raises(ModelInputError, match=r"states must be \(n, 12\)"):
        model.derivative(np.zeros((3, 9)), np.zeros((3, 4)))


@pytest.mark.parametrize("name", FAMILIES)
def test_fit_rejects_flights_without_controls(name: str, flights: list[FlightDataset]) -> None:
    ds = flights[0]
    frame = ds.frame.drop(columns=["m1", "m2", "m3", "m4"])
    none = with_frame(ds, frame, controls={"kind": "none", "columns": []})
    with pytest.raises(FitError, match="control kind 'none'"):
        make(name).fit([none])


@pytest.mark.parametrize("name", FAMILIES)
def test_fit_rejects_too_few_samples(name: str, flights: list[FlightDataset]) -> None:
    short = with_frame(flights[0], flights[0].frame.iloc[:12].reset_index(drop=True))
    with pytest.raises(FitError, match="too few samples: 1?[0-9] usable row"):
        make(name).fit([short])


@pytest.mark.parametrize("name", FAMILIES)
def test_fit_rejects_non_finite_values(name: str, flights: list[FlightDataset]) -> None:
    ds = flights[0]
    broken = FlightDataset(ds.frame.copy(), ds.meta)
    broken.frame.loc[40, "d_vz"] = np.nan  # after validation, as a later edit would
    with pytest.raises(FitError, match="non-finite target in column 'd_vz' at row 40"):
        make(name).fit([broken])


@pytest.mark.parametrize("name", FAMILIES)
def test_fit_rejects_flights_whose_control_kinds_differ(
    name: str, flights: list[FlightDataset]
) -> None:
    wrench = synthetic_flight(n=200, seed=5, kind="wrench_si")[0]
    with pytest.raises(FitError, match="different control kinds"):
        make(name).fit([flights[0], wrench])


@pytest.mark.parametrize("name", NETWORKS)
def test_load_rejects_tampered_weights(
    name: str, fitted: dict[str, DynamicsModel], tmp_path: Path
) -> None:
    fitted[name].save(tmp_path)
    weights = tmp_path / "weights.safetensors"
    data = bytearray(weights.read_bytes())
    data[-1] ^= 0xFF
    weights.write_bytes(bytes(data))
    with pytest.raises(ModelFileError, match=r"weights\.safetensors: SHA-256 .* does not match"):
        load_model(tmp_path)


def test_load_rejects_an_unknown_family_listing_the_known_ones(
    fitted: dict[str, DynamicsModel], tmp_path: Path
) -> None:
    fitted["greybox"].save(tmp_path)
    record = json.loads((tmp_path / "model.json").read_text())
    record["family"] = "gaussian-process"
    (tmp_path / "model.json").write_text(json.dumps(record))
    with pytest.raises(ModelFileError, match="unknown model family 'gaussian-process'.*greybox"):
        load_model(tmp_path)


def test_load_rejects_a_folder_without_model_json(tmp_path: Path) -> None:
    with pytest.raises(ModelFileError, match="model.json does not exist"):
        load_model(tmp_path)


def test_family_load_rejects_another_familys_folder(
    fitted: dict[str, DynamicsModel], tmp_path: Path
) -> None:
    fitted["linear"].save(tmp_path)
    with pytest.raises(ModelFileError, match="family is 'linear', not 'greybox'"):
        ALL_MODELS["greybox"].load(tmp_path)


@pytest.mark.parametrize("name", NETWORKS)
def test_network_training_is_reproducible_for_a_seed(
    name: str, fitted: dict[str, DynamicsModel], flights: list[FlightDataset]
) -> None:
    again = make(name).fit(flights)
    ds = flights[0]
    s, u = ds.states(), model_inputs(again, ds)
    np.testing.assert_array_equal(again.derivative(s, u), fitted[name].derivative(s, u))
    other = make(name, seed=1).fit(flights)
    assert not np.array_equal(other.derivative(s, u), again.derivative(s, u))


@pytest.mark.parametrize("name", NETWORKS)
def test_network_training_curve_is_recorded(name: str, fitted: dict[str, DynamicsModel]) -> None:
    curve = fitted[name].training_curve_
    assert curve["epoch"] == list(range(1, len(curve["epoch"]) + 1))
    assert len(curve["train_loss"]) == len(curve["val_loss"]) == len(curve["epoch"])
    assert all(math.isfinite(v) for v in curve["val_loss"])
    assert 1 <= curve["best_epoch"] <= len(curve["epoch"])


@pytest.mark.parametrize("name", NETWORKS)
def test_smoothed_jacobians_smooth_the_network_and_tend_to_the_exact_ones(
    name: str, fitted: dict[str, DynamicsModel], flights: list[FlightDataset]
) -> None:
    # SCP linearises every ReLU family smoothed; a family whose forward ignores the sharpness
    # would hand it the exact slopes (and "converged" windows that stall at creases).
    model, ds = fitted[name], flights[1]
    s, u = ds.states()[:40], model_inputs(model, ds)[:40]
    a, b = model.jacobians(s, u)
    gaps = []  # median over rows: a row within 1 / sharpness of a kink keeps a gap
    for sharpness in (3.0, 1e6):
        a_s, b_s = model.smoothed_jacobians(s, u, sharpness)
        per_row = np.maximum(np.abs(a_s - a).max(axis=(1, 2)), np.abs(b_s - b).max(axis=(1, 2)))
        gaps.append(float(np.median(per_row)))
    assert gaps[0] > 1e-6 * (np.abs(a).max() + np.abs(b).max())
    assert gaps[1] < 1e-2 * gaps[0]
