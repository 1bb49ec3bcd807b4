"""`sysid.readers.rosbag.ros1`: the ROS1 .bag reader (compressed chunks)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.typesys import Stores, get_typestore

from sysid.readers.rosbag import (
    read_bag,
)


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
