"""`sysid inspect --suggest-mapping`: a starting profile guessed from names and values."""

from __future__ import annotations

import re

import numpy as np
import pandas as pd
import pytest
from conftest import real_log
from scipy.spatial.transform import Rotation

from sysid.cli import main
from sysid.errors import IngestError
from sysid.frames import BODY_TO_FRD, WORLD_TO_NED, quat_to_matrix
from sysid.ingest import IngestOptions, ingest_log
from sysid.readers.profile import load_profile
from sysid.readers.suggest import suggest_mapping, write_suggested_mapping
from sysid.readers.suggest_names import field_groups

TOLERANCE = 0.01  # m, m/s, rad, rad/s


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """A simulated figure eight with take-off, landing and a turning yaw, as a canonical CSV."""
    from sysid.sim import SimConfig, simulate
    from sysid.sim.csv_writer import write_csv

    config = SimConfig(
        trajectory="figure8", duration_s=16.0, rate_hz=100.0, seed=3, takeoff_land=True,
        trajectory_params={"yaw_rate_rad_s": 0.6},
    )  # fmt: skip
    result = simulate(config)
    path = write_csv(result.dataset, tmp_path_factory.mktemp("suggest") / "canonical.csv")
    return result.dataset.frame, ingest_log(path, IngestOptions(deriv="fd"))


def _frames(world: str, body: str) -> tuple[np.ndarray, np.ndarray]:
    """Rotations taking NED vectors to `world` and FRD vectors to `body`."""
    return WORLD_TO_NED[world].T, BODY_TO_FRD[body].T


def _attitude(frame: pd.DataFrame, world: str, body: str) -> np.ndarray:
    """The flight's attitude re-expressed as `body` -> `world`, scalar first ``(n, 4)``."""
    c, d = (Rotation.from_matrix(m) for m in _frames(world, body))
    r = Rotation.from_quat(frame[["qw", "qx", "qy", "qz"]].to_numpy(), scalar_first=True)
    return (c * r * d.inv()).as_quat(scalar_first=True)


def other_lab_csv(frame: pd.DataFrame, world: str) -> pd.DataFrame:
    """ENU or z-up world, FLU body, mm, deg/s, ms stamps, PWM, quaternions scalar last, and a
    setpoint quaternion (the attitude 0.3 s ahead) named alike and listed first."""
    c, d = _frames(world, "flu")
    out = pd.DataFrame({"stamp_ms": frame["t"] * 1000.0 + 5000.0})
    q = _attitude(frame, world, "flu")
    setpoint = np.roll(q, -30, axis=0)
    setpoint[-30:] = q[-1]
    # Scalar last; named x y z w in ENU, indexed [0] .. [3] (order to be found) in z-up.
    names = [f"_{a}" for a in "xyzw"] if world == "enu" else [f"[{k}]" for k in range(4)]
    for i, name in zip((1, 2, 3, 0), names, strict=True):
        out[f"att_a{name}"] = setpoint[:, i]
    axes = "enu" if world == "enu" else "xyz"
    p = frame[["x", "y", "z"]].to_numpy() @ c.T * 1000.0
    for i, axis in enumerate(axes):
        out[f"pos_{axis}_mm"] = p[:, i]
    v = frame[["vx", "vy", "vz"]].to_numpy() @ c.T
    for i, axis in enumerate("xyz"):
        out[f"vel_{axis}"] = v[:, i]
    for i, name in zip((1, 2, 3, 0), names, strict=True):
        out[f"att_b{name}"] = q[:, i]
    w = frame[["wx", "wy", "wz"]].to_numpy() @ d.T
    f = frame[["acc_x", "acc_y", "acc_z"]].to_numpy() @ d.T
    for i, axis in enumerate("xyz"):
        out[f"gyro_{axis}"] = np.degrees(w[:, i])
        out[f"imu_acc_{axis}"] = f[:, i]
    for k in range(1, 5):
        out[f"esc{k}"] = 1000.0 + 1000.0 * frame[f"m{k}"]
    out["battery_v"] = frame["vbat"]
    return out


