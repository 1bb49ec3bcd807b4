"""The DataFlash writer: synthetic datasets written, read back with pymavlink and read_dataflash."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from pymavlink import DFReader

from sysid.dataset import FlightDataset
from sysid.errors import SchemaError
from sysid.frames import euler_to_quat
from sysid.readers.dataflash import read_dataflash
from sysid.sim.dataflash_writer import ARDUPILOT_DEFAULT_RATES_HZ, write_dataflash
from sysid.sim.export import SimulateRequest, simulate_log


def _hover(
    kind: str = "motors", *, rate_hz: float = 100.0, duration_s: float = 3.0
) -> FlightDataset:
    """A slowly turning hover 1 m up (NED z = -1) with small noisy commands."""
    rng = np.random.default_rng(3)
    n = int(round(duration_s * rate_hz))
    t = np.arange(n) / rate_hz
    rpy = np.column_stack([0.02 * np.sin(t), -0.01 * np.cos(t), -3.0 + 0.2 * t])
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
            "wz": np.full(n, 0.2),
            "acc_x": rng.normal(0.0, 0.1, n),
            "acc_y": rng.normal(0.0, 0.1, n),
            "acc_z": -9.81 + rng.normal(0.0, 0.1, n),
            "vbat": 16.4 - 0.05 * t,
        }
    )
    if kind == "motors":
        for i in range(1, 5):
            frame[f"m{i}"] = np.clip(0.5 + rng.normal(0.0, 0.05, n), 0.0, 1.0)
        controls = {"kind": "motors", "columns": ["m1", "m2", "m3", "m4"], "range": [0.0, 1.0]}
    elif kind == "wrench_normalised":
        frame["u1"] = 0.55 + rng.normal(0.0, 0.01, n)
        for col in ("u2", "u3", "u4"):
            frame[col] = rng.normal(0.0, 0.05, n)
        controls = {"kind": "wrench_normalised", "columns": ["u1", "u2", "u3", "u4"]}
    else:
        frame["u1"] = np.full(n, 14.7)
        for col in ("u2", "u3", "u4"):
            frame[col] = np.zeros(n)
        controls = {"kind": "wrench_si", "columns": ["u1", "u2", "u3", "u4"]}
    return FlightDataset(frame, {"controls": controls, "flight": "hover"})


def _f32(values: object) -> np.ndarray:
    return np.asarray(values, dtype=np.float32).astype(np.float64)


def test_dataflash_writer_round_trips_states_imu_battery_and_motors(tmp_path: Path) -> None:
    ds = _hover("motors")
    raw = read_dataflash(write_dataflash(ds, tmp_path / "hover.bin"))
    assert raw.warnings == []
    assert set(raw.streams) == {"ATT", "RATE", "IMU", "XKF1", "GPS", "BAT", "RCOU", "CTUN"}
    expected_t_ns = np.round(ds.t_s * 1e6).astype(np.int64) * 1000
    for stream in raw.streams.values():
        assert np.array_equal(stream.t_ns, expected_t_ns)
    f = ds.frame
    xkf1 = raw.streams["XKF1"].fields
    for field, col in zip(("PN", "PE", "PD", "VN", "VE", "VD"), ("x", "y", "z", "vx", "vy", "vz"),
                          strict=True):  # fmt: skip
        assert np.array_equal(xkf1[field], _f32(f[col]))
    att = raw.streams["ATT"].fields
    assert np.array_equal(att["Roll"], _f32(np.rad2deg(f["roll"])))
    assert np.array_equal(att["Yaw"], _f32(np.mod(np.rad2deg(f["yaw"]), 360.0)))
    rate = raw.streams["RATE"].fields
    assert np.array_equal(rate["Y"], _f32(np.rad2deg(f["wz"])))
    imu = raw.streams["IMU"].fields
    assert np.array_equal(imu["GyrX"], _f32(f["wx"]))
    assert np.array_equal(imu["AccZ"], _f32(f["acc_z"]))
    assert np.array_equal(raw.streams["BAT"].fields["Volt"], _f32(f["vbat"]))
    # RCOU is PWM in whole microseconds: 1000 + 1000 c, unused outputs 0.
    rcou = raw.streams["RCOU"].fields
    assert np.array_equal(rcou["C1"], np.round(1000.0 + 1000.0 * f["m1"].to_numpy()))
    assert (rcou["C5"] == 0).all()
    # Demands the simulator does not have are NaN, so no profile takes them for a signal.
    assert np.isnan(att["DesRoll"]).all() and np.isnan(rate["ROut"]).all()


def test_dataflash_writer_logs_xkf1_euler_in_centidegrees_as_arducopter_does(
    tmp_path: Path,
) -> None:
    ds = _hover("motors")
    raw = read_dataflash(write_dataflash(ds, tmp_path / "hover.bin"), {"XKF1": ["Roll", "Yaw"]})
    xkf1 = raw.streams["XKF1"].fields
    np.testing.assert_allclose(xkf1["Roll"], np.rad2deg(ds.frame["roll"]), atol=0.005 + 1e-9)
    np.testing.assert_allclose(
        xkf1["Yaw"], np.mod(np.rad2deg(ds.frame["yaw"]), 360.0), atol=0.005 + 1e-9
    )


def test_dataflash_writer_writes_a_normalised_wrench_as_throttle_and_rate_outputs(
    tmp_path: Path,
) -> None:
    ds = _hover("wrench_normalised")
    raw = read_dataflash(write_dataflash(ds, tmp_path / "wrench.bin"))
    assert "RCOU" not in raw.streams
    assert np.array_equal(raw.streams["CTUN"].fields["ThO"], _f32(ds.frame["u1"]))
    for field, col in zip(("ROut", "POut", "YOut"), ("u2", "u3", "u4"), strict=True):
        assert np.array_equal(raw.streams["RATE"].fields[field], _f32(ds.frame[col]))


def test_dataflash_writer_refuses_an_si_wrench(tmp_path: Path) -> None:
    with pytest.raises(SchemaError, match="wrench_si.*no ArduPilot message"):
        write_dataflash(_hover("wrench_si"), tmp_path / "si.bin")


def test_dataflash_writer_refuses_negative_time(tmp_path: Path) -> None:
    ds = _hover("motors")
    ds.frame["t"] = ds.frame["t"] - 1.0
    with pytest.raises(SchemaError, match="TimeUS is unsigned"):
        write_dataflash(ds, tmp_path / "neg.bin")


def test_dataflash_writer_subsamples_to_the_requested_rates(tmp_path: Path) -> None:
    ds = _hover("motors", rate_hz=250.0, duration_s=4.0)
    path = write_dataflash(ds, tmp_path / "rates.bin", rates_hz=ARDUPILOT_DEFAULT_RATES_HZ)
    raw = read_dataflash(path)
    for name, rate_hz in ARDUPILOT_DEFAULT_RATES_HZ.items():
        assert raw.streams[name].rate_hz() == pytest.approx(rate_hz, rel=1e-6), name


def test_dataflash_writer_rejects_rates_of_messages_not_written(tmp_path: Path) -> None:
    with pytest.raises(SchemaError, match="rates_hz names 'NKF1'"):
        write_dataflash(_hover("motors"), tmp_path / "x.bin", rates_hz={"NKF1": 10.0})
    with pytest.raises(SchemaError, match="must be positive"):
        write_dataflash(_hover("motors"), tmp_path / "x.bin", rates_hz={"ATT": 0.0})


def test_dataflash_writer_output_is_read_by_pymavlink_itself(tmp_path: Path) -> None:
    ds = _hover("motors")
    path = write_dataflash(ds, tmp_path / "hover.bin")
    with open(path, "rb") as handle:
        assert handle.read(3) == b"\xa3\x95\x80"  # FMT of FMT first
    log = DFReader.DFReader_binary(str(path), zero_time_base=True)
    first = log.recv_match(type=["ATT"])
    assert first.TimeUS == 0
    assert first.Roll == pytest.approx(np.rad2deg(ds.frame["roll"].iloc[0]), abs=1e-5)
    assert log.formats[log.name_to_id["IMU"]].instance_field == "I"
    assert log.counts[log.name_to_id["RCOU"]] == ds.n_samples
    log.close()


def test_simulate_writes_a_dataflash_log_with_its_sidecar(tmp_path: Path) -> None:
    out = tmp_path / "sim.bin"
    request = SimulateRequest(output=out, fmt="dataflash", duration_s=4.0, trajectory="hover",
                              takeoff_land=False)  # fmt: skip
    path = simulate_log(request)
    raw = read_dataflash(path)
    assert raw.streams["ATT"].rate_hz() == pytest.approx(50.0)
    assert raw.streams["XKF1"].rate_hz() == pytest.approx(25.0)
    truth = json.loads((tmp_path / "sim.bin.sim.json").read_text())
    assert "battery" in truth and "controller" in truth
