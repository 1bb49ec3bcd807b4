"""ROS1 ``.bag`` and ROS2 ``.db3`` / ``.mcap`` bags at the raw-stream level, through rosbags.

What it does, in order:

1. Find the format (``bag1``, ``db3``, ``mcap``) from the path: a ``.bag`` file, a ``.db3`` or
   ``.mcap`` file, or a rosbag2 folder holding ``metadata.yaml``.
2. List the connections (topic, type, message definition) with rosbags, or with the small ROS1
   index parser below, which reads the bag index with numpy instead of one Python object per
   message.
3. Build one typestore for the types it needs: definitions carried by the bag (ROS1 connection
   headers, MCAP schemas, newer rosbag2 metadata) first, then ``msg_dir`` (``<pkg>/msg/*.msg``),
   then the definitions bundled with sysid (``sysid/ingest/msgs``: mavros_msgs, px4_msgs), then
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
"""

from __future__ import annotations

import bz2
import mmap
import os
import re
import sqlite3
import struct
from collections.abc import Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from rosbags.interfaces import MessageDefinition, MessageDefinitionFormat, Nodetype
from rosbags.serde import SerdeError
from rosbags.typesys import (
    Stores,
    TypesysError,
    get_types_from_idl,
    get_types_from_msg,
    get_typestore,
)
from rosbags.typesys.base import normalize_fieldname
from rosbags.typesys.msg import normalize_msgtype
from rosbags.typesys.store import Typestore

from sysid.errors import IngestError
from sysid.ingest.streams import RawLog, Stream, StreamInfo

FORMATS = ("bag1", "db3", "mcap")
BUNDLED_MSG_DIR = Path(__file__).resolve().parent / "msgs"
DEFAULT_ROS2_DISTRO = "humble"
DEFAULT_ROS1_DISTRO = "noetic"
HEADER_TYPE = "std_msgs/msg/Header"

# Distribution short names ("humble") and full store names ("ros2_humble") -> rosbags stores.
DISTROS: dict[str, Stores] = {}
for _store in Stores:
    if _store.value.startswith("ros"):
        DISTROS[_store.value.split("_", 1)[1]] = _store
        DISTROS[_store.value] = _store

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


# -- records ---------------------------------------------------------------------------------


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


class _Conn(NamedTuple):
    """One connection (ROS1), channel (MCAP) or topic (db3), format-independent."""

    topic: str
    msgtype: str
    msgdef: MessageDefinition
    callerid: str
    count: int
    key: Any  # format-specific handle


@dataclass
class _Payloads:
    """Raw messages of one connection: receive times in file order and bytes by length."""

    t_ns: np.ndarray  # (n,) int64
    # payload length -> (message indices (k,), bytes (k, length) uint8)
    groups: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.t_ns)

    def message(self, index: int) -> bytes:
        for rows, mat in self.groups.values():
            hit = np.searchsorted(rows, index)
            if hit < len(rows) and rows[hit] == index:
                return mat[hit].tobytes()
        raise IndexError(index)  # pragma: no cover - indices come from t_ns


def _payloads_from_parts(
    t_parts: Sequence[np.ndarray], group_parts: Sequence[dict[int, list[np.ndarray]]]
) -> _Payloads:
    """Join per-chunk pieces: ``group_parts[i][length] = [local indices, bytes]``."""
    t_ns = np.concatenate(t_parts).astype(np.int64) if t_parts else np.empty(0, np.int64)
    base = np.cumsum([0, *[len(t) for t in t_parts]])
    collected: dict[int, tuple[list[np.ndarray], list[np.ndarray]]] = {}
    for offset, groups in zip(base, group_parts, strict=False):
        for length, (rows, mat) in groups.items():
            rows_list, mats = collected.setdefault(length, ([], []))
            rows_list.append(rows + offset)
            mats.append(mat)
    out = _Payloads(t_ns)
    for length, (rows_list, mats) in collected.items():
        rows = np.concatenate(rows_list)
        mat = mats[0] if len(mats) == 1 else np.concatenate(mats)
        order = np.argsort(rows, kind="stable")
        out.groups[length] = (rows[order], mat[order] if len(mats) > 1 else mat)
    return out


