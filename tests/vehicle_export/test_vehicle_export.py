"""Issue 29: `sysid export` of a fitted grey-box as a gz-sim SDF, an ArduPilot SITL frame and a
YAML, and `sysid simulate --vehicle FILE` reading the files back.

Two simulated 60 s DataFlash (PWM) flights of ``generic_x`` at 100 Hz, one with a yaw sine
(the yaw moments excited), one held out, are ingested with a vehicle file whose mass, inertia
and geometry are right but whose thrust map is 30 % low and motor lag 50 ms; a grey-box is
fitted on the yaw flight and exported. Everything runs through the command line, once per
module.
"""

from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import yaml

from sysid.cli import main
from sysid.dataset import read_datasets
from sysid.models import GreyBox, load_model
from sysid.sim.truth import greybox_parameters
from sysid.validate.scoring import one_step_rmse
from sysid.vehicles import VEHICLE_DIR, load_vehicle
from sysid.vehicles.formats import SYSID_NS, ardupilot_t_at

TRUE_LAG_S = 0.03
TRUE_YAW_M = 0.016


def _run(*args: str) -> None:
    assert main([*args]) == 0, args


@pytest.fixture(scope="module")
def flow(tmp_path_factory) -> dict:
    """simulate -> ingest (a wrong-thrust vehicle file) -> fit -> export, once."""
    d = tmp_path_factory.mktemp("export")
    approx = (VEHICLE_DIR / "generic_x.toml").read_text()
    approx = approx.replace("[0.0, 0.0, 10.0]", "[0.0, 0.0, 7.0]")  # thrust 30 % low
    approx = approx.replace("motor_time_constant_s = 0.03", "motor_time_constant_s = 0.05")
    approx = approx.replace('name = "generic_x"', 'name = "generic_x_approx"')
    (d / "approx.toml").write_text(approx)
    sim = ["simulate", "--format", "dataflash", "--duration", "60", "--rate-hz", "100"]
    _run(*sim, "--trajectory", "figure8", "--yaw-amplitude-rad", "1.0", "--yaw-period-s", "4",
         "--seed", "7", "-o", str(d / "yaw.bin"))  # fmt: skip
    _run(*sim, "--trajectory", "random_waypoints", "--seed", "8", "-o", str(d / "held.bin"))
    for name in ("yaw", "held"):
        _run("ingest", str(d / f"{name}.bin"), "--vehicle", str(d / "approx.toml"), "--rate",
             "100", "-q", "-o", str(d / f"{name}.parquet"))  # fmt: skip
    _run("fit", str(d / "yaw.parquet"), "--model", "greybox", "-q", "-o", str(d / "model"))
    sidecar = json.loads((d / "yaw.bin.sim.json").read_text())
    v_nominal = str(sidecar["battery"]["v_nominal_v"])
    exports = {
        "sdf": ("gz-sdf", []),
        "sdf_nominal": ("gz-sdf", ["--vbat-v", v_nominal]),
        "json_nominal": ("ardupilot-json", ["--vbat-v", v_nominal]),
        "json": ("ardupilot-json", []),
        "yaml": ("yaml", []),
    }
    for name, (fmt, extra) in exports.items():
        suffix = {"gz-sdf": "sdf", "ardupilot-json": "json", "yaml": "yaml"}[fmt]
        _run("export", str(d / "model"), "--format", fmt, "-o", str(d / f"{name}.{suffix}"),
             *extra)  # fmt: skip
    return {"dir": d, "sidecar": sidecar, "model": load_model(d / "model")}


def _sdf(path: Path) -> dict:
    root = ET.parse(path).getroot()
    model = root.find("model")
    plugins = [p for p in model.findall("plugin") if "MulticopterMotorModel" in p.get("name")]
    esc = model.find(f"{{{SYSID_NS}}}px4_esc")
    values = {k: [float(p.findtext(k)) for p in plugins] for k in
              ("motorConstant", "momentConstant", "timeConstantUp", "maxRotVelocity")}  # fmt: skip
    values["ec_min"], values["ec_max"] = float(esc.get("ec_min")), float(esc.get("ec_max"))
    values["turning"] = [p.findtext("turningDirection") for p in plugins]
    base = model.find("link")  # the body, first: its inertia is the vehicle's
    values |= {k: float(base.find("inertial/inertia").findtext(k)) for k in ("ixx", "iyy", "izz")}
    return values


