from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from rosbags.highlevel import AnyReader

from sysid.dataset import FlightDataset
from sysid.errors import SysidError
from sysid.frames import attitude_to_ned_frd, euler_to_quat, quat_to_euler
from sysid.sim.bag_writer import EPOCH_OFFSET_NS, write_bag


def _flight(
    n: int = 100, rate_hz: float = 100.0, kind: str = "wrench_normalised", yaw: float = 0.0
) -> FlightDataset:
    rng = np.random.default_rng(11)
    t = np.arange(n) / rate_hz
    rpy = np.c_[np.zeros(n), np.zeros(n), np.full(n, yaw)]
    cols = {"t": t, "x": np.full(n, 1.0), "y": np.full(n, 2.0), "z": np.full(n, -3.0)}
    cols |= {"vx": np.full(n, 0.5), "vy": np.zeros(n), "vz": np.zeros(n)}
    cols |= dict(zip(("roll", "pitch", "yaw"), rpy.T, strict=True))
    cols |= dict(zip(("qw", "qx", "qy", "qz"), euler_to_quat(rpy).T, strict=True))
    cols |= {"wx": np.full(n, 0.1), "wy": np.full(n, 0.2), "wz": np.full(n, 0.3)}
    if kind == "motors":
        columns = ["m1", "m2", "m3", "m4"]
        cols |= dict(zip(columns, rng.uniform(0, 1, (4, n)), strict=True))
        cols["m1"][0] = 0.5
        controls = {"kind": kind, "columns": columns, "unit": "1", "range": [0.0, 1.0]}
    else:
        columns = ["u1", "u2", "u3", "u4"]
        cols |= dict(zip(columns, rng.uniform(-1, 1, (4, n)), strict=True))
        controls = {"kind": kind, "columns": columns, "unit": "1", "range": [0.0, 1.0]}
    return FlightDataset(pd.DataFrame(cols), {"controls": controls, "flight": "w"})


def _messages(path: Path, topic: str) -> list:
    """Every message of a topic, deserialized by rosbags from the bag's own definitions."""
    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        return [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(conns)]


@pytest.mark.parametrize("fmt,name", [("bag1", "f.bag"), ("db3", "f"), ("mcap", "f")])
def test_write_bag_embeds_definitions_so_rosbags_reads_custom_types_alone(
    tmp_path: Path, fmt: str, name: str
) -> None:
    ds = _flight()
    path = write_bag(ds, tmp_path / name, fmt=fmt)
    controls = _messages(path, "/mavros/target_actuator_control")  # no typestore given
    assert len(controls) == ds.n_samples
    np.testing.assert_array_equal(
        [m.controls[3] for m in controls], ds.frame["u1"].to_numpy().astype(np.float32)
    )
    np.testing.assert_array_equal(
        [m.controls[0] for m in controls], ds.frame["u2"].to_numpy().astype(np.float32)
    )


def test_write_bag_stamps_headers_with_dataset_time_plus_the_epoch(tmp_path: Path) -> None:
    ds = _flight()
    path = write_bag(ds, tmp_path / "f.bag")
    poses = _messages(path, "/mavros/local_position/pose")
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in poses]
    np.testing.assert_array_equal(stamps, EPOCH_OFFSET_NS + np.round(ds.t_s * 1e9))
    assert poses[0].header.frame_id == "map"


def test_write_bag_converts_ned_frd_to_enu_flu_for_mavros(tmp_path: Path) -> None:
    ds = _flight(yaw=0.0)  # facing north in NED
    path = write_bag(ds, tmp_path / "f.mcap", fmt="mcap")
    pose = _messages(path, "/mavros/local_position/pose")[0].pose
    assert (pose.position.x, pose.position.y, pose.position.z) == (2.0, 1.0, 3.0)
    q = np.array([[pose.orientation.w, pose.orientation.x, pose.orientation.y, pose.orientation.z]])
    # north is +y in ENU: a FLU body facing north has yaw +90 degrees
    np.testing.assert_allclose(quat_to_euler(q)[0], [0.0, 0.0, np.pi / 2], atol=1e-12)
    np.testing.assert_allclose(
        attitude_to_ned_frd(q, "enu", "flu"), ds.columns(["qw", "qx", "qy", "qz"])[:1], atol=1e-12
    )
    twist = _messages(path, "/mavros/local_position/velocity_local")[0].twist
    assert (twist.linear.x, twist.linear.y, twist.linear.z) == (0.0, 0.5, -0.0)
    assert (twist.angular.x, twist.angular.y, twist.angular.z) == (0.1, -0.2, -0.3)
    imu = _messages(path, "/mavros/imu/data")[0]
    # hovering still: the specific force points up the body, +z in FLU
    assert imu.linear_acceleration.z == pytest.approx(9.80665)


