"""Reference quadrotor simulator: the rigid-body model plus motors, wind, battery and sensors.

The plant is `sysid.physics.rigid_body_derivative` (world NED, body FRD, states ordered as
`sysid.dataset.STATE_COLUMNS`) with, on top of it:

- per-motor thrust from the vehicle's polynomial map of the command (clipped to the command
  range; a motor at the bottom of the range is stopped), scaled by ``(V / V_nominal)^2``,
  through a first-order lag with the vehicle's motor time constant (switchable off);
- linear body-frame drag on the air-relative velocity, with wind = steady + Ornstein-Uhlenbeck
  gusts: a_drag = -R diag(d) R^T (v - w);
- a battery whose voltage falls with charge drawn and sags with load;
- a flat ground at z = 0 that holds the vehicle until the thrust lifts it;
- white sensor noise on the logged signals (the controller flies on the true state).

One loop integrates the 12 states by RK4 at ``internal_rate_hz`` with the commands held over
each step and the motor lag solved exactly within it. The loop uses a float-by-float copy of
the rigid-body model for speed; the derivatives reported in ``truth`` come from
`sysid.physics.rigid_body_derivative` itself, so a test comparing them with differences of
the integrated states checks that the two agree.
"""

from __future__ import annotations

import json
import math
import operator
import os
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy.signal import lfilter
from scipy.spatial.transform import Rotation

import sysid
from sysid.atomic import atomic_write_text
from sysid.dataset import (
    EULER_COLUMNS,
    QUATERNION_COLUMNS,
    SPECIFIC_FORCE_COLUMNS,
    STATE_COLUMNS,
    WRENCH_COLUMNS,
    FlightDataset,
    motor_columns,
)
from sysid.errors import SysidError
from sysid.frames import (
    GRAVITY_M_S2,
    canonical_sign,
    euler_to_matrix,
    euler_to_quat,
    quat_to_euler,
)
from sysid.physics import rigid_body_derivative
from sysid.sim.controller import CascadedController, ControllerGains, ThrustMap
from sysid.sim.trajectories import make_trajectory
from sysid.vehicles import Vehicle, load_vehicle

SIDECAR_SUFFIX = ".sim.json"
WIND_COLUMNS = ("wind_x", "wind_y", "wind_z")
IDLE_THRUST_FRACTION = 0.15  # of the hover thrust, per motor, while spun up on the ground


class SimulationError(SysidError, ValueError):
    """A simulator setting is out of range."""


# -- settings ------------------------------------------------------------------------------


@dataclass(frozen=True)
class WindConfig:
    """Air velocity, world NED (m/s): steady plus Ornstein-Uhlenbeck gusts per axis.

    The gust on each axis is a stationary first-order Gauss-Markov process with standard
    deviation ``gust_std_m_s`` and correlation time ``gust_time_constant_s``.
    """

    steady_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_std_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_time_constant_s: float = 2.0

    @classmethod
    def of_speed(
        cls, speed_m_s: float, *, from_heading_rad: float = 0.0, gust_fraction: float = 0.2
    ) -> WindConfig:
        """Horizontal wind of ``speed_m_s`` blowing from ``from_heading_rad`` (0 = north)."""
        gust = gust_fraction * speed_m_s
        return cls(
            steady_m_s=(
                -speed_m_s * math.cos(from_heading_rad),
                -speed_m_s * math.sin(from_heading_rad),
                0.0,
            ),
            gust_std_m_s=(gust, gust, 0.5 * gust),
        )


# Packs of the built-in vehicles; any other vehicle gets a 4S pack sized by its mass.
_BATTERY_DEFAULTS = {
    "crazyflie21": {
        "cells": 1,
        "capacity_ah": 0.25,
        "internal_resistance_ohm": 0.15,
        "hover_current_a": 2.0,
    },
}


