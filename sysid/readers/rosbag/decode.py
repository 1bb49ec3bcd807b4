"""Field layouts of messages and bulk decoding of raw payloads into float64 arrays.

For every group of messages with the same length, the message definition is walked to find
each field's byte offset (CDR: aligned relative to the payload after the 4-byte
encapsulation header; ROS1: packed) and the matrix is viewed as a numpy structured array;
messages whose layout cannot be pinned down go through rosbags' deserializer.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.typesys.base import normalize_fieldname
from rosbags.typesys.store import Typestore

from sysid.errors import IngestError
from sysid.readers.rosbag.payloads import _Payloads
from sysid.readers.rosbag.types import HEADER_TYPE

_BASE_DTYPES = {
    "bool": "u1",
    "byte": "u1",
    "char": "u1",
    "int8": "i1",
    "uint8": "u1",
    "int16": "<i2",
    "uint16": "<u2",
    "int32": "<i4",
    "uint32": "<u4",
    "int64": "<i8",
    "uint64": "<u8",
    "float32": "<f4",
    "float64": "<f8",
}
_BASE_SIZES = {name: np.dtype(code).itemsize for name, code in _BASE_DTYPES.items()}
# A length group splitting into more layouts than this is decoded message by message.
_MAX_LAYOUTS_PER_GROUP = 64
_PATH_TOKEN = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?")


def _parse_path(path: str) -> list[tuple[str, int | None]]:
    tokens = []
    for part in path.split("."):
        match = _PATH_TOKEN.fullmatch(part)
        if not match:
            raise IngestError(f"field path {path!r} is malformed; write e.g. pose.position.x")
        tokens.append((match.group(1), None if match.group(2) is None else int(match.group(2))))
    return tokens


def _ops(typestore: Typestore, typename: str, prefix: str = "") -> list[tuple[Any, ...]]:
    """Flatten a message definition into a list of layout operations.

    ``("prim", path, base)``, ``("array", path, base, n)`` for fixed or counted primitive arrays,
    ``("str", path)``, ``("seq", path, base)`` for primitive sequences, ``("mseq", path, type)``
    for sequences of messages, ``("sseq", path)`` for sequences of strings.
    """
    out: list[tuple[Any, ...]] = []
    for name, desc in typestore.fielddefs[typename][1]:
        path = f"{prefix}{name}"
        kind = desc[0]
        if kind == Nodetype.BASE:
            base = desc[1][0]
            out.append(("str", path) if base == "string" else ("prim", path, base))
        elif kind == Nodetype.NAME:
            out.extend(_ops(typestore, desc[1], f"{path}."))
        else:
            (subkind, sub), count = desc[1]
            if kind == Nodetype.ARRAY:
                if subkind == Nodetype.BASE and sub[0] != "string":
                    out.append(("array", path, sub[0], count))
                elif subkind == Nodetype.BASE:
                    out.extend(("str", f"{path}[{i}]") for i in range(count))
                else:
                    for i in range(count):
                        out.extend(_ops(typestore, sub, f"{path}[{i}]."))
            elif subkind == Nodetype.BASE:
                out.append(("sseq", path) if sub[0] == "string" else ("seq", path, sub[0]))
            else:
                out.append(("mseq", path, sub))
    return out


def _align(pos: int, size: int, origin: int) -> int:
    rel = pos - origin
    return origin + ((rel + size - 1) // size) * size


class _Layout(NamedTuple):
    rows: np.ndarray  # rows of the length group
    placed: dict[str, tuple[int, str, int]]  # path -> (offset, base, count or -1 for scalar)


def _layouts(
    mat: np.ndarray, ops: list[tuple[Any, ...]], typestore: Typestore, *, ros1: bool
) -> tuple[list[_Layout], np.ndarray]:
    """Byte layouts of a ``(k, length)`` group; returns layouts and the rows left undecided."""
    length = mat.shape[1]
    origin = 0 if ros1 else 4
    layouts: list[_Layout] = []
    failed: list[np.ndarray] = []

    def u32(rows: np.ndarray, pos: int) -> np.ndarray:
        return mat[rows, pos : pos + 4].copy().view("<u4").ravel()

    def walk(ops: list[tuple[Any, ...]], i: int, pos: int, rows: np.ndarray, placed: dict) -> None:
        if len(layouts) + len(failed) > _MAX_LAYOUTS_PER_GROUP:
            failed.append(rows)
            return
        while i < len(ops):
            op = ops[i]
            kind = op[0]
            if kind in ("prim", "array"):
                size = _BASE_SIZES.get(op[2])
                if size is None:  # float128, wstring, ...: leave it to the deserializer
                    failed.append(rows)
                    return
                if not ros1:
                    pos = _align(pos, size, origin)
                if kind == "prim":
                    placed[op[1]] = (pos, op[2], -1)
                    pos += size
                else:
                    placed[op[1]] = (pos, op[2], op[3])
                    pos += size * op[3]
                i += 1
                continue
            # variable part: a uint32 length or count, read for every row of the group
            if not ros1:
                pos = _align(pos, 4, origin)
            if pos + 4 > length:
                failed.append(rows)
                return
            values = u32(rows, pos)
            pos += 4
            for value in np.unique(values).tolist():
                sub = rows[values == value]
                if kind == "str":
                    walk(ops, i + 1, pos + value, sub, dict(placed))
                elif kind == "seq":
                    size = _BASE_SIZES.get(op[2])
                    if size is None:
                        failed.append(sub)
                        continue
                    start = _align(pos, size, origin) if (value and not ros1) else pos
                    here = dict(placed)
                    here[op[1]] = (start, op[2], value)
                    walk(ops, i + 1, start + size * value, sub, here)
                elif kind == "sseq":
                    strings = [("str", f"{op[1]}[{j}]") for j in range(value)]
                    walk(strings + ops[i + 1 :], 0, pos, sub, dict(placed))
                else:  # mseq
                    if value > 4096:
                        failed.append(sub)
                        continue
                    elements = []
                    for j in range(value):
                        elements.extend(_ops(typestore, op[2], f"{op[1]}[{j}]."))
                    walk(elements + ops[i + 1 :], 0, pos, sub, dict(placed))
            return
        tail = length - pos
        # CDR payloads may be padded to a multiple of 4 bytes
        if tail == 0 or (not ros1 and 0 < tail <= 3):
            layouts.append(_Layout(rows, placed))
        else:
            failed.append(rows)

    rows = np.arange(mat.shape[0])
    if not ros1:
        rows, other = _split_little_endian(mat, rows)
        if len(other):
            failed.append(other)
    if len(rows):
        walk(ops, 0, origin, rows, {})
    left = np.concatenate(failed) if failed else np.empty(0, dtype=np.int64)
    return layouts, np.sort(left)


def _split_little_endian(mat: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows of a CDR group in little-endian encoding, and the others."""
    # bulk decoding is for little-endian CDR only
    if mat.shape[1] >= 4:
        little = (mat[:, 0] == 0) & (mat[:, 1] == 1)
    else:
        little = np.zeros(len(rows), bool)
    if little.all():
        return rows, np.empty(0, dtype=rows.dtype)
    return rows[little], rows[~little]


