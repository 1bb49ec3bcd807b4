"""Synthetic flights with known parameters: exact rigid-body derivatives plus noise.

Not a simulator: states and commands are independent smooth random signals (no integration),
and the targets ``d_*`` are the rigid-body model's derivatives at those states, with the
vehicle's nominal thrust map applied to the lagged commands, plus white noise. That is all a
one-step (derivative) fit sees, so it pins parameter recovery exactly (the model tests and
`bench/fit.py` use it); `sysid.sim.simulate` makes real trajectories for rollouts.

The input lag is the models' own `sysid.models.base.apply_input_lag`, so that a model fitted
on these flights sees exactly the lag it assumes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from scipy.signal import butter, sosfiltfilt

from sysid.dataset import DERIVATIVE_COLUMNS, QUATERNION_COLUMNS, STATE_COLUMNS, FlightDataset
from sysid.dataset_meta import ControlsMeta, DatasetMeta
from sysid.frames import GRAVITY_M_S2, euler_rate_matrix, euler_to_quat
from sysid.input_lag import apply_input_lag
from sysid.rigid_body import rigid_body_derivative, wrench_accelerations
from sysid.vehicles import Vehicle, load_vehicle

VBAT_NOMINAL_V = 16.0


def _smooth(rng: np.random.Generator, n: int, k: int, cutoff_hz: float, dt_s: float) -> np.ndarray:
    sos = butter(2, cutoff_hz, fs=1.0 / dt_s, output="sos")
    x = sosfiltfilt(sos, rng.normal(size=(n + 200, k)), axis=0)[100:-100]
    return x / x.std(axis=0)


@dataclass(frozen=True)
class _Controls:
    """Logged controls ``(n, m)`` and the wrench ``(n, 4)`` (N, N m) they produce."""

    values: np.ndarray
    wrench: np.ndarray
    saturated: np.ndarray
    columns: list[str]
    unit: str
    limits: list[float] | None


def _random_states(
    rng: np.random.Generator,
    n: int,
    dt_s: float,
    speed_m_s: float,
    tilt_rad: float,
    yaw_span_rad: float,
    rate_rad_s: float,
) -> np.ndarray:
    """Smooth random states ``(n, 12)``, independent of one another (not integrated)."""
    s = np.zeros((n, 12))
    s[:, 0:3] = 2.0 * _smooth(rng, n, 3, 0.3, dt_s)
    s[:, 3:6] = speed_m_s * _smooth(rng, n, 3, 1.0, dt_s)
    s[:, 6:8] = tilt_rad * _smooth(rng, n, 2, 1.0, dt_s)
    s[:, 8] = yaw_span_rad * np.tanh(_smooth(rng, n, 1, 0.2, dt_s)[:, 0])
    s[:, 9:12] = rate_rad_s * _smooth(rng, n, 3, 2.0, dt_s)
    return s


def _hover_command(veh: Vehicle) -> float:
    """The raw command whose nominal thrust per motor carries 1 / N of the weight."""
    hover_thrust = veh.mass_kg * GRAVITY_M_S2 / veh.n_motors
    roots = (np.polynomial.Polynomial(veh.thrust_coefficients) - hover_thrust).roots()
    return float(roots.real[np.isreal(roots) & (roots.real > veh.command_min)].min())


def _motor_controls(
    veh: Vehicle,
    rng: np.random.Generator,
    commands: np.ndarray,
    dt_s: float,
    tau: float,
    volts: np.ndarray | None,
    saturate_fraction: float,
) -> _Controls:
    """Motor commands (some rows of motor 1 saturated if asked) through lag and thrust map."""
    n = len(commands)
    if saturate_fraction > 0:
        rows = rng.choice(n, int(saturate_fraction * n), replace=False)
        commands[rows, 0] = veh.command_max
    commands = np.clip(commands, veh.command_min, veh.command_max)
    lagged = apply_input_lag(commands, dt_s, np.full(veh.n_motors, tau))
    thrust_per_motor = veh.motor_thrust_n(lagged)
    if volts is not None:  # thrust ~ (V / V_nominal)^2, V_nominal = 16 V
        thrust_per_motor = thrust_per_motor * ((volts / VBAT_NOMINAL_V) ** 2)[:, None]
    return _Controls(
        values=commands,
        wrench=thrust_per_motor @ veh.mixer().T,
        saturated=np.any((commands >= veh.command_max) | (commands <= veh.command_min), axis=1),
        columns=[f"m{i}" for i in range(1, veh.n_motors + 1)],
        unit=veh.command_unit,
        limits=[veh.command_min, veh.command_max],
    )


def _wrench_controls(
    veh: Vehicle, wiggle: np.ndarray, dt_s: float, tau: float, command_spread: float
) -> _Controls:
    """An SI wrench about hover, lagged."""
    n = len(wiggle)
    inertia = np.asarray(veh.inertia_kg_m2)
    u = np.zeros((n, 4))
    u[:, 0] = veh.mass_kg * GRAVITY_M_S2 * (1.0 + 2 * command_spread * wiggle[:, 0])
    u[:, 1:4] = inertia * 5.0 * wiggle[:, 1:4]
    return _Controls(
        values=u,
        wrench=apply_input_lag(u, dt_s, np.full(4, tau)),
        saturated=np.zeros(n, dtype=bool),
        columns=["u1", "u2", "u3", "u4"],
        unit="N, N m",
        limits=None,
    )


def _frame(
    t: np.ndarray, s: np.ndarray, controls: _Controls, volts: np.ndarray | None, d: np.ndarray
) -> pd.DataFrame:
    """The dataset's columns: t, states, quaternions, controls, vbat, saturated, d_*."""
    frame = pd.DataFrame({"t": t})
    for j, name in enumerate(STATE_COLUMNS):
        frame[name] = s[:, j]
    for j, name in enumerate(QUATERNION_COLUMNS):
        frame[name] = euler_to_quat(s[:, 6:9])[:, j]
    for j, name in enumerate(controls.columns):
        frame[name] = controls.values[:, j]
    if volts is not None:
        frame["vbat"] = volts
    frame["saturated"] = controls.saturated
    for j, name in enumerate(DERIVATIVE_COLUMNS):
        frame[name] = d[:, j]
    return frame