def _band(model) -> np.ndarray:
    band = model.identification_["command_band"]
    return np.linspace(band["p5"], band["p95"], 21)


def test_the_sdf_thrust_over_the_flown_band_is_within_5_percent_of_the_truth(flow) -> None:
    sdf = _sdf(flow["dir"] / "sdf_nominal.sdf")
    c = _band(flow["model"])
    # PX4 gz_bridge: rotor speed = EC_MIN + (EC_MAX - EC_MIN) u, gz: thrust = kF w^2
    w = sdf["ec_min"] + (sdf["ec_max"] - sdf["ec_min"]) * c
    assert sdf["ec_max"] <= min(sdf["maxRotVelocity"])  # never clipped by the plugin
    thrust = np.array(sdf["motorConstant"])[:, None] * w[None, :] ** 2
    truth = np.polynomial.polynomial.polyval(c, flow["sidecar"]["thrust_map"]["coefficients"])
    error = np.abs(thrust / truth - 1.0).max()
    assert error <= 0.05, error
    # the vehicle file said 30 % less: the thrust came from the flights
    assert np.all(thrust > 1.2 * 0.7 * truth)


def test_a_greybox_wind_model_exports_its_still_air_thrust(flow) -> None:
    d = flow["dir"]
    _run("fit", str(d / "yaw.parquet"), "--model", "greybox-wind", "-q", "-o", str(d / "wind"))
    v_nominal = str(flow["sidecar"]["battery"]["v_nominal_v"])
    _run("export", str(d / "wind"), "--format", "gz-sdf", "-o", str(d / "wind.sdf"),
         "--vbat-v", v_nominal)  # fmt: skip
    sdf = _sdf(d / "wind.sdf")
    c = _band(flow["model"])
    w = sdf["ec_min"] + (sdf["ec_max"] - sdf["ec_min"]) * c
    thrust = sdf["motorConstant"][0] * w**2
    truth = np.polynomial.polynomial.polyval(c, flow["sidecar"]["thrust_map"]["coefficients"])
    assert np.abs(thrust / truth - 1.0).max() <= 0.05


def test_a_greybox_wind_thrust_correction_keeps_the_angular_acceleration_per_command(
    flow,
) -> None:
    # The wind model scales the collective force by (1 + k_A) and not the angular
    # accelerations: an export with k_A = 0.2 has 1.2x the rotor thrust and 1.2x the roll and
    # pitch inertia, so that torque per command over inertia stays the fitted model's.
    d = flow["dir"]
    if not (d / "wind").exists():
        _run("fit", str(d / "yaw.parquet"), "--model", "greybox-wind", "-q", "-o", str(d / "wind"))
    model = load_model(d / "wind")
    files = {}
    for k_a in (0.0, 0.2):
        model.shared_ = np.array(model.shared_, dtype=float)
        model.shared_[5] = k_a
        model.save(d / f"wind_ka{k_a}")
        files[k_a] = d / f"wind_ka{k_a}.sdf"
        _run("export", str(d / f"wind_ka{k_a}"), "--format", "gz-sdf", "-o", str(files[k_a]))
    plain, scaled = _sdf(files[0.0]), _sdf(files[0.2])
    ratio = np.array(scaled["motorConstant"]) / np.array(plain["motorConstant"])
    np.testing.assert_allclose(ratio, 1.2, rtol=1e-6)
    for axis in ("ixx", "iyy"):
        # the body link's inertia (the rotor links carry a small share): 1.2 within 0.5 %
        assert scaled[axis] / plain[axis] == pytest.approx(1.2, rel=5e-3), axis


def test_the_sdf_motor_lag_and_moment_constant_are_recovered(flow) -> None:
    sdf = _sdf(flow["dir"] / "sdf.sdf")
    lag = np.array(sdf["timeConstantUp"])
    assert np.all(np.abs(lag / TRUE_LAG_S - 1.0) <= 0.2), lag  # the file said 50 ms
    moment = np.array(sdf["momentConstant"])
    assert np.all(np.abs(moment / TRUE_YAW_M - 1.0) <= 0.1), moment
    # generic_x: motors 1, 2 ccw and 3, 4 cw (PX4 quad X)
    assert sdf["turning"] == ["ccw", "ccw", "cw", "cw"]