def _payloads_from_messages(messages: Iterable[tuple[int, bytes]]) -> _Payloads:
    """Fallback: a Python iterable of ``(receive time ns, raw bytes)``."""
    times: list[int] = []
    by_length: dict[int, tuple[list[int], list[bytes]]] = {}
    for index, (t_ns, raw) in enumerate(messages):
        times.append(t_ns)
        rows, chunks = by_length.setdefault(len(raw), ([], []))
        rows.append(index)
        chunks.append(bytes(raw))
    out = _Payloads(np.asarray(times, dtype=np.int64))
    for length, (rows, chunks) in by_length.items():
        mat = np.frombuffer(b"".join(chunks), dtype=np.uint8).reshape(len(rows), length)
        out.groups[length] = (np.asarray(rows, dtype=np.int64), mat)
    return out


def _gather_rows(
    src: np.ndarray, starts: np.ndarray, lengths: np.ndarray
) -> dict[int, list[np.ndarray]]:
    """Copy variable-length slices of `src` into one ``(k, length)`` matrix per length.

    A sliding-window view of `src` indexed by the start offsets copies each row in C without
    building a ``(k, length)`` index array.
    """
    groups: dict[int, list[np.ndarray]] = {}
    if len(starts) == 0:
        return groups
    uniques = np.unique(lengths)
    for length in uniques.tolist():
        rows = np.arange(len(starts)) if len(uniques) == 1 else np.flatnonzero(lengths == length)
        if length == 0:
            mat = np.zeros((len(rows), 0), dtype=np.uint8)
        else:
            mat = sliding_window_view(src, length)[starts[rows]]
        groups[length] = [rows, mat]
    return groups


def _u32_at(src: np.ndarray, positions: np.ndarray) -> np.ndarray:
    return sliding_window_view(src, 4)[positions].copy().view("<u4").ravel()


def _u64_at(src: np.ndarray, positions: np.ndarray) -> np.ndarray:
    return sliding_window_view(src, 8)[positions].copy().view("<u8").ravel()


# -- errors ----------------------------------------------------------------------------------


def _corrupt(path: Path, what: object, *, fmt: str) -> IngestError:
    hint = {
        "bag1": "if it was cut short, `rosbag reindex` may recover it",
        "mcap": "if it was cut short, `mcap recover` may recover it",
        "db3": "re-record it or check the copy (sqlite3 PRAGMA integrity_check)",
    }[fmt]
    return IngestError(f"{path}: bag is truncated or corrupt ({what}); {hint}")


# -- format detection ------------------------------------------------------------------------


def detect_format(path: str | os.PathLike[str]) -> str:
    """``bag1``, ``db3`` or ``mcap`` for a bag path; `IngestError` if it is none of them."""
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


# -- ROS1 ------------------------------------------------------------------------------------


