"""The simulator's ground truth: the truth frame of a run, and its parameters in the terms of
the grey-box model.

`truth_frame_of_run` builds `SimResult.truth`'s frame from what the integration loop logged,
with the derivatives of `sysid.rigid_body`. `greybox_parameters` reads a simulator sidecar
(`SimResult.params`, ``<log>.sim.json``) and returns the keywords of
`sysid.models.greybox.GreyBox.from_params`, so that the model does not need to know the
simulator's file format. This module must not import `sysid.models`: the
simulator sits below the models.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from sysid.dataset import (
    QUATERNION_COLUMNS,
    SPECIFIC_FORCE_COLUMNS,
    STATE_COLUMNS,
    WRENCH_COLUMNS,
    motor_columns,
)
from sysid.errors import SysidError
from sysid.frames import GRAVITY_M_S2, euler_to_matrix, euler_to_quat
from sysid.rigid_body import rigid_body_derivative, wrench_accelerations
from sysid.vehicles import Vehicle, load_vehicle
from sysid.vehicles.esc import EscCurve

GREYBOX_KINDS = ("motors", "wrench_si", "wrench_normalised")
WIND_COLUMNS = ("wind_x", "wind_y", "wind_z")


class SidecarError(SysidError, ValueError):
    """A sidecar that cannot be read as ground truth."""


# -- the truth frame -------------------------------------------------------------------------


def _wrap_angle(angle_rad: np.ndarray) -> np.ndarray:
    return (np.asarray(angle_rad) + math.pi) % (2 * math.pi) - math.pi


def truth_frame_of_run(
    vehicle: Vehicle,
    drag_per_s: Sequence[float],
    *,
    t_s: np.ndarray,
    states: np.ndarray,
    commands: np.ndarray,
    thrust_n: np.ndarray,
    vbat_v: np.ndarray,
    grounded: np.ndarray,
    saturated: np.ndarray,
    wind_m_s: np.ndarray,
    setpoints: Sequence[Any] | None = None,
) -> pd.DataFrame:
    """The true signals of a run at its output samples (`SimResult.truth`'s frame).

    Parameters
    ----------
    vehicle
        The simulated vehicle.
    drag_per_s
        Linear body-frame drag ``(3,)`` (1/s) on the air-relative velocity.
    t_s, states, commands, thrust_n, vbat_v, grounded, saturated, wind_m_s
        Per output sample: time ``(n,)`` (s), states ``(n, 12)``, motor commands ``(n, N)``,
        motor thrusts ``(n, N)`` (N), battery voltage ``(n,)`` (V), on the ground ``(n,)``,
        saturated ``(n,)`` and wind ``(n, 3)`` (m/s, NED).
    setpoints
        Per sample, the controller's last setpoint or None (`sysid.sim.setpoints`); None for
        no setpoint columns.

    Returns
    -------
    DataFrame
        ``t``, the states (yaw wrapped), ``qw..qz``, ``m1..mN``, ``vbat``, the IMU specific
        force, ``saturated``, the derivatives ``d_<state>`` of `sysid.rigid_body` (zero on the
        ground), the wrench ``u1..u4``, ``thrust_m1..``, the wind, ``airborne`` and the
        controller's setpoint (`sysid.sim.setpoints.SETPOINT_COLUMNS`) where given.
    """
    wrench = thrust_n @ vehicle.mixer().T
    rot = euler_to_matrix(states[:, 6:9])
    inertia = np.asarray(vehicle.inertia_kg_m2, dtype=float)
    specific_thrust, alpha = wrench_accelerations(
        wrench[:, 0], wrench[:, 1:], mass_kg=vehicle.mass_kg, inertia_kg_m2=inertia
    )
    # Drag acts on the air-relative velocity v - wind.
    deriv = rigid_body_derivative(
        states,
        specific_thrust,
        alpha,
        inertia_kg_m2=inertia,
        drag_per_s=np.asarray(drag_per_s, dtype=float),
        wind_m_s=wind_m_s,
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
    if setpoints is not None:
        from sysid.sim.setpoints import setpoint_columns

        for name, values in setpoint_columns(setpoints, states, vehicle).items():
            frame[name] = values
    return frame


# -- grey-box parameters ---------------------------------------------------------------------


def _merged(sidecar: Mapping[str, Any]) -> tuple[Any, dict[str, Any]]:
    """The vehicle as given and its fields overridden by the sidecar's top-level keys."""
    vdef = sidecar.get("vehicle")
    if isinstance(vdef, Mapping) and "motor_positions_m" not in vdef and "name" in vdef:
        base = {**load_vehicle(str(vdef["name"])).to_dict(), **vdef}  # a bare name
    elif isinstance(vdef, Mapping):
        base = dict(vdef)
    elif vdef is not None:
        base = load_vehicle(str(vdef)).to_dict()
    else:
        raise SidecarError("greybox_parameters: the sidecar needs a 'vehicle' (name, path or dict)")
    merged = {**base, **{k: v for k, v in sidecar.items() if k != "vehicle"}}
    table = merged.get("thrust_map")
    if isinstance(table, Mapping):
        # The simulator's sidecar keeps the thrust map in a table of its own.
        for key, name in (
            ("coefficients", "thrust_coefficients"),
            ("yaw_torque_per_thrust_m", "yaw_torque_per_thrust_m"),
        ):
            if key in table:
                merged[name] = table[key]
        battery = merged.get("battery")
        enabled = not isinstance(battery, Mapping) or battery.get("enabled", True)
        if table.get("v_nominal_v") and enabled:
            merged.setdefault("vbat_nominal_v", table["v_nominal_v"])
    return (dict(vdef) if isinstance(vdef, Mapping) else vdef), merged


def _vector3(merged: Mapping[str, Any], key: str) -> list[float]:
    """``merged[key]`` as three floats, zeros where absent."""
    return np.asarray(merged.get(key, np.zeros(3)), dtype=float).tolist()


def normalised_thrust_polynomial(
    raw: np.ndarray, command_min: float, command_max: float
) -> np.ndarray:
    """Coefficients ``(3,)`` of a polynomial in the raw command as one in the command
    normalised to [0, 1] by ``(command_min, command_max)`` (terms above c^2 dropped)."""
    poly = np.polynomial.Polynomial(np.asarray(raw, dtype=float))
    composed = poly(np.polynomial.Polynomial([command_min, command_max - command_min]))
    out = np.zeros(3)
    out[: len(composed.coef)] = composed.coef[:3]
    return out


def _motor_map(merged: Mapping[str, Any], mass: float, inertia: np.ndarray) -> dict[str, Any]:
    """Mass-normalised thrust map and moment gains of motor commands."""
    raw = np.zeros(3)
    coeffs = np.asarray(merged.get("thrust_coefficients", ()), dtype=float)[:3]
    raw[: len(coeffs)] = coeffs
    thrust = normalised_thrust_polynomial(
        raw, float(merged.get("command_min", 0.0)), float(merged.get("command_max", 1.0))
    )
    if isinstance(merged.get("esc"), Mapping):
        # the ESC's curve is a quadratic in the normalised command over the band flown
        thrust = EscCurve.from_dict(dict(merged["esc"])).polynomial()
    kyaw = float(merged.get("yaw_torque_per_thrust_m", 0.0))
    return {
        "thrust_coef_m_s2": (thrust / mass).tolist(),
        "moment_gain": [
            float(mass / inertia[0]),
            float(mass / inertia[1]),
            float(mass * kyaw / inertia[2]),
        ],
        "vbat_ref_v": merged.get("vbat_nominal_v"),
        "vbat_exponent": 2.0,  # thrust ~ (V / V_nominal)^2 in the simulator
    }


def greybox_parameters(sidecar: Mapping[str, Any]) -> dict[str, Any]:
    """The keywords of `GreyBox.from_params` that reproduce a simulated flight's physics.

    Parameters
    ----------
    sidecar
        ``vehicle``: a built-in name, a TOML path, or a dict as `Vehicle.to_dict` writes
        (the sidecar's); optional overrides ``mass_kg``, ``inertia_kg_m2`` (3,),
        ``thrust_coefficients`` (per-motor thrust in N as c0 + c1 c + c2 c^2 of the raw
        command), ``yaw_torque_per_thrust_m``, ``motor_time_constant_s``, ``drag_per_s`` (3,),
        ``drag_quadratic_per_m`` (3,), ``accel_ext_m_s2`` (3,), ``controls`` (a kind, or
        ``{"kind": ..., "columns": [...]}``; default ``motors``) and ``vbat_nominal_v``
        (thrust scales as (vbat / vbat_nominal_v)^2; None for no scaling). The simulator's
        ``thrust_map`` table (``coefficients``, ``yaw_torque_per_thrust_m``, ``v_nominal_v``)
        and ``battery.enabled`` are read as written; an ``esc`` (the vehicle's or the
        sidecar's, `EscCurve.to_dict`) replaces the polynomial by the ESC's curve, exact over
        ``[spin_min, spin_max]``. A wind (drag on the air velocity) is
        not representable and is left out.

    Returns
    -------
    dict
        ``vehicle``, ``control_kind``, ``input_columns`` (None for the default),
        ``thrust_coef_m_s2`` (3,), ``collective_gain``, ``moment_gain`` (3,),
        ``inertia_kg_m2`` (3,), ``input_lag_s``, ``drag_per_s``, ``drag_quadratic_per_m``,
        ``accel_ext_m_s2`` and ``vbat_ref_v`` / ``vbat_exponent``: plain JSON types.
    """
    vehicle, merged = _merged(sidecar)
    controls = merged.get("controls", "motors")
    kind = controls.get("kind", "motors") if isinstance(controls, Mapping) else str(controls)
    if kind not in GREYBOX_KINDS:
        raise SidecarError(f"greybox_parameters: control kind {kind!r}; use one of {GREYBOX_KINDS}")
    mass = float(merged["mass_kg"])
    inertia = np.asarray(merged["inertia_kg_m2"], dtype=float)
    out: dict[str, Any] = {
        "vehicle": vehicle,
        "control_kind": kind,
        "input_columns": None,
        "inertia_kg_m2": inertia.tolist(),
        "input_lag_s": float(merged.get("motor_time_constant_s", 0.0)),
        "drag_per_s": _vector3(merged, "drag_per_s"),
        "drag_quadratic_per_m": _vector3(merged, "drag_quadratic_per_m"),
        "accel_ext_m_s2": _vector3(merged, "accel_ext_m_s2"),
    }
    if kind == "motors":
        out.update(_motor_map(merged, mass, inertia))
    else:
        out.update({"collective_gain": 1.0 / mass, "moment_gain": (1.0 / inertia).tolist()})
    if isinstance(controls, Mapping) and controls.get("columns"):
        out["input_columns"] = list(controls["columns"])
    return out
