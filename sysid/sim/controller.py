"""Cascaded quadrotor controller for the reference simulator.

position PID -> desired acceleration -> collective thrust and attitude (NED, Lee et al. 2010)
attitude P -> body-rate setpoint -> body-rate PI -> moments (FRD)
thrust and moments -> per-motor thrusts (inverse mixer) -> commands (inverse thrust map)

Gains are bandwidths (1/s, 1/s^2): the loops are scaled by the vehicle's mass and inertia, so
one set of gains flies vehicles of any size; `ControllerGains.for_vehicle` only slows the
inner loops for slow motors. The controller flies on the true state: sensor noise in the
simulator is on the logged signals only.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from sysid.frames import GRAVITY_M_S2
from sysid.vehicles import Vehicle

if TYPE_CHECKING:
    from sysid.sim.rate_loop import RateLoop

Vec3 = tuple[float, float, float]


# Plain-float 3-vector helpers: the controller runs at every simulator step, where numpy's
# per-call overhead on 3-vectors would dominate.
def _cross(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _unit(a: Vec3) -> Vec3:
    n = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    return (a[0] / n, a[1] / n, a[2] / n)


def rotation_columns(roll_rad: float, pitch_rad: float, yaw_rad: float) -> tuple[Vec3, Vec3, Vec3]:
    """Columns (body x, y, z axes in NED) of R = Rz(yaw) Ry(pitch) Rx(roll), body -> world."""
    sr, cr = math.sin(roll_rad), math.cos(roll_rad)
    sp, cp = math.sin(pitch_rad), math.cos(pitch_rad)
    sy, cy = math.sin(yaw_rad), math.cos(yaw_rad)
    return (
        (cy * cp, sy * cp, -sp),
        (cy * sp * sr - sy * cr, sy * sp * sr + cy * cr, cp * sr),
        (cy * sp * cr + sy * sr, sy * sp * cr - cy * sr, cp * cr),
    )


@dataclass(frozen=True)
class ControllerGains:
    """Gains per axis (x, y, z) of each loop.

    Position: a = a_ref + kp e_p + kd e_v + ki int(e_p) (1/s^2, 1/s, 1/s^3). Attitude: rate
    setpoint = -att_p e_R (1/s). Rates: angular acceleration = rate_p e_w + rate_i int(e_w)
    (1/s, 1/s^2), times the inertia.

    Attributes
    ----------
    pos_p_per_s2
        Position proportional gains ``kp`` (1/s^2), x y z world NED.
    pos_d_per_s
        Velocity gains ``kd`` (1/s), x y z world NED.
    pos_i_per_s3
        Position integral gains ``ki`` (1/s^3), x y z world NED.
    pos_i_limit_m_s2
        Bound on each axis of the position integral term (m/s^2), anti-windup.
    att_p_per_s
        Attitude gains (1/s) on the rotation error ``e_R``, body roll pitch yaw axes (FRD).
    rate_p_per_s
        Body-rate proportional gains (1/s), FRD x y z.
    rate_i_per_s2
        Body-rate integral gains (1/s^2), FRD x y z.
    rate_i_limit_rad_s2
        Bound on each axis of the rate integral term (rad/s^2), anti-windup.
    max_tilt_rad
        Largest tilt of the thrust direction from vertical (rad).
    min_thrust_fraction
        Least collective specific thrust, as a fraction of gravity, so that the attitude stays
        controllable while descending.
    """

    pos_p_per_s2: tuple[float, float, float] = (6.0, 6.0, 6.0)
    pos_d_per_s: tuple[float, float, float] = (4.5, 4.5, 4.5)
    pos_i_per_s3: tuple[float, float, float] = (2.0, 2.0, 2.0)
    pos_i_limit_m_s2: float = 3.0
    att_p_per_s: tuple[float, float, float] = (7.0, 7.0, 3.0)
    rate_p_per_s: tuple[float, float, float] = (22.0, 22.0, 10.0)
    rate_i_per_s2: tuple[float, float, float] = (10.0, 10.0, 4.0)
    rate_i_limit_rad_s2: float = 20.0
    max_tilt_rad: float = 0.6
    min_thrust_fraction: float = 0.2  # of weight, so the attitude stays controllable

    @classmethod
    def for_vehicle(cls, vehicle: Vehicle) -> ControllerGains:
        """Default gains with the inner loops kept below the motors' bandwidth.

        Parameters
        ----------
        vehicle
            The vehicle flown: its motor time constant bounds the inner loops' bandwidth.
        """
        gains = cls()
        tau_s = vehicle.motor_time_constant_s
        if tau_s <= 0:
            return gains
        # A rate loop of bandwidth k through a first-order motor lag keeps about 45 degrees
        # of phase margin while k tau <= 1.
        scale = min(1.0, 1.0 / (tau_s * gains.rate_p_per_s[0]))
        return replace(
            gains,
            rate_p_per_s=tuple(k * scale for k in gains.rate_p_per_s),
            rate_i_per_s2=tuple(k * scale for k in gains.rate_i_per_s2),
            att_p_per_s=tuple(k * math.sqrt(scale) for k in gains.att_p_per_s),
        )

    def to_dict(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


class ThrustMap:
    """The vehicle's per-motor thrust map and its inverse over the command range.

    Thrust is ``max(poly(c), 0)`` (or the vehicle's ESC curve) for a running motor and 0 for
    a stopped one (command at the bottom of the range), scaled by ``gain`` (battery voltage)
    where given.

    Parameters
    ----------
    vehicle
        The vehicle: command range and per-motor thrust polynomial (N of command).
    n_grid
        Samples of the command range in the table the inverse map interpolates.
    """

    def __init__(self, vehicle: Vehicle, n_grid: int = 4001) -> None:
        self.command_min = vehicle.command_min
        self.command_max = vehicle.command_max
        self.coefficients = tuple(vehicle.thrust_coefficients)
        self._thrust = vehicle.motor_thrust_n  # the ESC's curve where set, else the polynomial
        self._grid_c = np.linspace(self.command_min, self.command_max, n_grid)
        # Monotone envelope so that the inverse is single-valued even for an odd polynomial.
        self._grid_t = np.maximum.accumulate(np.maximum(vehicle.motor_thrust_n(self._grid_c), 0))
        self.thrust_min_n = float(self._grid_t[0])
        self.thrust_max_n = float(self._grid_t[-1])

    def thrust_n(self, command: np.ndarray, gain: float = 1.0) -> np.ndarray:
        """Per-motor thrust (N) at ``command``: 0 for a stopped motor, else the map times ``gain``.

        Parameters
        ----------
        command
            Motor commands, any shape, in the vehicle's command units.
        gain
            Thrust per command relative to the nominal map (battery voltage compensation; 1 for
            nominal).
        """
        c = np.asarray(command, dtype=float)
        t = np.maximum(self._thrust(c), 0.0)
        return np.where(c <= self.command_min, 0.0, gain * t)

    def command(self, thrust_n: np.ndarray, gain: float = 1.0) -> np.ndarray:
        """Commands giving per-motor ``thrust_n`` at thrust ``gain``, clipped to the range.

        Parameters
        ----------
        thrust_n
            Per-motor thrusts (N), any shape.
        gain
            Thrust per command relative to the nominal map (battery voltage compensation; 1 for
            nominal).
        """
        return np.interp(np.asarray(thrust_n, dtype=float) / gain, self._grid_t, self._grid_c)


class CascadedController:
    """Position-attitude-rate cascade for one vehicle, run at a fixed step ``dt_s``.

    Parameters
    ----------
    vehicle
        Mass, inertia, mixer and thrust map.
    dt_s
        Controller period (s); the integrators use it.
    gains
        Loop gains; default `ControllerGains.for_vehicle`.
    rate_loop
        An autopilot's rate loop (`sysid.sim.rate_loop.RateLoop`) flying the body rates in
        place of the rate PI and allocation below; None for those.
    """

    def __init__(
        self,
        vehicle: Vehicle,
        dt_s: float,
        gains: ControllerGains | None = None,
        rate_loop: RateLoop | None = None,
    ):
        self.vehicle = vehicle
        self.rate_loop = rate_loop
        self.dt_s = dt_s
        self.gains = gains or ControllerGains.for_vehicle(vehicle)
        self.mass_kg = vehicle.mass_kg
        self.inertia_kg_m2 = tuple(float(v) for v in vehicle.inertia_kg_m2)
        self.thrust_map = ThrustMap(vehicle)
        self.mixer_inv = np.linalg.pinv(vehicle.mixer())  # (n_motors, 4)
        self._mixer_inv_rows = [tuple(float(v) for v in row) for row in self.mixer_inv]
        self.reset()

    def reset(self) -> None:
        """Clear the integrators (on the ground, before the controller takes over)."""
        self._pos_int = [0.0, 0.0, 0.0]
        self._rate_int = [0.0, 0.0, 0.0]
        if self.rate_loop is not None:
            self.rate_loop.reset()
        # (thrust N, desired body axes d1 d2 d3 in NED, body-rate feedforward FRD), or None
        self.last_setpoint: tuple[Any, ...] | None = None

    def hover_command(self, gain: float = 1.0) -> float:
        """Command holding the weight shared equally by every motor.

        Parameters
        ----------
        gain
            Thrust per command relative to the nominal map (battery voltage compensation; 1 for
            nominal).
        """
        weight_per_motor_n = self.mass_kg * GRAVITY_M_S2 / self.vehicle.n_motors
        return float(self.thrust_map.command(weight_per_motor_n, gain))

    def update(
        self,
        state: Sequence[float],
        pos_ref_m: Sequence[float],
        vel_ref_m_s: Sequence[float],
        acc_ref_m_s2: Sequence[float],
        yaw_ref_rad: float,
        yaw_rate_ref_rad_s: float,
        thrust_gain: float = 1.0,
        rate_offset_rad_s: Vec3 = (0.0, 0.0, 0.0),
        thrust_offset_n: float = 0.0,
    ) -> tuple[np.ndarray, bool]:
        """One controller step.

        Parameters
        ----------
        state
            12 floats in the order of `sysid.dataset.STATE_COLUMNS` (NED, FRD, rad).
        pos_ref_m, vel_ref_m_s, acc_ref_m_s2
            References, 3 floats each, NED.
        yaw_ref_rad, yaw_rate_ref_rad_s
            Heading reference and its rate.
        thrust_gain
            Thrust per command relative to the nominal map (battery compensation).
        rate_offset_rad_s
            Added to the body-rate setpoint after the attitude loop (FRD), as ArduPilot's
            SystemID mode injects its chirp on the rate axes.
        thrust_offset_n
            Added to the collective thrust after the position loop (N), as SystemID's
            ``Mixer Thrust`` injection.

        Returns
        -------
        commands, saturated
            ``(n_motors,)`` motor commands in the vehicle's range, and whether the allocation
            had to clip any motor.
        """
        g = self.gains
        dt = self.dt_s
        # Position PID with acceleration feedforward, NED.
        acc_des = [0.0, 0.0, 0.0]
        for i in range(3):
            e_p = pos_ref_m[i] - state[i]
            e_v = vel_ref_m_s[i] - state[3 + i]
            lim = g.pos_i_limit_m_s2
            self._pos_int[i] = min(max(self._pos_int[i] + g.pos_i_per_s3[i] * e_p * dt, -lim), lim)
            acc_des[i] = (
                acc_ref_m_s2[i]
                + g.pos_p_per_s2[i] * e_p
                + g.pos_d_per_s[i] * e_v
                + self._pos_int[i]
            )

        # Specific thrust wanted along body -z: f = g e3 - a (NED, z down); keep it upward
        # and within the tilt limit.
        fx, fy = -acc_des[0], -acc_des[1]
        fz = max(GRAVITY_M_S2 - acc_des[2], g.min_thrust_fraction * GRAVITY_M_S2)
        horizontal = math.hypot(fx, fy)
        max_horizontal = fz * math.tan(g.max_tilt_rad)
        if horizontal > max_horizontal:
            fx, fy = fx * max_horizontal / horizontal, fy * max_horizontal / horizontal
        bx, by, bz = rotation_columns(state[6], state[7], state[8])
        thrust_n = self.mass_kg * (fx * bz[0] + fy * bz[1] + fz * bz[2]) + thrust_offset_n

        # Desired attitude: body z along f, body x as close to the heading as it allows.
        d3 = _unit((fx, fy, fz))
        d2 = _unit(_cross(d3, (math.cos(yaw_ref_rad), math.sin(yaw_ref_rad), 0.0)))
        d1 = _cross(d2, d3)
        # e_R = 1/2 vee(Rd^T R - R^T Rd); entry (i, j) of Rd^T R is d_i . b_j.
        dots = [[sum(map(operator.mul, di, bj)) for bj in (bx, by, bz)] for di in (d1, d2, d3)]
        e_r = (
            0.5 * (dots[2][1] - dots[1][2]),
            0.5 * (dots[0][2] - dots[2][0]),
            0.5 * (dots[1][0] - dots[0][1]),
        )
        # Yaw-rate feedforward: the world z rate expressed in body axes, R^T (0, 0, r).
        # The injected rate joins it: the rate loop's setpoint is the attitude loop's output
        # plus both.
        ff = (
            bx[2] * yaw_rate_ref_rad_s + rate_offset_rad_s[0],
            by[2] * yaw_rate_ref_rad_s + rate_offset_rad_s[1],
            bz[2] * yaw_rate_ref_rad_s + rate_offset_rad_s[2],
        )
        # What an autopilot echoes as its attitude target (sysid.sim.setpoints logs it).
        self.last_setpoint = (thrust_n, d1, d2, d3, ff)

        # Body-rate PI, scaled by the inertia, plus the gyroscopic term w x J w.
        w = (state[9], state[10], state[11])
        if self.rate_loop is not None:  # an autopilot's rate law flies the body rates
            rate_sp = [-g.att_p_per_s[i] * e_r[i] + ff[i] for i in range(3)]
            per_motor_n = thrust_n / self.vehicle.n_motors
            command = float(self.thrust_map.command(per_motor_n, thrust_gain))
            return self.rate_loop.commands(command, rate_sp, w)
        jx, jy, jz = self.inertia_kg_m2
        lim = g.rate_i_limit_rad_s2
        alpha = [0.0, 0.0, 0.0]
        for i in range(3):
            e_w = -g.att_p_per_s[i] * e_r[i] + ff[i] - w[i]
            self._rate_int[i] = min(
                max(self._rate_int[i] + g.rate_i_per_s2[i] * e_w * dt, -lim), lim
            )
            alpha[i] = g.rate_p_per_s[i] * e_w + self._rate_int[i]
        gyro = _cross(w, (jx * w[0], jy * w[1], jz * w[2]))
        moments = (jx * alpha[0] + gyro[0], jy * alpha[1] + gyro[1], jz * alpha[2] + gyro[2])
        return self.allocate(thrust_n, moments, thrust_gain)

    def allocate(
        self, thrust_n: float, moments_n_m: Sequence[float], thrust_gain: float = 1.0
    ) -> tuple[np.ndarray, bool]:
        """Motor commands ``(n_motors,)`` for a wrench, and whether any motor was clipped.

        The yaw moment is the first to give way: where the full wrench needs a motor beyond
        its range, the yaw part is scaled down until it fits, then the rest is clipped.

        Parameters
        ----------
        thrust_n
            Collective thrust (N) along body -z.
        moments_n_m
            Roll, pitch and yaw moments (N m), body FRD.
        thrust_gain
            Thrust per command relative to the nominal map (battery compensation).
        """
        lo = self.thrust_map.thrust_min_n * thrust_gain
        hi = self.thrust_map.thrust_max_n * thrust_gain
        roll, pitch, yaw_moment = moments_n_m
        base = [a * thrust_n + b * roll + c * pitch for a, b, c, _ in self._mixer_inv_rows]
        yaw = [d * yaw_moment for *_, d in self._mixer_inv_rows]
        scale = 1.0
        for b, y in zip(base, yaw, strict=True):
            if y > 0:
                scale = min(scale, max(hi - b, 0.0) / y)
            elif y < 0:
                scale = min(scale, max(b - lo, 0.0) / -y)
        motor_thrust = [b + scale * y for b, y in zip(base, yaw, strict=True)]
        saturated = min(motor_thrust) < lo or max(motor_thrust) > hi
        return self.thrust_map.command(np.clip(motor_thrust, lo, hi), thrust_gain), saturated
