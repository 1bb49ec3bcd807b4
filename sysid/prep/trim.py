"""The airborne part of a flight, and command saturation.

Airborne means from lift-off (5 cm above the take-off point with the motors running) to
touch-down: the first return to within 5 cm of the take-off height (or the motors stopping)
after lift-off. A flight that bounces on landing thus ends before the impact; the last
`TOUCHDOWN_MARGIN_S` before it go too, since smoothed derivatives smear the impact into them.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

if TYPE_CHECKING:
    from sysid.prep.align import Segment

LIFTOFF_HEIGHT_M = 0.05
TAKEOFF_WINDOW_S = 0.5
TOUCHDOWN_MARGIN_S = 0.1
RUNNING_FRACTION = 0.05  # of the command range: below it a motor counts as stopped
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


def motors_running(frame: Segment | pd.DataFrame, controls: dict[str, Any]) -> np.ndarray:
    """Per sample: do the controls ask for thrust? True throughout for a log without controls."""
    kind = controls.get("kind", "none")
    n = _n_rows(frame)
    if kind == "none":
        return np.ones(n, dtype=bool)
    if kind == "motors":
        u = _columns(frame, controls["columns"])
        ranges = control_ranges(controls)
        if ranges is None:
            lo, hi = np.nanmin(u, axis=0), np.nanmax(u, axis=0)
        else:
            lo, hi = ranges[:, 0], ranges[:, 1]
        return (u > lo + RUNNING_FRACTION * (hi - lo)).any(axis=1)
    thrust = np.asarray(frame["u1"])
    return thrust > (RUNNING_FRACTION if kind != "wrench_si" else 0.0)


def airborne_span(
    frame: Segment | pd.DataFrame,
    controls: dict[str, Any],
    *,
    height_m: float = LIFTOFF_HEIGHT_M,
) -> tuple[int, int] | None:
    """Half-open row range from lift-off to touch-down, or None if it never leaves the ground.

    The take-off point is the median height over the first half second of the segment; a
    segment that is still airborne at its end keeps its last sample.
    """
    t = np.asarray(frame["t"])
    z = np.asarray(frame["z"])
    first = t < t[0] + TAKEOFF_WINDOW_S
    ground_z = float(np.median(z[first]))
    up = (ground_z - z > height_m) & motors_running(frame, controls)  # NED: up is -z
    if not up.any():
        return None
    lift_off = int(np.argmax(up))
    down = np.flatnonzero(~up[lift_off:])
    if len(down) == 0:
        return lift_off, len(t)  # still in the air when the log ends
    touch_down = lift_off + int(down[0])
    dt = (t[-1] - t[0]) / max(len(t) - 1, 1)
    end = max(lift_off + 1, touch_down - int(round(TOUCHDOWN_MARGIN_S / dt)))
    return lift_off, end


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
