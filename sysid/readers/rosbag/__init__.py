"""ROS1 ``.bag`` and ROS2 ``.db3`` / ``.mcap`` bags at the raw-stream level, through rosbags.

What it does, in order:

1. Find the format (``bag1``, ``db3``, ``mcap``) from the path: a ``.bag`` file, a ``.db3`` or
   ``.mcap`` file, or a rosbag2 folder holding ``metadata.yaml``.
2. List the connections (topic, type, message definition) with rosbags, or with the small ROS1
   index parser (`ros1`), which reads the bag index with numpy instead of one Python object per
   message.
3. Build one typestore for the types it needs: definitions carried by the bag (ROS1 connection
   headers, MCAP schemas, newer rosbag2 metadata) first, then ``msg_dir`` (``<pkg>/msg/*.msg``),
   then the definitions bundled with sysid (``sysid/readers/msgs``: mavros_msgs, px4_msgs), then
   the standard types of a ROS distribution (``ros_distro``, else the bag's metadata, else ROS2
   Humble; ROS1 Noetic for ``.bag``). `RawLog.info` records which source gave each type.
4. Pull the raw payloads of the wanted topics only, as ``(n, length)`` byte matrices grouped by
   payload length, straight from the file (ROS1 and MCAP: from the chunk indexes, vectorised;
   ``.db3``: one SQL query per topic).
5. Decode in bulk: for every group of messages with the same length, walk the message
   definition to find each field's byte offset (CDR: aligned relative to the payload after the
   4-byte encapsulation header; ROS1: packed) and view the matrix as a numpy structured array.
   Strings and sequences make the layout variable: the walk reads their lengths for the whole
   group and splits it where they differ. Messages whose layout cannot be pinned down, or whose
   walk does not end exactly at the payload length, go through rosbags' deserializer instead;
   both give identical float64 values.

Times are int64 nanoseconds. A stream's times are its header stamps where the message has a
``std_msgs/Header`` whose stamps are all set, else the bag's receive (log) times. Messages without
a header (px4_msgs) carry their own ``timestamp`` field in microseconds of the autopilot's clock:
ask for it as a field; the stream's times stay the receive times.

Publishers: connections of one topic with different types are refused. Connections of the same
type are merged when they are the same publisher (same caller id) or when their time ranges do
not overlap (a node restarted, a split bag); a warning says so. Two publishers whose messages
overlap in time would interleave two sources into one stream: refused, naming both.

The package splits the reader per format, as rosbags splits its storages: `ros1` (ROS1
``.bag``), `rosbag2` (sqlite3 ``.db3`` and ``.mcap``), `types` (typestore choice, bundled and
``--msg-dir`` types), `decode` (field layouts and payload decoding), `payloads` (records
shared by the readers) and `reader` (detection, topic selection, `read_bag`, `bag_info`).
This module is the facade: import from ``sysid.readers.rosbag``.
"""

from __future__ import annotations

# Private names kept importable for the simulator's bag writer (sysid/sim/bag_writer.py),
# which lays out messages with the reader's own tables, and for the tests.
from sysid.readers.rosbag.decode import _BASE_DTYPES as _BASE_DTYPES
from sysid.readers.rosbag.decode import _layouts as _layouts
from sysid.readers.rosbag.decode import _locate_field as _locate_field
from sysid.readers.rosbag.decode import _ops as _ops
from sysid.readers.rosbag.decode import _parse_path as _parse_path
from sysid.readers.rosbag.decode import check_field_paths, decode_payloads, message_fields
from sysid.readers.rosbag.payloads import FORMATS
from sysid.readers.rosbag.payloads import _Payloads as _Payloads
from sysid.readers.rosbag.payloads import _payloads_from_messages as _payloads_from_messages
from sysid.readers.rosbag.reader import BagInfo, bag_info, detect_format, inspect_bag, read_bag
from sysid.readers.rosbag.types import (
    BUNDLED_MSG_DIR,
    DEFAULT_ROS1_DISTRO,
    DEFAULT_ROS2_DISTRO,
    DISTROS,
    HEADER_TYPE,
    bundled_types,
    resolve_distro,
)

__all__ = [
    "BUNDLED_MSG_DIR",
    "DEFAULT_ROS1_DISTRO",
    "DEFAULT_ROS2_DISTRO",
    "DISTROS",
    "FORMATS",
    "HEADER_TYPE",
    "BagInfo",
    "bag_info",
    "bundled_types",
    "check_field_paths",
    "decode_payloads",
    "detect_format",
    "inspect_bag",
    "message_fields",
    "read_bag",
    "resolve_distro",
]