def _meta(flight: str, veh: Vehicle, kind: str, controls: _Controls, dt_s: float) -> DatasetMeta:
    """The dataset metadata of a synthetic flight, without its ``derivative`` entry."""
    return DatasetMeta(
        flight=flight,
        segment=0,
        vehicle=veh.name,
        controls=ControlsMeta(
            kind=kind, columns=controls.columns, unit=controls.unit, range=controls.limits
        ),
        rate_hz=1.0 / dt_s,
    )


def synthetic_flight(
    vehicle: str = "generic_x",
    *,
    n: int = 3000,
    dt_s: float = 0.01,
    seed: int = 0,
    kind: str = "motors",
    noise_accel_m_s2: float = 0.2,
    noise_angular_rad_s2: float = 1.0,
    drag_per_s: tuple[float, float, float] = (0.3, 0.3, 0.5),
    lag_s: float | None = None,
    command_spread: float = 0.12,
    command_cutoff_hz: float = 8.0,
    tilt_rad: float = 0.25,
    speed_m_s: float = 1.5,
    rate_rad_s: float = 1.0,
    yaw_span_rad: float = np.pi,
    vbat: bool = False,
    saturate_fraction: float = 0.0,
    flight: str | None = None,
) -> tuple[FlightDataset, dict[str, Any], np.ndarray]:
    """One synthetic flight, its true parameters and its exact derivatives.

    Returns
    -------
    dataset
        `FlightDataset` with states, quaternions, controls of `kind` (``motors`` or
        ``wrench_si``), noisy ``d_*`` targets and ``saturated``; ``vbat`` if asked, which
        then scales the motor thrust as ``(vbat / 16 V)^2``.
    params
        The true parameters in the simulator's sidecar form (vehicle name, ``controls``,
        ``motor_time_constant_s``, ``drag_per_s``, ``vbat_nominal_v``):
        ``GreyBox.from_params(**sysid.sim.truth.greybox_parameters(params))`` is the true
        model.
    truth
        Exact derivatives ``(n, 12)`` (the targets without noise).
    """
    rng = np.random.default_rng(seed)
    veh = load_vehicle(vehicle)
    tau = veh.motor_time_constant_s if lag_s is None else lag_s
    s = _random_states(rng, n, dt_s, speed_m_s, tilt_rad, yaw_span_rad, rate_rad_s)
    wiggle = _smooth(rng, n, veh.n_motors, command_cutoff_hz, dt_s)
    volts = VBAT_NOMINAL_V + 0.6 * _smooth(rng, n, 1, 0.05, dt_s)[:, 0] if vbat else None
    if kind == "motors":
        commands = (
            _hover_command(veh) + command_spread * (veh.command_max - veh.command_min) * wiggle
        )
        controls = _motor_controls(veh, rng, commands, dt_s, tau, volts, saturate_fraction)
    elif kind == "wrench_si":
        controls = _wrench_controls(veh, wiggle, dt_s, tau, command_spread)
    else:
        raise ValueError(f"synthetic flights have motors or wrench_si controls, not {kind!r}")
    inertia = np.asarray(veh.inertia_kg_m2, dtype=float)
    specific_thrust, alpha = wrench_accelerations(
        controls.wrench[:, 0], controls.wrench[:, 1:4], mass_kg=veh.mass_kg, inertia_kg_m2=inertia
    )
    truth = rigid_body_derivative(
        s, specific_thrust, alpha, inertia_kg_m2=inertia, drag_per_s=np.asarray(drag_per_s)
    )
    noisy = truth.copy()
    noisy[:, 3:6] += noise_accel_m_s2 * rng.normal(size=(n, 3))
    noisy[:, 9:12] += noise_angular_rad_s2 * rng.normal(size=(n, 3))
    # kinematic rows: p_dot = v and euler_dot = E w hold exactly in the data
    noisy[:, 6:9] = np.einsum("nij,nj->ni", euler_rate_matrix(s[:, 6], s[:, 7]), s[:, 9:12])
    frame = _frame(np.arange(n) * dt_s, s, controls, volts, noisy)
    meta = _meta(flight or f"synthetic-{kind}-{seed}", veh, kind, controls, dt_s)
    meta = meta.replace(
        derivative={
            "method": "exact",
            "noise_accel_m_s2": noise_accel_m_s2,
            "noise_angular_rad_s2": noise_angular_rad_s2,
        }
    )
    params: dict[str, Any] = {
        "vehicle": veh.name,
        "vbat_nominal_v": VBAT_NOMINAL_V if volts is not None and kind == "motors" else None,
        "controls": kind,
        "motor_time_constant_s": tau,
        "drag_per_s": list(drag_per_s),
    }
    return FlightDataset(frame, meta), params, truth
