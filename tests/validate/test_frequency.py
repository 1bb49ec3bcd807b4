"""Frequency responses (sysid/validate/frequency/, sysid frequency) on simulated chirps."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from sysid.cli import main
from sysid.dataset import read_datasets
from sysid.errors import SysidError
from sysid.models import GreyBox
from sysid.sim import SimConfig, simulate
from sysid.sim.chirp import Chirp
from sysid.sim.truth import greybox_parameters
from sysid.validate.frequency import (
    FrequencyResult,
    frequency_responses,
    read_frequency,
    write_frequency,
)


@pytest.fixture(scope="module")
def roll_flight(tmp_path_factory):
    """A 60 s roll chirp written as DataFlash, ingested and through `sysid frequency`, with
    the simulator's own grey-box (its sidecar's physics) as the model."""
    root = tmp_path_factory.mktemp("roll")
    log = root / "roll.bin"
    simulate_args = ["--trajectory", "chirp", "--axis", "roll", "--chirp-band", "0.5,20"]
    simulate_args += ["--duration", "60", "--format", "dataflash", "-o", str(log)]
    assert main(["simulate", *simulate_args]) == 0
    assert main(["ingest", str(log), "-o", str(root / "data"), "--quiet"]) == 0
    sidecar = json.loads((root / "roll.bin.sim.json").read_text())
    truth_model = GreyBox.from_params(**greybox_parameters(sidecar))
    truth_model.save(root / "truth")
    frf = root / "frf.json"
    assert main(["frequency", str(root / "data"), "-o", str(frf), "--model",
                 str(root / "truth"), "--quiet"]) == 0  # fmt: skip
    datasets = read_datasets(root / "data")
    assert len(datasets) == 1
    return datasets[0], sidecar, read_frequency(frf), json.loads(frf.read_text())


def test_roll_chirp_is_coherent_and_fits_the_motor_time_constant(roll_flight) -> None:
    _, sidecar, result, stored = roll_flight
    roll = result.axes["roll"]
    assert roll.estimator == "reference"
    band = (roll.freq_hz >= 1.0) & (roll.freq_hz <= 10.0)
    assert np.median(roll.coherence[band]) >= 0.6  # measured: 1.00
    tau_s = sidecar["motor_time_constant_s"]
    assert roll.fit is not None
    assert abs(roll.fit.time_constant_s - tau_s) <= 0.2 * tau_s  # measured: 29.6 ms for 30
    assert roll.fit.time_constant_stderr_s < 0.1 * tau_s
    # the file states the estimator's settings, the command and the schema's keys
    assert stored["settings"]["segment_s"] == 5.0 and stored["settings"]["overlap"] == 0.5
    assert stored["command_source"] == "vehicle file"
    fit = stored["axes"]["roll"]["fit"]
    assert set(fit) >= {"gain", "time_constant_s", "delay_s", "gain_stderr",
                        "time_constant_stderr_s", "delay_stderr_s"}  # fmt: skip
    # the other axes had no chirp: H1, with a note
    assert result.axes["pitch"].estimator == "h1"
    assert any("H1" in note for note in result.axes["pitch"].notes)


def _true_roll_plant(ds, sidecar, freq_hz: np.ndarray) -> np.ndarray:
    """The simulator's roll plant linearised where it flew: K exp(-s h/2) / (s (tau s + 1)),
    K the moment per unit of the mixer's command over the inertia at the flown mean command
    and battery voltage, h/2 the controller's hold."""
    rows = ds.frame["sid_input"].to_numpy() != 0
    lo, hi = np.asarray(ds.meta.controls.range, float).T
    commands = (ds.columns(["m1", "m2", "m3", "m4"])[rows] - lo) / (hi - lo)
    slope_n = np.polynomial.polynomial.polyval(
        commands.mean(), np.polynomial.polynomial.polyder(sidecar["thrust_map"]["coefficients"])
    )
    voltage_gain = (
        ds.frame["vbat"].to_numpy()[rows].mean() / sidecar["battery"]["v_nominal_v"]
    ) ** 2
    gain = voltage_gain * slope_n / sidecar["inertia_kg_m2"][0]
    s = 2j * math.pi * freq_hz
    hold_s = 0.5 / sidecar["controller"]["rate_hz"]
    tau_s = sidecar["motor_time_constant_s"]
    return gain * np.exp(-s * hold_s) / (s * (tau_s * s + 1.0))


