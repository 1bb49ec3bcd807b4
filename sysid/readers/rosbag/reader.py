"""Reading and inspecting bags: format detection, topic selection, decoding into streams."""

from __future__ import annotations

import os
import re
from collections.abc import Collection, Mapping
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from rosbags.serde import SerdeError
from rosbags.typesys.msg import normalize_msgtype
from rosbags.typesys.store import Typestore

from sysid.errors import IngestError
from sysid.readers.rosbag.decode import (
    _has_sequences,
    check_field_paths,
    decode_payloads,
    message_fields,
)
from sysid.readers.rosbag.payloads import _Conn, _Payloads
from sysid.readers.rosbag.ros1 import _Ros1Bag
from sysid.readers.rosbag.rosbag2 import _Rosbag2
from sysid.readers.rosbag.types import (
    _choose_types,
    _has_header,
    _missing_type_error,
    _TypeChoice,
    _undefined_types,
)
from sysid.readers.streams import RawLog, Stream, StreamInfo


class BagInfo(NamedTuple):
    """What a bag holds and which typestore reads it (`sysid inspect`)."""

    path: Path
    format: str  # bag1, db3, mcap
    typestore: str  # e.g. "bag definitions" or "bag definitions + ros2_humble"
    typestore_reason: str
    type_sources: dict[str, str]  # message type -> bag, msg_dir, sysid, or a store name
    start_ns: int
    end_ns: int
    message_count: int
    topics: list[StreamInfo]


def detect_format(path: str | os.PathLike[str]) -> str:
    """``bag1``, ``db3`` or ``mcap`` for a bag path; `IngestError` if it is none of them.

    Parameters
    ----------
    path
        A ROS1 ``.bag`` file, a ROS 2 ``.db3`` or ``.mcap`` file, or a rosbag2 folder holding
        ``metadata.yaml``.
    """
    path = Path(path)
    if not path.exists():
        raise IngestError(
            f"{path}: no such bag file or folder; check the path (a ROS2 bag is the folder "
            "holding metadata.yaml, or its .db3 / .mcap file)"
        )
    if path.is_dir():
        meta = path / "metadata.yaml"
        if not meta.is_file():
            raise IngestError(
                f"{path}: folder has no metadata.yaml, so it is not a rosbag2 folder; give the "
                ".bag, .db3 or .mcap file itself"
            )
        match = re.search(r"storage_identifier:\s*['\"]?(\w+)", meta.read_text())
        storage = match.group(1) if match else ""
        fmt = {"sqlite3": "db3", "mcap": "mcap"}.get(storage)
        if fmt is None:
            raise IngestError(
                f"{meta}: storage {storage or 'missing'!r} is not supported; sysid reads "
                "rosbag2 folders with sqlite3 or mcap storage"
            )
        return fmt
    fmt = {".bag": "bag1", ".db3": "db3", ".mcap": "mcap"}.get(path.suffix)
    if fmt is None:
        raise IngestError(
            f"{path}: not a bag (suffix {path.suffix!r}); sysid reads ROS1 .bag files, ROS2 "
            ".db3 / .mcap files and rosbag2 folders"
        )
    return fmt


def _open_bag(path: Path) -> _Ros1Bag | _Rosbag2:
    fmt = detect_format(path)
    if fmt == "bag1":
        return _Ros1Bag(path)
    return _Rosbag2(path, fmt)


