"""Message types of a bag: the typestore choice, the bundled msgs and ``--msg-dir`` types.

Definitions carried by the bag come first, then ``msg_dir`` (``<pkg>/msg/*.msg``), then the
definitions bundled with sysid (``sysid/readers/msgs``), then a ROS distribution's standard
types (see the package docstring).
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

from rosbags.interfaces import MessageDefinitionFormat, Nodetype
from rosbags.typesys import (
    Stores,
    TypesysError,
    get_types_from_idl,
    get_types_from_msg,
    get_typestore,
)
from rosbags.typesys.store import Typestore

from sysid.errors import IngestError
from sysid.readers.rosbag.payloads import _Conn

if TYPE_CHECKING:  # the readers import this module: annotations only
    from sysid.readers.rosbag.ros1 import _Ros1Bag
    from sysid.readers.rosbag.rosbag2 import _Rosbag2

# The bundled .msg definitions live in sysid/readers/msgs, beside this package.
BUNDLED_MSG_DIR = Path(__file__).resolve().parent.parent / "msgs"
DEFAULT_ROS2_DISTRO = "humble"
DEFAULT_ROS1_DISTRO = "noetic"
HEADER_TYPE = "std_msgs/msg/Header"

# Distribution short names ("humble") and full store names ("ros2_humble") -> rosbags stores.
DISTROS: dict[str, Stores] = {}
for _store in Stores:
    if _store.value.startswith("ros"):
        DISTROS[_store.value.split("_", 1)[1]] = _store
        DISTROS[_store.value] = _store


class _TypeChoice(NamedTuple):
    typestore: Typestore
    name: str
    reason: str
    sources: dict[str, str]
    missing: list[str]


def _msg_dir_types(msg_dir: str | os.PathLike[str] | None) -> dict[str, Any]:
    """Parse ``msg_dir/<pkg>/msg/<Name>.msg`` into a rosbags types dict."""
    if msg_dir is None:
        return {}
    root = Path(msg_dir)
    if not root.is_dir():
        raise IngestError(
            f"--msg-dir {root}: no such folder; give a folder laid out as <pkg>/msg/<Name>.msg"
        )
    types: dict[str, Any] = {}
    files = sorted(root.glob("*/msg/*.msg"))
    if not files and root.name == "msg":  # a package's own msg folder
        files = sorted(root.glob("*.msg"))
    for file in files:
        name = f"{file.parent.parent.name}/msg/{file.stem}"
        try:
            types.update(get_types_from_msg(file.read_text(), name))
        except TypesysError as err:
            raise IngestError(f"{file}: not a valid .msg definition ({err})") from err
    return types


_BUNDLED_TYPES: dict[str, Any] | None = None


def bundled_types() -> dict[str, Any]:
    """The .msg definitions shipped with sysid (mavros_msgs, px4_msgs), as a types dict."""
    global _BUNDLED_TYPES
    if _BUNDLED_TYPES is None:
        _BUNDLED_TYPES = _msg_dir_types(BUNDLED_MSG_DIR)
    return dict(_BUNDLED_TYPES)


def _bag_types(conns: Iterable[_Conn], warnings: list[str]) -> dict[str, Any]:
    types: dict[str, Any] = {}
    seen: set[tuple[str, str]] = set()
    for conn in conns:
        fmt, data = conn.msgdef
        if fmt == MessageDefinitionFormat.NONE or not data or (conn.msgtype, data) in seen:
            continue
        seen.add((conn.msgtype, data))
        try:
            if fmt == MessageDefinitionFormat.MSG:
                types.update(get_types_from_msg(data, conn.msgtype))
            else:
                sep = "=" * 80 + "\n"
                if data.startswith(f"{sep}IDL: "):
                    for part in data.split(sep)[1:]:
                        types.update(get_types_from_idl(part.split("\n", 1)[1]))
                else:
                    types.update(get_types_from_idl(data))
        except TypesysError as err:
            warnings.append(
                f"topic {conn.topic}: the bag's definition of {conn.msgtype} does not parse "
                f"({err}); using other sources"
            )
    return types


def _deps(fielddef: Any) -> list[str]:
    out = []
    for _, desc in fielddef[1]:
        if desc[0] == Nodetype.NAME:
            out.append(desc[1])
        elif desc[0] in (Nodetype.ARRAY, Nodetype.SEQUENCE) and desc[1][0][0] == Nodetype.NAME:
            out.append(desc[1][0][1])
    return out


def resolve_distro(ros_distro: str | None) -> Stores | None:
    """The rosbags store for a distribution name ("humble", "ros2_humble", "noetic").

    Parameters
    ----------
    ros_distro
        Distribution name, case-insensitive, with or without the ``ros1_`` / ``ros2_`` prefix;
        None gives None.
    """
    if ros_distro is None:
        return None
    store = DISTROS.get(ros_distro.lower())
    if store is None:
        names = sorted(k for k in DISTROS if "_" not in k)
        raise IngestError(f"--ros-distro {ros_distro!r} is unknown; use one of {', '.join(names)}")
    return store


def _choose_types(
    bag: _Ros1Bag | _Rosbag2,
    needed: Iterable[str],
    *,
    ros_distro: str | None,
    msg_dir: str | os.PathLike[str] | None,
    warnings: list[str],
) -> _TypeChoice:
    """Assemble one typestore holding `needed` and everything they refer to."""
    is_ros1 = bag.fmt == "bag1"
    explicit = resolve_distro(ros_distro)
    if explicit is not None:
        store_enum, why = explicit, f"--ros-distro {ros_distro}"
    elif bag.distro and bag.distro.lower() in DISTROS:
        store_enum, why = (
            DISTROS[bag.distro.lower()],
            f"the bag's metadata (ros_distro {bag.distro})",
        )
    elif is_ros1:
        store_enum, why = DISTROS[DEFAULT_ROS1_DISTRO], "a ROS1 bag without --ros-distro"
    else:
        store_enum, why = DISTROS[DEFAULT_ROS2_DISTRO], "the default for ROS2 bags"
    fallback = get_typestore(store_enum)
    candidates = [
        ("bag", _bag_types(bag.connections, warnings)),
        ("msg_dir", _msg_dir_types(msg_dir)),
        ("sysid", bundled_types()),
        (store_enum.value, fallback.fielddefs),
    ]
    typestore = get_typestore(Stores.EMPTY)
    chosen: dict[str, tuple[str, Any]] = {}
    missing: list[str] = []
    pending = list(dict.fromkeys(needed))
    while pending:
        name = pending.pop()
        if name in chosen or name in typestore.fielddefs or name in missing:
            continue
        for source, types in candidates:
            if name in types:
                chosen[name] = (source, types[name])
                pending.extend(_deps(types[name]))
                break
        else:
            missing.append(name)
    if chosen:
        typestore.register({name: fielddef for name, (_, fielddef) in chosen.items()})
    sources = {name: source for name, (source, _) in chosen.items()}
    used = list(dict.fromkeys(sources.values()))
    label = {"bag": "bag definitions", "msg_dir": "--msg-dir", "sysid": "sysid msgs"}
    parts = [label.get(s, s) for s in used] or ["none needed"]
    reasons = []
    if "bag" in used:
        reasons.append("the bag carries message definitions")
    if store_enum.value in used:
        reasons.append(f"standard types from {store_enum.value}, chosen by {why}")
    if "sysid" in used:
        reasons.append("custom types from sysid/readers/msgs (give --msg-dir if yours differ)")
    if "msg_dir" in used:
        reasons.append(f"custom types from --msg-dir {msg_dir}")
    return _TypeChoice(typestore, " + ".join(parts), "; ".join(reasons), sources, missing)


def _missing_type_error(path: Path, topic: str, msgtype: str, choice: _TypeChoice) -> IngestError:
    return IngestError(
        f"{path}: topic {topic}: no message definition for {msgtype!r}: the bag does not carry "
        f"it and neither sysid nor the standard types ({choice.name}) have it. Give "
        "--ros-distro DISTRO if it is a standard type of another ROS release (humble, jazzy, "
        "noetic, ...), or --msg-dir DIR holding <pkg>/msg/<Name>.msg for a custom package"
    )


def _undefined_types(typestore: Typestore, msgtype: str) -> list[str]:
    """`msgtype` or the types it refers to that the typestore lacks."""
    out, seen, pending = [], set(), [msgtype]
    while pending:
        name = pending.pop()
        if name in seen:
            continue
        seen.add(name)
        if name not in typestore.fielddefs:
            out.append(name)
            continue
        pending.extend(_deps(typestore.fielddefs[name]))
    return out


def _has_header(typestore: Typestore, msgtype: str) -> bool:
    fields = dict(typestore.fielddefs[msgtype][1])
    desc = fields.get("header")
    return desc is not None and desc[0] == Nodetype.NAME and desc[1] == HEADER_TYPE
