"""Reference quadrotor simulator: the rigid-body model plus motors, wind, battery and sensors.

The plant is the rigid-body model of `sysid.rigid_body` (world NED, body FRD, states ordered
as `sysid.dataset.STATE_COLUMNS`) with, on top of it:

- per-motor thrust from the vehicle's polynomial map of the command (clipped to the command
  range; a motor at the bottom of the range is stopped), scaled by ``(V / V_nominal)^2``,
  through a first-order lag with the vehicle's motor time constant (switchable off);
- linear body-frame drag on the air-relative velocity, with wind = steady + Ornstein-Uhlenbeck
  gusts: a_drag = -R diag(d) R^T (v - w);
- a battery whose voltage falls with charge drawn and sags with load;
- a flat ground at z = 0 that holds the vehicle until the thrust lifts it;
- white sensor noise on the logged signals (the controller flies on the true state).

One loop integrates the 12 states by RK4 at ``internal_rate_hz`` with the commands held over
each step and the motor lag solved exactly within it (`_fly`, with the plant's constants in
`_Plant` and the controller with its reference in `_Pilot`). The loop evaluates the model's
float-by-float form `sysid.rigid_body.rigid_body_row` for speed; the derivatives reported in
``truth`` come from its vectorised form `sysid.rigid_body.rigid_body_derivative`, so a test
comparing them with differences of the integrated states checks that the two agree.
"""

from __future__ import annotations

import json
import math
import operator
import os
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation

import sysid
from sysid.atomic import atomic_write_text
from sysid.dataset import (
    EULER_COLUMNS,
    QUATERNION_COLUMNS,
    SPECIFIC_FORCE_COLUMNS,
    STATE_COLUMNS,
    FlightDataset,
    motor_columns,
)
from sysid.dataset_meta import DatasetMeta, SourceMeta
from sysid.errors import SysidError
from sysid.frames import (
    GRAVITY_M_S2,
    canonical_sign,
    quat_to_euler,
)
from sysid.rigid_body import rigid_body_row
from sysid.sim.controller import CascadedController, ControllerGains, ThrustMap
from sysid.sim.setpoints import SETPOINT_COLUMNS, setpoint_sidecar
from sysid.sim.trajectories import Reference, Trajectory, make_trajectory
from sysid.sim.truth import truth_frame_of_run
from sysid.sim.wind import WIND_MODELS, WindConfig, airspeed_thrust_factor, wind_series
from sysid.vehicles import Vehicle, load_vehicle

SIDECAR_SUFFIX = ".sim.json"
IDLE_THRUST_FRACTION = 0.15  # of the hover thrust, per motor, while spun up on the ground


class SimulationError(SysidError, ValueError):
    """A simulator setting is out of range."""


# -- settings ------------------------------------------------------------------------------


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

    Attributes
    ----------
    enabled, initial_soc
        Simulate the pack (False keeps the voltage at nominal); its charge at the start, 0-1.
    cells, capacity_ah, internal_resistance_ohm, hover_current_a
        Cells in series, capacity (A h), internal resistance R (ohm), current drawn at hover
        thrust (A); None for the vehicle's defaults.
    v_full_per_cell, v_empty_per_cell, v_nominal_per_cell
        Cell voltage (V) full (soc 1), empty (soc 0), and where the thrust map holds as given.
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
        """This pack with the fields left as None filled from the vehicle's defaults.

        Parameters
        ----------
        vehicle
            The vehicle: ``crazyflie21`` has its own pack, any other a 4S pack sized by mass.
        """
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
        """Open-circuit voltage of the pack (V) at state of charge ``soc``, without sag.

        Parameters
        ----------
        soc
            State of charge, 0 (empty) to 1 (full).
        """
        per_cell = self.v_empty_per_cell + (self.v_full_per_cell - self.v_empty_per_cell) * soc
        return float(self.cells or 0) * per_cell


