"""Bags written by the simulator for the bag-reader tests (``tests/ingest/test_rosbag_*.py``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sysid.dataset import FlightDataset
from sysid.frames import euler_to_quat
from sysid.sim.bag_writer import write_bag

POSE = "/mavros/local_position/pose"


IMU = "/mavros/imu/data"


ACT = "/mavros/target_actuator_control"


RC = "/mavros/rc/out"


POSE_FIELDS = [
    "pose.position.x",
    "pose.position.y",
    "pose.position.z",
    "pose.orientation.w",
    "pose.orientation.x",
    "pose.orientation.y",
    "pose.orientation.z",
]


def _flight(n: int = 200, rate_hz: float = 100.0, kind: str = "wrench_normalised") -> FlightDataset:
    rng = np.random.default_rng(7)
    t = np.arange(n) / rate_hz
    rpy = np.c_[0.1 * np.sin(t), 0.2 * np.cos(t), 0.5 * t]
    cols = {"t": t, "x": np.sin(t), "y": 2 * np.cos(t), "z": -1.0 - 0.1 * t}
    cols |= {"vx": np.cos(t), "vy": -2 * np.sin(t), "vz": np.full(n, -0.1)}
    cols |= dict(zip(("roll", "pitch", "yaw"), rpy.T, strict=True))
    cols |= dict(zip(("qw", "qx", "qy", "qz"), euler_to_quat(rpy).T, strict=True))
    cols |= dict(zip(("wx", "wy", "wz"), rng.normal(0, 0.3, (3, n)), strict=True))
    cols |= dict(zip(("acc_x", "acc_y", "acc_z"), rng.normal(0, 1, (3, n)), strict=True))
    cols["vbat"] = 16.0 - 0.01 * t
    if kind == "motors":
        columns = ["m1", "m2", "m3", "m4"]
        cols |= dict(zip(columns, rng.uniform(0.2, 0.8, (4, n)), strict=True))
        controls = {"kind": kind, "columns": columns, "unit": "1", "range": [0.0, 1.0]}
    else:
        columns = ["u1", "u2", "u3", "u4"]
        cols |= dict(zip(columns, rng.uniform(-0.5, 0.9, (4, n)), strict=True))
        controls = {"kind": kind, "columns": columns, "unit": "1", "range": [0.0, 1.0]}
    return FlightDataset(pd.DataFrame(cols), {"controls": controls, "flight": "test"})


BAG_PATHS = {
    "bag1": "flight.bag",
    "db3": "flight_db3",
    "mcap": "flight_mcap",
    "db3-file": "flight.db3",
    "mcap-file": "flight.mcap",
}


@pytest.fixture(params=list(BAG_PATHS))
def written(request: pytest.FixtureRequest, tmp_path: Path) -> tuple[Path, str, FlightDataset]:
    ds = _flight()
    fmt = request.param.split("-")[0]
    path = write_bag(ds, tmp_path / BAG_PATHS[request.param], fmt=fmt)
    return path, fmt, ds