def test_roll_response_matches_the_true_linearised_plant(roll_flight) -> None:
    ds, sidecar, result, _ = roll_flight
    roll = result.axes["roll"]
    judged = roll.coherence >= 0.9
    assert judged.sum() >= 40  # most of the 0.5-20 Hz band
    plant = _true_roll_plant(ds, sidecar, roll.freq_hz)
    mag_err_db = roll.mag_db - 20 * np.log10(np.abs(plant))
    phase_err_deg = (roll.phase_deg - np.rad2deg(np.angle(plant)) + 180.0) % 360.0 - 180.0
    assert np.max(np.abs(mag_err_db[judged])) <= 2.0
    assert np.max(np.abs(phase_err_deg[judged])) <= 10.0
    assert result.settings.segment_s == 5.0  # the segment length is stated


def test_a_model_answers_the_same_input(roll_flight) -> None:
    _, _, result, _ = roll_flight
    roll, truth = result.axes["roll"], result.models["truth"]["roll"]
    judged = roll.coherence >= 0.9
    assert np.max(np.abs(truth.mag_db - roll.mag_db)[judged]) <= 2.0
    phase = (truth.phase_deg - roll.phase_deg + 180.0) % 360.0 - 180.0
    # The model holds each logged command for a log step (4 ms) where the controller changed
    # it every 2 ms: 1 ms more lag, 5 degrees at 15 Hz.
    assert np.max(np.abs(phase[judged & (roll.freq_hz <= 10.0)])) <= 10.0  # measured: 5.1
    assert np.max(np.abs(phase[judged])) <= 20.0
    assert any("one-step" in note for note in result.notes)
    assert truth.mag_error_db < 1.0 and truth.phase_error_deg < 10.0  # RMS where coherent


def test_dataflash_chirp_round_trips_within_float32(roll_flight) -> None:
    ds, sidecar, _, _ = roll_flight
    logged = sidecar["system_id"]
    meta = ds.meta.system_id
    assert (meta.axis, meta.ardupilot_axis, meta.injection, meta.source) == (
        "roll",
        7,
        "rate",
        "SIDS",
    )
    assert meta.band_hz == (0.5, 20.0)
    assert meta.start_s == pytest.approx(logged["start_s"], abs=1e-6)
    # SIDD covers the mode only; the dataset still spans the flight (the signal 0 outside)
    assert ds.t_s[0] < meta.start_s - 1.0 and ds.t_s[-1] > meta.start_s + logged["record_s"]
    assert any("read as 0 outside" in w for w in ds.meta.warnings)
    assert meta.record_s == pytest.approx(logged["record_s"], rel=1e-6)
    sweep = Chirp(axis="roll", start_hz=0.5, stop_hz=20.0, magnitude=logged["magnitude"],
                  record_s=logged["record_s"], fade_in_s=logged["fade_in_s"],
                  fade_out_s=logged["fade_out_s"])  # fmt: skip
    expected = sweep.waveform(ds.t_s - logged["start_s"])[0]
    # SIDD Targ is a float32: half an ulp of the magnitude
    precision = float(np.spacing(np.float32(logged["magnitude"])))
    np.testing.assert_allclose(ds.frame["sid_input"].to_numpy(), expected, rtol=0, atol=precision)
    assert np.abs(expected).max() > 0.9 * logged["magnitude"]


def _chirp(axis: str, trajectory: str = "chirp") -> tuple:
    params = {"axis": axis, "band_hz": (0.5, 20.0)} if trajectory == "chirp" else {}
    run = simulate(SimConfig(trajectory=trajectory, trajectory_params=params, duration_s=50.0,
                             rate_hz=200.0, controller_rate_hz=200.0))  # fmt: skip
    return run.dataset, run.params


def _true_yaw_gain(ds, params) -> float:
    commands = ds.columns(["m1", "m2", "m3", "m4"])
    slope = 2 * params["thrust_map"]["coefficients"][2] * commands.mean()
    voltage_gain = (ds.frame["vbat"].mean() / params["battery"]["v_nominal_v"]) ** 2
    return voltage_gain * slope / params["inertia_kg_m2"][2]