def _locate_field(placed: Mapping[str, tuple[int, str, int]], path: str) -> tuple[int, str] | None:
    """Offset and base type of one wanted field path in a layout; None where it is absent."""
    hit = placed.get(path)
    if hit is not None and hit[2] == -1:
        return hit[0], hit[1]
    match = re.fullmatch(r"(.*)\[(\d+)\]", path)
    if match:
        hit = placed.get(match.group(1))
        index = int(match.group(2))
        if hit is not None and 0 <= index < hit[2]:
            return hit[0] + index * _BASE_SIZES[hit[1]], hit[1]
    return None


def check_field_paths(typestore: Typestore, msgtype: str, paths: Iterable[str]) -> list[str]:
    """The wanted field paths that the message type does not have (sequence indices allowed).

    Parameters
    ----------
    typestore
        Typestore holding `msgtype` and every type it refers to.
    msgtype
        The message type, e.g. ``geometry_msgs/msg/PoseStamped``.
    paths
        Field paths as `message_fields` spells them: dotted names with ``[i]`` sequence or
        array indices (``pose.position.x``, ``controls[0]``).
    """
    bad = []
    for path in paths:
        typename = msgtype
        tokens = _parse_path(path)
        for depth, (name, index) in enumerate(tokens):
            fields = dict(typestore.fielddefs[typename][1]) if typename else {}
            desc = fields.get(name)
            if desc is None:
                bad.append(path)
                break
            last = depth == len(tokens) - 1
            if desc[0] in (Nodetype.ARRAY, Nodetype.SEQUENCE):
                sub = desc[1][0]
                if index is None or (desc[0] == Nodetype.ARRAY and index >= desc[1][1]):
                    bad.append(path)
                    break
                if sub[0] == Nodetype.NAME:
                    typename = sub[1]
                elif not last or sub[1][0] == "string":
                    bad.append(path)
                    break
            elif index is not None:
                bad.append(path)
                break
            elif desc[0] == Nodetype.NAME:
                typename = desc[1]
                if last:
                    bad.append(path)  # a whole sub-message is not one number
            elif desc[1][0] == "string" or not last:
                bad.append(path)
                break
    return bad


