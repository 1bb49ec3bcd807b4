"""`sysid.readers.rosbag.decode`: the bulk decoder against rosbags' deserializer."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rosbag_bags import POSE, POSE_FIELDS, _flight
from rosbags.typesys import Stores, get_typestore

from sysid.readers.rosbag import (
    _payloads_from_messages,
    decode_payloads,
    read_bag,
)
from sysid.sim.bag_writer import write_bag, writer_typestore


def _both_ways(raw: list[bytes], msgtype: str, store, *, ros1: bool) -> None:
    payloads = _payloads_from_messages((i, r) for i, r in enumerate(raw))
    from sysid.readers.rosbag import message_fields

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
