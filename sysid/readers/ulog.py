"""PX4 ULog reader: raw streams through pyulog, one stream per logged message instance.

A message logged with several instances is named ``name`` for multi_id 0 and ``name:k`` for
multi_id k > 0. Field names are pyulog's flattened names (``q[0]``, ``xyz[2]``,
``esc[1].esc_rpm``). Times come from each message's own ``timestamp`` field (microseconds
since boot) and are kept as int64 nanoseconds, converted exactly by integer multiplication.

Timestamps that go backwards or repeat within a stream are kept as read: the alignment stage
decides what to do with them, and a reader that silently reorders would hide a logger defect.

pyulog skips what it cannot parse instead of failing; this module turns what it skipped into
warnings on the returned `RawLog` (dropouts, corrupt messages, a tail cut off mid-message), and
every exception it raises into an `IngestError` naming the file.
"""

from __future__ import annotations

import contextlib
import io
import os
from collections.abc import Collection, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from pyulog.core import ULog

from sysid.errors import IngestError
from sysid.readers.streams import RawLog, Stream, StreamInfo, median_rate_hz

FORMAT = "ulog"
US_TO_NS = 1000
_HEADER_BYTES = 16  # magic (7), version (1), start timestamp (8)
_MAX_TIMESTAMP_US = np.iinfo(np.int64).max // US_TO_NS

# A complete logging message appended after the file's last byte. If pyulog parses it as a
# message of its own, the file ended on a message boundary; if not, the last message was cut
# off (pyulog stops there silently). Detecting truncation this way costs one extra message,
# where wrapping `read` to spot a short read costs a Python call per message (~50 % slower).
_SENTINEL_TEXT = b"sysid: end of file sentinel 7f3a9c"
_SENTINEL = (
    (1 + 8 + len(_SENTINEL_TEXT)).to_bytes(2, "little")
    + bytes([ULog.MSG_TYPE_LOGGING, ord("7")])
    + (0).to_bytes(8, "little")
    + _SENTINEL_TEXT
)


class _FileWithSentinel(io.RawIOBase):
    """A read-only raw file whose content is the file followed by `_SENTINEL`."""

    # `closed` as a slot, not IOBase's property: a BufferedReader reads `raw.closed` on every
    # read, pyulog reads twice per message, and the property made the parse ~8 % slower.
    __slots__ = ("closed", "_file", "_size", "_total", "_pos")

    def __init__(self, path: Path) -> None:
        self.closed = False
        self._file = open(path, "rb")  # noqa: SIM115 - closed by close()
        self._size = os.fstat(self._file.fileno()).st_size
        self._total = self._size + len(_SENTINEL)
        self._pos = 0

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def tell(self) -> int:
        return self._pos

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        base = {io.SEEK_SET: 0, io.SEEK_CUR: self._pos, io.SEEK_END: self._total}[whence]
        if base + offset < 0:
            # As a real file does: pyulog's corruption recovery can seek before the start.
            raise OSError(22, "Invalid argument: seek before the start of the file")
        self._pos = base + offset
        return self._pos

    def readinto(self, buffer: Any) -> int:
        view = memoryview(buffer).cast("B")
        n_read = 0
        if self._pos < self._size:
            self._file.seek(self._pos)
            n_read = self._file.readinto(view[: self._size - self._pos]) or 0
        if n_read < len(view) and self._pos + n_read >= self._size:
            start = self._pos + n_read - self._size
            tail = _SENTINEL[start : start + len(view) - n_read]
            view[n_read : n_read + len(tail)] = tail
            n_read += len(tail)
        self._pos += n_read
        return n_read

    def close(self) -> None:
        self._file.close()
        super().close()
        self.closed = True


def _parse(path: Path, message_names: list[str] | None) -> tuple[ULog, list[str], bool]:
    """Parse `path` with pyulog; return the log, pyulog's printed complaints, and truncation."""
    if not path.exists():
        raise IngestError(f"{path}: no such file; check the path")
    if not path.is_file():
        raise IngestError(f"{path}: not a file; give the path of a .ulg log")
    if path.stat().st_size == 0:
        raise IngestError(f"{path}: the file is empty (0 bytes); it is not a ULog")
    with open(path, "rb") as handle:
        header = handle.read(_HEADER_BYTES)
    if not header.startswith(ULog.HEADER_BYTES[: len(header)]) or len(header) < 7:
        raise _not_ulog(path)
    if len(header) < _HEADER_BYTES:
        raise IngestError(
            f"{path}: the file is cut off inside the ULog header ({len(header)} bytes); "
            "it holds no data: copy the log from the vehicle again"
        )
    printed = io.StringIO()
    # pyulog reports corruption by printing to stdout: keep it for the warnings instead.
    with contextlib.redirect_stdout(printed):
        handle = io.BufferedReader(_FileWithSentinel(path), buffer_size=1 << 16)
        try:
            ulog = ULog(handle, message_names, disable_str_exceptions=True)
        except Exception as err:  # pyulog raises many kinds on malformed input
            raise _wrap(path, err) from err
        finally:
            handle.close()
    logged = ulog.logged_messages
    truncated = not (logged and logged[-1].message == _SENTINEL_TEXT.decode())
    if not truncated:
        logged.pop()
    else:
        # The sentinel may have been swallowed into the cut-off message and parsed as its
        # payload: read the file again as it is, where pyulog stops silently at the cut.
        printed = io.StringIO()
        with contextlib.redirect_stdout(printed):
            try:
                ulog = ULog(str(path), message_names, disable_str_exceptions=True)
            except Exception as err:
                raise _wrap(path, err) from err
    complaints = [line.strip() for line in printed.getvalue().splitlines() if line.strip()]
    return ulog, list(dict.fromkeys(complaints)), truncated


