"""The ROS1 ``.bag`` (v2.0) reader: the bag index read with numpy over a memory map."""

from __future__ import annotations

import bz2
import mmap
import struct
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.interfaces import MessageDefinition, MessageDefinitionFormat
from rosbags.typesys.msg import normalize_msgtype

from sysid.errors import IngestError
from sysid.readers.rosbag.payloads import (
    _Conn,
    _corrupt,
    _gather_rows,
    _Payloads,
    _payloads_from_parts,
    _u32_at,
)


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
