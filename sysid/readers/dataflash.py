"""ArduPilot DataFlash (``.bin``) reader: raw streams through pymavlink's ``DFReader_binary``.

pymavlink indexes the file on open: it reads the FMT records (the layout of every message type:
struct format characters and column names) and lists the byte offset of every record per
message type. This reader then decodes each wanted message type in bulk: it gathers that
type's records from the memory-mapped file with one numpy index and views them as a packed
structured array built from the type's FMT layout. No layout is hard-coded here, and no Python
object is made per record.

Streams are named after the message type (``ATT``, ``XKF1``). A type whose FMTU record marks an
instance field (``#`` in its unit ids: ``IMU.I``, ``XKF1.C``, ``BAT.Inst``) is split per
instance as the ULog reader splits multi-instance topics: ``IMU`` for instance 0, ``IMU:k``
for instance k > 0. Fields keep ArduPilot's column names and the value scaling pymavlink
applies (``c``/``C``/``e``/``E`` centi-units x 0.01, ``L`` latitude/longitude x 1e-7).

Times come from each record's ``TimeUS`` (microseconds since boot; ``TimeMS`` in logs that
predate it) and are kept as int64 nanoseconds, in logged order.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
from collections.abc import Collection, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink import DFReader

from sysid.errors import IngestError
from sysid.readers.streams import RawLog, Stream, StreamInfo, median_rate_hz

FORMAT = "dataflash"
MAGIC = b"\xa3\x95\x80"  # record header 0xA3 0x95, then message id 0x80: an FMT record
HEADER_BYTES = 3
US_TO_NS = 1000
MS_TO_NS = 1_000_000
# Message types that describe the log rather than sample a signal.
META_TYPES = frozenset({"FMT", "FMTU", "UNIT", "MULT"})
# struct codes of pymavlink's FORMAT_TO_STRUCT -> numpy scalar types (all little endian).
_STRUCT_TO_NUMPY = {
    "b": "i1", "B": "u1", "h": "<i2", "H": "<u2", "i": "<i4", "I": "<u4",
    "q": "<i8", "Q": "<u8", "f": "<f4", "d": "<f8", "e": "<f2",
}  # fmt: skip


def format_dtype(format_chars: str, columns: Collection[str]) -> np.dtype:
    """The packed numpy dtype of a record payload laid out by an FMT ``Format`` string.

    Parameters
    ----------
    format_chars
        The FMT record's format characters (``"QffffffffB"``), as pymavlink's
        ``DFReader.FORMAT_TO_STRUCT`` defines them.
    columns
        Column names, one per format character; surplus characters get names ``_k``.

    Returns
    -------
    numpy.dtype
        A structured dtype without padding, whose itemsize is the payload length (the FMT
        ``Length`` less the 3 header bytes); string fields are ``S<n>``.

    Raises
    ------
    IngestError
        A format character that pymavlink does not know.
    """
    names = list(columns)
    fields = []
    for k, char in enumerate(format_chars):
        try:
            code = DFReader.FORMAT_TO_STRUCT[char][0]
        except KeyError:
            raise IngestError(
                f"DataFlash format character {char!r} (in {format_chars!r}) is unknown to "
                "pymavlink; update pymavlink"
            ) from None
        kind = f"S{code[:-1]}" if code.endswith("s") else _STRUCT_TO_NUMPY[code]
        fields.append((names[k] if k < len(names) and names[k] else f"_{k}", kind))
    return np.dtype(fields)


def _multipliers(format_chars: str, dtype: np.dtype) -> dict[str, float]:
    """Field -> the scale pymavlink applies on decode (centi-units, 1e-7 degrees)."""
    out = {}
    for name, char in zip(dtype.names or (), format_chars, strict=False):
        mult = DFReader.FORMAT_TO_STRUCT[char][1]
        if mult is not None:
            out[name] = float(mult)
    return out


class _Indexer(DFReader.DFReader_binary):
    """``DFReader_binary`` that only indexes: FMT layouts and record offsets per type.

    pymavlink's constructor also works out a GPS time base for its own ``_timestamp``; in a
    log without GPS that parses every record in Python, and this reader uses ``TimeUS``
    instead, so that step is skipped.
    """

    def init_clock(self) -> None:
        self.clock = None


def _check_file(path: Path) -> None:
    if not path.exists():
        raise IngestError(f"{path}: no such file; check the path")
    if not path.is_file():
        raise IngestError(f"{path}: not a file; give the path of an ArduPilot .bin log")
    size = path.stat().st_size
    if size == 0:
        raise IngestError(f"{path}: the file is empty (0 bytes); it is not a DataFlash log")
    with open(path, "rb") as handle:
        head = handle.read(len(MAGIC))
    if head != MAGIC[: len(head)] or len(head) < len(MAGIC):
        raise IngestError(
            f"{path}: not an ArduPilot DataFlash log (it does not start with an FMT record, "
            "bytes A3 95 80); give a .bin log downloaded from the autopilot's SD card, or use "
            "the reader for its real format (a .tlog telemetry log is not DataFlash)"
        )


class _Log:
    """An indexed DataFlash log: per-type layouts, offsets and what went wrong reading it."""

    def __init__(self, path: Path) -> None:
        _check_file(path)
        self.path = path
        printed = io.StringIO()
        # pymavlink reports skipped bytes by printing: keep them for the warnings instead.
        with contextlib.redirect_stderr(printed), contextlib.redirect_stdout(printed):
            try:
                self.reader = _Indexer(str(path), zero_time_base=True)
            except Exception as err:  # pymavlink raises many kinds on malformed input
                raise IngestError(
                    f"{path}: pymavlink cannot index this DataFlash log "
                    f"({type(err).__name__}: {err}); the file is damaged: download the log "
                    "from the autopilot again"
                ) from err
        self.complaints = list(
            dict.fromkeys(line.strip() for line in printed.getvalue().splitlines() if line.strip())
        )
        self.size = self.reader.data_len
        self.types = {
            fmt.name: type_id
            for type_id, fmt in self.reader.formats.items()
            if type_id != 0x80 or fmt.name == "FMT"
        }
        if len([name for name in self.types if name not in META_TYPES]) == 0:
            self.close()
            raise IngestError(
                f"{path}: a DataFlash header but no message formats (FMT records) beyond FMT "
                "itself; the log holds no data: download it from the autopilot again"
            )
        # The last record of the file, if the file ends inside it (the logger stopped mid-write).
        self.cut_type: str | None = None
        ends = {
            name: self.reader.offsets[type_id][-1] + self.reader.formats[type_id].len
            for name, type_id in self.types.items()
            if self.reader.offsets[type_id]
        }
        if ends and max(ends.values()) > self.size:
            self.cut_type = max(ends, key=ends.__getitem__)
        # Bytes in no record: pymavlink's indexer skips them (corrupt data) and says so only
        # on the C-level stderr, so count them here.
        in_records = sum(
            len(self.reader.offsets[type_id]) * self.reader.formats[type_id].len
            for type_id in self.types.values()
        )
        overhang = max(ends.values()) - self.size if self.cut_type else 0
        self.skipped_bytes = max(0, self.size - (in_records - overhang))

    def close(self) -> None:
        self.reader.close()

    def count(self, name: str) -> int:
        return len(self.reader.offsets[self.types[name]])

    def columns(self, name: str) -> list[str]:
        return list(self.reader.formats[self.types[name]].columns)

    def records(self, name: str) -> np.ndarray:
        """Every complete record of type `name` as a structured array ``(n,)``."""
        fmt = self.reader.formats[self.types[name]]
        dtype = format_dtype(fmt.format, fmt.columns)
        if dtype.itemsize + HEADER_BYTES != fmt.len:
            raise IngestError(
                f"{self.path}: the FMT record of {name} gives length {fmt.len} but format "
                f"{fmt.format!r} packs {dtype.itemsize + HEADER_BYTES} bytes; the log is "
                "damaged: download it from the autopilot again"
            )
        offsets = np.asarray(self.reader.offsets[self.types[name]], dtype=np.int64)
        complete = offsets + fmt.len <= self.size
        offsets = offsets[complete]  # drops a record cut off by the end of the file
        data = np.frombuffer(self.reader.data_map, dtype=np.uint8)
        try:
            payload = data[offsets[:, None] + np.arange(HEADER_BYTES, fmt.len)]
        finally:
            del data  # release the buffer, or the mmap cannot be closed
        return payload.view(dtype).reshape(-1)

    def instances(self, name: str, records: np.ndarray) -> dict[str, np.ndarray]:
        """Stream name -> its records: one stream, or one per value of the instance field."""
        field = self.reader.formats[self.types[name]].instance_field
        if field is None or field not in (records.dtype.names or ()):
            return {name: records}
        values = records[field]
        if values.dtype.kind == "S":
            return {name: records}
        return {
            name if int(k) == 0 else f"{name}:{int(k)}": records[values == k]
            for k in np.unique(values)
        }


def _times_ns(path: Path, name: str, records: np.ndarray) -> np.ndarray | None:
    names = records.dtype.names or ()
    field = next((f for f in ("TimeUS", "TimeMS") if f in names), None)
    if field is None:
        return None
    per_ns = US_TO_NS if field == "TimeUS" else MS_TO_NS
    stamps = records[field]
    if len(stamps) and int(stamps.max()) > np.iinfo(np.int64).max // per_ns:
        raise IngestError(
            f"{path}: message {name!r} has a {field} of {int(stamps.max())}, beyond the int64 "
            "nanosecond range; the log is corrupt there: cut it before that point"
        )
    # Below that bound the cast and the product are exact.
    return stamps.astype(np.int64) * per_ns


def _numeric(records: np.ndarray) -> list[str]:
    return [f for f in records.dtype.names or () if records.dtype[f].kind in "biuf"]


def _warnings(log: _Log, last_time_ns: int | None) -> list[str]:
    found = []
    if log.cut_type is not None:
        after = "" if last_time_ns is None else f" up to {last_time_ns * 1e-9:.3f} s after boot"
        found.append(
            f"{log.path}: the file ends in the middle of a {log.cut_type} record (cut off "
            f"while logging); the data{after} was read and the partial record was dropped"
        )
    if log.skipped_bytes:
        found.append(
            f"{log.path}: {log.skipped_bytes} byte(s) belong to no record (corrupt data that "
            "pymavlink skipped); the streams read may miss samples there"
        )
    found.extend(f"{log.path}: pymavlink: {line}" for line in log.complaints)
    return found


def inspect_dataflash(path: str | os.PathLike[str]) -> list[StreamInfo]:
    """List every message type (instance) of a DataFlash log with its count, rate and fields.

    Parameters
    ----------
    path
        An ArduPilot ``.bin`` log.

    Returns
    -------
    list of StreamInfo
        Sorted by stream name, only types with records; ``type`` is ``"dataflash"``,
        ``rate_hz`` the median over positive ``TimeUS`` intervals (NaN for types without a
        time field, FMT among them), ``fields`` the FMT column names.

    Raises
    ------
    IngestError
        The file is missing, empty, not DataFlash or cannot be indexed.
    """
    log = _Log(Path(path))
    infos = []
    try:
        for name in log.types:
            if log.count(name) == 0:
                continue
            for stream, records in log.instances(name, log.records(name)).items():
                infos.append(
                    StreamInfo(
                        name=stream,
                        type=FORMAT,
                        count=len(records),
                        rate_hz=median_rate_hz(_times_ns(log.path, name, records)),
                        fields=tuple(log.columns(name)),
                    )
                )
    finally:
        log.close()
    return sorted(infos, key=lambda info: info.name)


def read_dataflash(
    path: str | os.PathLike[str],
    wanted: Mapping[str, Collection[str]] | None = None,
    *,
    missing: str = "raise",
) -> RawLog:
    """Read the wanted message types and fields of an ArduPilot DataFlash log as raw streams.

    Parameters
    ----------
    path
        An ArduPilot ``.bin`` log.
    wanted
        Stream name (``ATT``, ``IMU``, ``IMU:1``) -> field names (``Roll``, ``GyrX``, ...).
        Only these message types are decoded. An empty collection of fields takes every
        numeric field; ``None`` takes every message type that has a time field.
    missing
        ``raise`` (default): a wanted stream or field the log lacks raises `IngestError`.
        ``skip``: an absent stream is left out and listed with the reason in
        ``info["skipped"]``; absent fields are left out and listed in
        ``info["skipped_fields"]`` (stream -> fields), for the ingest engine, which asks for
        every alternative of a profile.

    Returns
    -------
    RawLog
        Format ``"dataflash"``; one `Stream` per wanted stream with ``t_ns`` from ``TimeUS``
        (int64 ns, exactly 1000 x the logged microseconds since boot) and float64 fields
        ``(n,)`` in the units ArduPilot logs them (degrees, deg/s, m, m/s, m/s^2, V, PWM us),
        centi-unit fields already scaled as pymavlink scales them. ``info`` holds
        ``message_types`` (every type in the log with its record count), ``truncated``,
        ``last_time_ns`` and ``skipped_bytes`` (bytes in no record); ``warnings`` the
        recoverable defects (a record cut off at the end of the file, bytes pymavlink
        skipped), each naming the file.

    Raises
    ------
    IngestError
        The file is missing, empty, not DataFlash, holds no message formats or cannot be
        indexed; with ``missing="raise"`` a wanted stream or field is not in the log.
    """
    if missing not in ("raise", "skip"):
        raise ValueError(f"missing must be 'raise' or 'skip', got {missing!r}")
    log = _Log(Path(path))
    try:
        return _read(log, wanted, missing)
    finally:
        log.close()


def _system_id_settings(log: _Log) -> list[dict[str, float]]:
    """ArduCopter's SystemID settings records (SIDS: TimeUS Ax Mag FSt FSp TFin TC TR TFout,
    one per start of the mode), each field as a float, ``t_ns`` its time."""
    records = log.records("SIDS")
    t_ns = _times_ns(log.path, "SIDS", records)
    fields = [f for f in _numeric(records) if f not in ("TimeUS", "TimeMS")]
    return [
        {"t_ns": float(t_ns[k]) if t_ns is not None else math.nan}
        | {f: float(records[f][k]) for f in fields}
        for k in range(len(records))
    ]


def _read(log: _Log, wanted: Mapping[str, Collection[str]] | None, missing: str) -> RawLog:
    path = log.path
    if wanted is None:
        names = [n for n in log.types if n not in META_TYPES and log.count(n)]
    else:
        names = sorted({stream.split(":")[0] for stream in wanted})
    available: dict[str, tuple[str, np.ndarray, np.ndarray]] = {}
    for name in names:
        if name not in log.types or log.count(name) == 0:
            continue
        for stream, records in log.instances(name, log.records(name)).items():
            t_ns = _times_ns(path, name, records)
            if t_ns is not None:
                available[stream] = (name, t_ns, records)
    if wanted is None:
        wanted = {stream: () for stream in available}

    absent_streams = [s for s in wanted if s not in available]
    if absent_streams and missing == "raise":
        has = ", ".join(info.name for info in inspect_dataflash(path) if info.count)
        raise IngestError(
            f"{path}: no message {', '.join(map(repr, absent_streams))} with a TimeUS field; "
            f"the log has {has}. Pick a profile alternative or mapping that uses these, or "
            "enable the message in ArduPilot's LOG_BITMASK"
        )
    streams: dict[str, Stream] = {}
    skipped = {s: f"no message {s} in the log" for s in absent_streams}
    skipped_fields: dict[str, list[str]] = {}
    for stream, fields in wanted.items():
        if stream in skipped:
            continue
        name, t_ns, records = available[stream]
        numeric = _numeric(records)
        chosen = list(fields) or [f for f in numeric if f not in ("TimeUS", "TimeMS")]
        absent = [f for f in chosen if f not in numeric]
        if absent and missing == "raise":
            raise IngestError(
                f"{path}: message {stream!r} has no numeric field "
                f"{', '.join(map(repr, absent))}; its fields are "
                f"{', '.join(log.columns(name))}. Fix the mapping or profile to use one of them"
            )
        if absent:
            skipped_fields[stream] = absent
        fmt = log.reader.formats[log.types[name]]
        scale = _multipliers(fmt.format, records.dtype)
        streams[stream] = Stream(
            name=stream,
            t_ns=t_ns,
            fields={
                f: records[f].astype(np.float64) * scale.get(f, 1.0)
                for f in chosen
                if f not in absent
            },
            time_source="log",
            type=FORMAT,
        )
    last = [int(t[-1]) for _, t, _ in available.values() if len(t)]
    info: dict[str, Any] = {
        "message_types": {n: log.count(n) for n in log.types if log.count(n)},
        "truncated": log.cut_type is not None,
        "last_time_ns": max(last) if last else None,
        "skipped_bytes": log.skipped_bytes,
    }
    if missing == "skip":
        info["skipped"] = skipped
        info["skipped_fields"] = skipped_fields
    if "SIDS" in log.types and log.count("SIDS"):
        info["system_id"] = _system_id_settings(log)
    return RawLog(
        path=path,
        format=FORMAT,
        streams=streams,
        info=info,
        warnings=_warnings(log, info["last_time_ns"]),
    )