def message_fields(
    typestore: Typestore, msgtype: str, sample: object | None = None
) -> tuple[str, ...]:
    """Numeric leaf fields of a type, flattened (``pose.position.x``, ``controls[0]``).

    Header fields are left out (their stamps give the times). Sequences are expanded to the
    lengths they have in `sample` (one deserialized message); without a sample, or for a
    sequence empty in it, they show as ``name[]``.

    Parameters
    ----------
    typestore
        Typestore holding `msgtype` and every type it refers to.
    msgtype
        The message type, e.g. ``geometry_msgs/msg/PoseStamped``.
    sample
        One deserialized message of the type, to give its sequences their lengths; or None.
    """
    out: list[str] = []

    def walk(typename: str, prefix: str, value: object | None) -> None:
        for name, desc in typestore.fielddefs[typename][1]:
            if desc[0] == Nodetype.NAME and desc[1] == HEADER_TYPE and not prefix:
                continue
            path = f"{prefix}{name}"
            sub_value = (
                getattr(value, normalize_fieldname(name), None) if value is not None else None
            )
            if desc[0] == Nodetype.BASE:
                if desc[1][0] != "string":
                    out.append(path)
            elif desc[0] == Nodetype.NAME:
                walk(desc[1], f"{path}.", sub_value)
            else:
                (subkind, sub), count = desc[1]
                if subkind == Nodetype.BASE and sub[0] == "string":
                    continue
                if desc[0] == Nodetype.SEQUENCE:
                    count = len(sub_value) if sub_value is not None else 0
                    if not count:
                        out.append(f"{path}[]")
                        continue
                if subkind == Nodetype.BASE:
                    out.extend(f"{path}[{i}]" for i in range(count))
                else:
                    for i in range(count):
                        element = sub_value[i] if sub_value is not None else None
                        walk(sub, f"{path}[{i}].", element)

    walk(msgtype, "", sample)
    return tuple(out)


def _has_sequences(typestore: Typestore, msgtype: str) -> bool:
    return any(op[0] in ("seq", "mseq") for op in _ops(typestore, msgtype))


def _getpath(message: object, tokens: Sequence[tuple[str, int | None]]) -> float:
    value: Any = message
    for name, index in tokens:
        value = getattr(value, normalize_fieldname(name))
        if index is not None:
            if index >= len(value):
                return float("nan")
            value = value[index]
    return float(value)


def decode_payloads(
    payloads: _Payloads,
    msgtype: str,
    paths: Sequence[str],
    typestore: Typestore,
    *,
    ros1: bool,
    method: str = "auto",
) -> tuple[dict[str, np.ndarray], dict[str, int]]:
    """Decode `paths` of every message into float64 arrays, in message order.

    ``method`` is ``auto`` (bulk where the layout is exact, the deserializer elsewhere),
    ``bulk`` (as auto; kept for symmetry in tests) or ``deserializer`` (every message through
    rosbags). Returns the arrays and how many messages each method decoded. A sequence index
    beyond a message's sequence gives NaN.

    Parameters
    ----------
    payloads
        The raw messages of one connection, grouped by payload length (``_Payloads``).
    msgtype
        Their message type.
    paths
        Numeric leaf field paths to decode (see `check_field_paths`).
    typestore
        Typestore holding `msgtype` and every type it refers to.
    ros1
        True for ROS1 serialisation (no alignment, no CDR header), False for CDR (ROS 2).
    method
        ``"auto"``, ``"bulk"`` or ``"deserializer"``, as above.
    """
    n = len(payloads)
    out = {path: np.full(n, np.nan) for path in paths}
    counts = {"bulk": 0, "deserializer": 0}
    slow_rows: list[tuple[np.ndarray, np.ndarray]] = []
    ops = _ops(typestore, msgtype) if method != "deserializer" else []
    for length, (rows, mat) in payloads.groups.items():
        if method == "deserializer":
            slow_rows.append((rows, mat))
            continue
        layouts, left = _layouts(mat, ops, typestore, ros1=ros1)
        for layout in layouts:
            names, formats, offsets, targets = [], [], [], []
            for j, path in enumerate(paths):
                hit = _locate_field(layout.placed, path)
                if hit is not None:
                    names.append(f"f{j}")
                    formats.append(_BASE_DTYPES[hit[1]])
                    offsets.append(hit[0])
                    targets.append(path)
            sub = mat if len(layout.rows) == len(mat) else mat[layout.rows]
            sub = np.ascontiguousarray(sub)
            if names:
                dtype = np.dtype(
                    {"names": names, "formats": formats, "offsets": offsets, "itemsize": length}
                )
                view = sub.view(dtype).ravel()
                for name, path in zip(names, targets, strict=True):
                    out[path][rows[layout.rows]] = view[name]
            counts["bulk"] += len(layout.rows)
        if len(left):
            slow_rows.append((rows[left], mat[left]))
    if slow_rows:
        tokens = [_parse_path(p) for p in paths]
        deserialize = typestore.deserialize_ros1 if ros1 else typestore.deserialize_cdr
        for rows, mat in slow_rows:
            for row, raw in zip(rows.tolist(), mat, strict=True):
                message = deserialize(raw.tobytes(), msgtype)
                for path, tok in zip(paths, tokens, strict=True):
                    out[path][row] = _getpath(message, tok)
            counts["deserializer"] += len(rows)
    return out, counts
