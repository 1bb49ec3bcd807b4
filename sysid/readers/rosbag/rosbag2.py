"""ROS2 bags: sqlite3 ``.db3`` and ``.mcap`` storages, metadata and connections through
rosbags, raw bytes read directly (MCAP: from the chunk indexes; db3: one SQL query per topic).
"""

from __future__ import annotations

import mmap
import sqlite3
import struct
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from sysid.readers.rosbag.payloads import (
    _Conn,
    _corrupt,
    _gather_rows,
    _Payloads,
    _payloads_from_messages,
    _payloads_from_parts,
    _u32_at,
    _u64_at,
)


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
