"""Raw streams: what every reader returns, before a profile maps them to the canonical schema."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from sysid.errors import IngestError


def median_rate_hz(times: np.ndarray | None, ticks_per_s: float = 1e9) -> float:
    """Median rate over the positive intervals of `times` (some streams repeat a stamp).

    Parameters
    ----------
    times
        Integer time stamps (ns by default), increasing; None for none.
    ticks_per_s
        Stamps per second: 1e9 for ns, 1e6 for the us of ULog.

    Returns
    -------
    float
        Hz; NaN with fewer than two distinct stamps.
    """
    if times is None:
        return float("nan")
    steps = np.diff(np.asarray(times).astype(np.int64))
    steps = steps[steps > 0]
    return float(ticks_per_s / np.median(steps)) if len(steps) else float("nan")


class StreamInfo(NamedTuple):
    """What `sysid inspect` shows of one topic, ULog message or CSV column group."""

    name: str
    type: str  # message type ("geometry_msgs/msg/PoseStamped"), "ulog", or "csv"
    count: int
    rate_hz: float
    fields: tuple[str, ...]


@dataclass
class Stream:
    """One timestamped stream: int64 nanosecond times and float64 fields of the same length.

    ``time_source`` says where the times came from: ``header`` (message header stamps),
    ``receive`` (bag receive times), ``log`` (the log's own timestamps), ``column`` or
    ``previous`` (a record without a time field, stamped with the record before it).
    """

    name: str
    t_ns: np.ndarray
    fields: dict[str, np.ndarray]
    time_source: str = "log"
    type: str = ""

    def __post_init__(self) -> None:
        self.t_ns = np.asarray(self.t_ns, dtype=np.int64)
        for key, values in self.fields.items():
            if len(values) != len(self.t_ns):
                raise IngestError(
                    f"stream {self.name!r}: field {key!r} has {len(values)} values for "
                    f"{len(self.t_ns)} timestamps"
                )

    def __len__(self) -> int:
        return len(self.t_ns)

    def median_interval_s(self) -> float:
        if len(self.t_ns) < 2:
            return float("nan")
        return float(np.median(np.diff(self.t_ns))) * 1e-9

    def rate_hz(self) -> float:
        interval = self.median_interval_s()
        return 1.0 / interval if interval > 0 else float("nan")


@dataclass
class RawLog:
    """Every stream a reader took from one log file, plus what it noticed on the way."""

    path: Path
    format: str  # csv, ulog, bag1, db3, mcap
    streams: dict[str, Stream]
    info: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    def stream(self, name: str) -> Stream:
        try:
            return self.streams[name]
        except KeyError:
            raise IngestError(
                f"{self.path}: no stream {name!r}; it has {', '.join(sorted(self.streams))}"
            ) from None
