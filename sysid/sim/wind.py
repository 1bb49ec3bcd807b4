"""Wind for the simulator: a mean wind from a heading, with gusts, a sinusoid or turbulence.

Profiles (`WindConfig.profile`, ``sysid simulate --wind-profile``):

- ``steady``: the mean wind plus Ornstein-Uhlenbeck gusts per axis (a first-order Gauss-Markov
  process of standard deviation ``gust_std_m_s`` and correlation time ``gust_time_constant_s``);
- ``sinusoidal``: the mean speed varies as ``speed + amplitude sin(2 pi t / period)`` along the
  mean direction (8.5 + 2.4 sin t m/s, say), plus the gusts;
- ``dryden``: the mean wind plus Dryden turbulence (MIL-F-8785C, low altitude), convected by the
  mean wind: the longitudinal component is first order with time constant L_u / V, the lateral
  and vertical components second order; intensities in proportion to the mean speed, so there is
  no turbulence at zero wind.

Drag acts on the air-relative velocity (`sysid.sim.simulator`); the sidecar records the wind
settings and every logged sample of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import cont2discrete, lfilter

from sysid.errors import SysidError

__all__ = [
    "WIND_MODELS",
    "WIND_PROFILES",
    "WindConfig",
    "airspeed_thrust_factor",
    "dryden_scales",
    "wind_series",
]

WIND_PROFILES = ("steady", "sinusoidal", "dryden")
# How the sidecar names each profile's model.
WIND_MODELS = {
    "steady": "steady + Ornstein-Uhlenbeck gusts, NED",
    "sinusoidal": "steady + sinusoidal speed along the mean direction + OU gusts, NED",
    "dryden": "steady + Dryden turbulence (MIL-F-8785C low altitude, mean-wind convected), NED",
}
FT_PER_M = 1.0 / 0.3048


class WindError(SysidError, ValueError):
    """A wind setting is unknown or out of range."""


@dataclass(frozen=True)
class WindConfig:
    """Air velocity, world NED (m/s): a mean wind plus gusts, a sinusoid or turbulence.

    Attributes
    ----------
    steady_m_s, gust_std_m_s, gust_time_constant_s
        Mean air velocity and gust standard deviation per axis (m/s, world NED; 0 for no
        gusts), and the gusts' correlation time (s).
    profile
        ``steady``, ``sinusoidal`` or ``dryden`` (module docstring).
    sin_amplitude_m_s, sin_period_s
        Amplitude (m/s) and period (s) of the ``sinusoidal`` profile's speed variation.
    turbulence_intensity, altitude_m
        Dryden vertical intensity sigma_w as a fraction of the mean speed (MIL-F-8785C's light
        to moderate turbulence is about 0.1), and the height (m) that sets the scale lengths.
    """

    steady_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_std_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_time_constant_s: float = 2.0
    profile: str = "steady"
    sin_amplitude_m_s: float = 0.0
    sin_period_s: float = 2.0 * math.pi
    turbulence_intensity: float = 0.1
    altitude_m: float = 2.0

    def __post_init__(self) -> None:
        if self.profile not in WIND_PROFILES:
            raise WindError(
                f"unknown wind profile {self.profile!r}; use one of {', '.join(WIND_PROFILES)}"
            )

    @classmethod
    def of_speed(
        cls,
        speed_m_s: float,
        *,
        from_heading_rad: float = 0.0,
        gust_fraction: float = 0.2,
        profile: str = "steady",
        sin_amplitude_m_s: float | None = None,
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
            vertically); the ``dryden`` profile has its own turbulence instead.
        profile
            ``steady``, ``sinusoidal`` or ``dryden``.
        sin_amplitude_m_s
            Amplitude of the ``sinusoidal`` profile; default 0.28 of the speed (2.4 at 8.5 m/s).
        """
        gust = gust_fraction * speed_m_s if profile != "dryden" else 0.0
        amplitude = 0.28 * speed_m_s if sin_amplitude_m_s is None else sin_amplitude_m_s
        return cls(
            steady_m_s=(
                -speed_m_s * math.cos(from_heading_rad),
                -speed_m_s * math.sin(from_heading_rad),
                0.0,
            ),
            gust_std_m_s=(gust, gust, 0.5 * gust),
            profile=profile,
            sin_amplitude_m_s=amplitude if profile == "sinusoidal" else 0.0,
        )

    @property
    def mean_speed_m_s(self) -> float:
        """Horizontal speed of the mean wind (m/s)."""
        return math.hypot(self.steady_m_s[0], self.steady_m_s[1])


def dryden_scales(speed_m_s: float, altitude_m: float, intensity: float) -> dict[str, tuple]:
    """Dryden scale lengths (m) and intensities (m/s) at low altitude (MIL-F-8785C).

    Parameters
    ----------
    speed_m_s
        Mean wind speed (m/s); the intensities scale with it.
    altitude_m
        Height above the ground (m), at least 1 m in the formulas.
    intensity
        sigma_w / speed.

    Returns
    -------
    ``{"length_m": (L_u, L_v, L_w), "sigma_m_s": (s_u, s_v, s_w)}``.
    """
    h_ft = max(altitude_m, 1.0) * FT_PER_M
    base = 0.177 + 0.000823 * h_ft
    length_ft = h_ft / base**1.2
    sigma_w = intensity * speed_m_s
    sigma_u = sigma_w / base**0.4
    return {
        "length_m": (length_ft / FT_PER_M, length_ft / FT_PER_M, h_ft / FT_PER_M),
        "sigma_m_s": (sigma_u, sigma_u, sigma_w),
    }


