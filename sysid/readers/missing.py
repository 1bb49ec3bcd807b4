"""The error of a signal group that a log lacks: what the profile asked for, what the log holds.

A reader asked for a profile's streams returns only those, so the error lists the whole log
from the reader's ``info["contents"]`` where it keeps one (DataFlash: every message type and
its FMT columns), else from `sysid.readers.dispatch.inspect_log` (ULog, bags) or the CSV
header, read again on this error path only. Beside the list: the log's streams that hold
every field an alternative asks for, the names closest to the missing ones (difflib), and for
a missing position whether the log holds one only as latitude and longitude (no geodetic
conversion in sysid) or none at all.
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping, Sequence

import numpy as np

from sysid.errors import SysidError
from sysid.readers.profile import Alternative, Profile, apply_namespace
from sysid.readers.streams import RawLog

MAX_STREAMS_LISTED = 60
MAX_FIELDS_LISTED = 14
MAX_HOLDERS = 6
LATITUDE_NAMES = frozenset({"lat", "latitude"})
LONGITUDE_NAMES = frozenset({"lon", "lng", "longitude"})


def missing_for(raw: RawLog, alt: Alternative, namespace: str | None = None) -> list[str]:
    """What an alternative needs that the log lacks, as readable names.

    Parameters
    ----------
    raw
        The log as read.
    alt
        One alternative of a profile's signal group.
    namespace
        A ROS namespace prefixed to the profile's topics, or None.
    """
    missing = []
    for part in alt.parts:
        name = apply_namespace(part.stream, namespace)
        stream = raw.streams.get(name)
        if stream is None:
            missing.append(name if raw.format != "csv" else "/".join(part.fields))
            continue
        for f in part.fields:
            if f not in stream.fields or not np.isfinite(stream.fields[f]).any():
                missing.append(f if raw.format == "csv" else f"{name}.{f}")
    first = raw.streams.get(apply_namespace(alt.parts[0].stream, namespace))
    if first is not None:
        missing += [f"{first.name}.{f}" for f in alt.requires if f not in first.fields]
    return missing


def log_contents(raw: RawLog) -> dict[str, list[str]]:
    """Every stream of the log (not only those read) -> its fields.

    Parameters
    ----------
    raw
        The log as read; its file is read again (header or index only) where the reader kept
        no ``info["contents"]``.
    """
    kept = raw.info.get("contents")
    if isinstance(kept, Mapping):
        return {str(k): list(v) for k, v in kept.items()}
    try:
        if raw.format == "csv":
            from sysid.readers.csv import csv_columns

            return {"csv": csv_columns(raw.path)}
        from sysid.readers.dispatch import inspect_log

        return {info.name: list(info.fields) for info in inspect_log(raw.path) if info.count}
    except SysidError:  # a bag whose types need options this path lacks: what was read
        return {name: sorted(s.fields) for name, s in raw.streams.items()}


def missing_group_message(
    raw: RawLog, profile: Profile, group: str, namespace: str | None = None
) -> str:
    """The error text for a required signal group that no alternative of `profile` finds.

    Parameters
    ----------
    raw
        The log as read.
    profile
        The profile applied.
    group
        The signal group (``position``, ``attitude``).
    namespace
        A ROS namespace prefixed to the profile's topics, or None.
    """
    alts = profile.alternatives(group)
    options = [", ".join(missing_for(raw, a, namespace)) for a in alts]
    contents = log_contents(raw)
    csv = raw.format == "csv"
    what = "column(s)" if csv else "topic(s)/field(s)"
    lines = [
        f"{raw.path}: no {group} for profile {profile.name!r}: missing {what} "
        f"{' or '.join(options)}."
    ]
    holders = _holders(contents, alts, csv)
    if group == "position" and not holders:
        lines.append(_position_case(contents, csv))
    lines.append(holders)
    lines.append(_closest(raw, contents, alts, namespace))
    lines.append(_listing(contents, csv))
    lines.append("Pick another --profile or map the columns in your own --mapping file")
    return " ".join(line for line in lines if line)


def _listing(contents: Mapping[str, Sequence[str]], csv: bool) -> str:
    if csv:
        columns = list(contents.get("csv", ()))
        shown = ", ".join(columns[:MAX_STREAMS_LISTED])
        more = " ..." if len(columns) > MAX_STREAMS_LISTED else ""
        return f"The log has: {shown or 'nothing'}{more}."
    names = sorted(contents)
    parts = []
    for name in names[:MAX_STREAMS_LISTED]:
        fields = list(contents[name])
        more = f" +{len(fields) - MAX_FIELDS_LISTED}" if len(fields) > MAX_FIELDS_LISTED else ""
        parts.append(f"{name} ({', '.join(fields[:MAX_FIELDS_LISTED])}{more})")
    more = f" and {len(names) - MAX_STREAMS_LISTED} more" if len(names) > MAX_STREAMS_LISTED else ""
    return f"The log has {len(names)} stream(s): {'; '.join(parts) or 'nothing'}{more}."


def _holders(contents: Mapping[str, Sequence[str]], alts: Sequence[Alternative], csv: bool) -> str:
    """Streams of the log that hold every field an alternative's part asks for."""
    if csv:
        return ""
    found = []
    for alt in alts:
        for part in alt.parts:
            wanted = set(part.fields)
            for name, fields in contents.items():
                if name != part.stream and wanted <= set(fields):
                    found.append(f"{name} has {', '.join(part.fields)} (as {part.stream})")
    found = list(dict.fromkeys(found))
    more = f" and {len(found) - MAX_HOLDERS} more" if len(found) > MAX_HOLDERS else ""
    shown = "; ".join(found[:MAX_HOLDERS])
    return f"Fields asked for, under another name: {shown}{more}." if found else ""


