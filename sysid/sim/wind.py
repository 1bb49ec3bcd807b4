"""Wind for the simulator: a steady air velocity plus Ornstein-Uhlenbeck gusts per axis.

Drag acts on the air-relative velocity (`sysid.sim.simulator`); the sidecar records the wind.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

__all__ = ["WindConfig", "wind_series"]


@dataclass(frozen=True)
class WindConfig:
    """Air velocity, world NED (m/s): steady plus Ornstein-Uhlenbeck gusts per axis.

    The gust on each axis is a stationary first-order Gauss-Markov process with standard
    deviation ``gust_std_m_s`` and correlation time ``gust_time_constant_s``.

    Attributes
    ----------
    steady_m_s, gust_std_m_s, gust_time_constant_s
        Steady air velocity and gust standard deviation per axis (m/s, world NED; 0 for no
        gusts), and the gusts' correlation time (s).
    """

    steady_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_std_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_time_constant_s: float = 2.0

    @classmethod
    def of_speed(
        cls, speed_m_s: float, *, from_heading_rad: float = 0.0, gust_fraction: float = 0.2
    ) -> WindConfig:
        """Horizontal wind of ``speed_m_s`` blowing from ``from_heading_rad`` (0 = north).

        Parameters
        ----------
        speed_m_s
            Mean wind speed (m/s).
        from_heading_rad
            Where the wind comes from, clockwise from north (rad): 0 blows towards the south.
        gust_fraction
            Gust standard deviation as a fraction of the speed, horizontally (half of it
            vertically).
        """
        gust = gust_fraction * speed_m_s
        return cls(
            steady_m_s=(
                -speed_m_s * math.cos(from_heading_rad),
                -speed_m_s * math.sin(from_heading_rad),
                0.0,
            ),
            gust_std_m_s=(gust, gust, 0.5 * gust),
        )


def wind_series(cfg: WindConfig, n: int, dt_s: float, rng: np.random.Generator) -> np.ndarray:
    """Wind ``(n, 3)`` NED (m/s) at each internal step: steady plus stationary OU gusts.

    Parameters
    ----------
    cfg
        The wind settings.
    n
        Number of steps.
    dt_s
        Step (s).
    rng
        The simulator's random generator (gusts draw from it in a fixed order).
    """
    std = np.asarray(cfg.gust_std_m_s, dtype=float)
    steady = np.asarray(cfg.steady_m_s, dtype=float)
    if not np.any(std > 0):
        return np.tile(steady, (n, 1))
    a = math.exp(-dt_s / cfg.gust_time_constant_s)
    # Exact discretisation: w[k+1] = a w[k] + std sqrt(1 - a^2) xi, from the stationary law.
    drive = rng.standard_normal((n, 3)) * std * math.sqrt(1 - a * a)
    drive[0] = rng.standard_normal(3) * std
    return steady + lfilter([1.0], [1.0, -a], drive, axis=0)
