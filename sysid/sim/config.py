"""Settings of one simulated flight: vehicle, trajectory, rates, battery, noise, wind."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from sysid.errors import SysidError
from sysid.sim.controller import ControllerGains
from sysid.sim.rate_loop import RateLoopSpec
from sysid.sim.wind import WindConfig
from sysid.vehicles import Vehicle

IDLE_THRUST_FRACTION = 0.15  # of the hover thrust, per motor, while spun up on the ground
STRIKE_RESTITUTION = 0.4  # of the vertical speed, kept upwards at a strike (a stiff landing gear)
STRIKE_MIN_SPEED_M_S = 0.5  # slower touch-downs stop on the ground, as without a strike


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
    rate_loop
        An autopilot's rate loop (`sysid.sim.rate_loop`, ``sysid simulate --gains``) in place
        of the cascade's rate PI; ``controller_rate_hz`` must then be its loop rate.
    voltage_compensation
        The controller scales its commands by the measured voltage (as PX4 can).
    command_step
        Resolution of the flight controller's motor outputs in command units (a PWM output's
        1 us over its range); the motors get the commands rounded to it, as on a vehicle, so
        a log of integer PWM holds exactly what the motors got. 0 is continuous.
    ground
        A ground at z = 0 (NED); the vehicle rests on it when its thrust cannot lift it.
    ground_strike
        End the (last) flight in a strike at flight thrust: a fast descent into the ground,
        then about a second of bouncing with the motors still flying before they stop
        (`sysid.sim.trajectories.TakeoffLand`, `STRIKE_RESTITUTION`). Needs ``takeoff_land``.
    esc
        ``(spin_min, thrust_expo, spin_max)``: the motors follow ArduPilot's thrust curve
        (`sysid.vehicles.esc.EscCurve`, the vehicle's maximum thrust kept) instead of the
        vehicle's polynomial; spin_max None for the vehicle's own. None: the vehicle as it is.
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
    rate_loop: RateLoopSpec | None = None
    voltage_compensation: bool = True
    command_step: float = 0.0
    ground: bool = True
    ground_strike: bool = False
    esc: tuple[float, float, float | None] | None = None
    seed: int = 0
    flight: str = ""


def steps_per(internal_rate_hz: float, rate_hz: float, name: str) -> int:
    ratio = internal_rate_hz / rate_hz if rate_hz > 0 else 0.0
    steps = round(ratio)
    if steps < 1 or abs(ratio - steps) > 1e-9:
        raise SimulationError(
            f"{name} {rate_hz:g} Hz must divide internal_rate_hz {internal_rate_hz:g} Hz; "
            "pick a divisor or change internal_rate_hz"
        )
    return steps