def _closest(
    raw: RawLog,
    contents: Mapping[str, Sequence[str]],
    alts: Sequence[Alternative],
    namespace: str | None,
) -> str:
    """The names of the log closest to each missing stream or field (difflib)."""
    pairs = []
    columns = list(contents.get("csv", ())) if raw.format == "csv" else []
    for alt in alts:
        for part in alt.parts:
            name = apply_namespace(part.stream, namespace)
            if raw.format == "csv":
                for f in part.fields:
                    if f not in columns:
                        close = difflib.get_close_matches(f, columns, n=3, cutoff=0.75)
                        pairs += [f"{f} -> {', '.join(close)}"] if close else []
                continue
            if name not in contents:
                close = difflib.get_close_matches(name, list(contents), n=3, cutoff=0.5)
                pairs += [f"{name} -> {', '.join(close)}"] if close else []
                continue
            fields = list(contents[name])
            for f in part.fields:
                if f not in fields:
                    close = difflib.get_close_matches(f, fields, n=3, cutoff=0.5)
                    pairs += [f"{name}.{f} -> {', '.join(close)}"] if close else []
    pairs = list(dict.fromkeys(pairs))
    return f"Closest names in the log: {'; '.join(pairs)}." if pairs else ""


def _position_case(contents: Mapping[str, Sequence[str]], csv: bool) -> str:
    """Which of the two cases a missing position is: latitude/longitude only, or nothing."""
    geodetic = [
        name
        for name, fields in contents.items()
        if {f.lower() for f in fields} & LATITUDE_NAMES
        and {f.lower() for f in fields} & LONGITUDE_NAMES
    ]
    if geodetic:
        return (
            f"The log holds position only as latitude/longitude ({', '.join(sorted(geodetic))}): "
            "sysid needs a local position (an estimator's: ArduPilot's EKF1, NKF1 or XKF1, "
            "PX4's vehicle_local_position) and has no geodetic conversion, so a log older "
            "than the EKF (ArduCopter before 3.2), or flown without one, is out of scope."
        )
    return f"The log holds no position at all (no {'column' if csv else 'stream'} with one)."
