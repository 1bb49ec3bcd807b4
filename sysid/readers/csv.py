"""CSV logs (motion capture, Crazyflie, custom exports): one stream holding every column."""

from __future__ import annotations

import csv as stdlib_csv
import gzip
import os
from collections.abc import Collection
from pathlib import Path

import numpy as np
import pandas as pd

from sysid.errors import IngestError
from sysid.readers.profile import TIME_UNIT_NS
from sysid.readers.streams import RawLog, Stream, StreamInfo

STREAM = "csv"


def csv_columns(path: str | os.PathLike[str]) -> list[str]:
    """The header of a CSV file (plain, or gzip-compressed as ``.csv.gz``), without its body."""
    path = Path(path)
    opener = gzip.open if path.suffix.lower() == ".gz" else open
    try:
        with opener(path, "rt", newline="", encoding="utf-8") as handle:
            header = next(stdlib_csv.reader(handle), None)
    except FileNotFoundError:
        raise IngestError(f"{path}: no such file") from None
    except (UnicodeDecodeError, stdlib_csv.Error, OSError, EOFError) as err:
        raise IngestError(f"{path}: not a readable CSV file ({err})") from err
    if not header:
        raise IngestError(f"{path}: empty file; a CSV log needs a header row and samples")
    return [c.strip() for c in header]


def read_csv_log(
    path: str | os.PathLike[str],
    *,
    time_column: str = "t",
    time_unit: str = "s",
    columns: Collection[str] | None = None,
) -> RawLog:
    """Read a CSV log as one stream named ``csv``.

    Only `columns` (plus the time column) are parsed where given. Empty cells become NaN, which
    the profile treats as "no sample of this signal in this row".
    """
    path = Path(path)
    header = csv_columns(path)
    if time_column not in header:
        raise IngestError(
            f"{path}: no time column {time_column!r}; columns are {', '.join(header[:30])}. "
            "Name the time column in the mapping's [time] table"
        )
    wanted = [time_column, *(c for c in (columns or header) if c in header and c != time_column)]
    try:
        frame = pd.read_csv(path, usecols=wanted, skipinitialspace=True, low_memory=False)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as err:
        raise IngestError(f"{path}: not a readable CSV file ({err})") from err
    except (ValueError, OverflowError, MemoryError) as err:
        raise IngestError(f"{path}: cannot parse the CSV ({err})") from err
    warnings = []
    cut = _cut_last_row(path, len(header))
    if cut is not None and len(frame) > 1:
        # A log cut short mid-row (a full disk, a copy stopped): the row is dropped, said so.
        frame = frame.iloc[:-1]
        warnings.append(
            f"{path}: line {cut[0]} has {cut[1]} of the header's {len(header)} fields (the file "
            "was cut short mid-row); dropped that row"
        )
    if frame.empty:
        raise IngestError(f"{path}: no samples below the header")
    fields = {}
    for name in frame.columns:
        values = pd.to_numeric(frame[name], errors="coerce").to_numpy(dtype=float)
        text = frame[name].notna().to_numpy()
        bad = text & ~np.isfinite(values)
        if bad.any() and name == time_column:
            row = int(np.argmax(bad))
            raise IngestError(
                f"{path}: time column {name!r} is not numeric at row {row + 2} "
                f"({frame[name].iloc[row]!r})"
            )
        if bad.any() and bad.mean() > 0.5:
            continue  # a text column (labels, flags): not a signal
        fields[str(name)] = values
    t = fields.pop(time_column)
    ok = np.isfinite(t)
    if not ok.all():
        row = int(np.argmax(~ok))
        raise IngestError(f"{path}: time column {time_column!r} is empty at row {row + 2}")
    scale_ns = TIME_UNIT_NS[time_unit]
    # Subtract the first stamp before scaling: epoch seconds in float64 would lose nanoseconds.
    t0 = t[0]
    t_ns = np.round((t - t0) * scale_ns).astype(np.int64)
    info = {"start_time": float(t0), "time_unit": time_unit, "rows": len(t)}
    streams = {STREAM: Stream(STREAM, t_ns, fields, "column", "csv")}
    return RawLog(path, "csv", streams, info, warnings)


def _cut_last_row(path: Path, n_fields: int) -> tuple[int, int] | None:
    """(line number, fields) of the file's last row where it has fewer fields than the header,
    as when the file was cut short mid-row; None otherwise.

    A last row with every field cannot be told from a whole one (a file may end without a
    newline), so only a short row counts.
    """
    tail, lines = b"", 0
    opener = gzip.open if path.suffix.lower() == ".gz" else open
    with opener(path, "rb") as handle:
        while chunk := handle.read(1 << 20):
            lines += chunk.count(b"\n")
            tail = (tail + chunk)[-(1 << 16) :]
    before, newline, last = tail.rstrip(b"\r\n").rpartition(b"\n")
    text = last.decode("utf-8", errors="replace")
    if not text.strip():
        return None
    fields = len(next(stdlib_csv.reader([text]), []))
    if fields >= n_fields:
        return None
    # its number: one more than the newlines before it
    return lines - tail[len(before) + len(newline) :].count(b"\n") + 1, fields


def inspect_csv(path: str | os.PathLike[str], *, time_column: str = "t") -> list[StreamInfo]:
    """One entry per column with its count of non-empty samples and their rate."""
    raw = read_csv_log(path, time_column=time_column)
    stream = raw.streams[STREAM]
    infos = []
    for name, values in stream.fields.items():
        ok = np.isfinite(values)
        t = stream.t_ns[ok]
        rate = 1e9 / float(np.median(np.diff(t))) if len(t) > 1 else float("nan")
        infos.append(StreamInfo(name, "csv", int(ok.sum()), rate, (name,)))
    return infos
