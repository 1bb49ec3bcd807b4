"""`sysid.models.controlspace`: one control space across stacks (issue 11, item 1).

The same simulated flight written as a mavros bag (PWM commands), a PX4 ROS 2 db3 (normalised
commands), a CSV and a ULog must give interchangeable models: each model sees its commands
normalised by each dataset's declared range, records that rule, and applies each dataset's own
range at predict time.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from sim_flights import simulated_flights

from sysid.dataset import FlightDataset
from sysid.dataset_meta import DatasetMeta
from sysid.errors import FitError
from sysid.models import GreyBox, Linear, load_model, model_inputs
from sysid.models.controlspace import command_scaling, normalised_columns
from sysid.validate.scoring import one_step_rmse

FOUR = ("bag", "db3", "csv", "ulog")


@pytest.fixture(scope="module")
def four_formats(tmp_path_factory) -> dict[str, list[FlightDataset]]:
    return simulated_flights(tmp_path_factory.mktemp("controlspace"), FOUR)


@pytest.fixture(scope="module")
def greyboxes(four_formats) -> dict[str, GreyBox]:
    return {fmt: GreyBox().fit(data) for fmt, data in four_formats.items()}


def test_model_inputs_normalise_pwm_and_normalised_motor_commands_alike(four_formats) -> None:
    bag, db3 = four_formats["bag"][0], four_formats["db3"][0]
    assert bag.meta.controls.range[0] == [1000.0, 2000.0]  # the raw range stays in the metadata
    assert bag.columns(["m1"]).max() > 1000.0
    columns = ("m1", "m2", "m3", "m4")
    u_bag, u_db3 = normalised_columns(bag, columns), normalised_columns(db3, columns)
    assert 0.0 <= u_bag.min() and u_bag.max() <= 1.0
    n = min(len(u_bag), len(u_db3))
    assert np.median(np.abs(u_bag[:n] - u_db3[:n])) < 0.02  # the same flight, one space


def test_greybox_fitted_on_any_format_scores_within_1_3x_on_every_other(
    four_formats, greyboxes
) -> None:
    own = {f: one_step_rmse(greyboxes[f], four_formats[f]) for f in FOUR}
    for fitted in FOUR:
        for scored in FOUR:
            got = one_step_rmse(greyboxes[fitted], four_formats[scored])
            for key in ("accel", "angular_accel"):
                ratio = got[key] / own[scored][key]
                assert ratio <= 1.3, (fitted, scored, key, ratio)


def test_bag_and_db3_pooled_score_within_1_1x_of_the_single_format_fits(
    four_formats, greyboxes
) -> None:
    pooled = GreyBox().fit(four_formats["bag"] + four_formats["db3"])
    for fmt in ("bag", "db3"):
        own = one_step_rmse(greyboxes[fmt], four_formats[fmt])
        got = one_step_rmse(pooled, four_formats[fmt])
        for key in ("accel", "angular_accel"):
            assert got[key] / own[key] <= 1.1, (fmt, key, got[key] / own[key])


def test_model_json_records_the_normalisation_it_was_trained_with(four_formats, tmp_path) -> None:
    model = Linear().fit(four_formats["bag"] + four_formats["db3"])
    model.save(tmp_path / "linear")
    record = json.loads((tmp_path / "linear" / "model.json").read_text())["control_normalisation"]
    assert record["rule"] == "declared range"
    assert record["normalised_columns"] == ["m1", "m2", "m3", "m4"]
    ranges = sorted(r["range"][0][1] for r in record["ranges"])
    assert ranges == [1.0, 2000.0]
    # the hover input is a normalised command, not thousands of PWM units
    assert np.all((model.input_hover_[:4] > 0.3) & (model.input_hover_[:4] < 0.9))


def test_a_model_applies_each_datasets_own_range_at_predict_time(four_formats, greyboxes) -> None:
    model = greyboxes["db3"]
    bag, db3 = four_formats["bag"][0], four_formats["db3"][0]
    u_bag, u_db3 = model_inputs(model, bag), model_inputs(model, db3)
    assert u_bag[:, :4].max() <= 1.0 and abs(np.median(u_bag[:, 0]) - np.median(u_db3[:, 0])) < 0.02


def test_wrench_commands_stay_as_logged_and_collective_thrust_is_normalised(
    four_formats,
) -> None:
    ds = four_formats["db3"][0]
    meta = ds.meta.replace(
        controls={"kind": "wrench_si", "columns": ["u1", "u2", "u3", "u4"], "range": None}
    )
    columns = ("u1", "u2", "u3", "u4", "vbat")
    offset, scale = command_scaling(_with_meta(ds, meta), columns)
    assert offset.tolist() == [0.0] * 5 and scale.tolist() == [1.0] * 5
    meta = ds.meta.replace(
        controls={
            "kind": "attitude_thrust",
            "columns": ["u1", "qsp_w", "qsp_x", "qsp_y", "qsp_z"],
            "range": [[0.2, 0.8], [-1, 1], [-1, 1], [-1, 1], [-1, 1]],
        }
    )
    offset, scale = command_scaling(_with_meta(ds, meta), ("u1", "qsp_w", "qsp_x", "vbat"))
    assert offset.tolist() == [0.2, 0.0, 0.0, 0.0]
    assert np.allclose(scale, [0.6, 1.0, 1.0, 1.0])


def test_mixing_control_kinds_in_one_fit_is_an_error_naming_flights_and_kinds(
    four_formats,
) -> None:
    ds = four_formats["db3"][0]
    meta = ds.meta.replace(
        flight="wrenchy",
        controls={"kind": "wrench_si", "columns": ["u1", "u2", "u3", "u4"], "range": None},
    )
    other = _with_meta(ds, meta)
    with pytest.raises(FitError, match=r"motors: .*figure8_db3.*wrench_si: wrenchy"):
        GreyBox().fit([ds, other])


def test_a_model_folder_without_the_record_loads_as_raw_commands_with_a_warning(
    four_formats, greyboxes, tmp_path
) -> None:
    model = greyboxes["db3"]
    model.save(tmp_path / "gb")
    file = tmp_path / "gb" / "model.json"
    record = json.loads(file.read_text())
    del record["control_normalisation"]
    file.write_text(json.dumps(record))
    with pytest.warns(UserWarning, match="no control_normalisation record.*refit"):
        legacy = load_model(tmp_path / "gb")
    bag = four_formats["bag"][0]
    assert model_inputs(legacy, bag).max() > 1000.0  # raw, as it was trained
    db3 = four_formats["db3"][0]  # its range is the vehicle's [0, 1]: the same predictions
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        want = model.derivative(db3.states(), model_inputs(model, db3))
    got = legacy.derivative(db3.states(), model_inputs(legacy, db3))
    assert np.allclose(got, want)


def _with_meta(ds: FlightDataset, meta: DatasetMeta) -> FlightDataset:
    frame = ds.frame.copy()
    for i, name in enumerate(meta.controls.columns):
        frame[name] = frame[f"m{i % 4 + 1}"]
    return FlightDataset(frame, meta)