def _topic_infos(bag: _Ros1Bag | _Rosbag2, choice: _TypeChoice) -> list[StreamInfo]:
    infos = []
    for topic in sorted({c.topic for c in bag.connections}):
        conns = [c for c in bag.connections if c.topic == topic]
        types = sorted({c.msgtype for c in conns})
        times = np.sort(np.concatenate([bag.times(c) for c in conns]))
        rate = float("nan")
        if len(times) > 1:
            interval = float(np.median(np.diff(times)))
            rate = 1e9 / interval if interval > 0 else float("nan")
        fields: tuple[str, ...] = ()
        msgtype = types[0]
        if len(types) == 1 and msgtype in choice.typestore.fielddefs:
            sample = None
            if len(times) and _has_sequences(choice.typestore, msgtype):
                # sequence lengths (RC channels, ...) come from the first message
                sample = _first_message(bag, conns[0], msgtype, choice.typestore)
            fields = message_fields(choice.typestore, msgtype, sample)
        infos.append(StreamInfo(topic, " | ".join(types), len(times), rate, fields))
    return infos


def _first_message(
    bag: _Ros1Bag | _Rosbag2, conn: _Conn, msgtype: str, typestore: Typestore
) -> object | None:
    payloads = bag.payloads([conn])[conn.key]
    if not len(payloads):
        return None
    deserialize = typestore.deserialize_ros1 if bag.fmt == "bag1" else typestore.deserialize_cdr
    try:
        return deserialize(payloads.message(0), msgtype)
    except SerdeError:
        return None


def bag_info(
    path: str | os.PathLike[str],
    *,
    ros_distro: str | None = None,
    msg_dir: str | os.PathLike[str] | None = None,
) -> BagInfo:
    """Format, topics and the typestore used (and why) for one bag.

    Counts come from the bag index or metadata, rates from the median interval of the index's
    receive times; fields are empty for types with no definition found.

    Parameters
    ----------
    path
        A ROS1 ``.bag`` file, a ROS 2 ``.db3`` or ``.mcap`` file, or a rosbag2 folder.

    ros_distro
        ROS distribution whose standard message types to use (``"humble"``, ``"noetic"``...);
        None to take it from the bag's metadata, else the default for its ROS version.
    msg_dir
        Folder of custom definitions, ``<pkg>/msg/<Name>.msg``, used after those the bag
        carries; or None.
    """
    path = Path(path)
    bag = _open_bag(path)
    try:
        warnings: list[str] = []
        choice = _choose_types(
            bag,
            {c.msgtype for c in bag.connections},
            ros_distro=ros_distro,
            msg_dir=msg_dir,
            warnings=warnings,
        )
        topics = _topic_infos(bag, choice)
        start_ns, end_ns = bag.start_end_ns
        return BagInfo(
            path,
            bag.fmt,
            choice.name,
            choice.reason,
            choice.sources,
            start_ns,
            end_ns,
            sum(t.count for t in topics),
            topics,
        )
    finally:
        bag.close()


def inspect_bag(
    path: str | os.PathLike[str],
    *,
    ros_distro: str | None = None,
    msg_dir: str | os.PathLike[str] | None = None,
) -> list[StreamInfo]:
    """One `StreamInfo` per topic: name, type, count, rate (Hz) and flattened field names.

    Parameters
    ----------
    path
        A ROS1 ``.bag`` file, a ROS 2 ``.db3`` or ``.mcap`` file, or a rosbag2 folder.

    ros_distro
        ROS distribution whose standard message types to use (``"humble"``, ``"noetic"``...);
        None to take it from the bag's metadata, else the default for its ROS version.
    msg_dir
        Folder of custom definitions, ``<pkg>/msg/<Name>.msg``, used after those the bag
        carries; or None.
    """
    return bag_info(path, ros_distro=ros_distro, msg_dir=msg_dir).topics


def _same_type(expected: str, actual: str) -> bool:
    return normalize_msgtype(expected) == normalize_msgtype(actual)


