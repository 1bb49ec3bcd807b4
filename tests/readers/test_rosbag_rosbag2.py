"""`sysid.readers.rosbag.rosbag2`: ROS2 bags (the shared rosbag2 sample, a corrupt .db3)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import real_log
from rosbag_bags import POSE, POSE_FIELDS

from sysid.errors import IngestError
from sysid.readers.rosbag import (
    bag_info,
    inspect_bag,
    read_bag,
)


def test_inspect_bag_lists_the_shared_rosbag2_sample() -> None:
    infos = {i.name: i for i in inspect_bag(real_log("ros2/rosbag2_test"))}
    assert infos["/pose"].type == "geometry_msgs/msg/PoseStamped"
    assert infos["/imu"].type == "sensor_msgs/msg/Imu"
    assert infos["/battery"].type == "sensor_msgs/msg/BatteryState"
    for name in ("/pose", "/imu", "/battery"):
        assert infos[name].count == 1565
        assert infos[name].rate_hz == pytest.approx(25.0, rel=0.01)


def test_read_bag_reads_the_shared_sample_with_humble_types_and_its_synthetic_quaternion() -> None:
    bag = real_log("ros2/rosbag2_test")
    log = read_bag(bag, {"/pose": POSE_FIELDS})
    pose = log.stream("/pose")
    assert len(pose) == 1565
    q = np.c_[[pose.fields[f"pose.orientation.{a}"] for a in "xyzw"]].T
    np.testing.assert_array_equal(np.unique(q, axis=0), [[5.0, 6.0, 7.0, 8.0]])
    assert "ros2_humble" in log.info["typestore"]
    assert "default" in log.info["typestore_reason"]
    info = bag_info(bag, ros_distro="jazzy")
    assert info.typestore == "ros2_jazzy"
    assert "--ros-distro jazzy" in info.typestore_reason


def test_read_bag_refuses_a_corrupt_db3(tmp_path: Path) -> None:
    path = tmp_path / "bad.db3"
    path.write_bytes(b"not a database" * 100)
    with pytest.raises(IngestError, match=r"bad.db3: bag is truncated or corrupt"):
        read_bag(path, {POSE: ["pose.position.x"]})