@dataclass(frozen=True)
class NoiseConfig:
    """Standard deviations of white noise on each logged signal; 0 for none.

    ``attitude_rad`` is a random body-frame rotation per axis applied to the quaternion (the
    Euler angles follow from the noisy quaternion); the others add per axis.

    Attributes
    ----------
    position_m, velocity_m_s, attitude_rad
        Position (m) and velocity (m/s) noise, world NED; attitude (rad) per body FRD axis.
    gyro_rad_s, accel_m_s2, vbat_v
        Body-rate (rad/s) and specific-force (m/s^2) noise, body FRD; battery voltage (V).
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
    airspeed_thrust_gain_s_m
        ``(horizontal, axial)`` fractional change of every rotor's thrust per m/s of the
        air-relative velocity in the body frame: translational lift grows with the horizontal
        air speed; along the thrust axis (FRD z), air from below raises the thrust and air from
        above lowers it. The factor is clipped to [0.5, 1.5]; ``(0, 0)`` is off.
    wind, battery, noise
        See `WindConfig`, `BatteryConfig`, `NoiseConfig`.
    gains
        Controller gains; default `ControllerGains.for_vehicle`.
    voltage_compensation
        The controller scales its commands by the measured voltage (as PX4 can).
    command_step
        Resolution of the flight controller's motor outputs in command units (a PWM output's
        1 us over its range); the motors get the commands rounded to it, as on a vehicle, so
        a log of integer PWM holds exactly what the motors got. 0 is continuous.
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
    airspeed_thrust_gain_s_m: tuple[float, float] = (0.0, 0.0)
    wind: WindConfig = field(default_factory=WindConfig)
    battery: BatteryConfig = field(default_factory=BatteryConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    gains: ControllerGains | None = None
    voltage_compensation: bool = True
    command_step: float = 0.0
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
        """Write ``params`` as ``<path>.sim.json`` beside the output file ``path``.

        Parameters
        ----------
        path
            The simulated log's output file; the sidecar is `sidecar_path` of it.
        """
        return write_sidecar(self.params, path)


def sidecar_path(path: str | os.PathLike[str]) -> Path:
    """``<path>.sim.json``: where the ground truth of a simulated log ``path`` is kept.

    Parameters
    ----------
    path
        The simulated log's output file.
    """
    path = Path(path)
    return path.with_name(path.name + SIDECAR_SUFFIX)


def write_sidecar(params: dict[str, Any], path: str | os.PathLike[str]) -> Path:
    """Write ``params`` as JSON beside the output file ``path``, atomically; returns its path.

    Parameters
    ----------
    params, path
        JSON-serialisable ground truth (`SimResult.params`); the simulated log's output file.
    """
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
    wind = wind_series(cfg.wind, n_steps + 1, h, np.random.default_rng(wind_seq))
    plant = _Plant.build(cfg, vehicle, h)
    pilot = _Pilot.build(cfg, vehicle, trajectory, h, n_steps, steps_per_ctrl)
    records = _fly(cfg, plant, pilot, trajectory, wind, n_steps, (steps_per_ctrl, steps_per_out))

    truth_frame = truth_frame_of_run(vehicle, cfg.drag_per_s, **records.arrays())
    measured = _measure(truth_frame, vehicle, cfg.noise, np.random.default_rng(noise_seq))
    params = _params(cfg, vehicle, plant.battery, trajectory.describe(), traj_seed, plant.lag_s)
    return _result(cfg, vehicle, trajectory.name, truth_frame, measured, params)


def _result(
    cfg: SimConfig,
    vehicle: Vehicle,
    trajectory_name: str,
    truth_frame: pd.DataFrame,
    measured: pd.DataFrame,
    params: dict[str, Any],
) -> SimResult:
    """The `SimResult` of one run: the frames with their metadata."""
    flight = cfg.flight or f"sim-{trajectory_name}-{cfg.seed}"
    meta = DatasetMeta(
        source=SourceMeta.from_json("sysid.sim"),  # a name, not a file: stored as the string
        format="sim",
        profile=None,
        vehicle=vehicle.name,
        flight=flight,
        segment=0,
        controls=_controls_meta(vehicle),
        rate_hz=cfg.rate_hz,
        sim={"seed": cfg.seed, "trajectory": trajectory_name, "noise": asdict(cfg.noise)},
    )
    truth_meta = meta.replace(
        flight=f"{flight}-truth",
        derivative={"method": "truth", "settings": {"source": "sysid.rigid_body"}},
    )
    return SimResult(
        dataset=FlightDataset(measured, meta),
        truth=FlightDataset(truth_frame, truth_meta),
        params=params,
    )


@dataclass(frozen=True)
class _Plant:
    """The constants of one run's plant: rigid body, mixer, motor lag, battery, ground."""

    h: float  # internal step (s)
    mass_kg: float
    inertia: tuple[float, float, float]
    drag: tuple[float, float, float]
    mix_rows: list[tuple[float, ...]]
    lag_s: float
    e_half: float  # motor-lag decay over half a step and a full step
    e_full: float
    ground: bool
    battery: BatteryConfig
    hover_current_a: float
    resistance_ohm: float
    capacity_as: float
    hover_power: float  # n T_hover^1.5, momentum-theory power at hover

    @classmethod
    def build(cls, cfg: SimConfig, vehicle: Vehicle, h: float) -> _Plant:
        battery = cfg.battery.resolve(vehicle)
        lag_s = vehicle.motor_time_constant_s if cfg.motor_lag else 0.0
        e_half = math.exp(-0.5 * h / lag_s) if lag_s > 0 else 0.0
        hover_motor_n = vehicle.mass_kg * GRAVITY_M_S2 / vehicle.n_motors
        jx, jy, jz = (float(v) for v in vehicle.inertia_kg_m2)
        dx, dy, dz = (float(v) for v in cfg.drag_per_s)
        return cls(
            h=h,
            mass_kg=vehicle.mass_kg,
            inertia=(jx, jy, jz),
            drag=(dx, dy, dz),
            mix_rows=[tuple(float(v) for v in row) for row in vehicle.mixer()],
            lag_s=lag_s,
            e_half=e_half,
            e_full=e_half * e_half,
            ground=cfg.ground,
            battery=battery,
            hover_current_a=float(battery.hover_current_a or 0.0),
            resistance_ohm=float(battery.internal_resistance_ohm or 0.0),
            capacity_as=3600.0 * float(battery.capacity_ah or 0.0),
            hover_power=vehicle.n_motors * hover_motor_n**1.5,
        )

    def derivative(self, s: list[float], u: list[float], w: list[float]) -> list[float]:
        """`sysid.rigid_body.rigid_body_row` of wrench ``u`` (N, N m), drag on ``v - w``."""
        jx, jy, jz = self.inertia
        return rigid_body_row(
            s,
            u[0] / self.mass_kg,
            (u[1] / jx, u[2] / jy, u[3] / jz),
            inertia_kg_m2=self.inertia,
            drag_per_s=self.drag,
            wind_m_s=w,
        )

    def wrench(self, thrust: list[float]) -> list[float]:
        return [sum(map(operator.mul, row, thrust)) for row in self.mix_rows]

    def step(
        self,
        s: list[float],
        thrust: list[float],
        target: list[float],
        w: list[float],
        grounded: bool,
    ) -> tuple[list[float], list[float], bool]:
        """One RK4 step: the new state, the motor thrusts at its end and whether grounded."""
        h = self.h
        # Thrust over the step: exact solution of the lag with the target held (the wrench
        # is linear in the thrusts, so it follows the same exponential).
        u0 = self.wrench(thrust)
        if self.lag_s > 0:
            u_target = self.wrench(target)
            u_mid = [b + (a - b) * self.e_half for a, b in zip(u0, u_target, strict=True)]
            u_end = [b + (a - b) * self.e_full for a, b in zip(u0, u_target, strict=True)]
            end = [b + (a - b) * self.e_full for a, b in zip(thrust, target, strict=True)]
        else:
            u_mid = u_end = u0
            end = thrust
        k1 = self.derivative(s, u0, w)
        if grounded and k1[5] < 0:
            grounded = False  # the thrust lifts the vehicle off
        if not grounded:
            k2 = self.derivative([a + 0.5 * h * b for a, b in zip(s, k1, strict=True)], u_mid, w)
            k3 = self.derivative([a + 0.5 * h * b for a, b in zip(s, k2, strict=True)], u_mid, w)
            k4 = self.derivative([a + h * b for a, b in zip(s, k3, strict=True)], u_end, w)
            s = [
                a + h / 6 * (b1 + 2 * b2 + 2 * b3 + b4)
                for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4, strict=True)
            ]
            if self.ground and s[2] > 0:
                # Touch-down: the ground stops the vehicle and levels it.
                s = [s[0], s[1], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, s[8], 0.0, 0.0, 0.0]
                grounded = True
        return s, end, grounded

    def voltage(self, soc: float, current_a: float) -> float:
        """Terminal voltage (V): open circuit at charge ``soc`` less the sag R I."""
        return self.battery.open_circuit_v(soc) - self.resistance_ohm * current_a

    def drain(self, soc: float, thrust: list[float]) -> tuple[float, float]:
        """Charge left and terminal voltage after one step drawing the current of ``thrust``."""
        current_a = self.hover_current_a * sum(t**1.5 for t in thrust) / self.hover_power
        soc -= current_a * self.h / self.capacity_as
        return soc, self.voltage(soc, current_a)