def _select_connections(
    path: Path, topic: str, conns: list[_Conn], times: Mapping[Any, np.ndarray], warnings: list
) -> list[_Conn]:
    """Refuse or merge several connections of one topic (see the module docstring)."""
    if len(conns) == 1:
        return conns
    types = sorted({c.msgtype for c in conns})
    if len(types) > 1:
        raise IngestError(
            f"{path}: topic {topic} has publishers of different types ({', '.join(types)}); "
            "sysid cannot tell which one to use: filter the bag to one publisher "
            "(rosbag filter / ros2 bag convert) or remap one of them to another topic"
        )
    by_caller: dict[str, list[_Conn]] = {}
    for conn in conns:
        by_caller.setdefault(conn.callerid, []).append(conn)
    spans = []
    for caller, group in by_caller.items():
        t = np.concatenate([times[c.key] for c in group])
        if len(t):
            spans.append((int(t.min()), int(t.max()), caller))
    spans.sort()
    for (_, end_a, caller_a), (start_b, _, caller_b) in zip(spans, spans[1:], strict=False):
        if start_b <= end_a:
            who = f" ({caller_a or '?'} and {caller_b or '?'})" if caller_a or caller_b else ""
            raise IngestError(
                f"{path}: topic {topic} has {len(conns)} publishers{who} whose messages "
                f"overlap in time (from {start_b * 1e-9:.3f} s): merging them would interleave "
                "two sources into one stream. Filter the bag to one publisher or remap one"
            )
    warnings.append(
        f"topic {topic}: {len(conns)} connections of {types[0]} merged in time order "
        "(same publisher or one after the other)"
    )
    return conns


def read_bag(
    path: str | os.PathLike[str],
    wanted: Mapping[str, Collection[str]] | None = None,
    *,
    ros_distro: str | None = None,
    msg_dir: str | os.PathLike[str] | None = None,
    namespace: str | None = None,
    expected_types: Mapping[str, str] | None = None,
    missing: str = "raise",
) -> RawLog:
    """Read the wanted topics of a ROS1 or ROS2 bag into raw streams.

    Parameters
    ----------
    path
        A ROS1 ``.bag``, a rosbag2 folder (with ``metadata.yaml``), or a ``.db3`` / ``.mcap``.
    wanted
        Topic -> field paths (``pose.orientation.w``, ``controls[3]``, ``channels[0]``).
        Times need no field: header stamps are used where set. None reads every topic whose
        type has a definition, with all its numeric fields.
    ros_distro
        ROS distribution whose standard types read a bag without embedded definitions
        (``humble``, ``jazzy``, ``noetic``, ...); default: the bag's metadata, else Humble.
    msg_dir
        Folder of custom ``.msg`` files laid out as ``<pkg>/msg/<Name>.msg``.
    namespace
        Prefix of the bag's topics (``/uav1``): ``/mavros/imu/data`` reads
        ``/uav1/mavros/imu/data``. Streams keep the names given in `wanted`.
    expected_types
        Topic (as in `wanted`) -> message type the caller's profile expects; a different type
        raises `IngestError`.
    missing
        ``raise`` (default): a wanted topic the bag lacks, a field its type lacks, or a type
        other than expected raises `IngestError`. ``skip``: such topics are left out and listed
        with the reason in ``info["skipped"]``, for callers (the ingest engine) that ask for
        every alternative of a profile and take the first one present.

    Returns
    -------
    RawLog
        One `Stream` per wanted topic: ``t_ns`` int64 (header stamps or receive times, see
        ``time_source``), fields as float64 ``(n,)``. ``info`` holds ``typestore``,
        ``typestore_reason``, ``type_sources`` and, per topic, ``topic``, ``type``,
        ``time_source``, ``connections``, ``decoded`` (messages by bulk / deserializer).
    """
    path = Path(path)
    bag = _open_bag(path)
    try:
        return _read(
            bag, path, wanted, ros_distro, msg_dir, namespace, expected_types or {}, missing
        )
    finally:
        bag.close()


def _prefixed(namespace: str | None, topic: str) -> str:
    """``/mavros/x`` under ``/uav1`` is ``/uav1/mavros/x``; a name already under it is kept."""
    root = "/" + namespace.strip("/") if namespace and namespace.strip("/") else ""
    if not root or topic == root or topic.startswith(root + "/"):
        return topic
    return root + "/" + topic.lstrip("/")


