"""Reference trajectories for the simulator, world NED (altitude 1 m is z = -1).

A trajectory is sampled on a time array and gives position, velocity, acceleration and yaw
references, plus the motor schedule on the ground when it takes off and lands. Every flight
path is written as a function of a path time ``s`` and flown through a time warp ``s(t)``
whose rate ramps smoothly from 0 to 1 and back, so each flight starts and ends at rest and a
vehicle hovering at the start point follows it without a transient.

`TRAJECTORIES` maps each name to its factory ``f(duration_s, *, seed, **params)``; use
`make_trajectory` to build one by name, optionally wrapped in a take-off and landing.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace
from typing import Any, Protocol

import numpy as np
from scipy.interpolate import CubicSpline

from sysid.errors import SysidError
from sysid.sim.chirp import DEFAULT_BAND_HZ, Chirp, chirp_for_flight

# Path functions map path time s (n,) to (p, dp/ds, d2p/ds2), each (n, 3), NED.
PathFunction = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]


class TrajectoryError(SysidError, ValueError):
    """A trajectory name or parameter is unknown or out of range."""


@dataclass(frozen=True)
class Reference:
    """References sampled at times ``t_s`` ``(n,)``.

    Attributes
    ----------
    t_s
        ``(n,)`` sample times (s) from the start of the trajectory.
    pos_m, vel_m_s, acc_m_s2
        ``(n, 3)`` position, velocity and acceleration references, world NED.
    yaw_rad, yaw_rate_rad_s
        ``(n,)`` heading reference (ZYX yaw) and its rate.
    spin
        ``(n,)`` motor schedule on the ground: 0 motors off, up to 1 the fraction of the idle
        command while spinning up; 1 from the climb on.
    flying
        ``(n,)`` bool: the controller flies the vehicle (False while off or spinning up).
    landing
        ``(n,)`` bool: the descent to touch-down; the motors stop once the vehicle is down.
    sid_input
        ``(n,)`` the SystemID chirp's samples (`sysid.sim.chirp.Chirp`: deg/s added to the
        body-rate setpoint of axis `sid_axis`, or throttle added to the collective), or None
        for a flight without one.
    sid_axis
        The chirp's axis (``roll``, ``pitch``, ``yaw``, ``thrust``); empty without one.
    """

    t_s: np.ndarray
    pos_m: np.ndarray
    vel_m_s: np.ndarray
    acc_m_s2: np.ndarray
    yaw_rad: np.ndarray
    yaw_rate_rad_s: np.ndarray
    spin: np.ndarray
    flying: np.ndarray
    landing: np.ndarray
    sid_input: np.ndarray | None = None
    sid_axis: str = ""


class Trajectory(Protocol):
    """What the simulator flies: a named reference lasting ``duration_s`` seconds.

    `PathTrajectory` (the factories of `TRAJECTORIES`) and `TakeoffLand` implement it.
    """

    name: str
    duration_s: float

    def sample(self, t_s: np.ndarray) -> Reference:
        """The references at times ``t_s``.

        Parameters
        ----------
        t_s
            ``(n,)`` times (s) from the start of the trajectory; times outside
            ``[0, duration_s]`` hold the end values.
        """
        ...

    def describe(self) -> dict[str, Any]: ...


# -- time warp ----------------------------------------------------------------------------


def _time_warp(
    t_s: np.ndarray, duration_s: float, ramp_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Path time s(t), s'(t), s''(t) for a rate that ramps 0 -> 1 -> 0 by smoothstep.

    The rate is 3x^2 - 2x^3 over the first ``ramp_s`` (x = t / ramp_s) and mirrored over the
    last; s(duration_s) = duration_s - ramp_s.
    """
    t = np.clip(np.asarray(t_s, dtype=float), 0.0, duration_s)
    if ramp_s <= 0:
        return t, np.ones_like(t), np.zeros_like(t)

    def rise(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x = np.clip(tau / ramp_s, 0.0, 1.0)
        return ramp_s * (x**3 - 0.5 * x**4), 3 * x**2 - 2 * x**3, 6 * x * (1 - x) / ramp_s

    s_up, r_up, a_up = rise(t)
    s_dn, r_dn, a_dn = rise(duration_s - t)
    end_s = duration_s - ramp_s
    early, late = t < ramp_s, t > duration_s - ramp_s
    s = np.where(early, s_up, np.where(late, end_s - s_dn, t - 0.5 * ramp_s))
    rate = np.where(early, r_up, np.where(late, r_dn, 1.0))
    accel = np.where(early, a_up, np.where(late, -a_dn, 0.0))
    return s, rate, accel


def _min_jerk(
    tau: np.ndarray, p0: np.ndarray, p1: np.ndarray, span_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimum-jerk move from p0 to p1 ``(3,)`` over ``span_s``; tau ``(n,)`` from its start."""
    x = np.clip(tau / span_s, 0.0, 1.0)[:, None]
    d = (p1 - p0)[None, :]
    pos = p0 + d * (10 * x**3 - 15 * x**4 + 6 * x**5)
    vel = d * (30 * x**2 - 60 * x**3 + 30 * x**4) / span_s
    acc = d * (60 * x - 180 * x**2 + 120 * x**3) / span_s**2
    return pos, vel, acc


# -- flights -------------------------------------------------------------------------------


@dataclass(frozen=True)
class PathTrajectory:
    """A flight along ``path(s)`` through the time warp, with yaw = yaw_rad + yaw_rate * s
    + yaw_amplitude sin(2 pi s / yaw_period) (the sine excites the yaw moments)."""

    name: str
    duration_s: float
    path: PathFunction
    ramp_s: float = 2.0
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0
    params: dict[str, Any] = field(default_factory=dict)
    yaw_amplitude_rad: float = 0.0
    yaw_period_s: float = 4.0
    chirp: Chirp | None = None  # a SystemID chirp from the flight's start (the mode's start)

    def sample(self, t_s: np.ndarray) -> Reference:
        t = np.asarray(t_s, dtype=float)
        ramp_s = min(self.ramp_s, 0.5 * self.duration_s)
        s, rate, accel = _time_warp(t, self.duration_s, ramp_s)
        p, dp, ddp = self.path(s)
        vel = dp * rate[:, None]
        acc = ddp * (rate**2)[:, None] + dp * accel[:, None]
        w = 2 * math.pi / self.yaw_period_s
        return Reference(
            t_s=t,
            pos_m=p,
            vel_m_s=vel,
            acc_m_s2=acc,
            yaw_rad=self.yaw_rad + self.yaw_rate_rad_s * s + self.yaw_amplitude_rad * np.sin(w * s),
            yaw_rate_rad_s=(self.yaw_rate_rad_s + self.yaw_amplitude_rad * w * np.cos(w * s))
            * rate,
            spin=np.ones_like(t),
            flying=np.ones(t.shape, dtype=bool),
            landing=np.zeros(t.shape, dtype=bool),
            sid_input=None if self.chirp is None else self.chirp.waveform(t)[0],
            sid_axis="" if self.chirp is None else self.chirp.axis,
        )

    def describe(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "duration_s": self.duration_s,
            "ramp_s": self.ramp_s,
            "yaw_rad": self.yaw_rad,
            "yaw_rate_rad_s": self.yaw_rate_rad_s,
            # only where set: a flight without it describes itself as it always did
            **(
                {"yaw_amplitude_rad": self.yaw_amplitude_rad, "yaw_period_s": self.yaw_period_s}
                if self.yaw_amplitude_rad
                else {}
            ),
            **self.params,
            **({} if self.chirp is None else {"chirp": self.chirp.describe()}),
        }


def _centre(altitude_m: float, centre_xy_m: tuple[float, float]) -> np.ndarray:
    return np.array([centre_xy_m[0], centre_xy_m[1], -altitude_m], dtype=float)


def hover(
    duration_s: float,
    *,
    seed: int = 0,
    altitude_m: float = 1.0,
    centre_xy_m: tuple[float, float] = (0.0, 0.0),
    yaw_rad: float = 0.0,
) -> PathTrajectory:
    """Hold one point at ``altitude_m`` above the ground."""
    c = _centre(altitude_m, centre_xy_m)

    def path(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        zero = np.zeros((len(s), 3))
        return c + zero, zero, zero.copy()

    return PathTrajectory(
        "hover",
        duration_s,
        path,
        yaw_rad=yaw_rad,
        params={"altitude_m": altitude_m, "centre_xy_m": list(centre_xy_m)},
    )


def circle(
    duration_s: float,
    *,
    seed: int = 0,
    radius_m: float = 1.0,
    period_s: float = 8.0,
    altitude_m: float = 1.0,
    centre_xy_m: tuple[float, float] = (0.0, 0.0),
    yaw_rad: float = 0.0,
    yaw_rate_rad_s: float = 0.0,
    ramp_s: float = 2.0,
    yaw_amplitude_rad: float = 0.0,
    yaw_period_s: float = 4.0,
) -> PathTrajectory:
    """A horizontal circle, counter-clockwise seen from above (north to west), from (r, 0)."""
    c = _centre(altitude_m, centre_xy_m)
    w = 2 * math.pi / period_s

    def path(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        cs, sn, z = np.cos(w * s), np.sin(w * s), np.zeros_like(s)
        # NED: west is -y, so counter-clockwise seen from above is x = cos, y = -sin.
        p = c + radius_m * np.column_stack([cs, -sn, z])
        dp = radius_m * w * np.column_stack([-sn, -cs, z])
        ddp = radius_m * w**2 * np.column_stack([-cs, sn, z])
        return p, dp, ddp

    return PathTrajectory(
        "circle",
        duration_s,
        path,
        ramp_s=ramp_s,
        yaw_rad=yaw_rad,
        yaw_rate_rad_s=yaw_rate_rad_s,
        yaw_amplitude_rad=yaw_amplitude_rad,
        yaw_period_s=yaw_period_s,
        params={
            "radius_m": radius_m,
            "period_s": period_s,
            "altitude_m": altitude_m,
            "centre_xy_m": list(centre_xy_m),
        },
    )


def figure8(
    duration_s: float,
    *,
    seed: int = 0,
    size_m: tuple[float, float] = (1.0, 0.5),
    period_s: float = 10.0,
    altitude_m: float = 1.0,
    centre_xy_m: tuple[float, float] = (0.0, 0.0),
    yaw_rad: float = 0.0,
    yaw_rate_rad_s: float = 0.0,
    ramp_s: float = 2.0,
    yaw_amplitude_rad: float = 0.0,
    yaw_period_s: float = 4.0,
) -> PathTrajectory:
    """A horizontal figure eight: x = a sin(w s), y = b sin(2 w s), through the centre."""
    c = _centre(altitude_m, centre_xy_m)
    w = 2 * math.pi / period_s
    a, b = size_m

    def path(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        z = np.zeros_like(s)
        p = c + np.column_stack([a * np.sin(w * s), b * np.sin(2 * w * s), z])
        dp = np.column_stack([a * w * np.cos(w * s), 2 * b * w * np.cos(2 * w * s), z])
        ddp = np.column_stack([-a * w**2 * np.sin(w * s), -4 * b * w**2 * np.sin(2 * w * s), z])
        return p, dp, ddp

    return PathTrajectory(
        "figure8",
        duration_s,
        path,
        ramp_s=ramp_s,
        yaw_rad=yaw_rad,
        yaw_rate_rad_s=yaw_rate_rad_s,
        yaw_amplitude_rad=yaw_amplitude_rad,
        yaw_period_s=yaw_period_s,
        params={
            "size_m": list(size_m),
            "period_s": period_s,
            "altitude_m": altitude_m,
            "centre_xy_m": list(centre_xy_m),
        },
    )


_PLANE_AXES = {"xy": (0, 1), "yz": (1, 2), "xz": (0, 2)}


def _plane_sine(plane: str) -> Callable[..., PathTrajectory]:
    axes = _PLANE_AXES[plane]

    def make(
        duration_s: float,
        *,
        seed: int = 0,
        amplitude_m: tuple[float, float] = (0.5, 0.4),
        frequency_hz: tuple[float, float] = (0.2, 0.3),
        altitude_m: float = 1.0,
        centre_xy_m: tuple[float, float] = (0.0, 0.0),
        yaw_rad: float = 0.0,
        ramp_s: float = 2.0,
    ) -> PathTrajectory:
        c = _centre(altitude_m, centre_xy_m)
        if "z" in plane and amplitude_m[1] >= altitude_m:
            raise TrajectoryError(
                f"sine_{plane}: z amplitude {amplitude_m[1]} m reaches the ground from "
                f"altitude {altitude_m} m; lower amplitude_m or raise altitude_m"
            )
        w = [2 * math.pi * f for f in frequency_hz]

        def path(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            p = np.tile(c, (len(s), 1))
            dp, ddp = np.zeros_like(p), np.zeros_like(p)
            for axis, amp, wi in zip(axes, amplitude_m, w, strict=True):
                p[:, axis] += amp * np.sin(wi * s)
                dp[:, axis] = amp * wi * np.cos(wi * s)
                ddp[:, axis] = -amp * wi**2 * np.sin(wi * s)
            return p, dp, ddp

        return PathTrajectory(
            f"sine_{plane}",
            duration_s,
            path,
            ramp_s=ramp_s,
            yaw_rad=yaw_rad,
            params={
                "plane": plane,
                "amplitude_m": list(amplitude_m),
                "frequency_hz": list(frequency_hz),
                "altitude_m": altitude_m,
                "centre_xy_m": list(centre_xy_m),
            },
        )

    make.__name__ = f"sine_{plane}"
    make.__doc__ = (
        f"Two sinusoids in the {plane} plane (Bansal et al. 2016): axis {plane[0]} with the "
        f"first amplitude and frequency, axis {plane[1]} with the second."
    )
    return make


def random_waypoints(
    duration_s: float,
    *,
    seed: int = 0,
    segment_s: float = 3.0,
    half_width_m: float = 1.0,
    altitude_range_m: tuple[float, float] = (0.7, 1.5),
    altitude_m: float = 1.0,
    centre_xy_m: tuple[float, float] = (0.0, 0.0),
    yaw_rad: float = 0.0,
    ramp_s: float = 2.0,
) -> PathTrajectory:
    """Seeded random waypoints in a box, joined by a C2 cubic spline at rest at both ends.

    The first and last waypoints are the centre at ``altitude_m``; the others are uniform in
    ``[-half_width_m, half_width_m]^2`` by ``altitude_range_m``, one every ``segment_s``.
    """
    rng = np.random.default_rng(seed)
    path_s = max(duration_s - min(ramp_s, 0.5 * duration_s), 1e-3)
    n_segments = max(1, round(path_s / segment_s))
    c = _centre(altitude_m, centre_xy_m)
    points = np.tile(c, (n_segments + 1, 1))
    inner = n_segments - 1
    points[1:-1, :2] += rng.uniform(-half_width_m, half_width_m, size=(inner, 2))
    points[1:-1, 2] = -rng.uniform(*altitude_range_m, size=inner)
    knots_s = np.linspace(0.0, path_s, n_segments + 1)
    spline = CubicSpline(knots_s, points, axis=0, bc_type="clamped")

    def path(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s = np.clip(s, 0.0, path_s)
        return spline(s), spline(s, 1), spline(s, 2)

    return PathTrajectory(
        "random_waypoints",
        duration_s,
        path,
        ramp_s=ramp_s,
        yaw_rad=yaw_rad,
        params={
            "seed": seed,
            "segment_s": segment_s,
            "half_width_m": half_width_m,
            "altitude_range_m": list(altitude_range_m),
            "altitude_m": altitude_m,
            "centre_xy_m": list(centre_xy_m),
            "waypoints_m": points.tolist(),
        },
    )


def chirp(
    duration_s: float,
    *,
    seed: int = 0,
    axis: str = "roll",
    band_hz: tuple[float, float] = DEFAULT_BAND_HZ,
    magnitude: float | None = None,
    fade_in_s: float | None = None,
    fade_out_s: float | None = None,
    altitude_m: float = 1.0,
    centre_xy_m: tuple[float, float] = (0.0, 0.0),
    yaw_rad: float = 0.0,
) -> PathTrajectory:
    """Hover with ArduPilot's SystemID chirp on one axis (`sysid.sim.chirp`): added to the
    body-rate setpoint (roll, pitch, yaw) or the collective (thrust) about hover, from the
    mode's start at the flight's start, its record filling the flight less 2 s."""
    sweep = chirp_for_flight(
        axis,
        duration_s,
        band_hz=(float(band_hz[0]), float(band_hz[1])),
        magnitude=magnitude,
        fade_in_s=fade_in_s,
        fade_out_s=fade_out_s,
    )
    still = hover(duration_s, altitude_m=altitude_m, centre_xy_m=centre_xy_m, yaw_rad=yaw_rad)
    return replace(still, name="chirp", chirp=sweep)


TRAJECTORIES: dict[str, Callable[..., PathTrajectory]] = {
    "hover": hover,
    "circle": circle,
    "figure8": figure8,
    "sine_xy": _plane_sine("xy"),
    "sine_yz": _plane_sine("yz"),
    "sine_xz": _plane_sine("xz"),
    "random_waypoints": random_waypoints,
    "chirp": chirp,
}


# -- take-off and landing -----------------------------------------------------------------


@dataclass(frozen=True)
class TakeoffLand:
    """A flight wrapped in the ground phases of a real log.

    Motors off on the ground for ``off_s``, spin-up to idle for ``spinup_s``, a minimum-jerk
    climb of ``climb_s`` from the ground below the flight's start (z = 0) to it, the flight,
    a minimum-jerk descent of ``descent_s`` to ``sink_m`` below the ground below its end (so
    that the vehicle touches down before the descent ends), then idle on the ground with the
    motors off for ``after_s``.

    Attributes
    ----------
    flight
        The flight between climb and descent; its start and end positions give the take-off and
        touch-down points (straight below them, at z = 0, NED).
    off_s
        Motors off on the ground at the start (s).
    spinup_s
        Spin-up to idle on the ground (s).
    climb_s
        Minimum-jerk climb to the flight's start (s).
    descent_s
        Minimum-jerk descent from the flight's end (s).
    after_s
        Idle on the ground, motors off, after the descent (s).
    sink_m
        Depth below the ground (m, NED z positive down) that the descent aims for.
    strike
        End in a ground strike instead: the first `strike_s` of the descent dive to
        `strike_sink_m` below the ground, then for `bounce_s` the reference holds `bounce_m`
        above it with the motors flying (the vehicle bounces, as a controller recovering
        does), and only then is it landing.
    strike_s, strike_sink_m, bounce_s, bounce_m
        The dive (s), its depth below the ground (m), the bounce at flight thrust (s) and the
        height it aims for (m).
    """

    flight: PathTrajectory
    off_s: float = 1.0
    spinup_s: float = 1.0
    climb_s: float = 2.5
    descent_s: float = 4.0
    after_s: float = 1.5
    sink_m: float = 0.05
    strike: bool = False
    strike_s: float = 1.5
    strike_sink_m: float = 0.3
    bounce_s: float = 1.0
    bounce_m: float = 0.12

    @property
    def name(self) -> str:
        return self.flight.name

    @property
    def ground_s(self) -> float:
        """Time spent outside the flight itself (ground phases, climb and descent)."""
        return self.off_s + self.spinup_s + self.climb_s + self.descent_s + self.after_s

    @property
    def duration_s(self) -> float:
        return self.flight.duration_s + self.ground_s

    def sample(self, t_s: np.ndarray) -> Reference:
        """The references at times ``t_s``: ground phases, climb, the flight, descent.

        Parameters
        ----------
        t_s
            ``(n,)`` times (s) from the start of the log (motors off at t = 0).
        """
        t = np.asarray(t_s, dtype=float)
        t_climb = self.off_s + self.spinup_s
        t_flight = t_climb + self.climb_s
        t_descent = t_flight + self.flight.duration_s
        ends = self.flight.sample(np.array([0.0, self.flight.duration_s]))
        start, end = ends.pos_m
        ground_start = np.array([start[0], start[1], 0.0])
        ground_end = np.array([end[0], end[1], self.sink_m])

        ref = self.flight.sample(t - t_flight)
        pos, vel, acc = ref.pos_m.copy(), ref.vel_m_s.copy(), ref.acc_m_s2.copy()
        climb = t < t_flight
        p, v, a = _min_jerk(t[climb] - t_climb, ground_start, start, self.climb_s)
        pos[climb], vel[climb], acc[climb] = p, v, a
        descent = t >= t_descent
        landing = descent
        if self.strike:
            dive = descent & (t < t_descent + self.strike_s)
            below = np.array([end[0], end[1], self.strike_sink_m])
            p, v, a = _min_jerk(t[dive] - t_descent, end, below, self.strike_s)
            pos[dive], vel[dive], acc[dive] = p, v, a
            after = descent & ~dive
            pos[after], vel[after], acc[after] = [end[0], end[1], -self.bounce_m], 0.0, 0.0
            landing = t >= t_descent + self.strike_s + self.bounce_s
        else:
            p, v, a = _min_jerk(t[descent] - t_descent, end, ground_end, self.descent_s)
            pos[descent], vel[descent], acc[descent] = p, v, a
        yaw = ref.yaw_rad.copy()
        yaw_rate = np.where(climb | descent, 0.0, ref.yaw_rate_rad_s)
        yaw[climb], yaw[descent] = ends.yaw_rad[0], ends.yaw_rad[1]
        spin = np.clip((t - self.off_s) / self.spinup_s, 0.0, 1.0)
        sid = None if ref.sid_input is None else np.where(climb | descent, 0.0, ref.sid_input)
        return Reference(
            t_s=t,
            pos_m=pos,
            vel_m_s=vel,
            acc_m_s2=acc,
            yaw_rad=yaw,
            yaw_rate_rad_s=yaw_rate,
            spin=spin,
            flying=t >= t_climb,
            landing=landing,
            sid_input=sid,
            sid_axis=ref.sid_axis,
        )

    @property
    def flight_start_s(self) -> float:
        """Time from the log's start to the flight's (the end of the climb), s."""
        return self.off_s + self.spinup_s + self.climb_s

    def describe(self) -> dict[str, Any]:
        return {
            **self.flight.describe(),
            "duration_s": self.duration_s,
            "takeoff_land": {
                "flight_s": self.flight.duration_s,
                "off_s": self.off_s,
                "spinup_s": self.spinup_s,
                "climb_s": self.climb_s,
                "descent_s": self.descent_s,
                "after_s": self.after_s,
                "sink_m": self.sink_m,
                **(
                    {
                        "strike_s": self.strike_s,
                        "strike_sink_m": self.strike_sink_m,
                        "bounce_s": self.bounce_s,
                        "bounce_m": self.bounce_m,
                    }
                    if self.strike
                    else {}
                ),
            },
        }


@dataclass(frozen=True)
class Hops:
    """Several flights in one log, one after the other: each a `TakeoffLand` of its own
    (motors off, spin-up, climb, flight, descent, touch-down, motors off).

    The simulator stops the motors at each touch-down and lets the next hop's spin-up start
    them again (`Reference.flying` is False on the ground between hops).

    Attributes
    ----------
    hops
        The flights, in order; each lasts its own ``duration_s``.
    """

    hops: tuple[TakeoffLand, ...]

    @property
    def name(self) -> str:
        return self.hops[0].name

    @property
    def duration_s(self) -> float:
        return float(sum(h.duration_s for h in self.hops))

    def sample(self, t_s: np.ndarray) -> Reference:
        """The references at times ``t_s``: each hop's own, from its start.

        Parameters
        ----------
        t_s
            ``(n,)`` times (s) from the start of the log.
        """
        t = np.asarray(t_s, dtype=float)
        starts = np.cumsum([0.0] + [h.duration_s for h in self.hops[:-1]])
        which = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(self.hops) - 1)
        parts = [self.hops[k].sample(t - starts[k]) for k in range(len(self.hops))]
        picked = {
            f.name: np.choose(
                which.reshape((-1,) + (1,) * (getattr(parts[0], f.name).ndim - 1)),
                [getattr(p, f.name) for p in parts],
            )
            for f in fields(Reference)
            if f.name not in ("t_s", "sid_input", "sid_axis")
        }
        if parts[0].sid_input is not None:
            raise TrajectoryError("a chirp flies in one flight; use flights=1")
        return Reference(t_s=t, **picked)

    def describe(self) -> dict[str, Any]:
        first = self.hops[0].describe()
        return {**first, "duration_s": self.duration_s, "flights": len(self.hops)}


def make_trajectory(
    name: str,
    duration_s: float,
    *,
    seed: int = 0,
    takeoff_land: bool = False,
    flights: int = 1,
    strike: bool = False,
    **params: Any,
) -> PathTrajectory | TakeoffLand | Hops:
    """Build a registered trajectory whose whole log lasts ``duration_s``.

    With ``takeoff_land`` the ground phases, climb and descent (`TakeoffLand`, 10 s) come out
    of ``duration_s`` and the flight gets the rest.

    Parameters
    ----------
    name
        A key of `TRAJECTORIES` (``hover``, ``circle``, ``figure8``, ``sine_xy``, ...).
    duration_s
        Length of the whole log (s); at least the ground phases plus 2 s with ``takeoff_land``.
    seed
        Seed of the random trajectories (``random_waypoints``); the others ignore it.
    takeoff_land
        Wrap the flight in `TakeoffLand` with its default phases.
    flights
        Flights in the log (`Hops`, with ``takeoff_land``): each takes off, flies the
        trajectory for its share of ``duration_s`` and lands with the motors stopping.
    strike
        The (last) flight ends in a ground strike (`TakeoffLand.strike`); needs
        ``takeoff_land``.
    **params
        Keyword parameters of the trajectory's factory; an unknown one is an error.
    """
    try:
        factory = TRAJECTORIES[name]
    except KeyError:
        raise TrajectoryError(
            f"unknown trajectory {name!r}; use one of {', '.join(TRAJECTORIES)}"
        ) from None
    accepted = set(inspect.signature(factory).parameters) - {"duration_s", "seed"}
    unknown = sorted(set(params) - accepted)
    if unknown:
        raise TrajectoryError(
            f"trajectory {name!r} has no parameter {', '.join(unknown)}; "
            f"it takes {', '.join(sorted(accepted))}"
        )
    if flights < 1 or (flights > 1 and not takeoff_land):
        raise TrajectoryError(
            f"flights={flights}: several flights need takeoff_land (each one lands), and at "
            "least 1 flight"
        )
    if strike and not takeoff_land:
        raise TrajectoryError("a ground strike needs takeoff_land (the flight must descend)")
    if name == "chirp" and flights > 1:
        raise TrajectoryError("a chirp flies in one flight; use flights=1")
    if not takeoff_land:
        return factory(duration_s, seed=seed, **params)
    ground_s = TakeoffLand(hover(1.0)).ground_s  # the default phases, whatever the flight
    hop_s = duration_s / flights
    if hop_s < ground_s + 2.0:
        raise TrajectoryError(
            f"takeoff_land needs duration_s of at least {ground_s + 2.0:g} s per flight "
            f"({ground_s:g} s on the ground, climbing and descending); got {hop_s:g} s"
        )
    if flights == 1:
        return TakeoffLand(factory(duration_s - ground_s, seed=seed, **params), strike=strike)
    # Each hop its own seed, so that random trajectories differ from hop to hop.
    return Hops(
        tuple(
            TakeoffLand(
                factory(hop_s - ground_s, seed=seed + k, **params),
                strike=strike and k == flights - 1,
            )
            for k in range(flights)
        )
    )