def test_write_bag_maps_motor_commands_to_pwm_on_rc_out(tmp_path: Path) -> None:
    ds = _flight(kind="motors")
    path = write_bag(ds, tmp_path / "f.bag")
    rc = _messages(path, "/mavros/rc/out")
    assert rc[0].channels.tolist()[0] == 1500
    expected = np.round(1000 + 1000 * ds.columns(["m1", "m2", "m3", "m4"]))
    np.testing.assert_array_equal([m.channels for m in rc], expected)


def test_write_bag_writes_px4_setpoints_with_thrust_along_minus_z(tmp_path: Path) -> None:
    ds = _flight()
    path = write_bag(ds, tmp_path / "px4", fmt="db3", topics="px4_ros2")
    thrust = _messages(path, "/fmu/out/vehicle_thrust_setpoint")
    torque = _messages(path, "/fmu/out/vehicle_torque_setpoint")
    np.testing.assert_array_equal(
        [m.xyz[2] for m in thrust], (-ds.frame["u1"].to_numpy()).astype(np.float32)
    )
    np.testing.assert_array_equal(
        [m.xyz[1] for m in torque], ds.frame["u3"].to_numpy().astype(np.float32)
    )
    np.testing.assert_array_equal([m.timestamp for m in thrust], np.round(ds.t_s * 1e6))
    odom = _messages(path, "/fmu/out/vehicle_odometry")[0]
    np.testing.assert_array_equal(odom.position, np.float32([1.0, 2.0, -3.0]))
    assert odom.pose_frame == 1


def test_write_bag_selects_samples_at_the_rates_asked(tmp_path: Path) -> None:
    ds = _flight(n=500, rate_hz=250.0)
    path = write_bag(ds, tmp_path / "f.bag", rates_hz={"pose": 50.0, "imu": 125.0})
    assert len(_messages(path, "/mavros/local_position/pose")) == 100
    assert len(_messages(path, "/mavros/imu/data")) == 250
    assert len(_messages(path, "/mavros/target_actuator_control")) == 500


def test_write_bag_leaves_no_temporary_files_and_refuses_to_overwrite(tmp_path: Path) -> None:
    ds = _flight()
    write_bag(ds, tmp_path / "f", fmt="mcap")
    write_bag(ds, tmp_path / "g.db3", fmt="db3")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f", "g.db3"]
    assert sorted(p.name for p in (tmp_path / "f").iterdir()) == ["f.mcap", "metadata.yaml"]
    with pytest.raises(SysidError, match=r"f exists; remove it or pass overwrite=True"):
        write_bag(ds, tmp_path / "f", fmt="mcap")
    write_bag(ds, tmp_path / "f", fmt="db3", overwrite=True)
    assert sorted(p.name for p in (tmp_path / "f").iterdir()) == ["f.db3", "metadata.yaml"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f", "g.db3"]


def test_write_bag_refuses_unknown_formats_topics_and_rate_keys(tmp_path: Path) -> None:
    ds = _flight()
    with pytest.raises(SysidError, match=r"bag format 'ulog' is unknown"):
        write_bag(ds, tmp_path / "a", fmt="ulog")
    with pytest.raises(SysidError, match=r"topic set 'dji' is unknown"):
        write_bag(ds, tmp_path / "a", topics="dji")
    with pytest.raises(SysidError, match=r"unknown topic key\(s\) odometry for mavros"):
        write_bag(ds, tmp_path / "a.bag", rates_hz={"odometry": 10})
    assert not list(tmp_path.iterdir())