class _Ros1Bag:
    """Minimal ROS1 bag v2.0 index reader over a memory map.

    rosbags' reader builds one Python object per index entry; here each chunk's index is one
    numpy view of (sec, nsec, offset) triples, and message records are located vectorised.
    """

    fmt = "bag1"

    def __init__(self, path: Path) -> None:
        self.path = path
        self.size = path.stat().st_size
        if self.size == 0:
            raise _corrupt(path, "file is empty", fmt="bag1")
        self._fh = path.open("rb")
        self.mm = mmap.mmap(self._fh.fileno(), 0, access=mmap.ACCESS_READ)
        self.buf = np.frombuffer(self.mm, dtype=np.uint8)
        self.distro: str | None = None
        try:
            self._open()
        except (struct.error, KeyError, ValueError, IndexError) as err:
            self.close()
            raise _corrupt(path, err, fmt="bag1") from err
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        # drop every view of the map first, so that it can be unmapped now
        self.index = []
        self.buf = np.empty(0, np.uint8)
        try:
            self.mm.close()
        except BufferError:  # views still alive: let the garbage collector unmap
            pass
        self._fh.close()

    # record helpers: header_len, header fields "name=value", data_len, data
    def _fields(self, start: int, end: int) -> dict[str, bytes]:
        out: dict[str, bytes] = {}
        pos = start
        while pos < end:
            (flen,) = struct.unpack_from("<I", self.mm, pos)
            pos += 4
            if pos + flen > end:
                raise ValueError(f"record field overruns its header at byte {pos}")
            name, sep, value = self.mm[pos : pos + flen].partition(b"=")
            if not sep:
                raise ValueError(f"malformed record field at byte {pos}")
            out[name.decode()] = value
            pos += flen
        return out

    def _record(self, pos: int) -> tuple[dict[str, bytes], int, int]:
        if pos + 4 > self.size:
            raise ValueError(f"record at byte {pos} lies beyond the end of the file")
        (hlen,) = struct.unpack_from("<I", self.mm, pos)
        hend = pos + 4 + hlen
        if hend + 4 > self.size:
            raise ValueError(f"record header at byte {pos} runs past the end of the file")
        header = self._fields(pos + 4, hend)
        (dlen,) = struct.unpack_from("<I", self.mm, hend)
        if hend + 4 + dlen > self.size:
            raise ValueError(f"record data at byte {hend + 4} runs past the end of the file")
        return header, hend + 4, dlen

    def _open(self) -> None:
        magic = self.mm[:13]
        if magic != b"#ROSBAG V2.0\n":
            if magic.startswith(b"#ROSBAG"):
                raise IngestError(f"{self.path}: bag version {magic[8:11]!r} is not supported")
            raise _corrupt(self.path, "file magic is not '#ROSBAG V2.0'", fmt="bag1")
        header, _, _ = self._record(13)
        index_pos = struct.unpack("<Q", header["index_pos"])[0]
        conn_count = struct.unpack("<I", header["conn_count"])[0]
        chunk_count = struct.unpack("<I", header["chunk_count"])[0]
        if index_pos == 0 or index_pos >= self.size:
            raise _corrupt(self.path, "the bag index is missing (recording not closed)", fmt="bag1")
        pos = index_pos
        self.connections: list[_Conn] = []
        for _ in range(conn_count):
            head, dpos, dlen = self._record(pos)
            if head["op"] != b"\x07":
                raise ValueError(f"expected a connection record at byte {pos}")
            data = self._fields(dpos, dpos + dlen)
            conn_id = struct.unpack("<I", head["conn"])[0]
            topic = head["topic"].decode()
            self.connections.append(
                _Conn(
                    topic=topic,
                    msgtype=normalize_msgtype(data["type"].decode()),
                    msgdef=MessageDefinition(
                        MessageDefinitionFormat.MSG, data.get("message_definition", b"").decode()
                    ),
                    callerid=data.get("callerid", b"").decode(),
                    count=0,
                    key=conn_id,
                )
            )
            pos = dpos + dlen
        # chunk infos, then each chunk's record and the index records that follow it
        self.chunks: list[tuple[int, str, int, int]] = []  # data pos, compression, size, raw
        self.index: list[dict[int, np.ndarray]] = []  # per chunk: conn id -> (k, 3) uint32
        infos = []
        for _ in range(chunk_count):
            head, dpos, dlen = self._record(pos)
            if head["op"] != b"\x06":
                raise ValueError(f"expected a chunk info record at byte {pos}")
            infos.append(
                (
                    struct.unpack("<Q", head["chunk_pos"])[0],
                    struct.unpack("<I", head["count"])[0],
                )
            )
            pos = dpos + dlen
        counts: dict[int, int] = {}
        for chunk_pos, n_conns in infos:
            head, dpos, dlen = self._record(chunk_pos)
            if head["op"] != b"\x05":
                raise ValueError(f"expected a chunk record at byte {chunk_pos}")
            raw_size = struct.unpack("<I", head["size"])[0]
            self.chunks.append((dpos, head["compression"].decode(), dlen, raw_size))
            entries: dict[int, np.ndarray] = {}
            ipos = dpos + dlen
            for _ in range(n_conns):
                ihead, idpos, idlen = self._record(ipos)
                if ihead["op"] != b"\x04":
                    raise ValueError(f"expected an index record at byte {ipos}")
                conn_id = struct.unpack("<I", ihead["conn"])[0]
                count = struct.unpack("<I", ihead["count"])[0]
                if idlen != 12 * count:
                    raise ValueError(f"index record at byte {ipos} has a wrong length")
                entries[conn_id] = self.buf[idpos : idpos + idlen].view("<u4").reshape(count, 3)
                counts[conn_id] = counts.get(conn_id, 0) + count
                ipos = idpos + idlen
            self.index.append(entries)
        self.connections = [c._replace(count=counts.get(c.key, 0)) for c in self.connections]

    def times(self, conn: _Conn) -> np.ndarray:
        parts = [
            entries[conn.key][:, 0].astype(np.int64) * 1_000_000_000 + entries[conn.key][:, 1]
            for entries in self.index
            if conn.key in entries
        ]
        return np.concatenate(parts) if parts else np.empty(0, np.int64)

    def _chunk_data(self, index: int) -> np.ndarray:
        dpos, compression, dlen, raw_size = self.chunks[index]
        if compression == "none":
            return self.buf[dpos : dpos + dlen]
        raw = bytes(self.mm[dpos : dpos + dlen])
        if compression == "bz2":
            data = bz2.decompress(raw)
        elif compression == "lz4":
            from lz4.frame import decompress as lz4_decompress  # rosbags depends on lz4

            data = lz4_decompress(raw)
        else:
            raise IngestError(f"{self.path}: chunk compression {compression!r} is not supported")
        if len(data) != raw_size:
            raise _corrupt(self.path, f"chunk {index} decompresses to the wrong size", fmt="bag1")
        return np.frombuffer(data, dtype=np.uint8)

    def payloads(self, conns: Sequence[_Conn]) -> dict[Any, _Payloads]:
        wanted = {c.key for c in conns}
        t_parts: dict[int, list[np.ndarray]] = {k: [] for k in wanted}
        g_parts: dict[int, list[dict[int, list[np.ndarray]]]] = {k: [] for k in wanted}
        for index, entries in enumerate(self.index):
            here = wanted & entries.keys()
            if not here:
                continue
            src = self._chunk_data(index)
            for conn_id in sorted(here):
                entry = entries[conn_id]
                t_ns = entry[:, 0].astype(np.int64) * 1_000_000_000 + entry[:, 1]
                starts, lengths = self._locate(src, conn_id, entry[:, 2].astype(np.int64), t_ns)
                t_parts[conn_id].append(t_ns)
                g_parts[conn_id].append(_gather_rows(src, starts, lengths))
        return {k: _payloads_from_parts(t_parts[k], g_parts[k]) for k in wanted}

    def _locate(
        self, src: np.ndarray, conn_id: int, offsets: np.ndarray, t_ns: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Data start and length of each message record at `offsets` in a chunk."""
        if len(offsets) == 0:
            return offsets, offsets
        if offsets.max() + 8 > len(src):
            raise _corrupt(self.path, "an index entry points past its chunk", fmt="bag1")
        hlen = _u32_at(src, offsets).astype(np.int64)
        starts = np.empty_like(offsets)
        lengths = np.empty_like(offsets)
        done = np.zeros(len(offsets), dtype=bool)
        # Records written by one writer share a header layout: find where op and conn sit in
        # the first record of each header length, then check every record of that length.
        for value in np.unique(hlen).tolist():
            rows = np.flatnonzero(hlen == value)
            first = int(offsets[rows[0]])
            layout = self._header_layout(src, first, value)
            if layout is None:
                continue
            op_at, conn_at, time_at = layout
            base = offsets[rows]
            if base.max() + 8 + value > len(src):
                continue
            ok = src[base + op_at] == 2
            ok &= _u32_at(src, base + conn_at) == conn_id
            stamp = _u32_at(src, base + time_at).astype(np.int64) * 1_000_000_000
            ok &= stamp + _u32_at(src, base + time_at + 4) == t_ns[rows]
            rows = rows[ok]
            base = offsets[rows]
            starts[rows] = base + 8 + value
            lengths[rows] = _u32_at(src, base + 4 + value)
            done[rows] = True
        for row in np.flatnonzero(~done).tolist():  # odd records: walk them one by one
            starts[row], lengths[row] = self._locate_one(src, int(offsets[row]), conn_id)
        if (starts + lengths).max() > len(src):
            raise _corrupt(self.path, "a message runs past its chunk", fmt="bag1")
        return starts, lengths

    @staticmethod
    def _header_layout(src: np.ndarray, pos: int, hlen: int) -> tuple[int, int, int] | None:
        raw = src[pos + 4 : pos + 4 + hlen].tobytes()
        found: dict[bytes, int] = {}
        at = 0
        while at + 4 <= len(raw):
            (flen,) = struct.unpack_from("<I", raw, at)
            item = raw[at + 4 : at + 4 + flen]
            name, sep, _ = item.partition(b"=")
            if not sep:
                return None
            found[name] = 4 + at + 4 + len(name) + 1  # relative to the record start
            at += 4 + flen
        if not {b"op", b"conn", b"time"} <= found.keys():
            return None
        return found[b"op"], found[b"conn"], found[b"time"]

    def _locate_one(self, src: np.ndarray, pos: int, conn_id: int) -> tuple[int, int]:
        raw = memoryview(src)
        while True:  # connection records may precede a message inside a chunk
            if pos + 4 > len(src):
                raise _corrupt(self.path, "a message record lies past its chunk", fmt="bag1")
            (hlen,) = struct.unpack_from("<I", raw, pos)
            fields = {}
            at = pos + 4
            while at < pos + 4 + hlen:
                (flen,) = struct.unpack_from("<I", raw, at)
                name, _, value = bytes(raw[at + 4 : at + 4 + flen]).partition(b"=")
                fields[name] = value
                at += 4 + flen
            (dlen,) = struct.unpack_from("<I", raw, pos + 4 + hlen)
            if fields.get(b"op") == b"\x02":
                if struct.unpack("<I", fields[b"conn"])[0] != conn_id:
                    raise _corrupt(self.path, "an index entry points at another topic", fmt="bag1")
                return pos + 8 + hlen, dlen
            if fields.get(b"op") != b"\x07":
                raise _corrupt(self.path, "an index entry points at no message", fmt="bag1")
            pos += 8 + hlen + dlen

    @property
    def start_end_ns(self) -> tuple[int, int]:
        times = [self.times(c) for c in self.connections]
        times = [t for t in times if len(t)]
        if not times:
            return 0, 0
        return int(min(t.min() for t in times)), int(max(t.max() for t in times))


# -- ROS2: MCAP ------------------------------------------------------------------------------


def _storage_files(path: Path, suffix: str) -> list[Path]:
    if path.is_file():
        return [path]
    from ruamel.yaml import YAML  # a rosbags dependency

    meta = YAML(typ="safe").load((path / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    # Older writers stored paths relative to the parent folder: keep the file name only.
    files = [path / Path(x).name for x in info["relative_file_paths"]]
    return [f for f in files if f.suffix == suffix] or files


def _rosbag2_meta(path: Path) -> dict[str, Any]:
    if not path.is_dir():
        return {}
    from ruamel.yaml import YAML

    try:
        meta = YAML(typ="safe").load((path / "metadata.yaml").read_text())
        return dict(meta["rosbag2_bagfile_information"])
    except Exception as err:  # malformed YAML of many kinds
        raise _corrupt(path / "metadata.yaml", err, fmt="db3") from err


class _Rosbag2:
    """ROS2 bags: rosbags' reader for metadata and connections, raw bytes read directly."""

    def __init__(self, path: Path, fmt: str) -> None:
        from rosbags.rosbag2 import Reader, ReaderError

        self.path = path
        self.fmt = fmt
        self.meta = _rosbag2_meta(path)
        compression = str(self.meta.get("compression_mode", "") or "").lower()
        self.compressed = compression not in ("", "none")
        self.reader = Reader(path)
        try:
            self.reader.open()
        except ReaderError as err:
            raise _corrupt(path, " ".join(map(str, err.args)), fmt=fmt) from err
        except (OSError, struct.error, ValueError, sqlite3.DatabaseError) as err:
            raise _corrupt(path, err, fmt=fmt) from err
        self.distro = self.meta.get("ros_distro") or getattr(
            getattr(self.reader.storage, "metadata", None), "ros_distro", None
        )
        self._rconns = list(self.reader.connections)
        self.connections = [
            _Conn(c.topic, c.msgtype, c.msgdef, "", c.msgcount, i)
            for i, c in enumerate(self._rconns)
        ]
        if fmt == "mcap":
            self._mcaps = self._mcap_storages()

    def close(self) -> None:
        self.reader.close()
        for handle, mm in getattr(self, "_maps", {}).values():
            try:
                mm.close()
            except BufferError:
                pass
            handle.close()

    @property
    def start_end_ns(self) -> tuple[int, int]:
        if not self.reader.message_count:
            return 0, 0
        return int(self.reader.start_time), int(self.reader.end_time) - 1

    # -- mcap
    def _mcap_storages(self) -> list[Any]:
        storage = self.reader.storage
        return list(getattr(storage, "storages", [storage]))

    def _map(self, storage: Any) -> np.ndarray:
        self._maps = getattr(self, "_maps", {})
        key = id(storage)
        if key not in self._maps:
            handle = Path(storage.path).open("rb")
            self._maps[key] = (handle, mmap.mmap(handle.fileno(), 0, access=mmap.ACCESS_READ))
        return np.frombuffer(self._maps[key][1], dtype=np.uint8)

    def _mcap_parts(self, conn: _Conn) -> list[tuple[Any, int]]:
        """(storage, channel id) pairs of one logical connection, in file order."""
        if len(self._mcaps) == 1 and self._mcaps[0] is self.reader.storage:
            return [(self._mcaps[0], self._rconns[conn.key].id)]
        parts = []
        for storage in self._mcaps:
            for channel in storage.connections:
                if channel.topic == conn.topic and channel.msgtype == conn.msgtype:
                    parts.append((storage, channel.id))
        return parts

    def times(self, conn: _Conn) -> np.ndarray:
        if self.fmt == "db3":
            return self._db3_times(conn)
        if self.compressed:
            return self.payloads([conn])[conn.key].t_ns
        out = []
        for storage, channel_id in self._mcap_parts(conn):
            buf = self._map(storage)
            for chunk in storage.chunks:
                index = self._mcap_message_index(buf, chunk, channel_id)
                if index is not None:
                    out.append(np.sort(index["t"].astype(np.int64)))
        return np.concatenate(out) if out else np.empty(0, np.int64)

    @staticmethod
    def _mcap_message_index(buf: np.ndarray, chunk: Any, channel_id: int) -> np.ndarray | None:
        pos = chunk.message_index_offsets.get(channel_id)
        if pos is None:
            return None
        if buf[pos] != 0x07:
            raise ValueError(f"no message index at byte {pos}")
        n_bytes = int(_u32_at(buf, np.array([pos + 11]))[0])
        dtype = np.dtype([("t", "<u8"), ("off", "<u8")])
        return np.frombuffer(buf, dtype=dtype, count=n_bytes // 16, offset=pos + 15)

    def payloads(self, conns: Sequence[_Conn]) -> dict[Any, _Payloads]:
        if self.compressed:
            return self._payloads_via_rosbags(conns)
        if self.fmt == "db3":
            return {c.key: self._db3_payloads(c) for c in conns}
        out = {}
        for conn in conns:
            try:
                out[conn.key] = self._mcap_payloads(conn)
            except (ValueError, IndexError, struct.error) as err:
                raise _corrupt(self.path, err, fmt="mcap") from err
        return out

    def _mcap_payloads(self, conn: _Conn) -> _Payloads:
        t_parts: list[np.ndarray] = []
        g_parts: list[dict[int, list[np.ndarray]]] = []
        for storage, channel_id in self._mcap_parts(conn):
            buf = self._map(storage)
            if not storage.chunks:  # unindexed file: rosbags scans it
                return self._payloads_via_rosbags([conn])[conn.key]
            for chunk in storage.chunks:
                if chunk.message_index_offsets and channel_id not in chunk.message_index_offsets:
                    continue
                src = self._mcap_chunk_records(buf, chunk)
                index = self._mcap_message_index(buf, chunk, channel_id)
                if index is None:
                    t_ns, starts, lengths = self._mcap_scan(src, channel_id)
                else:
                    # file (write) order, so that a clock running backwards shows
                    offsets = np.sort(index["off"].astype(np.int64))
                    if len(offsets) and offsets.max() + 31 > len(src):
                        raise ValueError("a message index entry points past its chunk")
                    if len(offsets) and not np.all(src[offsets] == 0x05):
                        raise ValueError("a message index entry points at no message")
                    rec_len = _u64_at(src, offsets + 1).astype(np.int64)
                    channel = sliding_window_view(src, 2)[offsets + 9].copy().view("<u2")
                    if not np.all(channel.ravel() == channel_id):
                        raise ValueError("a message index entry points at another channel")
                    t_ns = _u64_at(src, offsets + 15).astype(np.int64)
                    starts = offsets + 31
                    lengths = rec_len - 22
                    if len(starts) and (starts + lengths).max() > len(src):
                        raise ValueError("a message runs past its chunk")
                t_parts.append(t_ns)
                g_parts.append(_gather_rows(src, starts, lengths))
        return _payloads_from_parts(t_parts, g_parts)

    @staticmethod
    def _mcap_chunk_records(buf: np.ndarray, chunk: Any) -> np.ndarray:
        start = chunk.chunk_start_offset + 9 + 40 + len(chunk.compression)
        data = buf[start : start + chunk.compressed_size]
        if len(data) != chunk.compressed_size:
            raise ValueError("a chunk runs past the end of the file")
        if not chunk.compression:
            return data
        from rosbags.rosbag2.storage_mcap import decompress

        crc = int(_u32_at(buf, np.array([chunk.chunk_start_offset + 9 + 24]))[0])
        raw = decompress(data.tobytes(), chunk.compression, chunk.uncompressed_size, crc)
        return np.frombuffer(raw, dtype=np.uint8)

    @staticmethod
    def _mcap_scan(src: np.ndarray, channel_id: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Walk a chunk's records one by one (chunks without message indexes)."""
        raw = memoryview(src)
        times, starts, lengths = [], [], []
        pos = 0
        while pos + 9 <= len(src):
            op = raw[pos]
            (size,) = struct.unpack_from("<Q", raw, pos + 1)
            if op == 0x05:
                (cid,) = struct.unpack_from("<H", raw, pos + 9)
                if cid == channel_id:
                    times.append(struct.unpack_from("<Q", raw, pos + 15)[0])
                    starts.append(pos + 31)
                    lengths.append(size - 22)
            pos += 9 + size
        return (
            np.asarray(times, dtype=np.int64),
            np.asarray(starts, dtype=np.int64),
            np.asarray(lengths, dtype=np.int64),
        )

    # -- db3
    def _db3_query(self, conn: _Conn, columns: str) -> list[tuple[Any, ...]]:
        rows: list[tuple[Any, ...]] = []
        for db in _storage_files(self.path, ".db3"):
            try:
                con = sqlite3.connect(f"file:{db}?mode=ro&immutable=1", uri=True)
                try:
                    rows += con.execute(
                        f"SELECT {columns} FROM messages WHERE topic_id IN "
                        "(SELECT id FROM topics WHERE name = ? AND type = ?) ORDER BY id",
                        (conn.topic, conn.msgtype),
                    ).fetchall()
                finally:
                    con.close()
            except sqlite3.DatabaseError as err:
                raise _corrupt(db, err, fmt="db3") from err
        return rows

    def _db3_times(self, conn: _Conn) -> np.ndarray:
        rows = self._db3_query(conn, "timestamp")
        return np.asarray([r[0] for r in rows], dtype=np.int64)

    def _db3_payloads(self, conn: _Conn) -> _Payloads:
        return _payloads_from_messages(self._db3_query(conn, "timestamp, data"))

    def _payloads_via_rosbags(self, conns: Sequence[_Conn]) -> dict[Any, _Payloads]:
        from rosbags.rosbag2 import ReaderError

        out = {}
        for conn in conns:
            try:
                out[conn.key] = _payloads_from_messages(
                    (t, raw)
                    for _, t, raw in self.reader.messages(connections=[self._rconns[conn.key]])
                )
            except (ReaderError, struct.error, ValueError) as err:
                raise _corrupt(self.path, err, fmt=self.fmt) from err
        return out


def _open_bag(path: Path) -> _Ros1Bag | _Rosbag2:
    fmt = detect_format(path)
    if fmt == "bag1":
        return _Ros1Bag(path)
    return _Rosbag2(path, fmt)


# -- types -----------------------------------------------------------------------------------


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
    """The rosbags store for a distribution name ("humble", "ros2_humble", "noetic")."""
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
        reasons.append("custom types from sysid/ingest/msgs (give --msg-dir if yours differ)")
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


# -- message layouts -------------------------------------------------------------------------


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
        # bulk decoding is for little-endian CDR only
        little = (mat[:, 0] == 0) & (mat[:, 1] == 1) if length >= 4 else np.zeros(len(rows), bool)
        if not little.all():
            failed.append(rows[~little])
            rows = rows[little]
    if len(rows):
        walk(ops, 0, origin, rows, {})
    left = np.concatenate(failed) if failed else np.empty(0, dtype=np.int64)
    return layouts, np.sort(left)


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
    """The wanted field paths that the message type does not have (sequence indices allowed)."""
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


# -- public API ------------------------------------------------------------------------------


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
    """One `StreamInfo` per topic: name, type, count, rate (Hz) and flattened field names."""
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
        conns = by_topic[topic]
        msgtype = conns[0].msgtype
        undefined = _undefined_types(choice.typestore, msgtype)
        if undefined:
            if fields is None:  # reading everything: skip what cannot be decoded
                warnings.append(f"topic {topic}: no definition for {undefined[0]}; skipped")
                continue
            raise _missing_type_error(path, topic, undefined[0], choice)
        paths = list(message_fields(choice.typestore, msgtype)) if fields is None else list(fields)
        paths = [p for p in paths if not p.endswith("[]")]
        bad = check_field_paths(choice.typestore, msgtype, paths)
        if bad and missing == "skip":
            skipped[name] = f"topic {topic} ({msgtype}) has no field {', '.join(bad)}"
            continue
        if bad:
            have = ", ".join(message_fields(choice.typestore, msgtype)) or "none"
            raise IngestError(
                f"{path}: topic {topic} ({msgtype}) has no numeric field {', '.join(bad)}; "
                f"its fields are {have}"
            )
        payloads = bag.payloads(conns)
        times = {c.key: payloads[c.key].t_ns for c in conns}
        conns = _select_connections(path, topic, conns, times, warnings)
        stream, info = _decode_topic(
            path, name, topic, msgtype, conns, payloads, paths, choice, bag
        )
        streams[name] = stream
        topics_info[name] = info
        del payloads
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