@dataclass
class _Pilot:
    """The controller with its reference, sampled at the controller's steps."""

    controller: CascadedController
    thrust_map: ThrustMap
    ref: Reference  # at the controller's steps
    # Python lists: indexing them per step is much cheaper than indexing numpy arrays.
    ref_rows: tuple[list[Any], ...]
    n_motors: int
    c_min: float
    c_max: float
    c_idle: float
    voltage_compensation: bool
    command_step: float

    @classmethod
    def build(
        cls,
        cfg: SimConfig,
        vehicle: Vehicle,
        trajectory: Trajectory,
        h: float,
        n_steps: int,
        steps_per_ctrl: int,
    ) -> _Pilot:
        t_ctrl = np.arange(0, n_steps + 1, steps_per_ctrl) * h
        ref = trajectory.sample(t_ctrl)
        thrust_map = ThrustMap(vehicle)
        hover_motor_n = vehicle.mass_kg * GRAVITY_M_S2 / vehicle.n_motors
        return cls(
            controller=CascadedController(vehicle, steps_per_ctrl * h, cfg.gains),
            thrust_map=thrust_map,
            ref=ref,
            ref_rows=(
                ref.pos_m.tolist(),
                ref.vel_m_s.tolist(),
                ref.acc_m_s2.tolist(),
                ref.yaw_rad.tolist(),
                ref.yaw_rate_rad_s.tolist(),
            ),
            n_motors=vehicle.n_motors,
            c_min=vehicle.command_min,
            c_max=vehicle.command_max,
            c_idle=float(thrust_map.command(IDLE_THRUST_FRACTION * hover_motor_n)),
            voltage_compensation=cfg.voltage_compensation,
            command_step=cfg.command_step,
        )

    def command(
        self, j: int, s: list[float], gain: float, landed: bool
    ) -> tuple[np.ndarray, bool, list[float]]:
        """Commands at controller step ``j``, whether saturated, and their nominal thrusts."""
        if landed or not self.ref.flying[j]:
            self.controller.reset()
            spin = 0.0 if landed else float(self.ref.spin[j])
            commands = np.full(self.n_motors, self.c_min + spin * (self.c_idle - self.c_min))
            clipped = False
        else:
            pos, vel, acc, yaw, yaw_rate = (rows[j] for rows in self.ref_rows)
            commands, clipped = self.controller.update(
                s, pos, vel, acc, yaw, yaw_rate, gain if self.voltage_compensation else 1.0
            )
            if self.command_step:
                steps = np.round((commands - self.c_min) / self.command_step)
                commands = self.c_min + steps * self.command_step
        saturated = clipped or bool(
            np.any(commands <= self.c_min) or np.any(commands >= self.c_max)
        )
        return commands, saturated, self.thrust_map.thrust_n(commands).tolist()


