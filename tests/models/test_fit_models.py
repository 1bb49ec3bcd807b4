"""fit_models (what `sysid fit` calls), one-step RMSE and split files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sysid.dataset import DERIVATIVE_COLUMNS, FlightDataset
from sysid.errors import FitError, SysidError
from sysid.fit import SplitError, fit_models, read_split
from sysid.models import ALL_MODELS, GreyBox, load_model
from sysid.sim.synthetic import synthetic_flight
from sysid.sim.truth import greybox_parameters
from sysid.validate.scoring import one_step_rmse

FAST = {
    "nn-bansal": {"hidden": [8], "max_epochs": 3, "n_threads": 1},
    "nn-deep": {"hidden": [8, 8], "max_epochs": 3, "n_threads": 1},
    "hybrid": {"hidden": [8], "max_epochs": 3, "n_threads": 1},
    "nn-adaptive": {"hidden": [8], "n_basis": 4, "max_epochs": 3, "n_threads": 1},
}


@pytest.fixture(scope="module")
def flights() -> dict[str, list[FlightDataset]]:
    train = [synthetic_flight(n=500, seed=s, flight=f"hover-{s:02d}")[0] for s in (1, 2)]
    val = [synthetic_flight(n=400, seed=7, flight="hover-07")[0]]
    return {"train": train, "val": val}


def test_fit_all_saves_one_folder_per_family_and_scores_on_validation(
    flights: dict, tmp_path: Path
) -> None:
    report = fit_models(flights["train"], flights["val"], "all", tmp_path, params=FAST)
    assert list(report.models) == list(ALL_MODELS)
    assert report.skipped == {}
    assert report.evaluated_on == "val"
    assert report.val_flights == ["hover-07#0"]
    for name, summary in report.models.items():
        assert summary.path == tmp_path / name
        assert (tmp_path / name / "model.json").is_file()
        assert load_model(tmp_path / name).name == name
        assert set(summary.rmse) == {*DERIVATIVE_COLUMNS, "accel", "angular_accel"}
        assert summary.fit_time_s > 0
    json.dumps(report.to_dict())  # the CLI writes it as JSON
    # the physics families are near the noise floor: sqrt(3) * 0.2 m/s^2 and sqrt(3) rad/s^2
    assert report.models["greybox"].rmse["accel"] < 1.1 * np.sqrt(3) * 0.2
    assert report.models["greybox"].rmse["angular_accel"] < 1.1 * np.sqrt(3) * 1.0


def test_fit_one_family_saves_into_the_output_folder_itself(flights: dict, tmp_path: Path) -> None:
    report = fit_models(flights["train"], model="greybox", out_dir=tmp_path)
    assert list(report.models) == ["greybox"]
    assert report.evaluated_on == "train"
    assert (tmp_path / "model.json").is_file()
    assert load_model(tmp_path).name == "greybox"


def test_fit_chooses_the_online_force_length_on_flights_it_is_not_scored_on(
    flights: dict, tmp_path: Path
) -> None:
    from sysid.validate.rollout import (
        ONLINE_FORCE_CANDIDATES_S,
        choose_online_force_s,
        model_online_force_s,
    )

    for val, chosen_on in (([], "training"), (flights["val"], "validation")):
        report = fit_models(flights["train"], val, "greybox", tmp_path)
        record = json.loads((tmp_path / "model.json").read_text())["online_force"]
        assert record["chosen_on"] == f"{chosen_on} flights" and record["horizon_s"] == 0.5
        assert set(record["pos_err_m"]) == {f"{c:g}" for c in ONLINE_FORCE_CANDIDATES_S}
        # choose_online_force_s's choice on the validation flights, else the training ones
        model = load_model(tmp_path)
        on = val or flights["train"]
        chosen, errors = choose_online_force_s(model, on, horizon_s=0.5, integrator="rk4")
        assert record["length_s"] == chosen == model_online_force_s(model)
        assert record["pos_err_m"][f"{chosen:g}"] == pytest.approx(errors[chosen])
        assert any(f"on the {chosen_on} flights" in n for n in report.models["greybox"].notes)
    # a record that is not a length is refused, naming it
    model.online_force_ = {"length_s": float("nan")}
    with pytest.raises(SysidError, match="online_force.length_s"):
        model_online_force_s(model)
    # a model built from parameters has none
    truth = GreyBox.from_params(**greybox_parameters(synthetic_flight(n=10)[1]))
    assert model_online_force_s(truth) == 0.0


def test_fit_all_skips_families_that_cannot_take_the_control_kind(
    flights: dict, tmp_path: Path
) -> None:
    ds = flights["train"][0]
    frame = ds.frame.drop(columns=["m1", "m2", "m3", "m4"])
    frame["u1"] = 0.6
    frame["qsp_w"], frame["qsp_x"], frame["qsp_y"], frame["qsp_z"] = 1.0, 0.0, 0.0, 0.0
    controls = {"kind": "attitude_thrust", "columns": ["u1", "qsp_w", "qsp_x", "qsp_y", "qsp_z"]}
    attitude = FlightDataset(frame, ds.meta.replace(controls=controls))
    report = fit_models([attitude], model="all", out_dir=tmp_path, params=FAST)
    # linear and greybox model the closed attitude loop (issue 11, item 3); hybrid and
    # nn-adaptive with them
    models = ["linear", "greybox", "nn-bansal", "nn-deep", "hybrid", "nn-adaptive"]
    assert list(report.models) == models
    assert set(report.skipped) == {"greybox-wind"}
    assert "attitude_thrust" in report.skipped["greybox-wind"]


def test_fit_rejects_an_unknown_family_listing_the_known_ones(flights: dict) -> None:
    with pytest.raises(FitError, match="unknown model family gp; use one of linear, greybox"):
        fit_models(flights["train"], model="gp", out_dir="unused")
    with pytest.raises(FitError, match="no training flight"):
        fit_models([], model="all", out_dir="unused")


def test_one_step_rmse_aggregates_are_norms_of_the_vector_errors(flights: dict) -> None:
    truth = GreyBox.from_params(**greybox_parameters(synthetic_flight(n=10)[1]))
    rmse = one_step_rmse(truth, flights["val"])
    accel = np.sqrt(sum(rmse[c] ** 2 for c in ("d_vx", "d_vy", "d_vz")))
    angular = np.sqrt(sum(rmse[c] ** 2 for c in ("d_wx", "d_wy", "d_wz")))
    assert rmse["accel"] == pytest.approx(accel)
    assert rmse["angular_accel"] == pytest.approx(angular)
    assert rmse["accel"] == pytest.approx(np.sqrt(3) * 0.2, rel=0.1)  # the noise
    assert rmse["d_x"] == pytest.approx(0.0, abs=1e-12)


def test_one_step_rmse_is_zero_for_the_true_model_on_exact_targets() -> None:
    ds, params, _ = synthetic_flight(n=300, seed=4, noise_accel_m_s2=0.0, noise_angular_rad_s2=0.0)
    rmse = one_step_rmse(GreyBox.from_params(**greybox_parameters(params)), [ds])
    assert max(rmse.values()) < 1e-9


# -- split files --------------------------------------------------------------------------


def write_split(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_read_split_parses_the_three_groups(tmp_path: Path) -> None:
    split = read_split(
        write_split(
            tmp_path / "split.toml",
            """