def euler_lab_csv(frame: pd.DataFrame) -> pd.DataFrame:
    """Z-up world, FLU body, Euler angles in degrees only, ns stamps in a column named `stamp`,
    specific force in g, velocity in cm/s, commands left normalised."""
    c, d = _frames("zup", "flu")
    out = pd.DataFrame({"stamp": np.round(frame["t"] * 1e9)})
    p = frame[["x", "y", "z"]].to_numpy() @ c.T
    v = frame[["vx", "vy", "vz"]].to_numpy() @ c.T * 100.0
    f = frame[["acc_x", "acc_y", "acc_z"]].to_numpy() @ d.T / 9.80665
    w = frame[["wx", "wy", "wz"]].to_numpy() @ d.T
    euler = Rotation.from_quat(_attitude(frame, "zup", "flu"), scalar_first=True).as_euler("ZYX")
    for i, axis in enumerate("xyz"):
        out[f"mocap.{axis}"], out[f"mocap.v{axis}"] = p[:, i], v[:, i]
        out[f"gyro.{axis}"], out[f"accel.{axis}"] = w[:, i], f[:, i]
    for i, angle in enumerate(("roll", "pitch", "yaw")):
        out[f"att.{angle}"] = np.degrees(euler[:, 2 - i])
    for k in range(1, 5):
        out[f"motor{k}"] = frame[f"m{k}"]
    return out


def _quantities(frame: pd.DataFrame) -> dict[str, np.ndarray]:
    r = quat_to_matrix(frame[["qw", "qx", "qy", "qz"]].to_numpy())
    return {
        "height": -frame["z"].to_numpy(),
        "speed": np.linalg.norm(frame[["vx", "vy", "vz"]].to_numpy(), axis=1),
        "tilt": np.arccos(np.clip(r[:, 2, 2], -1.0, 1.0)),
        **{c: frame[c].to_numpy() for c in ("wx", "wy", "wz")},
    }


def assert_same_flight(result, reference) -> None:
    """Same segments, and height, speed, tilt and body rates within 0.01 on common times."""
    assert len(result.datasets) == len(reference.datasets)
    for ds, ref in zip(result.datasets, reference.datasets, strict=True):
        t, t_ref = ds.frame["t"].to_numpy(), ref.frame["t"].to_numpy()
        assert t[0] == pytest.approx(t_ref[0], abs=0.011)
        assert t[-1] == pytest.approx(t_ref[-1], abs=0.011)
        inside = (t >= t_ref[0]) & (t <= t_ref[-1])
        got, want = _quantities(ds.frame), _quantities(ref.frame)
        for name, values in got.items():
            error = np.abs(values[inside] - np.interp(t[inside], t_ref, want[name]))
            assert error.max() < TOLERANCE, (name, error.max())


def _problems(result) -> list[str]:
    return [f.message for f in result.summary.findings if f.problem not in ("", "weak")]


@pytest.mark.parametrize("world", ["enu", "zup"])
def test_suggested_mapping_of_a_renamed_flight_ingests_as_the_canonical_one(
    flight, tmp_path, world
):
    frame, canonical = flight
    log = tmp_path / "other_lab.csv"
    other_lab_csv(frame, world).to_csv(log, index=False)
    mapping = tmp_path / "other_lab.toml"
    assert main(["inspect", str(log), "--suggest-mapping", str(mapping)]) == 0
    profile = load_profile(mapping)
    assert profile.raw["world"] == world  # ENU only where the axis names say e n u
    assert profile.raw["body"] == "flu"
    assert profile.time_column == "stamp_ms" and profile.time_unit == "ms"
    attitude = profile.alternatives("attitude")[0]
    # The state, not the setpoint listed before it; w x y z whatever the file's order.
    state = ("att_b_w", "att_b_x", "att_b_y", "att_b_z")
    if world == "zup":
        state = ("att_b[3]", "att_b[0]", "att_b[1]", "att_b[2]")
    assert attitude.parts[0].fields == state
    assert profile.alternatives("position")[0].unit == "mm"
    assert profile.alternatives("body_rates")[0].unit == "deg/s"
    assert profile.alternatives("controls")[0].range == ((1000.0, 2000.0),) * 4
    text = mapping.read_text()
    assert re.search(
        r'unit = "mm"  # d2/dt2 agrees with the specific force at scale 0\.00(09|10)', text
    )
    result = ingest_log(log, IngestOptions(mapping=mapping, deriv="fd"))
    assert _problems(result) == []
    assert_same_flight(result, canonical)


def test_suggestion_reads_euler_degrees_and_ns_stamps_from_consistency_and_step(flight, tmp_path):
    frame, canonical = flight
    log = tmp_path / "euler_lab.csv"
    euler_lab_csv(frame).to_csv(log, index=False)
    suggestion = suggest_mapping(log)
    path = tmp_path / "euler_lab.toml"
    path.write_text(suggestion.text)
    profile = load_profile(path)
    attitude = profile.alternatives("attitude")[0]
    assert attitude.euler and attitude.unit == "deg"
    assert (profile.time_column, profile.time_unit) == ("stamp", "ns")  # 1e7 per step: 100 Hz
    assert profile.alternatives("specific_force")[0].unit == "g"
    assert profile.alternatives("velocity")[0].unit == "cm/s"
    assert profile.alternatives("body_rates")[0].unit == "rad/s"
    assert profile.alternatives("controls")[0].range == ((0.0, 1.0),) * 4
    assert 'world = "zup"' in suggestion.text and "nothing in the data fixes" in suggestion.text
    result = ingest_log(log, IngestOptions(mapping=path, deriv="fd"))
    assert _problems(result) == []
    assert_same_flight(result, canonical)