def test_the_sdf_says_what_was_identified_and_what_was_assumed(flow) -> None:
    text = (flow["dir"] / "sdf.sdf").read_text()
    assert re.search(r"timeConstantUp = [\d.]+ \+- [\d.e-]+ s \(identified", text)
    assert re.search(r"momentConstant = [\d.]+ \+- [\d.e-]+ m \(identified", text)
    assert "maxRotVelocity = 838 rad/s (assumed" in text
    assert "rollingMomentCoefficient = 1e-06 N s (assumed" in text
    assert "mass = 1.5 kg (vehicle file generic_x" in text
    assert "param set SIM_GZ_EC_MAX1" in text and "PX4 (v1.14+" in text


def test_the_ardupilot_hover_is_within_3_percent_of_the_truth(flow) -> None:
    frame = load_vehicle(flow["dir"] / "json_nominal.json")  # reads its `#` comments too
    raw = json.loads("\n".join(
        line for line in (flow["dir"] / "json_nominal.json").read_text().splitlines()
        if not line.startswith("#")))  # fmt: skip
    keys = ("mass", "diagonal_size", "hoverThrOut", "propExpo", "spin_min", "spin_max",
            "slew_max", "mdrag_coef", "num_motors", "refVoltage", "moment_inertia")  # fmt: skip
    assert set(keys) <= set(raw)
    # SIM_Motor: hoverThrOut is the thrust curve's value at hover; the command it implies
    t = ardupilot_t_at(raw["hoverThrOut"], raw["propExpo"])
    hover = raw["spin_min"] + (raw["spin_max"] - raw["spin_min"]) * t
    truth = flow["sidecar"]["hover_command"]
    assert abs(hover / truth - 1.0) <= 0.03, (hover, truth)
    assert frame.mass_kg == 1.5 and frame.esc is not None
    # the read-back vehicle's hover, through sysid's ESC curve, is the same command
    weight = 1.5 * 9.80665 / 4
    assert frame.esc.actuator(weight) == pytest.approx(hover, rel=1e-6)


def test_the_vehicle_read_back_from_the_sdf_predicts_as_well_as_the_fit(flow) -> None:
    held = read_datasets(flow["dir"] / "held.parquet")
    fitted = flow["model"]
    vehicle = load_vehicle(flow["dir"] / "sdf.sdf")
    # the file's thrust holds at the voltage it states; sysid's vehicles scale as (V / V0)^2
    truth_like = {
        "vehicle": vehicle.to_dict(),
        "drag_per_s": vehicle.extra["drag_per_s"],
        "vbat_nominal_v": vehicle.extra["vbat_v"],
    }
    read_back = GreyBox.from_params(**greybox_parameters(truth_like))
    ratio = one_step_rmse(read_back, held)["accel"] / one_step_rmse(fitted, held)["accel"]
    assert ratio <= 1.3, ratio


def test_simulate_flies_the_exported_files_with_their_semantics(flow, tmp_path) -> None:
    d = flow["dir"]
    for name in ("sdf.sdf", "json.json"):
        log = tmp_path / f"{name}.csv"
        _run("simulate", "--vehicle", str(d / name), "--duration", "15", "-o", str(log))
        truth = json.loads(log.with_name(log.name + ".sim.json").read_text())
        vehicle = load_vehicle(d / name)
        assert truth["mass_kg"] == pytest.approx(1.5)
        weight = 1.5 * 9.80665 / 4
        assert vehicle.motor_thrust_n(np.array(truth["hover_command"])) == pytest.approx(weight)
    # the JSON's ESC curve is ArduPilot's: no thrust below spin_min
    frame = load_vehicle(d / "json.json")
    assert frame.motor_thrust_n(np.array(0.5 * frame.esc.spin_min)) == 0.0


def test_the_yaml_lists_every_coefficient_with_its_error_unit_and_flights(flow) -> None:
    import yaml

    doc = yaml.safe_load((flow["dir"] / "yaml.yaml").read_text())
    record = json.loads((flow["dir"] / "model" / "model.json").read_text())
    assert set(doc["coefficients"]) == set(record["coefficients"])
    lag = doc["coefficients"]["input_lag_s"]
    assert lag["stderr"] > 0 and lag["unit"].startswith("s") and lag["flights"] == ["yaw#0"]
    assert doc["vehicle"]["mass_kg"]["source"].startswith("vehicle file")