@dataclass(frozen=True)
class BatteryConfig:
    """A LiPo pack: open-circuit voltage linear in the charge left, sag R I under load.

    V = cells (v_empty + (v_full - v_empty) soc) - R I, with the current drawn
    I = hover_current (sum_i T_i^1.5) / (sum_i T_hover^1.5) (momentum theory: power ~ T^1.5).
    Thrust per command scales as (V / (cells v_nominal))^2. Fields left as None come from the
    vehicle (`resolve`). With ``enabled=False`` the voltage stays at nominal.
    """

    enabled: bool = True
    cells: int | None = None
    capacity_ah: float | None = None
    internal_resistance_ohm: float | None = None
    hover_current_a: float | None = None
    v_full_per_cell: float = 4.2
    v_empty_per_cell: float = 3.5
    v_nominal_per_cell: float = 3.9
    initial_soc: float = 1.0

    def resolve(self, vehicle: Vehicle) -> BatteryConfig:
        defaults = _BATTERY_DEFAULTS.get(
            vehicle.name,
            {
                "cells": 4,
                "capacity_ah": 2.0 * vehicle.mass_kg,
                "internal_resistance_ohm": 0.04,
                "hover_current_a": 10.0 * vehicle.mass_kg,
            },
        )
        filled = {
            k: v if getattr(self, k) is None else getattr(self, k) for k, v in defaults.items()
        }
        return replace(self, **filled)

    @property
    def v_nominal_v(self) -> float:
        return float(self.cells or 0) * self.v_nominal_per_cell

    def open_circuit_v(self, soc: float) -> float:
        per_cell = self.v_empty_per_cell + (self.v_full_per_cell - self.v_empty_per_cell) * soc
        return float(self.cells or 0) * per_cell


