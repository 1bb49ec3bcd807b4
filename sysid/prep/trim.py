"""The airborne part of a flight, and command saturation.

Airborne means from lift-off (5 cm above the take-off point with the motors running) to
touch-down: the first return to within 5 cm of the take-off height (or the motors stopping)
after lift-off. A flight that bounces on landing thus ends before the impact; the last
`TOUCHDOWN_MARGIN_S` before it go too, since smoothed derivatives smear the impact into them.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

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


def motors_running(frame: pd.DataFrame, controls: dict[str, Any]) -> np.ndarray:
    """Per sample: do the controls ask for thrust? True throughout for a log without controls."""
    kind = controls.get("kind", "none")
    n = len(frame)
    if kind == "none":
        return np.ones(n, dtype=bool)
    if kind == "motors":
        u = frame[list(controls["columns"])].to_numpy()
        ranges = control_ranges(controls)
        if ranges is None:
            lo, hi = np.nanmin(u, axis=0), np.nanmax(u, axis=0)
        else:
            lo, hi = ranges[:, 0], ranges[:, 1]
        return (u > lo + RUNNING_FRACTION * (hi - lo)).any(axis=1)
    thrust = frame["u1"].to_numpy()
    return thrust > (RUNNING_FRACTION if kind != "wrench_si" else 0.0)


def airborne_span(
    frame: pd.DataFrame, controls: dict[str, Any], *, height_m: float = LIFTOFF_HEIGHT_M
) -> tuple[int, int] | None:
    """Half-open row range from lift-off to touch-down, or None if it never leaves the ground.

    The take-off point is the median height over the first half second of the segment; a
    segment that is still airborne at its end keeps its last sample.
    """
    t = frame["t"].to_numpy()
    z = frame["z"].to_numpy()
    first = t < t[0] + TAKEOFF_WINDOW_S
    ground_z = float(np.median(z[first]))
    up = (ground_z - z > height_m) & motors_running(frame, controls)  # NED: up is -z
    if not up.any():
        return None
    lift_off = int(np.argmax(up))
    down = np.flatnonzero(~up[lift_off:])
    if len(down) == 0:
        return lift_off, len(frame)  # still in the air when the log ends
    touch_down = lift_off + int(down[0])
    dt = (t[-1] - t[0]) / max(len(t) - 1, 1)
    end = max(lift_off + 1, touch_down - int(round(TOUCHDOWN_MARGIN_S / dt)))
    return lift_off, end


def saturated(frame: pd.DataFrame, controls: dict[str, Any]) -> np.ndarray:
    """Per sample: is any command at the edge of its range?

    For ``attitude_thrust`` only the thrust has a range; a log without ranges flags nothing.
    """
    ranges = control_ranges(controls)
    if ranges is None:
        return np.zeros(len(frame), dtype=bool)
    columns = list(controls["columns"])
    if controls.get("kind") == "attitude_thrust":
        columns, ranges = columns[:1], ranges[:1]
    u = frame[columns].to_numpy()
    lo, hi = ranges[:, 0], ranges[:, 1]
    margin = SATURATION_FRACTION * (hi - lo)
    return ((u <= lo + margin) | (u >= hi - margin)).any(axis=1)
