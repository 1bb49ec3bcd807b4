"""The landed state that the simulator's writers put in each log format, from its own truth.

Autopilots publish their landed state when it changes and, between changes, at a low rate
(PX4's land detector about once a second; mavros' ``extended_state`` as the autopilot sends
EXTENDED_SYS_STATE; ArduPilot logs its state in STAT). The writers take the simulator's
ground contact (``~truth["airborne"]``) and write it at `LANDED_RATES_HZ` plus every change,
so the change is exact in the log whatever the rate.
"""

from __future__ import annotations

import numpy as np

# Rates (Hz) of the landed messages between changes, per writer.
LANDED_RATES_HZ = {"ulog": 1.0, "mavros": 5.0, "px4_ros2": 1.0, "dataflash": 10.0}
# mavros_msgs/ExtendedState landed_state values (MAVLink MAV_LANDED_STATE).
MAV_LANDED_STATE_ON_GROUND = 1
MAV_LANDED_STATE_IN_AIR = 2


def landed_rows(t_s: np.ndarray, on_ground: np.ndarray, rate_hz: float | None) -> np.ndarray:
    """Rows of a dataset at which a landed message is written: ticks at `rate_hz` from the
    first row (every row for None) and every row where the state changes.

    Parameters
    ----------
    t_s
        ``(n,)`` sample times (s).
    on_ground
        ``(n,)`` bool, True where the vehicle rests on the ground.
    rate_hz
        Rate between changes (Hz), or None for every row.
    """
    n = len(t_s)
    if rate_hz is None or n == 0:
        return np.arange(n)
    ticks = np.arange(t_s[0], t_s[-1] + 1e-12, 1.0 / rate_hz)
    rows = np.clip(np.searchsorted(t_s, ticks - 1e-9), 0, n - 1)
    changes = np.flatnonzero(np.diff(on_ground.astype(np.int8))) + 1
    return np.union1d(rows, changes)