def _ou(std: np.ndarray, tau_s: float, n: int, dt_s: float, rng: np.random.Generator):
    a = math.exp(-dt_s / tau_s)
    # Exact discretisation: w[k+1] = a w[k] + std sqrt(1 - a^2) xi, from the stationary law.
    drive = rng.standard_normal((n, std.size)) * std * math.sqrt(1 - a * a)
    drive[0] = rng.standard_normal(std.size) * std
    return lfilter([1.0], [1.0, -a], drive, axis=0)


def _dryden(cfg: WindConfig, n: int, dt_s: float, rng: np.random.Generator) -> np.ndarray:
    """Turbulence ``(n, 3)`` in NED: longitudinal along the mean wind, lateral, vertical."""
    speed = cfg.mean_speed_m_s
    out = np.zeros((n, 3))
    if speed <= 0:
        return out  # no convection, no turbulence
    scales = dryden_scales(speed, cfg.altitude_m, cfg.turbulence_intensity)
    (l_u, l_v, l_w), (s_u, s_v, s_w) = scales["length_m"], scales["sigma_m_s"]
    axes = np.zeros((n, 3))
    axes[:, 0] = _ou(np.array([s_u]), l_u / speed, n, dt_s, rng)[:, 0]
    for j, (length, sigma) in ((1, (l_v, s_v)), (2, (l_w, s_w))):
        tau = length / speed
        # H(s) = sigma sqrt(tau / pi) (1 + sqrt(3) tau s) / (1 + tau s)^2, for white noise of
        # unit two-sided spectral density; sampled noise of variance pi / dt has that density.
        num = sigma * math.sqrt(tau / math.pi) * np.array([math.sqrt(3.0) * tau, 1.0])
        den = np.array([tau * tau, 2.0 * tau, 1.0])
        b, a, _ = cont2discrete((num, den), dt_s, method="bilinear")
        noise = rng.standard_normal(n) * math.sqrt(math.pi / dt_s)
        axes[:, j] = lfilter(np.ravel(b), a, noise)
    heading = math.atan2(cfg.steady_m_s[1], cfg.steady_m_s[0])  # direction the wind blows to
    c, s = math.cos(heading), math.sin(heading)
    out[:, 0] = c * axes[:, 0] - s * axes[:, 1]
    out[:, 1] = s * axes[:, 0] + c * axes[:, 1]
    out[:, 2] = axes[:, 2]
    return out


def wind_series(cfg: WindConfig, n: int, dt_s: float, rng: np.random.Generator) -> np.ndarray:
    """Wind ``(n, 3)`` NED (m/s) at each internal step of the simulator.

    Parameters
    ----------
    cfg
        The wind settings.
    n
        Number of steps.
    dt_s
        Step (s).
    rng
        The simulator's random generator for the wind (draws in a fixed order per profile).
    """
    steady = np.asarray(cfg.steady_m_s, dtype=float)
    out = np.tile(steady, (n, 1))
    if cfg.profile == "sinusoidal" and cfg.mean_speed_m_s > 0:
        t_s = dt_s * np.arange(n)
        direction = steady / max(np.linalg.norm(steady), 1e-12)
        out += np.outer(
            cfg.sin_amplitude_m_s * np.sin(2 * math.pi * t_s / cfg.sin_period_s), direction
        )
    if cfg.profile == "dryden":
        return out + _dryden(cfg, n, dt_s, rng)
    std = np.asarray(cfg.gust_std_m_s, dtype=float)
    if np.any(std > 0):
        out += _ou(std, cfg.gust_time_constant_s, n, dt_s, rng)
    return out


def airspeed_thrust_factor(
    state: list[float], wind_m_s: list[float], gains_s_m: tuple[float, float]
) -> float:
    """Factor on every rotor's thrust from the air-relative velocity in the body frame.

    ``clip(1 + g_h |v_air,xy| + g_a v_air,z, 0.5, 1.5)`` with ``v_air = R^T (v - wind)`` in
    FRD: translational lift grows with the horizontal air speed, and air meeting the rotors
    from below (``v_air,z > 0``: descending through the air) raises the thrust.

    Parameters
    ----------
    state
        The 12 states (`sysid.dataset.STATE_COLUMNS`), Python floats.
    wind_m_s
        Air velocity, world NED (m/s).
    gains_s_m
        ``(g_h, g_a)``, fractional change per m/s.
    """
    roll, pitch, yaw = state[6], state[7], state[8]
    dv = (state[3] - wind_m_s[0], state[4] - wind_m_s[1], state[5] - wind_m_s[2])
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    # Rows of R^T for R = Rz(yaw) Ry(pitch) Rx(roll), body -> world.
    bx = cp * cy * dv[0] + cp * sy * dv[1] - sp * dv[2]
    by = (sr * sp * cy - cr * sy) * dv[0] + (sr * sp * sy + cr * cy) * dv[1] + sr * cp * dv[2]
    bz = (cr * sp * cy + sr * sy) * dv[0] + (cr * sp * sy - sr * cy) * dv[1] + cr * cp * dv[2]
    factor = 1.0 + gains_s_m[0] * math.hypot(bx, by) + gains_s_m[1] * bz
    return min(max(factor, 0.5), 1.5)
