"""`sysid.models.greybox`: what the data identify (issue 11, item 2).

The thrust map, the per-axis moment gains, the mixer signs and the motor order come from the
data; the vehicle file is a starting value. Wrong motor orders and flipped spins are detected
and reported, coefficients on a bound are reported, unexcited quantities are named, and a
flight without any vehicle file still fits.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import FIXTURES
from sim_flights import simulated_flights, unknown_vehicle

from sysid.dataset import FlightDataset
from sysid.ingest import IngestOptions, ingest_log
from sysid.models import GreyBox, load_model, model_inputs
from sysid.prep.derivatives import with_derivative_targets
from sysid.sim.synthetic import synthetic_flight
from sysid.sim.truth import greybox_parameters
from sysid.validate.scoring import one_step_rmse
from sysid.vehicles import VEHICLE_DIR

GENERIC_X = (VEHICLE_DIR / "generic_x.toml").read_text()
NOISE = {"noise_accel_m_s2": 0.3, "noise_angular_rad_s2": 1.0}


def _vehicle_file(folder: Path, *, order=(0, 1, 2, 3), flip=()) -> Path:
    """generic_x with its [[motors]] tables reordered and the given spins flipped."""
    head, *motors = GENERIC_X.split("[[motors]]")
    tail = motors[-1].split("[thrust_map]")
    motors[-1] = tail[0]
    blocks = [motors[j].strip() for j in order]
    for i in flip:
        spin = "cw" if '"ccw"' in blocks[i] else "ccw"
        blocks[i] = (
            blocks[i].replace('"ccw"', '"x"').replace('"cw"', '"x"').replace('"x"', f'"{spin}"')
        )
    text = head + "".join(f"[[motors]]\n{b}\n" for b in blocks) + "[thrust_map]" + tail[1]
    path = folder / "approximate.toml"
    path.write_text(text.replace('name = "generic_x"', 'name = "approximate"'))
    return path


@pytest.fixture(scope="module")
def figure8(tmp_path_factory) -> list[FlightDataset]:
    return simulated_flights(tmp_path_factory.mktemp("ident"), ("csv",))["csv"]


def test_a_wrong_motor_order_in_the_vehicle_file_is_detected_and_corrected(
    figure8, tmp_path
) -> None:
    right = GreyBox().fit(figure8)
    wrong = GreyBox(vehicle=str(_vehicle_file(tmp_path, order=(2, 3, 0, 1)))).fit(figure8)
    geometry = wrong.identification_["geometry"]
    assert geometry["order"] == [2, 3, 0, 1]
    assert any("motor order" in f for f in wrong.identification_["findings"])
    assert right.identification_["geometry"]["order"] == [0, 1, 2, 3]
    assert not right.identification_["findings"] or "yaw" in right.identification_["findings"][0]
    ratio = (
        one_step_rmse(wrong, figure8)["angular_accel"]
        / one_step_rmse(right, figure8)["angular_accel"]
    )
    assert ratio < 1.05


def test_a_flipped_spin_in_the_vehicle_file_is_detected_where_yaw_is_excited(tmp_path) -> None:
    flights = [synthetic_flight(n=6000, seed=s, **NOISE)[0] for s in (11, 12)]
    model = GreyBox(vehicle=str(_vehicle_file(tmp_path, flip=(0, 1)))).fit(flights)
    assert model.identification_["geometry"]["spin_flipped"] == [0, 1]
    assert any("mixer sign" in f for f in model.identification_["findings"])


def test_a_constant_yaw_flight_names_the_yaw_gain_as_not_identified(figure8, tmp_path) -> None:
    model = GreyBox().fit(figure8)
    (note,) = model.identification_["not_identified"]
    assert note.startswith("moment_gain[2] (yaw): not identified")
    assert any("do not excite the yaw" in f for f in model.identification_["findings"])
    model.save(tmp_path / "gb")
    record = json.loads((tmp_path / "gb" / "model.json").read_text())
    assert record["identification"]["not_identified"] == [note]
    assert load_model(tmp_path / "gb").identification_["not_identified"] == [note]


def test_a_coefficient_on_its_bound_is_reported(figure8) -> None:
    # the simulator has no quadratic drag: it ends on its lower bound of 0
    model = GreyBox(drag="quadratic").fit(figure8)
    assert any(b.startswith("drag_quadratic") for b in model.identification_["at_bound"])


def test_without_a_vehicle_file_the_greybox_fits_and_says_so(figure8) -> None:
    flights = [unknown_vehicle(ds) for ds in figure8]
    model = GreyBox().fit(flights)
    assert model.identification_["vehicle"] == "unknown"
    assert "mass-normalised" in model.identification_["findings"][0]
    known = GreyBox().fit(figure8)
    ratio = one_step_rmse(model, flights)["accel"] / one_step_rmse(known, figure8)["accel"]
    assert ratio < 1.1


def test_the_demo_flights_fit_without_a_vehicle_file() -> None:
    train = []
    for name in ("circle.csv", "figure8.ulg", "sine_xy_mavros.bag"):
        train += [
            unknown_vehicle(ds)
            for ds in ingest_log(FIXTURES / name, IngestOptions(rate_hz=100.0)).datasets
        ]
    model = GreyBox().fit(train)
    assert model.identification_["geometry"]["source"].startswith("from the data")
    held = [
        unknown_vehicle(ds)
        for ds in ingest_log(FIXTURES / "sine_yz_px4.db3", IngestOptions(rate_hz=100.0)).datasets
    ]
    assert one_step_rmse(model, held)["angular_accel"] < 1.0


def _band_error(model: GreyBox, flights: list[FlightDataset], truth: dict) -> np.ndarray:
    """Relative error of the thrust map over the flown band (5th, 50th, 95th percentile)."""
    u = np.concatenate([model_inputs(model, ds)[:, :4] for ds in flights])
    c = np.percentile(u, [5, 50, 95])
    fitted = np.polynomial.polynomial.polyval(c, model.thrust_coef_)
    vbat_scale = (model.vbat_ref_v_ / truth["vbat_ref_v"]) ** 2 if truth["vbat_ref_v"] else 1.0
    true = np.polynomial.polynomial.polyval(c, truth["thrust_coef_m_s2"]) * vbat_scale
    return np.abs(fitted / true - 1.0)


LOG_FORMATS = ["bag", "db3", "csv", "ulog", "mcap", "dataflash"]


@pytest.fixture(scope="module", params=LOG_FORMATS)
def fitted_format(request, tmp_path_factory) -> tuple[GreyBox, list[FlightDataset], dict]:
    fmt = request.param
    flights = simulated_flights(tmp_path_factory.mktemp(fmt), (fmt,), duration_s=30.0)[fmt]
    sidecar = json.loads(Path(flights[0].meta.source.path + ".sim.json").read_text())
    return GreyBox().fit(flights), flights, greybox_parameters(sidecar)


def test_greybox_recovers_the_simulators_thrust_map_on_every_log_format(fitted_format) -> None:
    model, flights, truth = fitted_format
    assert np.all(_band_error(model, flights, truth) < 0.03)


def test_a_figure_eight_names_the_yaw_gain_as_not_identified_on_every_format(
    fitted_format,
) -> None:
    model, _, _ = fitted_format
    assert any("yaw" in n for n in model.identification_["not_identified"])


def test_greybox_recovers_the_simulators_roll_and_pitch_gains_on_every_log_format(
    fitted_format,
) -> None:
    """The default fit compares its angular accelerations with the dataset's smoothed
    targets as the smoother sees them (unmatched, the gains came out 1-16 % low), issue 11,
    item 2. PWM logs hold what the motors flew (the simulator's `command_step`)."""
    model, _, truth = fitted_format
    gain_err = np.abs(model.moment_gain_ / np.asarray(truth["moment_gain"]) - 1.0)
    assert np.all(gain_err[:2] < 0.03), gain_err
    assert not any("roll" in n or "pitch" in n for n in model.identification_["not_identified"])


def test_the_battery_term_is_fitted_where_the_flights_identify_it(fitted_format) -> None:
    """30 s of a pack draining under load: the thrust per volt is identified (issue 22; the
    18 s flights of tests/models/test_esc_thrust.py are not, and hold the prior)."""
    model, _, _ = fitted_format
    record = model.identification_["vbat"]
    assert record["identified"] and record["relative_stderr"] <= 0.5, record
    assert model.vbat_mode_ == "offset"


def test_the_rates_targets_recover_the_roll_and_pitch_gains_too(fitted_format) -> None:
    """`angular_targets="rates"`: the central differences of the logged rates, unbiased."""
    _, flights, truth = fitted_format
    model = GreyBox(angular_targets="rates").fit(flights)
    gain_err = np.abs(model.moment_gain_ / np.asarray(truth["moment_gain"]) - 1.0)
    assert np.all(gain_err[:2] < 0.03), gain_err


def test_flights_shorter_than_their_smoothing_leave_the_moment_gains_undetermined() -> None:
    """No angular row is far enough from the ends for the differentiator's response: the
    gains are named, not reported with a standard error of 0."""
    (ds,) = [with_derivative_targets(synthetic_flight(n=120, seed=1)[0], "savgol", window_s=1.19)]
    model = GreyBox().fit([ds])
    assert np.all(np.isinf(model.stderr_["moment_gain"]))
    notes = model.identification_["not_identified"]
    assert len(notes) == 3 and all("not determined" in n for n in notes)
