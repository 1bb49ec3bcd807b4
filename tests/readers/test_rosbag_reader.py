"""`sysid.readers.rosbag.reader`: reading and inspecting bags of every format, topic
selection, publishers, clocks and the errors that name the way out."""

# The shared `written` fixture is imported from rosbag_bags; the tests taking it as an
# argument are not redefinitions.
# ruff: noqa: F811

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from rosbag_bags import (
    ACT,
    IMU,
    POSE,
    POSE_FIELDS,
    RC,
    _flight,
    written,  # noqa: F401  (a fixture: pytest finds it here)
)
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

from sysid.errors import IngestError
from sysid.readers.rosbag import (
    inspect_bag,
    read_bag,
)
from sysid.sim.bag_writer import EPOCH_OFFSET_NS, write_bag


def test_read_bag_round_trips_mavros_topics_with_exact_header_stamps(written) -> None:
    path, fmt, ds = written
    log = read_bag(path, {POSE: POSE_FIELDS, ACT: ["controls[3]", "controls[0]"]})
    assert log.format == fmt
    pose = log.stream(POSE)
    expected_ns = EPOCH_OFFSET_NS + np.round(ds.t_s * 1e9).astype(np.int64)
    np.testing.assert_array_equal(pose.t_ns, expected_ns)
    assert pose.time_source == "header"
    # ENU position of the NED dataset, float64 as stored
    np.testing.assert_array_equal(pose.fields["pose.position.x"], ds.frame["y"].to_numpy())
    np.testing.assert_array_equal(pose.fields["pose.position.y"], ds.frame["x"].to_numpy())
    np.testing.assert_array_equal(pose.fields["pose.position.z"], -ds.frame["z"].to_numpy())
    act = log.stream(ACT)
    np.testing.assert_array_equal(
        act.fields["controls[3]"], ds.frame["u1"].to_numpy().astype(np.float32)
    )
    assert log.info["topics"][POSE]["decoded"] == {"bulk": len(ds.frame), "deserializer": 0}
    assert log.info["topics"][POSE]["time_source"] == "header"


def test_read_bag_gives_px4_timestamps_in_microseconds_and_receive_times(tmp_path: Path) -> None:
    ds = _flight(kind="motors")
    path = write_bag(ds, tmp_path / "px4", fmt="mcap", topics="px4_ros2")
    log = read_bag(
        path,
        {
            "/fmu/out/vehicle_odometry": ["timestamp", "position[2]", "q[0]"],
            "/fmu/out/actuator_motors": ["control[0]", "control[4]"],
        },
    )
    odom = log.stream("/fmu/out/vehicle_odometry")
    assert odom.time_source == "receive"
    np.testing.assert_array_equal(odom.fields["timestamp"], np.round(ds.t_s * 1e6))
    np.testing.assert_array_equal(odom.t_ns, EPOCH_OFFSET_NS + np.round(ds.t_s * 1e9))
    np.testing.assert_array_equal(
        odom.fields["position[2]"], ds.frame["z"].to_numpy().astype(np.float32)
    )
    motors = log.stream("/fmu/out/actuator_motors")
    np.testing.assert_array_equal(
        motors.fields["control[0]"], ds.frame["m1"].to_numpy().astype(np.float32)
    )
    assert np.isnan(motors.fields["control[4]"]).all()  # unused outputs are NaN in PX4


def test_inspect_bag_lists_topics_types_counts_rates_and_fields(tmp_path: Path) -> None:
    path = write_bag(_flight(kind="motors"), tmp_path / "f.bag", fmt="bag1", rates_hz={"pose": 50})
    infos = {i.name: i for i in inspect_bag(path)}
    assert infos[POSE].type == "geometry_msgs/msg/PoseStamped"
    assert infos[POSE].count == 100
    assert infos[POSE].rate_hz == pytest.approx(50.0)
    assert infos[IMU].rate_hz == pytest.approx(100.0)
    assert "pose.orientation.w" in infos[POSE].fields
    assert infos[RC].fields == ("channels[0]", "channels[1]", "channels[2]", "channels[3]")


