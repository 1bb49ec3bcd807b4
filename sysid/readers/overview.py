"""What `sysid inspect` lists of a log: its format and its streams with their rates.

A CSV has no streams of its own: its time column is guessed (`guess_time_column`), its columns
are shown one row per candidate signal group (``q*``: qw qx qy qz), and rates are in Hz of the
guessed time unit.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NamedTuple

from sysid.errors import SysidError
from sysid.readers.dispatch import detect_format, inspect_log
from sysid.readers.profile import TIME_UNIT_NS
from sysid.readers.streams import StreamInfo
from sysid.readers.suggest import guess_time_column
from sysid.readers.suggest_names import field_groups

__all__ = ["LogOverview", "log_overview"]


class LogOverview(NamedTuple):
    """A log's format and what it holds, one row per stream (or CSV column group)."""

    format: str
    streams: list[StreamInfo]


def log_overview(
    path: str | os.PathLike[str], *, ros_options: Mapping[str, Any] | None = None
) -> LogOverview:
    """The format of a log and its streams, with rates in Hz.

    Parameters
    ----------
    path
        A log file or a ROS2 bag folder.
    ros_options
        ``ros_distro``, ``msg_dir``, ``namespace`` for bags (`read_log`).
    """
    path = Path(path)
    fmt = detect_format(path)
    if fmt != "csv":
        return LogOverview(fmt, inspect_log(path, ros_options=ros_options))
    try:
        time_column, time_unit, _ = guess_time_column(path)
    except SysidError:
        time_column, time_unit = "t", "s"  # inspect_log names the missing time column
    infos = inspect_log(path, time_column=time_column, ros_options=ros_options)
    return LogOverview(fmt, _csv_column_groups(infos, time_unit))


def _csv_column_groups(infos: list[StreamInfo], time_unit: str) -> list[StreamInfo]:
    """A CSV's columns as one row per candidate group (``q*``: qw qx qy qz), then the rest;
    rates in Hz of the time column's guessed unit (`inspect_log` reads it as seconds)."""
    per_s = TIME_UNIT_NS["s"] / TIME_UNIT_NS[time_unit]
    infos = [info._replace(rate_hz=info.rate_hz * per_s) for info in infos]

    by_name = {info.name: info for info in infos}
    rows, used = [], set()
    for cand in field_groups("csv", list(by_name)):
        if used & set(cand.fields):
            continue  # a column belongs to its first group only
        used |= set(cand.fields)
        first = by_name[cand.fields[0]]
        name = cand.key.replace("{}", "*").replace("#", "*")
        kind = f"{len(cand.fields)} columns"
        rows.append(StreamInfo(name, kind, first.count, first.rate_hz, cand.fields))
    rows += [info for info in infos if info.name not in used]
    return rows
