"""Synthetic flights for the model tests: exact rigid-body derivatives plus noise.

Not a simulator: states and commands are independent smooth random signals (no integration),
and the targets ``d_*`` are the rigid-body model's derivatives at those states, with the
vehicle's nominal thrust map applied to the lagged commands, plus white noise. That is all a
one-step (derivative) fit sees, so it pins parameter recovery exactly; `sysid.sim` makes real
trajectories for rollouts.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd
from scipy.signal import butter, sosfiltfilt

from sysid.dataset import DERIVATIVE_COLUMNS, QUATERNION_COLUMNS, STATE_COLUMNS, FlightDataset
from sysid.frames import GRAVITY_M_S2, euler_rate_matrix, euler_to_quat
from sysid.models.base import apply_input_lag
from sysid.physics import rigid_body_derivative
from sysid.vehicles import load_vehicle

VBAT_NOMINAL_V = 16.0


def _smooth(rng: np.random.Generator, n: int, k: int, cutoff_hz: float, dt_s: float) -> np.ndarray:
    sos = butter(2, cutoff_hz, fs=1.0 / dt_s, output="sos")
    x = sosfiltfilt(sos, rng.normal(size=(n + 200, k)), axis=0)[100:-100]
    return x / x.std(axis=0)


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
        The true parameters in the form `GreyBox.from_params` takes.
    truth
        Exact derivatives ``(n, 12)`` (the targets without noise).
    """
    rng = np.random.default_rng(seed)
    veh = load_vehicle(vehicle)
    tau = veh.motor_time_constant_s if lag_s is None else lag_s
    t = np.arange(n) * dt_s
    s = np.zeros((n, 12))
    s[:, 0:3] = 2.0 * _smooth(rng, n, 3, 0.3, dt_s)
    s[:, 3:6] = speed_m_s * _smooth(rng, n, 3, 1.0, dt_s)
    s[:, 6:8] = tilt_rad * _smooth(rng, n, 2, 1.0, dt_s)
    s[:, 8] = yaw_span_rad * np.tanh(_smooth(rng, n, 1, 0.2, dt_s)[:, 0])
    s[:, 9:12] = rate_rad_s * _smooth(rng, n, 3, 2.0, dt_s)
    span = veh.command_max - veh.command_min
    n_mot = veh.n_motors
    hover_thrust = veh.mass_kg * GRAVITY_M_S2 / n_mot
    poly = np.polynomial.Polynomial(veh.thrust_coefficients)
    c_hover = (poly - hover_thrust).roots()
    c_hover = float(c_hover.real[np.isreal(c_hover) & (c_hover.real > veh.command_min)].min())
    wiggle = _smooth(rng, n, n_mot, command_cutoff_hz, dt_s)
    volts = VBAT_NOMINAL_V + 0.6 * _smooth(rng, n, 1, 0.05, dt_s)[:, 0] if vbat else None
    if kind == "motors":
        commands = c_hover + command_spread * span * wiggle
        if saturate_fraction > 0:
            rows = rng.choice(n, int(saturate_fraction * n), replace=False)
            commands[rows, 0] = veh.command_max
        commands = np.clip(commands, veh.command_min, veh.command_max)
        lagged = apply_input_lag(commands, dt_s, np.full(n_mot, tau))
        thrust_per_motor = veh.motor_thrust_n(lagged)
        if volts is not None:  # thrust ~ (V / V_nominal)^2, V_nominal = 16 V
            thrust_per_motor = thrust_per_motor * ((volts / VBAT_NOMINAL_V) ** 2)[:, None]
        wrench = thrust_per_motor @ veh.mixer().T
        saturated = np.any((commands >= veh.command_max) | (commands <= veh.command_min), axis=1)
        controls = commands
        columns = [f"m{i}" for i in range(1, n_mot + 1)]
        unit, limits = veh.command_unit, [veh.command_min, veh.command_max]
    elif kind == "wrench_si":
        inertia = np.asarray(veh.inertia_kg_m2)
        u = np.zeros((n, 4))
        u[:, 0] = veh.mass_kg * GRAVITY_M_S2 * (1.0 + 2 * command_spread * wiggle[:, 0])
        u[:, 1:4] = inertia * 5.0 * wiggle[:, 1:4]
        wrench = apply_input_lag(u, dt_s, np.full(4, tau))
        saturated = np.zeros(n, dtype=bool)
        controls = u
        columns = ["u1", "u2", "u3", "u4"]
        unit, limits = "N, N m", None
    else:
        raise ValueError(f"synthetic flights have motors or wrench_si controls, not {kind!r}")
    truth = rigid_body_derivative(
        s,
        wrench[:, 0],
        wrench[:, 1:4],
        mass_kg=veh.mass_kg,
        inertia_kg_m2=np.asarray(veh.inertia_kg_m2),
        drag_per_s=np.asarray(drag_per_s),
    )
    noisy = truth.copy()
    noisy[:, 3:6] += noise_accel_m_s2 * rng.normal(size=(n, 3))
    noisy[:, 9:12] += noise_angular_rad_s2 * rng.normal(size=(n, 3))
    # kinematic rows: p_dot = v and euler_dot = E w hold exactly in the data
    noisy[:, 6:9] = np.einsum("nij,nj->ni", euler_rate_matrix(s[:, 6], s[:, 7]), s[:, 9:12])
    frame = pd.DataFrame({"t": t})
    for j, name in enumerate(STATE_COLUMNS):
        frame[name] = s[:, j]
    for j, name in enumerate(QUATERNION_COLUMNS):
        frame[name] = euler_to_quat(s[:, 6:9])[:, j]
    for j, name in enumerate(columns):
        frame[name] = controls[:, j]
    if volts is not None:
        frame["vbat"] = volts
    frame["saturated"] = saturated
    for j, name in enumerate(DERIVATIVE_COLUMNS):
        frame[name] = noisy[:, j]
    name = flight or f"synthetic-{kind}-{seed}"
    meta = {
        "flight": name,
        "segment": 0,
        "vehicle": veh.name,
        "controls": {"kind": kind, "columns": columns, "unit": unit, "range": limits},
        "derivative": {
            "method": "exact",
            "noise_accel_m_s2": noise_accel_m_s2,
            "noise_angular_rad_s2": noise_angular_rad_s2,
        },
        "rate_hz": 1.0 / dt_s,
    }
    params: dict[str, Any] = {
        "vehicle": veh.name,
        "vbat_nominal_v": VBAT_NOMINAL_V if volts is not None and kind == "motors" else None,
        "controls": kind,
        "motor_time_constant_s": tau,
        "drag_per_s": list(drag_per_s),
    }
    return FlightDataset(frame, meta), params, truth