def _read(
    bag: _Ros1Bag | _Rosbag2,
    path: Path,
    wanted: Mapping[str, Collection[str]] | None,
    ros_distro: str | None,
    msg_dir: str | os.PathLike[str] | None,
    namespace: str | None,
    expected_types: Mapping[str, str],
    missing: str,
) -> RawLog:
    if missing not in ("raise", "skip"):
        raise ValueError(f"missing must be 'raise' or 'skip', not {missing!r}")
    warnings: list[str] = []
    by_topic: dict[str, list[_Conn]] = {}
    for conn in bag.connections:
        by_topic.setdefault(conn.topic, []).append(conn)
    if wanted is None:
        wanted = {topic: None for topic in by_topic}  # type: ignore[misc]
        namespace = None
    actual = {name: _prefixed(namespace, name) for name in wanted}
    skipped = _unavailable(path, by_topic, actual, expected_types, missing)
    todo = {name: fields for name, fields in wanted.items() if name not in skipped}
    choice = _choose_types(
        bag,
        {c.msgtype for name in todo for c in by_topic[actual[name]]},
        ros_distro=ros_distro,
        msg_dir=msg_dir,
        warnings=warnings,
    )
    streams: dict[str, Stream] = {}
    topics_info: dict[str, dict[str, Any]] = {}
    for name, fields in todo.items():
        topic = actual[name]
        read = _read_topic(
            bag, path, name, topic, by_topic[topic], fields, choice, missing, skipped, warnings
        )
        if read is not None:
            streams[name], topics_info[name] = read
    return RawLog(
        path=path,
        format=bag.fmt,
        streams=streams,
        info={
            "typestore": choice.name,
            "typestore_reason": choice.reason,
            "type_sources": choice.sources,
            "topics": topics_info,
            "skipped": skipped,
        },
        warnings=warnings,
    )


def _unavailable(
    path: Path,
    by_topic: Mapping[str, list[_Conn]],
    actual: Mapping[str, str],
    expected_types: Mapping[str, str],
    missing: str,
) -> dict[str, str]:
    """Wanted streams whose topic is absent or of another type than expected, with why.

    Raises `IngestError` for the first of them when `missing` is ``raise``.
    """
    skipped: dict[str, str] = {}
    absent = [name for name, topic in actual.items() if topic not in by_topic]
    if absent and missing == "raise":
        shown = ", ".join(actual[a] for a in absent)
        raise IngestError(
            f"{path}: no topic {shown}; it has {', '.join(sorted(by_topic)) or 'no topics'}. "
            "Map the right topics with --mapping, or set --namespace if they are prefixed"
        )
    for name in absent:
        skipped[name] = f"no topic {actual[name]} in the bag"
    for name, expected in expected_types.items():
        types = {c.msgtype for c in by_topic.get(actual.get(name, name), [])}
        if types and not any(_same_type(expected, t) for t in types):
            message = (
                f"topic {actual.get(name, name)} is {', '.join(sorted(types))}, but the "
                f"profile expects {normalize_msgtype(expected)}"
            )
            if missing == "raise":
                raise IngestError(
                    f"{path}: {message}; pick another profile or map the topic with --mapping"
                )
            skipped[name] = message
    return skipped


