from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from sysid.dataset import FlightDataset
from sysid.errors import IngestError
from sysid.frames import euler_to_quat
from sysid.ingest.rosbag import (
    _payloads_from_messages,
    bag_info,
    decode_payloads,
    inspect_bag,
    read_bag,
)
from sysid.sim.bag_writer import EPOCH_OFFSET_NS, write_bag, writer_typestore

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


# -- round trips -----------------------------------------------------------------------------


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


@pytest.mark.parametrize("compression", ["lz4", "bz2"])
def test_read_bag_reads_compressed_ros1_chunks(tmp_path: Path, compression: str) -> None:
    store = get_typestore(Stores.ROS1_NOETIC)
    msg = store.types["geometry_msgs/msg/Vector3Stamped"]
    header = store.types["std_msgs/msg/Header"]
    stamp = store.types["builtin_interfaces/msg/Time"]
    vec = store.types["geometry_msgs/msg/Vector3"]
    path = tmp_path / "c.bag"
    writer = Writer1(path)
    writer.set_compression(getattr(Writer1.CompressionFormat, compression.upper()))
    with writer:
        conn = writer.add_connection("/v", msg.__msgtype__, typestore=store)
        for i in range(50):
            m = msg(header(i, stamp(100 + i, 5), "f"), vec(float(i), 0.0, -1.0))
            writer.write(conn, (200 + i) * 10**9, store.serialize_ros1(m, msg.__msgtype__))
    stream = read_bag(path, {"/v": ["vector.x"]}).stream("/v")
    np.testing.assert_array_equal(stream.fields["vector.x"], np.arange(50.0))
    np.testing.assert_array_equal(stream.t_ns, (100 + np.arange(50)) * 10**9 + 5)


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


# -- bulk decoder ----------------------------------------------------------------------------


def _both_ways(raw: list[bytes], msgtype: str, store, *, ros1: bool) -> None:
    payloads = _payloads_from_messages((i, r) for i, r in enumerate(raw))
    from sysid.ingest.rosbag import message_fields

    paths = [p for p in message_fields(store, msgtype) if not p.endswith("[]")]
    fast, used = decode_payloads(payloads, msgtype, paths, store, ros1=ros1)
    slow, _ = decode_payloads(payloads, msgtype, paths, store, ros1=ros1, method="deserializer")
    assert used["bulk"] == len(raw)
    for path in paths:
        np.testing.assert_array_equal(fast[path], slow[path], err_msg=path)


def _random_messages(store, msgtype: str, n: int, rng) -> list:
    from sysid.sim.bag_writer import _default_message

    out = []
    for i in range(n):
        m = _default_message(store, msgtype)
        fill(m, store, msgtype, rng, i)
        out.append(m)
    return out


def fill(message, store, msgtype: str, rng, i: int) -> None:
    """Random values everywhere; strings and sequences of varying length."""
    from rosbags.interfaces import Nodetype

    for name, desc in store.fielddefs[msgtype][1]:
        kind = desc[0]
        if kind == Nodetype.BASE:
            base = desc[1][0]
            if base == "string":
                setattr(message, name, "frame" * (i % 3))
            elif base.startswith("float"):
                setattr(message, name, float(np.dtype(base).type(rng.normal())))
            elif base == "bool":
                setattr(message, name, bool(i % 2))
            else:
                info = np.iinfo(base if base != "byte" and base != "char" else "uint8")
                setattr(message, name, int(rng.integers(max(info.min, -1000), min(info.max, 1000))))
        elif kind == Nodetype.NAME:
            fill(getattr(message, name), store, desc[1], rng, i)
        else:
            (subkind, sub), count = desc[1]
            if subkind != Nodetype.BASE or sub[0] == "string":
                continue
            n = count if kind == Nodetype.ARRAY else i % 4
            values = rng.normal(size=n) * 100
            setattr(message, name, values.astype(sub[0] if sub[0] != "bool" else "u1"))


BULK_TYPES = {
    "pose_stamped": "geometry_msgs/msg/PoseStamped",
    "twist_stamped": "geometry_msgs/msg/TwistStamped",
    "imu": "sensor_msgs/msg/Imu",
    "battery_state": "sensor_msgs/msg/BatteryState",
    "actuator_control": "mavros_msgs/msg/ActuatorControl",
    "rc_out": "mavros_msgs/msg/RCOut",
    "attitude_target": "mavros_msgs/msg/AttitudeTarget",
    "vehicle_odometry": "px4_msgs/msg/VehicleOdometry",
    "actuator_motors": "px4_msgs/msg/ActuatorMotors",
    "battery_status": "px4_msgs/msg/BatteryStatus",
}


@pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "cdr"])
@pytest.mark.parametrize("key", list(BULK_TYPES))
def test_bulk_decoder_matches_deserializer_for_type(key: str, ros1: bool) -> None:
    store = writer_typestore(ros1)
    msgtype = BULK_TYPES[key]
    rng = np.random.default_rng(3)
    messages = _random_messages(store, msgtype, 12, rng)
    serialise = store.serialize_ros1 if ros1 else store.serialize_cdr
    _both_ways([bytes(serialise(m, msgtype)) for m in messages], msgtype, store, ros1=ros1)


def test_bulk_decoder_matches_deserializer_for_pose_stamped_in_a_real_bag(tmp_path: Path) -> None:
    path = write_bag(_flight(), tmp_path / "f.bag", fmt="bag1")
    fast = read_bag(path, {POSE: POSE_FIELDS}).stream(POSE)
    from rosbags.highlevel import AnyReader

    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.topic == POSE]
        msgs = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(conns)]
    np.testing.assert_array_equal(
        fast.fields["pose.orientation.w"], [m.pose.orientation.w for m in msgs]
    )