@dataclass
class _Records:
    """What the loop logs at each output sample."""

    t_s: list[float] = field(default_factory=list)
    states: list[list[float]] = field(default_factory=list)
    commands: list[np.ndarray] = field(default_factory=list)
    thrust_n: list[list[float]] = field(default_factory=list)
    vbat_v: list[float] = field(default_factory=list)
    grounded: list[bool] = field(default_factory=list)
    saturated: list[bool] = field(default_factory=list)
    wind_m_s: list[list[float]] = field(default_factory=list)
    setpoints: list[Any] = field(default_factory=list)  # controller.last_setpoint

    def arrays(self) -> dict[str, Any]:
        """The records as arrays, keyed as `sysid.sim.truth.truth_frame_of_run` takes them."""
        out: dict[str, Any] = {f.name: np.array(getattr(self, f.name)) for f in fields(self)[:-1]}
        out["setpoints"] = list(self.setpoints)
        out["grounded"] = np.array(self.grounded, dtype=bool)
        out["saturated"] = np.array(self.saturated, dtype=bool)
        return out


def _start(cfg: SimConfig, trajectory: Trajectory) -> tuple[list[float], bool]:
    """Initial state: at rest on the ground below the start, or hovering at the start."""
    start = trajectory.sample(np.array([0.0]))
    s = [0.0] * 12
    s[0:3] = start.pos_m[0].tolist()
    s[8] = float(start.yaw_rad[0])
    grounded = cfg.takeoff_land
    if grounded:
        s[2] = 0.0
    return s, grounded