def test_an_existing_file_is_refused_without_force(flow) -> None:
    path = flow["dir"] / "yaml.yaml"
    before = path.read_text()
    args = ["export", str(flow["dir"] / "model"), "--format", "yaml", "-o", str(path)]
    assert main(args) == 1 and path.read_text() == before
    assert main([*args, "--force", "--set", "mass=2.0"]) == 0
    assert "given (--set mass)" in path.read_text()


def test_a_network_family_is_a_clear_error_and_writes_nothing(flow, tmp_path, capsys) -> None:
    from sysid.models import BansalNN

    data = read_datasets(flow["dir"] / "yaw.parquet")
    BansalNN(hidden=[4], max_epochs=1, n_threads=1).fit(data).save(tmp_path / "nn")
    out = tmp_path / "nn.sdf"
    assert main(["export", str(tmp_path / "nn"), "--format", "gz-sdf", "-o", str(out)]) == 1
    assert "only the physical grey-box" in capsys.readouterr().err and not out.exists()


def test_a_model_without_mass_needs_a_vehicle_file(flow, tmp_path, capsys) -> None:
    from sysid.dataset import FlightDataset

    data = [FlightDataset(ds.frame, ds.meta.replace(vehicle="unknown", vehicle_params=None))
            for ds in read_datasets(flow["dir"] / "yaw.parquet")]  # fmt: skip
    GreyBox().fit(data).save(tmp_path / "unknown")
    out = tmp_path / "u.json"
    args = ["export", str(tmp_path / "unknown"), "--format", "ardupilot-json", "-o", str(out)]
    assert main([*args, "--mass", "1.5"]) == 1
    message = capsys.readouterr().err
    assert "--vehicle FILE" in message and not out.exists()
    # with the vehicle's mass, inertia and geometry the same export works
    assert main([*args, "--vehicle", "generic_x"]) == 0
    frame = load_vehicle(out)
    assert frame.mass_kg == 1.5 and frame.n_motors == 4
    assert "geometry, mass and J_z from --vehicle generic_x" in out.read_text()
    # measured 0.0136: without a vehicle file the fit's yaw rests on the data's own geometry
    assert frame.yaw_torque_per_thrust_m == pytest.approx(TRUE_YAW_M, rel=0.2)


def test_strict_refuses_a_curve_the_format_cannot_represent(flow, tmp_path, capsys) -> None:
    # a given motorConstant far from the identified one: the curve misses it by far more
    out = tmp_path / "s.sdf"
    args = ["export", str(flow["dir"] / "model"), "--format", "gz-sdf", "-o", str(out),
            "--set", "motorConstant=1e-5"]  # fmt: skip
    assert main([*args, "--strict"]) == 1 and not out.exists()
    assert "above 3 %" in capsys.readouterr().err
    assert main(args) == 0 and out.exists()  # without --strict: a warning
    assert "above 3 %" in capsys.readouterr().err


def test_export_help_lists_the_set_keys_of_each_format() -> None:
    from sysid.cli.export import SET_HELP
    from sysid.vehicle_export import SET_KEYS

    for fmt, keys in SET_KEYS.items():
        part = re.search(rf"{fmt}: ([^;]*)", SET_HELP).group(1)
        assert [k.strip() for k in part.split(",")] == list(keys), fmt


def test_the_output_error_terms_are_not_written_and_the_export_says_so(flow) -> None:
    from dataclasses import replace

    d = flow["dir"]
    model = load_model(d / "model")
    model.params_ = replace(
        model.params_,
        rate_damping_per_s=np.array([17.0, 18.0, 0.0]),
        moment_offset=np.array([0.5, -0.4, 0.0]),
    )
    model.save(d / "damped")
    _run("export", str(d / "damped"), "--format", "yaml", "-o", str(d / "damped.yaml"))
    notes = yaml.safe_load((d / "damped.yaml").read_text())["notes"]
    assert any("not written" in n and "17, 18, 0 /s" in n for n in notes), notes