def test_suggestion_without_an_attitude_says_so_and_ingest_names_the_group(tmp_path):
    t = np.arange(500) / 100.0
    log = tmp_path / "position_only.csv"
    pd.DataFrame({"time": t, "x": np.sin(t), "y": np.cos(t), "z": 1.0 + 0.1 * t}).to_csv(
        log, index=False
    )
    mapping = tmp_path / "position_only.toml"
    suggestion = write_suggested_mapping(log, mapping)
    assert "NO ATTITUDE FOUND" in mapping.read_text()
    assert any("no attitude" in note for note in suggestion.notes)
    load_profile(mapping)  # still a valid profile
    with pytest.raises(IngestError, match="no attitude for profile .*FILL_IN_qw"):
        ingest_log(log, IngestOptions(mapping=mapping))


def test_inspect_of_an_unmatched_csv_groups_its_columns_and_points_to_suggest_mapping(
    flight, tmp_path, capsys
):
    log = tmp_path / "other_lab.csv"
    other_lab_csv(flight[0], "enu").to_csv(log, index=False)
    assert main(["inspect", str(log)]) == 0
    shown = capsys.readouterr().out
    assert "no built-in profile matches" in shown and "--suggest-mapping" in shown
    assert "pos_*_mm" in shown and "100.0" in shown  # one row per group, rate from ms stamps
    assert "pos_e_mm\n" not in shown


def test_field_groups_find_vectors_quaternions_angles_and_indexed_commands():
    names = ["t", "px", "py", "pz", "q[0]", "q[1]", "q[2]", "q[3]", "pid_controller_roll",
             "pid_controller_pitch", "pid_controller_yaw", "pose.orientation.w",
             "pose.orientation.x", "pose.orientation.y", "pose.orientation.z", "PN", "PE", "PD",
             "esc1", "esc2", "esc3", "esc4"]  # fmt: skip
    found = {(c.key, c.kind): c for c in field_groups("s", names)}
    assert found[("p{}", "vector")].fields == ("px", "py", "pz")
    assert found[("q[#]", "quaternion_indexed")].fields == ("q[0]", "q[1]", "q[2]", "q[3]")
    assert found[("pid_controller_{}", "euler")].name_class == 2  # a controller output
    assert found[("pose.orientation.{}", "quaternion")].fields[0] == "pose.orientation.w"
    assert found[("P{}", "vector")].world == "ned"
    assert found[("esc#", "indexed")].fields == ("esc1", "esc2", "esc3", "esc4")


def test_suggestion_for_nanobench_agrees_with_the_builtin_profile(tmp_path):
    log = real_log("nanobench/B2_circle_medium_rep2.csv")
    mapping = tmp_path / "nanobench.toml"
    write_suggested_mapping(log, mapping)
    profile = load_profile(mapping)
    assert (profile.raw["world"], profile.raw["body"]) == ("zup", "flu")
    # Vicon's quaternion (scalar last in the file), not the onboard estimate's.
    assert profile.alternatives("attitude")[0].parts[0].fields == ("qw", "qx", "qy", "qz")
    assert profile.alternatives("specific_force")[0].unit == "g"
    assert profile.alternatives("controls")[0].range == ((0.0, 65535.0),) * 4
    suggested = ingest_log(log, IngestOptions(mapping=mapping, deriv="fd"))
    builtin = ingest_log(log, IngestOptions(profile="nanobench", deriv="fd"))
    assert _problems(suggested) == _problems(builtin)
    assert_same_flight(suggested, builtin)


def test_suggestion_for_a_mavros_bag_names_streams_and_ingests_like_the_profile(tmp_path):
    from conftest import FIXTURES

    log = FIXTURES / "sine_xy_mavros.bag"
    mapping = tmp_path / "bag.toml"
    suggestion = write_suggested_mapping(log, mapping)
    profile = load_profile(mapping)
    assert profile.formats == ("bag1",)
    assert profile.alternatives("body_rates")[0].parts[0].stream == "/mavros/imu/data"
    assert 'stream = "/mavros/local_position/pose"' in suggestion.text
    suggested = ingest_log(log, IngestOptions(mapping=mapping, deriv="fd"))
    builtin = ingest_log(log, IngestOptions(profile="mavros", deriv="fd"))
    assert _problems(suggested) == []
    assert_same_flight(suggested, builtin)
