"""The airborne part of a flight, and command saturation.

Flight detection (lift-off, touch-down, several flights, logs that start or end in the air)
lives in `sysid.prep.flights`; `airborne_span` here is its first flight, for callers that
want one span.

Saturation is judged against the range in use (`range_in_use`): the declared range (profile,
mapping or vehicle) where the commands stay inside it, else the span of the commands
themselves. A sample is saturated where a command sits within `SATURATION_FRACTION` of that
range of its minimum or its maximum for a plateau of at least `SATURATION_MIN_RUN_SAMPLES`
grid samples and `SATURATION_MIN_RUN_S` seconds; a command that touches an edge once is not.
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
    "range_in_use",
    "saturated",
]

# Saturation (see the module docstring). 0.5 % of the range: PWM is integer microseconds, and
# an ESC at its limit jitters by a count or two (3 us of a 610 us range in use).
SATURATION_FRACTION = 5e-3
# A plateau: 3 samples at the least (one grid sample between two is an interpolated touch),
# and 50 ms, several samples of a command stream at 100 Hz (the mavros and Crazyflie rate).
SATURATION_MIN_RUN_SAMPLES = 3
SATURATION_MIN_RUN_S = 0.05
# Commands beyond the declared range by more than this fraction of it: the range is not the
# one in use (float32 storage and rounding stay far inside it).
OUTSIDE_RANGE_FRACTION = 1e-3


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


def _saturable(controls: dict[str, Any]) -> list[int]:
    """Indices of the control columns that saturate: for ``attitude_thrust`` the thrust only."""
    n = len(controls.get("columns", []))
    return [0] if controls.get("kind") == "attitude_thrust" and n else list(range(n))


def range_in_use(
    commands: Sequence[np.ndarray], controls: dict[str, Any]
) -> tuple[list[list[float]], bool, str]:
    """The command range in use: the declared one, or the data's span where they leave it.

    Parameters
    ----------
    commands
        One ``(n_k,)`` array per control column (in ``controls["columns"]`` order), the
        samples of the log inside ``--start``/``--end``, in the commands' unit.
    controls
        The controls record, with its declared ``range`` (``(m, 2)`` per column).

    Returns
    -------
    ranges
        ``(m, 2)`` per-column ``[lo, hi]`` in use: the declared range where every saturable
        column stays inside it (within `OUTSIDE_RANGE_FRACTION`); else, for the columns
        outside, the span of the data (pooled over all motors for ``motors``: one ESC range).
    estimated
        Whether any column's range was estimated from the data.
    message
        A warning line when estimated, else ``""``.
    """
    declared = control_ranges(controls)
    if declared is None:
        return [], False, ""
    columns = list(controls["columns"])
    if declared.ndim == 1:  # one [lo, hi] for every column
        declared = np.tile(declared, (len(columns), 1))
    ranges = declared.copy()
    outside = []
    spans = {}
    for i in _saturable(controls):
        u = np.asarray(commands[i], dtype=float)
        u = u[np.isfinite(u)]
        if not len(u):
            continue
        lo, hi = declared[i]
        spans[i] = (float(u.min()), float(u.max()))
        tol = OUTSIDE_RANGE_FRACTION * (hi - lo)
        if spans[i][0] < lo - tol or spans[i][1] > hi + tol:
            outside.append(i)
    if controls.get("kind") == "motors" and outside:
        outside = sorted(spans)  # the motors share one range: estimate it from all of them
        pooled = (min(a for a, _ in spans.values()), max(b for _, b in spans.values()))
        spans = {i: pooled for i in spans}
    outside = [i for i in outside if spans[i][1] > spans[i][0]]  # a constant says no range
    for i in outside:
        ranges[i] = spans[i]
    if not outside:
        return ranges.tolist(), False, ""
    unit = controls.get("unit") or ""
    lines = [
        f"{columns[i]} {spans[i][0]:.6g}-{spans[i][1]:.6g} {unit}".rstrip()
        + f" (declared {declared[i][0]:.6g}-{declared[i][1]:.6g})"
        for i in outside
    ]
    if controls.get("kind") == "motors":
        i = outside[0]
        lines = [
            f"{columns[outside[0]]}..{columns[outside[-1]]} span "
            f"{spans[i][0]:.6g}-{spans[i][1]:.6g} {unit}".rstrip()
            + f", outside the declared {declared[i][0]:.6g}-{declared[i][1]:.6g}"
        ]
    message = (
        f"controls: {'; '.join(lines)}: saturation is judged against the range in use "
        "estimated from the data (controls.range_in_use); models still normalise by the "
        "declared range (controls.range)"
    )
    return ranges.tolist(), True, message


def _plateaus(edge: np.ndarray, min_run: int) -> np.ndarray:
    """``(n,)`` True inside runs of at least `min_run` consecutive True of `edge`."""
    padded = np.r_[False, edge, False].astype(np.int8)
    bounds = np.flatnonzero(np.diff(padded))
    starts, ends = bounds[::2], bounds[1::2]
    out = np.zeros(len(edge), dtype=bool)
    long = (ends - starts) >= min_run
    for a, b in zip(starts[long].tolist(), ends[long].tolist(), strict=True):  # a few runs
        out[a:b] = True
    return out


def saturation_min_run(frame: Segment | pd.DataFrame) -> int:
    """Grid samples a plateau needs: `SATURATION_MIN_RUN_SAMPLES` and `SATURATION_MIN_RUN_S`."""
    n = _n_rows(frame)
    has_t = "t" in frame.columns if isinstance(frame, pd.DataFrame) else "t" in frame
    if not has_t or n < 2:
        return SATURATION_MIN_RUN_SAMPLES
    t = np.asarray(frame["t"], dtype=float)
    dt = (t[-1] - t[0]) / (n - 1)
    by_time = int(np.ceil(SATURATION_MIN_RUN_S / dt - 1e-9)) if dt > 0 else 0
    return max(SATURATION_MIN_RUN_SAMPLES, by_time)


def saturated(frame: Segment | pd.DataFrame, controls: dict[str, Any]) -> np.ndarray:
    """Per sample: does any command sit on a plateau at an edge of its range in use?

    Parameters
    ----------
    frame
        A segment's columns or a DataFrame with the control columns (and ``t``, s, for the
        plateau's minimum duration; without it only `SATURATION_MIN_RUN_SAMPLES` counts).
    controls
        The controls record: ``range_in_use`` where ingest estimated it, else ``range``.

    Returns
    -------
    np.ndarray
        ``(n,)`` bool. For ``attitude_thrust`` only the thrust has a range; a log without
        ranges flags nothing.
    """
    rng = controls.get("range_in_use") or controls.get("range")
    if not rng:
        return np.zeros(_n_rows(frame), dtype=bool)
    ranges = np.asarray(rng, dtype=float)
    if ranges.ndim == 1:
        ranges = np.tile(ranges, (len(controls["columns"]), 1))
    index = _saturable(controls)
    columns = [controls["columns"][i] for i in index]
    ranges = ranges[index]
    u = _columns(frame, columns)
    lo, hi = ranges[:, 0], ranges[:, 1]
    margin = SATURATION_FRACTION * (hi - lo)
    min_run = saturation_min_run(frame)
    flags = np.zeros(len(u), dtype=bool)
    for edge in (u <= lo + margin, u >= hi - margin):
        # Per column and edge (a plateau stays at one edge), where any sample is there at all.
        for j in np.flatnonzero(edge.any(axis=0)).tolist():
            flags |= _plateaus(edge[:, j], min_run)
    return flags