@dataclass(frozen=True)
class NoiseConfig:
    """Standard deviations of white noise on each logged signal; 0 for none.

    ``attitude_rad`` is a random body-frame rotation per axis applied to the quaternion (the
    Euler angles follow from the noisy quaternion); the others add per axis.
    """

    position_m: float = 0.002
    velocity_m_s: float = 0.01
    attitude_rad: float = 0.003
    gyro_rad_s: float = 0.01
    accel_m_s2: float = 0.05
    vbat_v: float = 0.01

    @classmethod
    def zero(cls) -> NoiseConfig:
        return cls(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class SimConfig:
    """Settings of one simulated flight; every field has a usable default.

    Parameters
    ----------
    vehicle
        Built-in name, TOML path or a `Vehicle`.
    trajectory, trajectory_params
        A name in `sysid.sim.trajectories.TRAJECTORIES` and its keyword parameters.
    takeoff_land
        Start and end on the ground (motors off, spin-up, climb ... landing, idle); the ground
        phases come out of ``duration_s``.
    duration_s
        Length of the log (s).
    rate_hz
        Output rate of ``dataset`` and ``truth``; must divide ``internal_rate_hz``.
    internal_rate_hz, controller_rate_hz
        RK4 step rate and controller rate (the latter must divide the former).
    motor_lag
        First-order lag on rotor thrust with the vehicle's time constant; off makes the plant
        exactly the 12-state model.
    drag_per_s
        Linear drag coefficients per body axis (FRD), 1/s, on the air-relative velocity.
    wind, battery, noise
        See `WindConfig`, `BatteryConfig`, `NoiseConfig`.
    gains
        Controller gains; default `ControllerGains.for_vehicle`.
    voltage_compensation
        The controller scales its commands by the measured voltage (as PX4 can).
    ground
        A ground at z = 0 (NED); the vehicle rests on it when its thrust cannot lift it.
    seed
        Seeds wind, random trajectories and sensor noise (independent streams).
    flight
        Flight name in the metadata; default ``sim-<trajectory>-<seed>``.
    """

    vehicle: str | Vehicle = "generic_x"
    trajectory: str = "circle"
    trajectory_params: dict[str, Any] = field(default_factory=dict)
    takeoff_land: bool = False
    duration_s: float = 20.0
    rate_hz: float = 100.0
    internal_rate_hz: float = 1000.0
    controller_rate_hz: float = 500.0
    motor_lag: bool = True
    drag_per_s: tuple[float, float, float] = (0.3, 0.3, 0.15)
    wind: WindConfig = field(default_factory=WindConfig)
    battery: BatteryConfig = field(default_factory=BatteryConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    gains: ControllerGains | None = None
    voltage_compensation: bool = True
    ground: bool = True
    seed: int = 0
    flight: str = ""


# -- result --------------------------------------------------------------------------------


@dataclass
class SimResult:
    """One simulated flight.

    Attributes
    ----------
    dataset
        What a log would hold, at ``rate_hz``: ``t``, the 12 states and ``qw..qz`` with sensor
        noise, motor commands ``m1..mN`` (control kind ``motors``), ``vbat`` (V),
        ``acc_x acc_y acc_z`` (IMU specific force, body FRD, m/s^2) and ``saturated``.
    truth
        The same columns without noise, plus the model's derivatives ``d_<state>``, the
        wrench ``u1..u4`` (N, N m, FRD) and per-motor thrust ``thrust_m1..`` (N) acting at
        each sample, the wind ``wind_x wind_y wind_z`` (NED, m/s) and ``airborne``.
    params
        JSON-serialisable ground truth: vehicle, thrust map, motor lag, drag, wind, battery,
        noise, controller, trajectory, seed (the sidecar).
    """

    dataset: FlightDataset
    truth: FlightDataset
    params: dict[str, Any]

    def write_sidecar(self, path: str | os.PathLike[str]) -> Path:
        """Write ``params`` as ``<path>.sim.json`` beside the output file ``path``."""
        return write_sidecar(self.params, path)


def sidecar_path(path: str | os.PathLike[str]) -> Path:
    """``<path>.sim.json``: where the ground truth of a simulated log ``path`` is kept."""
    path = Path(path)
    return path.with_name(path.name + SIDECAR_SUFFIX)


def write_sidecar(params: dict[str, Any], path: str | os.PathLike[str]) -> Path:
    """Write ``params`` as JSON beside the output file ``path``, atomically; returns its path."""
    return atomic_write_text(
        sidecar_path(path), json.dumps(params, indent=2, sort_keys=True) + "\n"
    )


# -- simulation ----------------------------------------------------------------------------


def _steps_per(internal_rate_hz: float, rate_hz: float, name: str) -> int:
    ratio = internal_rate_hz / rate_hz if rate_hz > 0 else 0.0
    steps = round(ratio)
    if steps < 1 or abs(ratio - steps) > 1e-9:
        raise SimulationError(
            f"{name} {rate_hz:g} Hz must divide internal_rate_hz {internal_rate_hz:g} Hz; "
            "pick a divisor or change internal_rate_hz"
        )
    return steps


def _gusts(cfg: WindConfig, n: int, dt_s: float, rng: np.random.Generator) -> np.ndarray:
    """Wind ``(n, 3)`` NED (m/s) at each internal step: steady plus stationary OU gusts."""
    std = np.asarray(cfg.gust_std_m_s, dtype=float)
    steady = np.asarray(cfg.steady_m_s, dtype=float)
    if not np.any(std > 0):
        return np.tile(steady, (n, 1))
    a = math.exp(-dt_s / cfg.gust_time_constant_s)
    # Exact discretisation: w[k+1] = a w[k] + std sqrt(1 - a^2) xi, from the stationary law.
    drive = rng.standard_normal((n, 3)) * std * math.sqrt(1 - a * a)
    drive[0] = rng.standard_normal(3) * std
    return steady + lfilter([1.0], [1.0, -a], drive, axis=0)


def simulate(config: SimConfig | None = None, **overrides: Any) -> SimResult:
    """Fly one trajectory and return the logged signals, the truth and the parameters.

    Parameters
    ----------
    config
        Settings; default `SimConfig()`.
    **overrides
        Fields of `SimConfig` replacing those of ``config``.

    Returns
    -------
    SimResult
        ``dataset`` and ``truth`` at ``rate_hz``, ``params`` for the sidecar.
    """
    cfg = replace(config or SimConfig(), **overrides)
    vehicle = cfg.vehicle if isinstance(cfg.vehicle, Vehicle) else load_vehicle(cfg.vehicle)
    if cfg.duration_s <= 0:
        raise SimulationError(f"duration_s must be positive, got {cfg.duration_s}")
    if cfg.takeoff_land and not cfg.ground:
        raise SimulationError("takeoff_land needs the ground: set ground=True")
    steps_per_out = _steps_per(cfg.internal_rate_hz, cfg.rate_hz, "rate_hz")
    steps_per_ctrl = _steps_per(cfg.internal_rate_hz, cfg.controller_rate_hz, "controller_rate_hz")
    h = 1.0 / cfg.internal_rate_hz
    n_steps = round(cfg.duration_s * cfg.internal_rate_hz)
    n_steps -= n_steps % steps_per_out

    wind_seq, traj_seq, noise_seq = np.random.SeedSequence(cfg.seed).spawn(3)
    traj_seed = int(traj_seq.generate_state(1)[0])
    trajectory = make_trajectory(
        cfg.trajectory,
        cfg.duration_s,
        seed=traj_seed,
        takeoff_land=cfg.takeoff_land,
        **cfg.trajectory_params,
    )
    t_ctrl = np.arange(0, n_steps + 1, steps_per_ctrl) * h
    ref = trajectory.sample(t_ctrl)
    # Python lists: indexing them per step is much cheaper than indexing numpy arrays.
    ref_pos, ref_vel, ref_acc = ref.pos_m.tolist(), ref.vel_m_s.tolist(), ref.acc_m_s2.tolist()
    ref_yaw, ref_yaw_rate = ref.yaw_rad.tolist(), ref.yaw_rate_rad_s.tolist()
    wind = _gusts(cfg.wind, n_steps + 1, h, np.random.default_rng(wind_seq))

    battery = cfg.battery.resolve(vehicle)
    hover_current_a = float(battery.hover_current_a or 0.0)
    resistance_ohm = float(battery.internal_resistance_ohm or 0.0)
    capacity_as = 3600.0 * float(battery.capacity_ah or 0.0)
    thrust_map = ThrustMap(vehicle)
    controller = CascadedController(vehicle, steps_per_ctrl * h, cfg.gains)
    lag_s = vehicle.motor_time_constant_s if cfg.motor_lag else 0.0
    mixer = vehicle.mixer()
    mix_rows = [tuple(float(v) for v in row) for row in mixer]
    n_motors = vehicle.n_motors
    mass, g = vehicle.mass_kg, GRAVITY_M_S2
    jx, jy, jz = (float(v) for v in vehicle.inertia_kg_m2)
    dx, dy, dz = (float(v) for v in cfg.drag_per_s)
    hover_motor_n = mass * g / n_motors
    hover_power = n_motors * hover_motor_n**1.5
    c_min, c_max = vehicle.command_min, vehicle.command_max
    c_idle = float(thrust_map.command(IDLE_THRUST_FRACTION * hover_motor_n))

    def derivative(s: list[float], u: list[float], w: list[float]) -> list[float]:
        # sysid.physics.rigid_body_derivative for one state, drag on the air-relative velocity.
        _, _, _, vx, vy, vz, roll, pitch, yaw, p, q, r = s
        sr, cr = math.sin(roll), math.cos(roll)
        sp, cp = math.sin(pitch), math.cos(pitch)
        sy, cy = math.sin(yaw), math.cos(yaw)
        r00, r01, r02 = cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr
        r10, r11, r12 = sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr
        r20, r21, r22 = -sp, cp * sr, cp * cr
        ax, ay, az = vx - w[0], vy - w[1], vz - w[2]
        bx = dx * (r00 * ax + r10 * ay + r20 * az)
        by = dy * (r01 * ax + r11 * ay + r21 * az)
        bz = dz * (r02 * ax + r12 * ay + r22 * az)
        f = u[0] / mass
        tp = sp / cp
        return [
            vx,
            vy,
            vz,
            -f * r02 - (r00 * bx + r01 * by + r02 * bz),
            -f * r12 - (r10 * bx + r11 * by + r12 * bz),
            g - f * r22 - (r20 * bx + r21 * by + r22 * bz),
            p + sr * tp * q + cr * tp * r,
            cr * q - sr * r,
            (sr * q + cr * r) / cp,
            (u[1] - (jz - jy) * q * r) / jx,
            (u[2] - (jx - jz) * r * p) / jy,
            (u[3] - (jy - jx) * p * q) / jz,
        ]

    def wrench(thrust: list[float]) -> list[float]:
        return [sum(map(operator.mul, row, thrust)) for row in mix_rows]

    # Initial state: at rest on the ground below the start, or hovering at the start.
    start = trajectory.sample(np.array([0.0]))
    s = [0.0] * 12
    s[0:3] = start.pos_m[0].tolist()
    s[8] = float(start.yaw_rad[0])
    grounded = cfg.takeoff_land
    if grounded:
        s[2] = 0.0
    thrust = [0.0 if grounded else hover_motor_n] * n_motors
    soc = battery.initial_soc
    if battery.enabled:
        volt = battery.open_circuit_v(soc) - resistance_ohm * (0.0 if grounded else hover_current_a)
    else:
        volt = battery.v_nominal_v

    landed = False
    commands = np.full(n_motors, c_min)
    nominal_thrust: list[float] = [0.0] * n_motors
    saturated = False
    e_half = math.exp(-0.5 * h / lag_s) if lag_s > 0 else 0.0
    e_full = e_half * e_half
    rec_t, rec_s, rec_c, rec_thrust, rec_v, rec_ground, rec_sat, rec_wind = ([] for _ in range(8))

    for k in range(n_steps + 1):
        gain = (volt / battery.v_nominal_v) ** 2 if battery.enabled else 1.0
        if k % steps_per_ctrl == 0:
            j = k // steps_per_ctrl
            landed = landed or (grounded and bool(ref.landing[j]))
            if landed or not ref.flying[j]:
                controller.reset()
                spin = 0.0 if landed else float(ref.spin[j])
                commands = np.full(n_motors, c_min + spin * (c_idle - c_min))
                clipped = False
            else:
                commands, clipped = controller.update(
                    s,
                    ref_pos[j],
                    ref_vel[j],
                    ref_acc[j],
                    ref_yaw[j],
                    ref_yaw_rate[j],
                    gain if cfg.voltage_compensation else 1.0,
                )
            saturated = clipped or bool(np.any(commands <= c_min) or np.any(commands >= c_max))
            nominal_thrust = thrust_map.thrust_n(commands).tolist()
        target = [gain * t for t in nominal_thrust]
        if lag_s <= 0:
            thrust = target
        w = wind[k].tolist()
        if k % steps_per_out == 0:
            rec_t.append(k * h)
            rec_s.append(list(s))
            rec_c.append(commands)
            rec_thrust.append(list(thrust))
            rec_v.append(volt)
            rec_ground.append(grounded)
            rec_sat.append(saturated)
            rec_wind.append(w)
        if k == n_steps:
            break

        # Thrust over the step: exact solution of the lag with the target held (the wrench
        # is linear in the thrusts, so it follows the same exponential).
        u0 = wrench(thrust)
        if lag_s > 0:
            u_target = wrench(target)
            u_mid = [b + (a - b) * e_half for a, b in zip(u0, u_target, strict=True)]
            u_end = [b + (a - b) * e_full for a, b in zip(u0, u_target, strict=True)]
            end = [b + (a - b) * e_full for a, b in zip(thrust, target, strict=True)]
        else:
            u_mid = u_end = u0
            end = thrust

        k1 = derivative(s, u0, w)
        if grounded and k1[5] < 0:
            grounded = False  # the thrust lifts the vehicle off
        if not grounded:
            k2 = derivative([a + 0.5 * h * b for a, b in zip(s, k1, strict=True)], u_mid, w)
            k3 = derivative([a + 0.5 * h * b for a, b in zip(s, k2, strict=True)], u_mid, w)
            k4 = derivative([a + h * b for a, b in zip(s, k3, strict=True)], u_end, w)
            s = [
                a + h / 6 * (b1 + 2 * b2 + 2 * b3 + b4)
                for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4, strict=True)
            ]
            if cfg.ground and s[2] > 0:
                # Touch-down: the ground stops the vehicle and levels it.
                s = [s[0], s[1], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, s[8], 0.0, 0.0, 0.0]
                grounded = True
        thrust = end

        if battery.enabled:
            current_a = hover_current_a * sum(t**1.5 for t in thrust) / hover_power
            soc -= current_a * h / capacity_as
            volt = battery.open_circuit_v(soc) - resistance_ohm * current_a

    truth_frame = _truth_frame(
        vehicle,
        cfg,
        t_s=np.array(rec_t),
        states=np.array(rec_s),
        commands=np.array(rec_c),
        thrust_n=np.array(rec_thrust),
        vbat_v=np.array(rec_v),
        grounded=np.array(rec_ground, dtype=bool),
        saturated=np.array(rec_sat, dtype=bool),
        wind_m_s=np.array(rec_wind),
    )
    measured = _measure(truth_frame, vehicle, cfg.noise, np.random.default_rng(noise_seq))
    params = _params(cfg, vehicle, battery, trajectory.describe(), traj_seed, lag_s)
    flight = cfg.flight or f"sim-{trajectory.name}-{cfg.seed}"
    meta = {
        "source": "sysid.sim",
        "format": "sim",
        "profile": None,
        "vehicle": vehicle.name,
        "flight": flight,
        "segment": 0,
        "controls": _controls_meta(vehicle),
        "rate_hz": cfg.rate_hz,
        "sim": {"seed": cfg.seed, "trajectory": trajectory.name, "noise": asdict(cfg.noise)},
    }
    truth_meta = {
        **json.loads(json.dumps(meta)),
        "flight": f"{flight}-truth",
        "derivative": {"method": "truth", "settings": {"source": "sysid.physics"}},
    }
    return SimResult(
        dataset=FlightDataset(measured, meta),
        truth=FlightDataset(truth_frame, truth_meta),
        params=params,
    )


def _controls_meta(vehicle: Vehicle) -> dict[str, Any]:
    return {
        "kind": "motors",
        "columns": list(motor_columns(vehicle.n_motors)),
        "unit": vehicle.command_unit,
        "range": [vehicle.command_min, vehicle.command_max],
    }


def _wrap_angle(angle_rad: np.ndarray) -> np.ndarray:
    return (np.asarray(angle_rad) + math.pi) % (2 * math.pi) - math.pi


def _truth_frame(
    vehicle: Vehicle,
    cfg: SimConfig,
    *,
    t_s: np.ndarray,
    states: np.ndarray,
    commands: np.ndarray,
    thrust_n: np.ndarray,
    vbat_v: np.ndarray,
    grounded: np.ndarray,
    saturated: np.ndarray,
    wind_m_s: np.ndarray,
) -> pd.DataFrame:
    """The true signals at the output samples, with derivatives from `sysid.physics`."""
    wrench = thrust_n @ vehicle.mixer().T
    rot = euler_to_matrix(states[:, 6:9])
    drag = np.asarray(cfg.drag_per_s, dtype=float)
    # Drag acts on v - wind: the wind's share enters the model as an external acceleration.
    wind_body = np.einsum("nji,nj->ni", rot, wind_m_s)
    accel_wind = np.einsum("nij,nj->ni", rot, drag * wind_body)
    deriv = rigid_body_derivative(
        states,
        wrench[:, 0],
        wrench[:, 1:],
        mass_kg=vehicle.mass_kg,
        inertia_kg_m2=np.asarray(vehicle.inertia_kg_m2),
        drag_per_s=drag,
        accel_ext_m_s2=accel_wind,
    )
    deriv[grounded] = 0.0  # the ground holds the vehicle still
    gravity = np.array([0.0, 0.0, GRAVITY_M_S2])
    specific_force = np.einsum("nji,nj->ni", rot, deriv[:, 3:6] - gravity)

    frame = pd.DataFrame({"t": t_s})
    for i, name in enumerate(STATE_COLUMNS):
        frame[name] = states[:, i]
    frame["yaw"] = _wrap_angle(frame["yaw"].to_numpy())
    quat = euler_to_quat(states[:, 6:9])
    for i, name in enumerate(QUATERNION_COLUMNS):
        frame[name] = quat[:, i]
    for i, name in enumerate(motor_columns(vehicle.n_motors)):
        frame[name] = commands[:, i]
    frame["vbat"] = vbat_v
    for i, name in enumerate(SPECIFIC_FORCE_COLUMNS):
        frame[name] = specific_force[:, i]
    frame["saturated"] = saturated
    for i, name in enumerate(STATE_COLUMNS):
        frame[f"d_{name}"] = deriv[:, i]
    for i, name in enumerate(WRENCH_COLUMNS):
        frame[name] = wrench[:, i]
    for i in range(vehicle.n_motors):
        frame[f"thrust_m{i + 1}"] = thrust_n[:, i]
    for i, name in enumerate(WIND_COLUMNS):
        frame[name] = wind_m_s[:, i]
    frame["airborne"] = ~grounded
    return frame


def _measure(
    truth: pd.DataFrame, vehicle: Vehicle, noise: NoiseConfig, rng: np.random.Generator
) -> pd.DataFrame:
    """The logged signals: the truth's dataset columns with white sensor noise."""
    n = len(truth)
    columns = [
        "t",
        *STATE_COLUMNS,
        *QUATERNION_COLUMNS,
        *motor_columns(vehicle.n_motors),
        "vbat",
        *SPECIFIC_FORCE_COLUMNS,
        "saturated",
    ]
    frame = truth.loc[:, columns].copy()
    # One draw per signal in a fixed order, so a zero std leaves the others' noise unchanged.
    draws = {name: rng.standard_normal((n, 3)) for name in ("pos", "vel", "att", "gyro", "acc")}
    draws["vbat"] = rng.standard_normal(n)
    for cols, key, std in (
        (("x", "y", "z"), "pos", noise.position_m),
        (("vx", "vy", "vz"), "vel", noise.velocity_m_s),
        (("wx", "wy", "wz"), "gyro", noise.gyro_rad_s),
        (SPECIFIC_FORCE_COLUMNS, "acc", noise.accel_m_s2),
    ):
        frame.loc[:, list(cols)] += std * draws[key]
    frame["vbat"] += noise.vbat_v * draws["vbat"]
    if noise.attitude_rad > 0:
        q = truth.loc[:, list(QUATERNION_COLUMNS)].to_numpy()
        rot = Rotation.from_quat(q, scalar_first=True) * Rotation.from_rotvec(
            noise.attitude_rad * draws["att"]
        )
        q_noisy = canonical_sign(rot.as_quat(scalar_first=True))
        frame.loc[:, list(QUATERNION_COLUMNS)] = q_noisy
        frame.loc[:, list(EULER_COLUMNS)] = quat_to_euler(q_noisy)
    return frame


def _params(
    cfg: SimConfig,
    vehicle: Vehicle,
    battery: BatteryConfig,
    trajectory: dict[str, Any],
    trajectory_seed: int,
    lag_s: float,
) -> dict[str, Any]:
    """The ground truth of a run as plain JSON types (the sidecar)."""
    gains = cfg.gains or ControllerGains.for_vehicle(vehicle)
    params = {
        "simulator": "sysid.sim",
        "sysid_version": sysid.__version__,
        "seed": cfg.seed,
        "duration_s": cfg.duration_s,
        "rate_hz": cfg.rate_hz,
        "internal_rate_hz": cfg.internal_rate_hz,
        "integrator": "rk4",
        "gravity_m_s2": GRAVITY_M_S2,
        "vehicle": vehicle.to_dict(),
        "mass_kg": vehicle.mass_kg,
        "inertia_kg_m2": list(vehicle.inertia_kg_m2),
        "thrust_map": {
            "coefficients": list(vehicle.thrust_coefficients),
            "form": "per-motor thrust N = (V / v_nominal_v)^2 * max(sum_k c_k command^k, 0); "
            "0 at command_min (motor stopped)",
            "command_unit": vehicle.command_unit,
            "command_min": vehicle.command_min,
            "command_max": vehicle.command_max,
            "yaw_torque_per_thrust_m": vehicle.yaw_torque_per_thrust_m,
            "v_nominal_v": battery.v_nominal_v if battery.enabled else None,
        },
        "controls": _controls_meta(vehicle),
        "mixer": vehicle.mixer().tolist(),
        "motor_lag": cfg.motor_lag,
        "motor_time_constant_s": lag_s,
        "drag_per_s": list(cfg.drag_per_s),
        "drag_form": "a_drag = -R diag(drag_per_s) R^T (v - wind), body FRD",
        "wind": {**asdict(cfg.wind), "model": "steady + Ornstein-Uhlenbeck gusts, NED"},
        "battery": {**asdict(battery), "v_nominal_v": battery.v_nominal_v},
        "noise": asdict(cfg.noise),
        "ground": {"enabled": cfg.ground, "z_m": 0.0},
        "controller": {
            "rate_hz": cfg.controller_rate_hz,
            "voltage_compensation": cfg.voltage_compensation,
            "gains": gains.to_dict(),
            "idle_thrust_fraction": IDLE_THRUST_FRACTION,
        },
        "trajectory": {
            **trajectory,
            "takeoff_land": trajectory.get("takeoff_land", False),
            "seed": trajectory_seed,
        },
    }
    return json.loads(json.dumps(params))  # tuples to lists, and proof it serialises
