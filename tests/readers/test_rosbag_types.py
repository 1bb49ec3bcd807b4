"""`sysid.readers.rosbag.types`: message definitions from --msg-dir and --ros-distro."""

# The shared `written` fixture is imported from rosbag_bags; the tests taking it as an
# argument are not redefinitions.
# ruff: noqa: F811

from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np
import pytest
from rosbag_bags import (
    POSE,
    written,  # noqa: F401  (a fixture: pytest finds it here)
)
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from sysid.errors import IngestError
from sysid.readers.rosbag import (
    read_bag,
)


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