def test_read_bag_prefixes_topics_with_namespace_and_keeps_given_names(tmp_path: Path) -> None:
    store = get_typestore(Stores.ROS2_HUMBLE)
    msg = store.types["std_msgs/msg/Float64"]
    path = tmp_path / "ns"
    with Writer2(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection("/uav1/value", msg.__msgtype__, typestore=store)
        for i in range(5):
            writer.write(conn, i * 10**8, store.serialize_cdr(msg(float(i)), msg.__msgtype__))
    log = read_bag(path, {"/value": ["data"]}, namespace="/uav1")
    assert log.stream("/value").time_source == "receive"
    np.testing.assert_array_equal(log.stream("/value").fields["data"], np.arange(5.0))
    assert log.info["topics"]["/value"]["topic"] == "/uav1/value"
    # a name already under the namespace is not prefixed twice
    assert "/uav1/value" in read_bag(path, {"/uav1/value": ["data"]}, namespace="uav1").streams


def test_read_bag_with_missing_skip_lists_what_it_left_out(written) -> None:
    path, _, _ = written
    log = read_bag(path, {POSE: ["pose.position.x"], "/nope": ["x"]}, missing="skip")
    assert list(log.streams) == [POSE]
    assert "no topic /nope" in log.info["skipped"]["/nope"]


def test_read_bag_refuses_a_missing_path(tmp_path: Path) -> None:
    with pytest.raises(IngestError, match=r"no such bag file or folder"):
        read_bag(tmp_path / "nope.bag", {})


@pytest.mark.parametrize("name", ["flight.bag", "flight.mcap"])
def test_read_bag_refuses_a_truncated_bag(tmp_path: Path, name: str) -> None:
    path = write_bag(_flight(), tmp_path / name, fmt="bag1" if name.endswith("bag") else "mcap")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(IngestError, match=r"truncated or corrupt.*recover") as raised:
        read_bag(path, {POSE: ["pose.position.x"]})
    message = str(raised.value)  # said once, not nested in itself
    assert message.count("truncated or corrupt") == 1 and message.count("may recover") == 1


def test_read_bag_names_the_topics_a_bag_has_when_one_is_absent(written) -> None:
    path, _, _ = written
    with pytest.raises(IngestError, match=r"no topic /nope; it has .*/mavros/imu/data"):
        read_bag(path, {"/nope": ["x"]})


def test_read_bag_refuses_a_topic_of_another_type_than_expected(written) -> None:
    path, _, _ = written
    with pytest.raises(IngestError, match=r"is geometry_msgs/msg/PoseStamped, but the profile"):
        read_bag(path, {POSE: ["pose.position.x"]}, expected_types={POSE: "nav_msgs/Odometry"})


def test_read_bag_names_the_fields_of_a_topic_when_one_is_unknown(written) -> None:
    path, _, _ = written
    with pytest.raises(IngestError, match=r"no numeric field pose.nope; its fields are pose"):
        read_bag(path, {POSE: ["pose.nope"]})


def _ros1_two_publishers(path: Path, *, second_type: str, offset_s: float) -> Path:
    store = get_typestore(Stores.ROS1_NOETIC)
    header = store.types["std_msgs/msg/Header"]
    stamp = store.types["builtin_interfaces/msg/Time"]
    with Writer1(path) as writer:
        a = writer.add_connection(
            "/v", "geometry_msgs/msg/Vector3Stamped", typestore=store, callerid="/a"
        )
        b = writer.add_connection("/v", second_type, typestore=store, callerid="/b")
        vec = store.types["geometry_msgs/msg/Vector3Stamped"]
        inner = store.types["geometry_msgs/msg/Vector3"]
        for i in range(10):
            m = vec(header(i, stamp(10 + i, 0), ""), inner(1.0, 2.0, 3.0))
            writer.write(a, (10 + i) * 10**9, store.serialize_ros1(m, vec.__msgtype__))
        for i in range(10):
            t = 10 + offset_s + i
            if second_type == vec.__msgtype__:
                m = vec(header(i, stamp(int(t), 0), ""), inner(4.0, 5.0, 6.0))
            else:
                m = store.types[second_type](header(i, stamp(int(t), 0), ""), inner(4.0, 5.0, 6.0))
            writer.write(b, int(t * 10**9), store.serialize_ros1(m, second_type))
    return path


def test_read_bag_refuses_two_publishers_of_different_types_on_one_topic(tmp_path: Path) -> None:
    path = _ros1_two_publishers(
        tmp_path / "two.bag", second_type="geometry_msgs/msg/PointStamped", offset_s=0.5
    )
    with pytest.raises(IngestError, match=r"topic /v has publishers of different types"):
        read_bag(path, {"/v": ["header.seq"]})


def test_read_bag_refuses_two_publishers_whose_messages_interleave(tmp_path: Path) -> None:
    path = _ros1_two_publishers(
        tmp_path / "two.bag", second_type="geometry_msgs/msg/Vector3Stamped", offset_s=0.5
    )
    with pytest.raises(IngestError, match=r"2 publishers \(/a and /b\) whose messages overlap"):
        read_bag(path, {"/v": ["vector.x"]})


def test_read_bag_merges_publishers_one_after_the_other_with_a_warning(tmp_path: Path) -> None:
    path = _ros1_two_publishers(
        tmp_path / "two.bag", second_type="geometry_msgs/msg/Vector3Stamped", offset_s=20
    )
    log = read_bag(path, {"/v": ["vector.x"]})
    np.testing.assert_array_equal(log.stream("/v").fields["vector.x"], [1.0] * 10 + [4.0] * 10)
    assert any("2 connections" in w and "merged" in w for w in log.warnings)


def test_read_bag_refuses_a_clock_that_jumps_backwards(tmp_path: Path) -> None:
    store = get_typestore(Stores.ROS2_HUMBLE)
    msgtype = "geometry_msgs/msg/PointStamped"
    msg, header = store.types[msgtype], store.types["std_msgs/msg/Header"]
    stamp, point = (
        store.types["builtin_interfaces/msg/Time"],
        store.types["geometry_msgs/msg/Point"],
    )
    path = tmp_path / "jump"
    with Writer2(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection("/p", msgtype, typestore=store)
        for i, sec in enumerate([100, 101, 102, 50, 51]):
            m = msg(header(stamp(sec, 0), "map"), point(0.0, 0.0, 0.0))
            writer.write(conn, (200 + i) * 10**9, store.serialize_cdr(m, msgtype))
    with pytest.raises(IngestError, match=r"topic /p: the header clock jumps backwards .*50\.0"):
        read_bag(path, {"/p": ["point.x"]})


def test_read_bag_uses_receive_times_where_header_stamps_are_zero(tmp_path: Path) -> None:
    store = get_typestore(Stores.ROS2_HUMBLE)
    msgtype = "geometry_msgs/msg/PointStamped"
    msg, header = store.types[msgtype], store.types["std_msgs/msg/Header"]
    stamp, point = (
        store.types["builtin_interfaces/msg/Time"],
        store.types["geometry_msgs/msg/Point"],
    )
    path = tmp_path / "zero.mcap"
    folder = tmp_path / "zero"
    with Writer2(folder, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection("/p", msgtype, typestore=store)
        for i in range(3):
            m = msg(header(stamp(0, 0), ""), point(float(i), 0.0, 0.0))
            writer.write(conn, (7 + i) * 10**9, store.serialize_cdr(m, msgtype))
    shutil.move(folder / "zero.mcap", path)
    stream = read_bag(path, {"/p": ["point.x"]}).stream("/p")
    assert stream.time_source == "receive"
    np.testing.assert_array_equal(stream.t_ns, [7 * 10**9, 8 * 10**9, 9 * 10**9])