def test_a_yaw_chirp_identifies_the_yaw_gain_and_a_figure_eight_does_not() -> None:
    chirp_ds, chirp_params = _chirp("yaw")
    yaw = frequency_responses([chirp_ds], axes=("yaw",)).axes["yaw"]
    true_gain = _true_yaw_gain(chirp_ds, chirp_params)
    assert yaw.fit is not None
    assert abs(yaw.fit.gain / true_gain - 1) < 0.1  # measured: 3.5 % low
    assert yaw.fit.gain_stderr < 0.05 * yaw.fit.gain
    eight_ds, eight_params = _chirp("yaw", trajectory="figure8")
    eight = frequency_responses([eight_ds], axes=("yaw",)).axes["yaw"]
    band = (eight.freq_hz >= 1.0) & (eight.freq_hz <= 10.0)
    assert np.median(eight.coherence[band]) < 0.3  # measured: 0.03
    if eight.fit is not None:  # what a fit there is cannot be trusted
        assert abs(eight.fit.gain / _true_yaw_gain(eight_ds, eight_params) - 1) > 0.2


def test_thrust_chirp_is_collective_to_vertical_acceleration() -> None:
    ds, params = _chirp("thrust")
    thrust = frequency_responses([ds], axes=("thrust",)).axes["thrust"]
    assert thrust.estimator == "reference" and thrust.fit is not None
    # K: m/s^2 per unit of the mixer's collective (the sum of the normalised commands)
    slope = (
        2 * params["thrust_map"]["coefficients"][2] * ds.columns(["m1", "m2", "m3", "m4"]).mean()
    )
    battery, vbat_v = params["battery"], ds.frame["vbat"].mean()
    voltage_gain = (vbat_v / battery["v_nominal_v"]) ** 2
    # The battery sags with the collective: (V / V_n)^2 falls by 2 R dI / V, with the current
    # ~ T^1.5 (sysid.sim.config.BatteryConfig): 3 R I_hover / V per unit of relative thrust.
    sag = 1.0 - 3.0 * battery["internal_resistance_ohm"] * battery["hover_current_a"] / vbat_v
    true_gain = sag * voltage_gain * slope / params["mass_kg"]
    assert thrust.fit.gain == pytest.approx(true_gain, rel=0.05)
    assert thrust.fit.time_constant_s == pytest.approx(params["motor_time_constant_s"], rel=0.2)


def test_frf_json_round_trips(tmp_path, roll_flight) -> None:
    _, _, result, stored = roll_flight
    path = write_frequency(result, tmp_path / "again.json")
    assert json.loads(path.read_text()) == stored
    assert FrequencyResult.from_json(stored).axes["roll"].fit == result.axes["roll"].fit


def test_bad_input_is_a_clear_error(tmp_path, roll_flight) -> None:
    assert main(["frequency", str(tmp_path / "none.parquet"), "-o", str(tmp_path / "f.json")]) == 1
    assert main(["frequency", str(tmp_path), "-o", str(tmp_path / "f.json"), "--axis", "up"]) == 2
    assert not (tmp_path / "f.json").exists()


def test_a_wrench_log_and_a_grey_box_geometry_give_the_same_response(roll_flight) -> None:
    ds, sidecar, result, _ = roll_flight
    from sysid.dataset import FlightDataset
    from sysid.dataset_meta import ControlsMeta
    from sysid.vehicles import load_vehicle

    # the same flight as a wrench log: u = M c, the mixer's moments of the normalised commands
    lo, hi = np.asarray(ds.meta.controls.range, float).T
    commands = (ds.columns(["m1", "m2", "m3", "m4"]) - lo) / (hi - lo)
    wrench = commands @ load_vehicle("generic_x").mixer().T
    frame = ds.frame.drop(columns=["m1", "m2", "m3", "m4"]).assign(
        **{f"u{k + 1}": wrench[:, k] for k in range(4)}
    )
    controls = ControlsMeta.from_json(
        {"kind": "wrench_normalised", "columns": ["u1", "u2", "u3", "u4"]}
    )
    as_wrench = FlightDataset(frame, ds.meta.replace(controls=controls))
    roll = frequency_responses([as_wrench], axes=("roll",))
    assert roll.command_source == "wrench"
    np.testing.assert_allclose(roll.axes["roll"].mag_db, result.axes["roll"].mag_db, atol=1e-6)
    # no vehicle file: the grey-box's geometry makes the moments, and frf.json says so
    unknown = FlightDataset(ds.frame, ds.meta.replace(vehicle="unknown", vehicle_params=None))
    with pytest.raises(SysidError, match="no mixer"):
        frequency_responses([unknown], axes=("roll",))
    model = GreyBox.from_params(**greybox_parameters(sidecar))
    by_model = frequency_responses([unknown], {"truth": model}, axes=("roll",))
    assert by_model.command_source == "grey-box geometry"
    np.testing.assert_allclose(by_model.axes["roll"].mag_db, result.axes["roll"].mag_db, atol=1e-6)
