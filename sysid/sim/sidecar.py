"""A simulated log's ground truth (the sidecar ``<log>.sim.json``): what it holds, where it goes."""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path
from typing import Any

import sysid
from sysid.atomic import atomic_write_text
from sysid.dataset import (
    motor_columns,
)
from sysid.frames import (
    GRAVITY_M_S2,
)
from sysid.sim.config import IDLE_THRUST_FRACTION, STRIKE_RESTITUTION, BatteryConfig, SimConfig
from sysid.sim.controller import ControllerGains, ThrustMap
from sysid.sim.setpoints import setpoint_sidecar
from sysid.sim.wind import WIND_MODELS
from sysid.vehicles import Vehicle

SIDECAR_SUFFIX = ".sim.json"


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


def controls_meta(vehicle: Vehicle) -> dict[str, Any]:
    return {
        "kind": "motors",
        "columns": list(motor_columns(vehicle.n_motors)),
        "unit": vehicle.command_unit,
        "range": [vehicle.command_min, vehicle.command_max],
    }


def sidecar_params(
    cfg: SimConfig,
    vehicle: Vehicle,
    battery: BatteryConfig,
    trajectory: dict[str, Any],
    trajectory_seed: int,
    lag_s: float,
) -> dict[str, Any]:
    """The ground truth of a run as plain JSON types (the sidecar)."""
    gains = cfg.gains or ControllerGains.for_vehicle(vehicle)
    params: dict[str, Any] = {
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
        "controls": controls_meta(vehicle),
        "hover_command": hover_command(vehicle),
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
        "ground": {
            "enabled": cfg.ground,
            "z_m": 0.0,
            **({"strike_restitution": STRIKE_RESTITUTION} if cfg.ground_strike else {}),
        },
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
    if vehicle.esc is not None:
        params["esc"] = vehicle.esc.to_dict()
        params["thrust_map"]["form"] = "per-motor thrust N = (V / v_nominal_v)^2 * the ESC curve "
        params["thrust_map"]["form"] += "(esc.form); 0 at command_min (motor stopped)"
    return json.loads(json.dumps(params))  # tuples to lists, and proof it serialises


def hover_command(vehicle: Vehicle) -> float:
    """The command normalised to [0, 1] by the command range at which the motors, sharing
    the weight equally, hold it at the nominal battery voltage (through the ESC curve where
    the vehicle has one).

    Parameters
    ----------
    vehicle
        The simulated vehicle.
    """
    weight_n = vehicle.mass_kg * GRAVITY_M_S2 / vehicle.n_motors
    c = float(ThrustMap(vehicle).command(weight_n))
    return (c - vehicle.command_min) / (vehicle.command_max - vehicle.command_min)
