"""The airborne part of a flight, and command saturation.

Flight detection (lift-off, touch-down, several flights, logs that start or end in the air)
lives in `sysid.prep.flights`; `airborne_span` here is its first flight, for callers that
want one span.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from sysid.prep.flights import (
    LIFTOFF_HEIGHT_M,
    RUNNING_FRACTION,
    TOUCHDOWN_MARGIN_S,
    detect_flights,
    motors_running,
)

if TYPE_CHECKING:
    from sysid.prep.align import Segment

__all__ = [
    "LIFTOFF_HEIGHT_M",
    "RUNNING_FRACTION",
    "TOUCHDOWN_MARGIN_S",
    "airborne_span",
    "control_ranges",
    "motors_running",
    "saturated",
]

SATURATION_FRACTION = 1e-3  # of the command range: this close to an edge counts as saturated


def control_ranges(controls: dict[str, Any]) -> np.ndarray | None:
    """``(m, 2)`` ranges of the control columns (from the profile or the vehicle), or None."""
    ranges = controls.get("range")
    if not ranges:
        return None
    return np.asarray(ranges, dtype=float)


def _n_rows(frame: Segment | pd.DataFrame) -> int:
    """Rows of a DataFrame or of a segment's columns (the ``len`` of a dict counts columns)."""
    if isinstance(frame, pd.DataFrame):
        return len(frame)
    return len(next(iter(frame.values()), ()))


def _columns(frame: Segment | pd.DataFrame, names: Sequence[str]) -> np.ndarray:
    """``(n, len(names))`` values of a segment's columns or a DataFrame's."""
    return np.column_stack([np.asarray(frame[name]) for name in names])


def airborne_span(
    frame: Segment | pd.DataFrame, controls: dict[str, Any]
) -> tuple[int, int] | None:
    """Half-open row range of the first flight (`sysid.prep.flights.detect_flights`), or None
    if the segment never leaves the ground."""
    flights = detect_flights(frame, controls).flights
    return (flights[0].start, flights[0].end) if flights else None


def saturated(frame: Segment | pd.DataFrame, controls: dict[str, Any]) -> np.ndarray:
    """Per sample: is any command at the edge of its range?

    For ``attitude_thrust`` only the thrust has a range; a log without ranges flags nothing.
    """
    ranges = control_ranges(controls)
    if ranges is None:
        return np.zeros(_n_rows(frame), dtype=bool)
    columns = list(controls["columns"])
    if controls.get("kind") == "attitude_thrust":
        columns, ranges = columns[:1], ranges[:1]
    u = _columns(frame, columns)
    lo, hi = ranges[:, 0], ranges[:, 1]
    margin = SATURATION_FRACTION * (hi - lo)
    return ((u <= lo + margin) | (u >= hi - margin)).any(axis=1)