def _not_ulog(path: Path) -> IngestError:
    return IngestError(
        f"{path}: not a ULog file (it does not start with the ULog magic bytes 'ULog'); "
        "give a PX4 .ulg log, or use the reader for its real format"
    )


def _wrap(path: Path, err: Exception) -> IngestError:
    text = str(err)
    if "Header too short" in text or "Failed to parse header" in text:
        return _not_ulog(path)
    return IngestError(
        f"{path}: pyulog cannot parse this ULog ({type(err).__name__}: {text}); the file is "
        "damaged or cut off, or uses a newer ULog feature: copy the log from the vehicle again "
        "or update pyulog"
    )


def _stream_name(data: ULog.Data) -> str:
    return data.name if data.multi_id == 0 else f"{data.name}:{data.multi_id}"


def _times_ns(path: Path, name: str, timestamp_us: np.ndarray) -> np.ndarray:
    if len(timestamp_us) and int(timestamp_us.max()) > _MAX_TIMESTAMP_US:
        raise IngestError(
            f"{path}: message {name!r} has a timestamp of {int(timestamp_us.max())} us, beyond "
            "the int64 nanosecond range; the log is corrupt there: cut it before that point"
        )
    # uint64 -> int64 is exact below the bound checked above; the product is exact too.
    return timestamp_us.astype(np.int64) * US_TO_NS


def _release(ulog: ULog) -> str | None:
    """``v1.14.0``, ``v1.11.2 (dev)``, ... from ``ver_sw_release``; None where absent."""
    version = ulog.get_version_info()
    if version is None or version == (0, 0, 0, 0):
        return None
    return ulog.get_version_info_str() or "v{}.{}.{} (dev)".format(*version[:3])


def _info(ulog: ULog) -> dict[str, Any]:
    info_msgs = ulog.msg_info_dict
    dropouts = [
        {"t_ns": int(d.timestamp) * US_TO_NS, "duration_ms": int(d.duration)} for d in ulog.dropouts
    ]
    return {
        "start_time_us": int(ulog.start_timestamp),
        "start_time_ns": int(ulog.start_timestamp) * US_TO_NS,
        "last_time_us": int(ulog.last_timestamp),
        "software_version": info_msgs.get("ver_sw"),
        "software_release": _release(ulog),
        "software_branch": info_msgs.get("ver_sw_branch"),
        "system": info_msgs.get("sys_name"),
        "hardware": info_msgs.get("ver_hw"),
        "dropouts": dropouts,
        "dropout_total_ms": sum(d["duration_ms"] for d in dropouts),
        "file_corrupt": bool(ulog.file_corruption),
    }


def _warnings(path: Path, ulog: ULog, complaints: list[str], truncated: bool) -> list[str]:
    found: list[str] = []
    if ulog.dropouts:
        total_ms = sum(int(d.duration) for d in ulog.dropouts)
        first_s = (int(ulog.dropouts[0].timestamp) - int(ulog.start_timestamp)) * 1e-6
        found.append(
            f"{path}: {len(ulog.dropouts)} logging dropout(s) totalling {total_ms} ms (the "
            f"first {first_s:.3f} s after the log start): messages were lost there and their "
            "streams have gaps"
        )
    if truncated:
        found.append(
            f"{path}: the file ends in the middle of a message (cut off while logging); the "
            f"data up to {(int(ulog.last_timestamp) - int(ulog.start_timestamp)) * 1e-6:.3f} s "
            "after the log start was read and the partial message after it was dropped"
        )
    if ulog.file_corruption:
        found.append(
            f"{path}: pyulog found corrupt data and skipped it; the streams read may miss "
            "samples there"
        )
    found.extend(f"{path}: pyulog: {line}" for line in complaints)
    return found