[split]
train = ["hover-0[12]"]
val = ["hover-07"]
test = ["data/*.parquet"]
""",
        )
    )
    assert split.train == ("hover-0[12]",)
    assert split.val == ("hover-07",)
    assert split.test == ("data/*.parquet",)
    assert split.base_dir == tmp_path


def test_split_selects_flights_by_name_and_by_file_glob(flights: dict, tmp_path: Path) -> None:
    data = tmp_path / "data"
    test_ds = synthetic_flight(n=100, seed=9, flight="figure8-01")[0]
    test_path = test_ds.write_parquet(data / "figure8.parquet")
    split = read_split(
        write_split(
            tmp_path / "split.toml",
            """
[split]
train = ["hover-0[12]"]
val = ["hover-07#0"]
test = ["data/*.parquet", "never-*"]
""",
        )
    )
    everything = [*flights["train"], *flights["val"], test_ds]
    paths = [None, None, None, test_path]
    chosen = split.select(everything, paths)
    assert [ds.name for ds in chosen.train] == ["hover-01#0", "hover-02#0"]
    assert [ds.name for ds in chosen.val] == ["hover-07#0"]
    assert [ds.name for ds in chosen.test] == ["figure8-01#0"]
    assert chosen.unmatched == ["never-*"]
    assert split.files() == [test_path]


def test_split_rejects_a_flight_in_two_groups(flights: dict, tmp_path: Path) -> None:
    split = read_split(
        write_split(tmp_path / "s.toml", '[split]\ntrain = ["hover-*"]\nval = ["hover-07"]\n')
    )
    with pytest.raises(SplitError, match="hover-07#0 .* is in split groups train and val"):
        split.select([*flights["train"], *flights["val"]])


def test_split_needs_training_flights(flights: dict, tmp_path: Path) -> None:
    split = read_split(write_split(tmp_path / "s.toml", '[split]\ntrain = ["nothing-*"]\n'))
    with pytest.raises(SplitError, match="train patterns .* match none"):
        split.select(flights["train"])


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[other]\ntrain = ['a']\n", r"no \[split\] table"),
        ("[split]\ntrain = ['a']\nholdout = ['b']\n", "unknown split group"),
        ("[split]\ntrain = [1, 2]\n", "must be a list of names or globs"),
        ("[split]\nval = ['a']\n", "split.train is empty"),
        ("[split\ntrain = ['a']\n", "not valid TOML"),
    ],
)
def test_read_split_rejects_malformed_files(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(SplitError, match=message):
        read_split(write_split(tmp_path / "bad.toml", text))
    with pytest.raises(SplitError, match="does not exist"):
        read_split(tmp_path / "missing.toml")
