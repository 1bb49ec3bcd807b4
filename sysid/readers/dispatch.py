"""One `read_log` facade over the per-format readers, and format detection."""

from __future__ import annotations

import os
from collections.abc import Collection, Mapping
from pathlib import Path
from typing import Any

from sysid.errors import IngestError
from sysid.readers.streams import RawLog, StreamInfo

# Formats in the order `ALL_READERS` tests them; each name is a `RawLog.format`.
ALL_READERS = ("csv", "ulog", "bag1", "db3", "mcap", "dataflash")
SUFFIX_FORMAT = {
    ".csv": "csv",
    ".ulg": "ulog",
    ".bag": "bag1",
    ".db3": "db3",
    ".mcap": "mcap",
    ".bin": "dataflash",
}
MAGIC_FORMAT = (
    (b"ULog\x01\x12\x35", "ulog"),
    (b"#ROSBAG V2.0", "bag1"),
    (b"\x89MCAP", "mcap"),
    (b"SQLite format 3\x00", "db3"),
    (b"\xa3\x95\x80", "dataflash"),  # a DataFlash log starts with an FMT record
)


def detect_format(path: str | os.PathLike[str]) -> str:
    """The log format of `path`, from its suffix, its first bytes, or a bag folder's files."""
    path = Path(path)
    if path.is_dir():
        if (path / "metadata.yaml").exists():
            storage = {p.suffix for p in path.iterdir()}
            return "mcap" if ".mcap" in storage else "db3"
        raise IngestError(
            f"{path}: a folder, but not a ROS2 bag (no metadata.yaml); pass the log file itself"
        )
    if not path.exists():
        raise IngestError(f"{path}: no such file")
    if path.suffix.lower() in SUFFIX_FORMAT:
        return SUFFIX_FORMAT[path.suffix.lower()]
    if path.name.lower().endswith(".csv.gz"):
        return "csv"  # a gzip-compressed CSV (the shipped NanoBench flights, fixtures/real)
    with open(path, "rb") as handle:
        head = handle.read(16)
    for magic, fmt in MAGIC_FORMAT:
        if head.startswith(magic):
            return fmt
    raise IngestError(
        f"{path}: unknown log format; sysid reads .csv (or .csv.gz), .ulg, .bag, .db3, .mcap, "
        ".bin (ArduPilot DataFlash) and ROS2 bag folders"
    )


def read_log(
    path: str | os.PathLike[str],
    *,
    wanted: Mapping[str, Collection[str]] | None = None,
    time_column: str = "t",
    time_unit: str = "s",
    ros_options: Mapping[str, Any] | None = None,
    expected_types: Mapping[str, str] | None = None,
) -> RawLog:
    """Read the wanted streams and fields of any supported log.

    Streams of `wanted` that a log lacks are left out, not an error: a profile asks for every
    alternative, and the mapping stage says which signal is missing.
    """
    fmt = detect_format(path)
    if fmt == "csv":
        from sysid.readers.csv import read_csv_log

        columns = set().union(*wanted.values()) if wanted else None
        return read_csv_log(path, time_column=time_column, time_unit=time_unit, columns=columns)
    if fmt == "ulog":
        from sysid.readers.ulog import read_ulog

        return read_ulog(path, wanted, missing="skip")
    if fmt == "dataflash":
        from sysid.readers.dataflash import read_dataflash

        return read_dataflash(path, wanted, missing="skip")
    from sysid.readers.rosbag import read_bag

    return read_bag(
        path, wanted, missing="skip", expected_types=expected_types, **dict(ros_options or {})
    )


def inspect_log(
    path: str | os.PathLike[str],
    *,
    time_column: str = "t",
    ros_options: Mapping[str, Any] | None = None,
) -> list[StreamInfo]:
    fmt = detect_format(path)
    if fmt == "csv":
        from sysid.readers.csv import inspect_csv

        return inspect_csv(path, time_column=time_column)
    if fmt == "ulog":
        from sysid.readers.ulog import inspect_ulog

        return inspect_ulog(path)
    if fmt == "dataflash":
        from sysid.readers.dataflash import inspect_dataflash

        return inspect_dataflash(path)
    from sysid.readers.rosbag import inspect_bag

    options = {k: v for k, v in dict(ros_options or {}).items() if k != "namespace"}
    return inspect_bag(path, **options)