def inspect_ulog(path: str | os.PathLike[str]) -> list[StreamInfo]:
    """List every logged message instance of a ULog with its count, rate and fields.

    pyulog finds the subscriptions only while reading the data section, so this parses the
    file once in full (about 0.1 s for a 4 MB log).

    Parameters
    ----------
    path
        A PX4 ``.ulg`` file.

    Returns
    -------
    list of StreamInfo
        Sorted by stream name; ``type`` is ``"ulog"``, ``rate_hz`` the median over positive
        timestamp intervals (NaN with fewer than two distinct timestamps), ``fields``
        pyulog's flattened field names, ``timestamp`` first.
    """
    path = Path(path)
    ulog, _, _ = _parse(path, None)
    infos = [
        StreamInfo(
            name=_stream_name(data),
            type=FORMAT,
            count=len(data.data["timestamp"]),
            rate_hz=median_rate_hz(data.data["timestamp"], 1e6),
            fields=tuple(f.field_name for f in data.field_data),
        )
        for data in ulog.data_list
    ]
    return sorted(infos, key=lambda info: info.name)


def read_ulog(
    path: str | os.PathLike[str],
    wanted: Mapping[str, Collection[str]] | None = None,
    *,
    missing: str = "raise",
) -> RawLog:
    """Read the wanted messages and fields of a ULog as raw streams.

    Parameters
    ----------
    path
        A PX4 ``.ulg`` file.
    wanted
        Stream name (``vehicle_attitude``, ``battery_status:1``) -> field names
        (``q[0]``, ...). Only these messages are parsed (pyulog's message filter), which is
        what makes a read fast. An empty collection of fields takes every field; ``None``
        takes every message and field.
    missing
        ``raise`` (default): a wanted message or field the log lacks raises `IngestError`.
        ``skip``: an absent message is left out and listed with the reason in
        ``info["skipped"]``; absent fields are left out of their stream and listed in
        ``info["skipped_fields"]`` (stream -> fields). For callers (the ingest engine) that
        ask for every alternative of a profile and take the first one present.

    Returns
    -------
    RawLog
        Format ``"ulog"``; one `Stream` per wanted message with ``t_ns`` from its
        ``timestamp`` field (int64 ns, exactly 1000 x the logged microseconds, kept in logged
        order even where it goes backwards) and float64 fields ``(n,)``. ``info`` holds the
        log start time (``start_time_us``/``start_time_ns``), ``software_version`` (git
        hash), ``software_release``, ``system``, ``hardware``, ``dropouts``, ``file_corrupt``
        and ``truncated``; ``warnings`` the recoverable defects (dropouts, corrupt data
        skipped, a truncated tail), each naming the file.

    Raises
    ------
    IngestError
        The file is missing, empty, not a ULog or cannot be parsed; with ``missing="raise"``
        a wanted message or field is not in the log (the message lists what the log has).
    """
    if missing not in ("raise", "skip"):
        raise ValueError(f"missing must be 'raise' or 'skip', got {missing!r}")
    path = Path(path)
    base_names = None if wanted is None else sorted({name.split(":")[0] for name in wanted})
    ulog, complaints, truncated = _parse(path, base_names)
    available = {_stream_name(data): data for data in ulog.data_list}

    if wanted is None:
        wanted = {name: () for name in available}
    absent_streams = [name for name in wanted if name not in available]
    if absent_streams and missing == "raise":
        raise IngestError(_missing_message_text(path, absent_streams, truncated))

    streams: dict[str, Stream] = {}
    skipped = {name: f"no message {name} in the log" for name in absent_streams}
    skipped_fields: dict[str, list[str]] = {}
    for name, fields in wanted.items():
        if name in skipped:
            continue
        data = available[name]
        every = [f.field_name for f in data.field_data if f.field_name != "timestamp"]
        names = list(fields) or every
        absent = [f for f in names if f not in data.data]
        if absent and missing == "raise":
            raise IngestError(
                f"{path}: message {name!r} has no field {', '.join(map(repr, absent))}; its "
                f"fields are {', '.join(f.field_name for f in data.field_data)}. Fix the "
                "mapping or profile to use one of them"
            )
        if absent:
            skipped_fields[name] = absent
        streams[name] = Stream(
            name=name,
            t_ns=_times_ns(path, name, data.data["timestamp"]),
            fields={f: data.data[f].astype(np.float64) for f in names if f not in absent},
            time_source="log",
            type=FORMAT,
        )
    info = _info(ulog)
    info["truncated"] = truncated
    if missing == "skip":
        info["skipped"] = skipped
        info["skipped_fields"] = skipped_fields
    return RawLog(
        path=path,
        format=FORMAT,
        streams=streams,
        info=info,
        warnings=_warnings(path, ulog, complaints, truncated),
    )


def _missing_message_text(path: Path, missing: list[str], truncated: bool) -> str:
    # The filtered parse knows only the wanted messages: list the others on this error path.
    has = [info.name for info in inspect_ulog(path)]
    if not has:
        cut = " and is truncated" if truncated else ""
        return (
            f"{path}: the log holds no logged data at all (its data section is empty{cut}); "
            "it cannot provide "
            f"{', '.join(map(repr, missing))}. Use a log recorded while the logger was running"
        )
    return (
        f"{path}: no logged message {', '.join(map(repr, missing))}; the log has "
        f"{', '.join(has)}. Pick a profile alternative or mapping that uses these, or enable "
        "the message in the PX4 logger (SDLOG_PROFILE / logger_topics.txt)"
    )