def test_decoder_falls_back_to_deserializer_for_big_endian_cdr() -> None:
    store = get_typestore(Stores.ROS2_HUMBLE)
    msgtype = "geometry_msgs/msg/Vector3"
    vec = store.types[msgtype]
    raw = [
        bytes(store.serialize_cdr(vec(1.5, 2.0, i), msgtype, little_endian=False)) for i in range(3)
    ]
    payloads = _payloads_from_messages(enumerate(raw))
    values, used = decode_payloads(payloads, msgtype, ["z"], store, ros1=False)
    assert used == {"bulk": 0, "deserializer": 3}
    np.testing.assert_array_equal(values["z"], [0.0, 1.0, 2.0])


# -- the shared rosbag2 sample ---------------------------------------------------------------


def test_inspect_bag_lists_the_shared_rosbag2_sample(shared_data: Path) -> None:
    infos = {i.name: i for i in inspect_bag(shared_data / "ros2" / "rosbag2_test")}
    assert infos["/pose"].type == "geometry_msgs/msg/PoseStamped"
    assert infos["/imu"].type == "sensor_msgs/msg/Imu"
    assert infos["/battery"].type == "sensor_msgs/msg/BatteryState"
    for name in ("/pose", "/imu", "/battery"):
        assert infos[name].count == 1565
        assert infos[name].rate_hz == pytest.approx(25.0, rel=0.01)


def test_read_bag_reads_the_shared_sample_with_humble_types_and_its_synthetic_quaternion(
    shared_data: Path,
) -> None:
    log = read_bag(shared_data / "ros2" / "rosbag2_test", {"/pose": POSE_FIELDS})
    pose = log.stream("/pose")
    assert len(pose) == 1565
    q = np.c_[[pose.fields[f"pose.orientation.{a}"] for a in "xyzw"]].T
    np.testing.assert_array_equal(np.unique(q, axis=0), [[5.0, 6.0, 7.0, 8.0]])
    assert "ros2_humble" in log.info["typestore"]
    assert "default" in log.info["typestore_reason"]
    info = bag_info(shared_data / "ros2" / "rosbag2_test", ros_distro="jazzy")
    assert info.typestore == "ros2_jazzy"
    assert "--ros-distro jazzy" in info.typestore_reason


# -- errors ----------------------------------------------------------------------------------


def test_read_bag_refuses_a_missing_path(tmp_path: Path) -> None:
    with pytest.raises(IngestError, match=r"no such bag file or folder"):
        read_bag(tmp_path / "nope.bag", {})


@pytest.mark.parametrize("name", ["flight.bag", "flight.mcap"])
def test_read_bag_refuses_a_truncated_bag(tmp_path: Path, name: str) -> None:
    path = write_bag(_flight(), tmp_path / name, fmt="bag1" if name.endswith("bag") else "mcap")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(IngestError, match=r"truncated or corrupt.*recover"):
        read_bag(path, {POSE: ["pose.position.x"]})


def test_read_bag_refuses_a_corrupt_db3(tmp_path: Path) -> None:
    path = tmp_path / "bad.db3"
    path.write_bytes(b"not a database" * 100)
    with pytest.raises(IngestError, match=r"bad.db3: bag is truncated or corrupt"):
        read_bag(path, {POSE: ["pose.position.x"]})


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


def _custom_type_db3(tmp_path: Path) -> tuple[Path, Path]:
    """A .db3 of a custom type whose definition is then removed, as older rosbag2 wrote."""
    text = "std_msgs/Header header\nfloat32 level\n"
    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg(text, "my_pkg/msg/Level"))
    msg = store.types["my_pkg/msg/Level"]
    header, stamp = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    path = tmp_path / "old"
    with Writer2(path, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        conn = writer.add_connection("/level", "my_pkg/msg/Level", typestore=store)
        for i in range(4):
            m = msg(header(stamp(1 + i, 0), ""), 0.5 * i)
            writer.write(conn, (1 + i) * 10**9, store.serialize_cdr(m, "my_pkg/msg/Level"))
    con = sqlite3.connect(path / "old.db3")
    con.execute("DELETE FROM message_definitions")
    con.commit()
    con.close()
    msg_dir = tmp_path / "msgs"
    (msg_dir / "my_pkg" / "msg").mkdir(parents=True)
    (msg_dir / "my_pkg" / "msg" / "Level.msg").write_text(text)
    return path, msg_dir


def test_read_bag_names_both_options_when_a_definition_is_missing(tmp_path: Path) -> None:
    path, _ = _custom_type_db3(tmp_path)
    with pytest.raises(IngestError, match=r"'my_pkg/msg/Level'.*--ros-distro.*--msg-dir"):
        read_bag(path, {"/level": ["level"]})


def test_read_bag_reads_custom_types_from_msg_dir(tmp_path: Path) -> None:
    path, msg_dir = _custom_type_db3(tmp_path)
    log = read_bag(path, {"/level": ["level"]}, msg_dir=msg_dir)
    np.testing.assert_array_equal(log.stream("/level").fields["level"], [0.0, 0.5, 1.0, 1.5])
    assert log.info["type_sources"]["my_pkg/msg/Level"] == "msg_dir"
    assert log.info["type_sources"]["std_msgs/msg/Header"] == "ros2_humble"


def test_read_bag_refuses_an_unknown_ros_distro(written) -> None:
    path, _, _ = written
    with pytest.raises(IngestError, match=r"--ros-distro 'hoary' is unknown; use one of .*humble"):
        read_bag(path, {POSE: ["pose.position.x"]}, ros_distro="hoary")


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