def _read_topic(
    bag: _Ros1Bag | _Rosbag2,
    path: Path,
    name: str,
    topic: str,
    conns: list[_Conn],
    fields: Collection[str] | None,
    choice: _TypeChoice,
    missing: str,
    skipped: dict[str, str],
    warnings: list[str],
) -> tuple[Stream, dict[str, Any]] | None:
    """One wanted topic as a stream and its info; None where it is skipped (noted)."""
    msgtype = conns[0].msgtype
    undefined = _undefined_types(choice.typestore, msgtype)
    if undefined:
        if fields is None:  # reading everything: skip what cannot be decoded
            warnings.append(f"topic {topic}: no definition for {undefined[0]}; skipped")
            return None
        raise _missing_type_error(path, topic, undefined[0], choice)
    paths = list(message_fields(choice.typestore, msgtype)) if fields is None else list(fields)
    paths = [p for p in paths if not p.endswith("[]")]
    bad = check_field_paths(choice.typestore, msgtype, paths)
    if bad and missing == "skip":
        skipped[name] = f"topic {topic} ({msgtype}) has no field {', '.join(bad)}"
        return None
    if bad:
        have = ", ".join(message_fields(choice.typestore, msgtype)) or "none"
        raise IngestError(
            f"{path}: topic {topic} ({msgtype}) has no numeric field {', '.join(bad)}; "
            f"its fields are {have}"
        )
    payloads = bag.payloads(conns)
    times = {c.key: payloads[c.key].t_ns for c in conns}
    conns = _select_connections(path, topic, conns, times, warnings)
    return _decode_topic(path, name, topic, msgtype, conns, payloads, paths, choice, bag)


def _decode_topic(
    path: Path,
    name: str,
    topic: str,
    msgtype: str,
    conns: list[_Conn],
    payloads: Mapping[Any, _Payloads],
    paths: list[str],
    choice: _TypeChoice,
    bag: _Ros1Bag | _Rosbag2,
) -> tuple[Stream, dict[str, Any]]:
    header = _has_header(choice.typestore, msgtype)
    stamp_paths = ["header.stamp.sec", "header.stamp.nanosec"] if header else []
    all_paths = list(dict.fromkeys([*paths, *stamp_paths]))
    receive_parts, value_parts = [], []
    counts = {"bulk": 0, "deserializer": 0}
    for conn in conns:
        try:
            values, used = decode_payloads(
                payloads[conn.key], msgtype, all_paths, choice.typestore, ros1=bag.fmt == "bag1"
            )
        except SerdeError as err:
            raise IngestError(
                f"{path}: topic {topic}: messages do not match the definition of {msgtype} "
                f"from {choice.sources.get(msgtype, '?')} ({err}); give the right definition "
                "with --msg-dir, or the bag's ROS release with --ros-distro"
            ) from err
        receive_parts.append(payloads[conn.key].t_ns)
        value_parts.append(values)
        counts = {k: counts[k] + used[k] for k in counts}
    receive_ns = np.concatenate(receive_parts)
    values = {p: np.concatenate([v[p] for v in value_parts]) for p in all_paths}
    if len(conns) > 1:  # merged connections: one stream in receive order
        order = np.argsort(receive_ns, kind="stable")
        receive_ns = receive_ns[order]
        values = {p: v[order] for p, v in values.items()}
    time_source = "receive"
    t_ns = receive_ns
    if header and len(receive_ns):
        sec = values["header.stamp.sec"].astype(np.int64)
        nsec = values["header.stamp.nanosec"].astype(np.int64)
        stamps = sec * 1_000_000_000 + nsec
        if np.all(stamps != 0):
            t_ns, time_source = stamps, "header"
    steps = np.diff(t_ns)
    if len(steps) and steps.min() < 0:
        at = int(np.argmax(steps < 0)) + 1
        raise IngestError(
            f"{path}: topic {topic}: the {time_source} clock jumps backwards at message {at} "
            f"(t = {t_ns[at] * 1e-9:.6f} s after {t_ns[at - 1] * 1e-9:.6f} s); split the bag "
            "at the jump or re-record with a monotonic clock"
        )
    fields = {p: values[p] for p in paths}
    stream = Stream(name=name, t_ns=t_ns, fields=fields, time_source=time_source, type=msgtype)
    info = {
        "topic": topic,
        "type": msgtype,
        "time_source": time_source,
        "connections": len(conns),
        "count": len(t_ns),
        "decoded": counts,
        "receive_t0_ns": int(receive_ns[0]) if len(receive_ns) else None,
    }
    return stream, info
