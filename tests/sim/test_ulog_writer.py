"""The ULog writer: synthetic datasets written, read back with pyulog and read_ulog."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from pyulog.core import ULog

from sysid.dataset import FlightDataset
from sysid.errors import SchemaError
from sysid.frames import euler_to_quat
from sysid.readers.ulog import read_ulog
from sysid.sim.ulog_writer import write_ulog


def _hover(
    kind: str = "motors", *, rate_hz: float = 100.0, duration_s: float = 3.0, seed: int = 1
) -> FlightDataset:
    """A slowly turning hover 1 m up (NED z = -1) with small noisy commands."""
    rng = np.random.default_rng(seed)
    n = int(round(duration_s * rate_hz))
    t = np.arange(n) / rate_hz
    yaw_rate = 0.2
    rpy = np.column_stack([0.02 * np.sin(t), -0.01 * np.cos(t), yaw_rate * t])
    q = euler_to_quat(rpy)
    frame = pd.DataFrame(
        {
            "t": t,
            "x": 0.1 * np.sin(t),
            "y": 0.1 * np.cos(t),
            "z": -1.0 + 0.01 * np.sin(3 * t),
            "vx": 0.1 * np.cos(t),
            "vy": -0.1 * np.sin(t),
            "vz": 0.03 * np.cos(3 * t),
            "roll": rpy[:, 0],
            "pitch": rpy[:, 1],
            "yaw": rpy[:, 2],
            "qw": q[:, 0],
            "qx": q[:, 1],
            "qy": q[:, 2],
            "qz": q[:, 3],
            "wx": 0.02 * np.cos(t),
            "wy": 0.01 * np.sin(t),
            "wz": np.full(n, yaw_rate),
            "acc_x": rng.normal(0.0, 0.1, n),
            "acc_y": rng.normal(0.0, 0.1, n),
            "acc_z": -9.81 + rng.normal(0.0, 0.1, n),
            "vbat": 16.4 - 0.05 * t,
        }
    )
    if kind == "motors":
        for i in range(1, 5):
            frame[f"m{i}"] = 1500.0 + rng.normal(0.0, 20.0, n)
        controls = {
            "kind": "motors",
            "columns": ["m1", "m2", "m3", "m4"],
            "range": [1000.0, 2000.0],
            "unit": "pwm",
        }
    elif kind == "wrench_normalised":
        frame["u1"] = 0.55 + rng.normal(0.0, 0.01, n)
        for col in ("u2", "u3", "u4"):
            frame[col] = rng.normal(0.0, 0.05, n)
        controls = {"kind": "wrench_normalised", "columns": ["u1", "u2", "u3", "u4"]}
    elif kind == "wrench_si":
        frame["u1"] = np.full(n, 14.7)
        for col in ("u2", "u3", "u4"):
            frame[col] = np.zeros(n)
        controls = {"kind": "wrench_si", "columns": ["u1", "u2", "u3", "u4"]}
    else:
        raise ValueError(kind)
    return FlightDataset(frame, {"controls": controls, "flight": "hover"})


def _with_range(ds: FlightDataset, declared: list) -> FlightDataset:
    """`ds` with another declared command range."""
    controls = ds.meta.controls.replace(range=declared)
    return FlightDataset(ds.frame, ds.meta.replace(controls=controls))


def _f32(values: np.ndarray) -> np.ndarray:
    return np.asarray(values, dtype=np.float32).astype(np.float64)


def test_ulog_writer_round_trips_states_imu_battery_and_motors(tmp_path: Path) -> None:
    ds = _hover("motors")
    path = write_ulog(ds, tmp_path / "hover.ulg")
    raw = read_ulog(path)
    assert raw.warnings == []
    assert set(raw.streams) == {
        "vehicle_local_position",
        "vehicle_attitude",
        "vehicle_angular_velocity",
        "sensor_combined",
        "battery_status",
        "actuator_motors",
    }
    expected_t_ns = np.round(ds.t_s * 1e6).astype(np.int64) * 1000
    for stream in raw.streams.values():
        assert np.array_equal(stream.t_ns, expected_t_ns)
    pos = raw.streams["vehicle_local_position"].fields
    for col in ("x", "y", "z", "vx", "vy", "vz"):
        assert np.array_equal(pos[col], _f32(ds.frame[col]))
    att = raw.streams["vehicle_attitude"].fields
    q = np.column_stack([att[f"q[{k}]"] for k in range(4)])
    assert np.array_equal(q, _f32(ds.columns(["qw", "qx", "qy", "qz"])))
    rates = raw.streams["vehicle_angular_velocity"].fields
    w = np.column_stack([rates[f"xyz[{k}]"] for k in range(3)])
    assert np.array_equal(w, _f32(ds.columns(["wx", "wy", "wz"])))
    imu = raw.streams["sensor_combined"].fields
    acc = np.column_stack([imu[f"accelerometer_m_s2[{k}]"] for k in range(3)])
    assert np.array_equal(acc, _f32(ds.columns(["acc_x", "acc_y", "acc_z"])))
    assert np.array_equal(raw.streams["battery_status"].fields["voltage_v"], _f32(ds.frame["vbat"]))


def test_ulog_writer_normalises_motor_commands_by_the_recorded_range(tmp_path: Path) -> None:
    ds = _hover("motors")
    raw = read_ulog(write_ulog(ds, tmp_path / "hover.ulg"), {"actuator_motors": []})
    motors = raw.streams["actuator_motors"].fields
    commands = np.column_stack([motors[f"control[{k}]"] for k in range(4)])
    expected = (ds.controls() - 1000.0) / 1000.0
    assert np.allclose(commands, expected, rtol=0, atol=1e-6)
    # PX4 marks unused actuator slots NaN.
    assert np.isnan(motors["control[4]"]).all() and len(motors) == 12


def test_ulog_writer_normalises_motors_by_per_motor_ranges(tmp_path: Path) -> None:
    ds = _with_range(_hover("motors"), [[1000.0, 2000.0]] * 3 + [[0.0, 3000.0]])
    raw = read_ulog(write_ulog(ds, tmp_path / "hover.ulg"), {"actuator_motors": ["control[3]"]})
    expected = ds.frame["m4"].to_numpy() / 3000.0
    assert np.allclose(raw.streams["actuator_motors"].fields["control[3]"], expected, atol=1e-6)


def test_ulog_writer_writes_a_normalised_wrench_as_px4_thrust_and_torque_setpoints(
    tmp_path: Path,
) -> None:
    ds = _hover("wrench_normalised")
    raw = read_ulog(write_ulog(ds, tmp_path / "wrench.ulg"))
    assert "actuator_motors" not in raw.streams
    thrust = raw.streams["vehicle_thrust_setpoint"].fields
    # PX4 thrust is negative up along body z: u1 = -xyz[2].
    assert np.array_equal(thrust["xyz[2]"], -_f32(ds.frame["u1"]))
    assert np.array_equal(thrust["xyz[0]"], np.zeros(ds.n_samples))
    torque = raw.streams["vehicle_torque_setpoint"].fields
    for k, col in enumerate(("u2", "u3", "u4")):
        assert np.array_equal(torque[f"xyz[{k}]"], _f32(ds.frame[col]))


def test_ulog_writer_output_reads_back_with_pyulog(tmp_path: Path) -> None:
    ds = _hover("motors")
    ulog = ULog(str(write_ulog(ds, tmp_path / "hover.ulg")))
    assert not ulog.file_corruption
    attitude = ulog.get_dataset("vehicle_attitude")
    assert attitude.data["timestamp"].dtype == np.uint64
    assert attitude.data["q[0]"].dtype == np.float32
    assert len(attitude.data["timestamp"]) == ds.n_samples
    assert ulog.start_timestamp == 0
    assert ulog.msg_info_dict["sys_name"] == "sysid"


def test_ulog_writer_decimates_messages_to_the_requested_rates(tmp_path: Path) -> None:
    ds = _hover("motors", rate_hz=1000.0, duration_s=2.0)
    rates = {"vehicle_local_position": 100, "vehicle_attitude": 250, "battery_status": 10}
    raw = read_ulog(write_ulog(ds, tmp_path / "fast.ulg", rates_hz=rates))
    for name, rate in rates.items():
        stream = raw.streams[name]
        assert stream.rate_hz() == pytest.approx(rate, rel=1e-9)
        assert len(stream) == int(ds.duration_s * rate) + 1
    # Decimation selects dataset samples, it does not interpolate.
    att = raw.streams["vehicle_attitude"]
    rows = np.searchsorted(np.round(ds.t_s * 1e9).astype(np.int64), att.t_ns)
    assert np.array_equal(att.fields["q[0]"], _f32(ds.frame["qw"].to_numpy()[rows]))
    assert len(raw.streams["vehicle_angular_velocity"]) == ds.n_samples


def test_ulog_writer_keeps_every_sample_when_the_rate_exceeds_the_datasets(tmp_path: Path) -> None:
    ds = _hover("motors", rate_hz=100.0)
    raw = read_ulog(write_ulog(ds, tmp_path / "slow.ulg", rates_hz={"vehicle_attitude": 250}))
    assert len(raw.streams["vehicle_attitude"]) == ds.n_samples


def test_ulog_writer_writes_params_to_a_json_sidecar(tmp_path: Path) -> None:
    params = {"mass_kg": 1.5, "seed": 3}
    path = write_ulog(_hover(), tmp_path / "hover.ulg", params=params)
    sidecar = tmp_path / "hover.ulg.sim.json"
    assert json.loads(sidecar.read_text()) == params
    assert path == tmp_path / "hover.ulg"


def test_ulog_writer_replaces_an_existing_file_and_leaves_no_temporary(tmp_path: Path) -> None:
    path = tmp_path / "hover.ulg"
    path.write_bytes(b"old")
    write_ulog(_hover(), path)
    assert path.read_bytes().startswith(b"ULog")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["hover.ulg"]


def test_ulog_writer_refuses_an_si_wrench(tmp_path: Path) -> None:
    with pytest.raises(SchemaError, match=r"hover#0: control kind 'wrench_si' has no PX4"):
        write_ulog(_hover("wrench_si"), tmp_path / "si.ulg")
    assert list(tmp_path.iterdir()) == []


def test_ulog_writer_rejects_rates_for_messages_it_does_not_write(tmp_path: Path) -> None:
    with pytest.raises(SchemaError, match=r"rates_hz names 'vehicle_thrust_setpoint'.*use one of"):
        write_ulog(_hover("motors"), tmp_path / "x.ulg", rates_hz={"vehicle_thrust_setpoint": 50})


def test_ulog_writer_rejects_a_rate_that_is_not_positive(tmp_path: Path) -> None:
    with pytest.raises(SchemaError, match=r"rates_hz\['vehicle_attitude'\] = 0: a rate must be"):
        write_ulog(_hover(), tmp_path / "x.ulg", rates_hz={"vehicle_attitude": 0})


def test_ulog_writer_rejects_an_empty_motor_range(tmp_path: Path) -> None:
    ds = _with_range(_hover("motors"), [2000.0, 1000.0])
    with pytest.raises(SchemaError, match=r"meta\.controls\.range.*lo < hi"):
        write_ulog(ds, tmp_path / "x.ulg")


def test_ulog_writer_rejects_negative_times(tmp_path: Path) -> None:
    ds = _hover("motors")
    ds.frame["t"] -= 1.0
    with pytest.raises(SchemaError, match=r"t starts at -1 s; ULog timestamps are unsigned"):
        write_ulog(ds, tmp_path / "x.ulg")


@pytest.mark.parametrize("kind", ["motors", "wrench_normalised"])
def test_ulog_writer_output_maps_with_the_px4_ulog_profile(tmp_path: Path, kind: str) -> None:
    from sysid.readers.mapping import map_log
    from sysid.readers.profile import load_profile

    profile = load_profile("px4_ulog")
    path = write_ulog(_hover(kind), tmp_path / f"{kind}.ulg")
    raw = read_ulog(path, profile.wanted_fields(), missing="skip")
    mapped = map_log(raw, profile)
    assert mapped.controls["kind"] == kind
    assert {s.group for s in mapped.signals} >= {
        "position",
        "velocity",
        "attitude",
        "body_rates",
        "specific_force",
    }
