"""Write a flight in any log format sysid reads; `sysid simulate` and the fixtures use this."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sysid.dataset import FlightDataset
from sysid.errors import SysidError

LOG_FORMATS = ("csv", "ulog", "bag", "db3", "mcap", "dataflash")
# Realistic per-stream rates for logs written from a high-rate simulation (PX4 and mavros
# defaults); CSV keeps the dataset's own rate, as a motion-capture export would.
MAVROS_RATES_HZ = {
    "pose": 100.0,
    "velocity": 100.0,
    "imu": 250.0,
    "actuator_control": 250.0,
    "rc_out": 100.0,
    "battery": 10.0,
}
PX4_ROS2_RATES_HZ = {
    "odometry": 100.0,
    "actuator_motors": 250.0,
    "thrust_setpoint": 250.0,
    "torque_setpoint": 250.0,
    "battery": 10.0,
}


def write_log(
    dataset: FlightDataset,
    path: str | os.PathLike[str],
    *,
    fmt: str,
    topics: str = "mavros",
    realistic_rates: bool = False,
    params: dict[str, Any] | None = None,
    landed: np.ndarray | None = None,
) -> Path:
    """Write `dataset` as a CSV, ULog or bag at `path`, with the ground truth as a sidecar.

    ``landed`` (``(n,)`` bool ground contact, the simulator's ``~airborne``) becomes the log's
    landed state in every format that has one (ULog, DataFlash, both bag topic sets); a CSV
    export has none, as a motion-capture export has none.
    """
    from sysid.sim.simulator import write_sidecar

    path = Path(path)
    if fmt == "csv":
        from sysid.sim.csv_writer import write_csv

        return write_csv(dataset, path, params=params)
    if fmt == "ulog":
        from sysid.sim.ulog_writer import PX4_DEFAULT_RATES_HZ, write_ulog

        rates = None
        if realistic_rates:
            columns = set(dataset.frame.columns)
            written = {"vehicle_local_position", "vehicle_attitude", "vehicle_angular_velocity"}
            written |= {"sensor_combined"} if "acc_x" in columns else set()
            written |= {"battery_status"} if "vbat" in columns else set()
            written |= {
                "motors": {"actuator_motors"},
                "wrench_normalised": {"vehicle_thrust_setpoint", "vehicle_torque_setpoint"},
                "attitude_thrust": {"vehicle_attitude_setpoint", "vehicle_rates_setpoint"},
            }.get(dataset.control_kind, set())
            rates = {k: v for k, v in PX4_DEFAULT_RATES_HZ.items() if k in written}
        return write_ulog(dataset, path, rates_hz=rates, params=params, landed=landed)
    if fmt == "dataflash":
        from sysid.sim.dataflash_writer import ARDUPILOT_DEFAULT_RATES_HZ, write_dataflash

        rates = ARDUPILOT_DEFAULT_RATES_HZ if realistic_rates else None
        if rates is not None:
            columns = set(dataset.frame.columns)
            unwritten = {"IMU"} if "acc_x" not in columns else set()
            unwritten |= {"BAT"} if "vbat" not in columns else set()
            unwritten |= {"RCOU"} if dataset.control_kind != "motors" else set()
            rates = {k: v for k, v in rates.items() if k not in unwritten}
        return write_dataflash(dataset, path, rates_hz=rates, params=params, landed=landed)
    if fmt in ("bag", "db3", "mcap"):
        from sysid.sim.bag_writer import write_bag

        rates = None
        if realistic_rates:
            rates = MAVROS_RATES_HZ if topics == "mavros" else PX4_ROS2_RATES_HZ
        written = write_bag(
            dataset,
            path,
            fmt="bag1" if fmt == "bag" else fmt,
            topics=topics,
            rates_hz=rates,
            overwrite=True,
            landed=landed,
        )
        if params is not None:
            write_sidecar(params, written)
        return written
    raise SysidError(f"unknown log format {fmt!r}; use one of {', '.join(LOG_FORMATS)}")


@dataclass
class SimulateRequest:
    """What `sysid simulate` asks for."""

    output: Path
    trajectory: str = "circle"
    duration_s: float = 20.0
    vehicle: str = "generic_x"
    wind_m_s: float = 0.0
    fmt: str = "csv"
    topics: str = "mavros"
    seed: int = 0
    takeoff_land: bool = True
    motor_lag: bool = True
    noise: bool = True
    trajectory_params: dict[str, Any] = field(default_factory=dict)


def simulate_log(request: SimulateRequest) -> Path:
    """Simulate a flight and write it as a log with its ground-truth sidecar."""
    from sysid.sim.simulator import NoiseConfig, SimConfig, WindConfig, simulate

    if request.fmt not in LOG_FORMATS:
        raise SysidError(f"unknown log format {request.fmt!r}; use one of {', '.join(LOG_FORMATS)}")
    # Bags and ULogs carry streams at their own rates: simulate fast and let the writer pick.
    rate_hz = 100.0 if request.fmt == "csv" else 250.0
    config = SimConfig(
        vehicle=request.vehicle,
        trajectory=request.trajectory,
        trajectory_params=dict(request.trajectory_params),
        takeoff_land=request.takeoff_land,
        duration_s=request.duration_s,
        rate_hz=rate_hz,
        motor_lag=request.motor_lag,
        wind=WindConfig.of_speed(request.wind_m_s) if request.wind_m_s else WindConfig(),
        noise=NoiseConfig() if request.noise else NoiseConfig.zero(),
        seed=request.seed,
        flight=request.output.stem if request.output.suffix else request.output.name,
    )
    result = simulate(config)
    return write_log(
        result.dataset,
        request.output,
        fmt=request.fmt,
        topics=request.topics,
        realistic_rates=request.fmt != "csv",
        params=result.params,
        landed=~result.truth.frame["airborne"].to_numpy(dtype=bool),
    )