def _fly(
    cfg: SimConfig,
    plant: _Plant,
    pilot: _Pilot,
    trajectory: Trajectory,
    wind: np.ndarray,
    n_steps: int,
    steps_per: tuple[int, int],
) -> _Records:
    """The integration loop: controller, motor lag, RK4 and battery, logged at the output rate.

    ``steps_per`` is the number of internal steps per controller step and per output sample.
    """
    steps_per_ctrl, steps_per_out = steps_per
    s, grounded = _start(cfg, trajectory)
    battery = plant.battery
    hover_motor_n = plant.mass_kg * GRAVITY_M_S2 / pilot.n_motors
    thrust = [0.0 if grounded else hover_motor_n] * pilot.n_motors
    soc = battery.initial_soc
    if battery.enabled:
        volt = plant.voltage(soc, 0.0 if grounded else plant.hover_current_a)
    else:
        volt = battery.v_nominal_v
    landed = saturated = False
    commands = np.full(pilot.n_motors, pilot.c_min)
    nominal_thrust: list[float] = [0.0] * pilot.n_motors
    rec = _Records()
    airspeed_gains = tuple(float(g) for g in cfg.airspeed_thrust_gain_s_m)
    for k in range(n_steps + 1):
        gain = (volt / battery.v_nominal_v) ** 2 if battery.enabled else 1.0
        if k % steps_per_ctrl == 0:
            j = k // steps_per_ctrl
            landed = pilot.ref.flying[j] and (landed or (grounded and pilot.ref.landing[j]))
            commands, saturated, nominal_thrust = pilot.command(j, s, gain, landed)
        w = wind[k].tolist()
        if airspeed_gains != (0.0, 0.0):
            gain *= airspeed_thrust_factor(s, w, airspeed_gains)
        target = [gain * t for t in nominal_thrust]
        if plant.lag_s <= 0:
            thrust = target
        if k % steps_per_out == 0:
            rec.t_s.append(k * plant.h)
            rec.states.append(list(s))
            rec.commands.append(commands)
            rec.thrust_n.append(list(thrust))
            rec.vbat_v.append(volt)
            rec.grounded.append(grounded)
            rec.saturated.append(saturated)
            rec.wind_m_s.append(w)
            rec.setpoints.append(pilot.controller.last_setpoint)
        if k == n_steps:
            break
        s, thrust, grounded = plant.step(s, thrust, target, w, grounded)
        if battery.enabled:
            soc, volt = plant.drain(soc, thrust)
    return rec


def _controls_meta(vehicle: Vehicle) -> dict[str, Any]:
    return {
        "kind": "motors",
        "columns": list(motor_columns(vehicle.n_motors)),
        "unit": vehicle.command_unit,
        "range": [vehicle.command_min, vehicle.command_max],
    }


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
        *SETPOINT_COLUMNS,  # commands: no noise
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
        "wind": {**asdict(cfg.wind), "model": WIND_MODELS[cfg.wind.profile]},
        "airspeed_thrust_gain_s_m": list(cfg.airspeed_thrust_gain_s_m),
        "airspeed_thrust_form": "thrust x clip(1 + g_h |v_air,xy| + g_a v_air,z, 0.5, 1.5); "
        "v_air = R^T (v - wind), body FRD",
        "battery": {**asdict(battery), "v_nominal_v": battery.v_nominal_v},
        "noise": asdict(cfg.noise),
        "ground": {"enabled": cfg.ground, "z_m": 0.0},
        "controller": {
            "rate_hz": cfg.controller_rate_hz,
            "voltage_compensation": cfg.voltage_compensation,
            "gains": gains.to_dict(),
            "idle_thrust_fraction": IDLE_THRUST_FRACTION,
        },
        "attitude_setpoint": setpoint_sidecar(vehicle, gains),
        "trajectory": {
            **trajectory,
            "takeoff_land": trajectory.get("takeoff_land", False),
            "seed": trajectory_seed,
        },
    }
    return json.loads(json.dumps(params))  # tuples to lists, and proof it serialises
