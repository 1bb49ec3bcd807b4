"""The grey-box's predictions from its parameter record: derivative, Jacobians, hover input.

Functions of a `GreyBoxParams`, the model's control kind and its input columns (the model's
equations: `sysid.models.greybox._model`). `GreyBox` checks its arrays and calls them; an
``attitude_thrust`` model hands over to its loop (`sysid.models.greybox._loop`).
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from sysid.frames import GRAVITY_M_S2
from sysid.models.greybox._params import motor_geometry
from sysid.models.greybox._state import GreyBoxParams
from sysid.rigid_body import (
    RigidBodyPartials,
    rigid_body_derivative,
    rigid_body_partials,
    rigid_body_row,
)


def input_map(
    p: GreyBoxParams, control_kind: str, columns: Sequence[str], u: np.ndarray, partials: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Specific thrust A ``(n,)``, alpha ``(n, 3)`` and their partials ``(n, m)``,
    ``(n, 3, m)`` (None unless `partials`) of lagged inputs `u` ``(n, m)`` in `columns`.

    Parameters
    ----------
    p
        The fitted record.
    control_kind
        ``motors``, ``wrench_si`` or ``wrench_normalised``.
    columns
        The input columns of `u`, in order.
    u
        Lagged inputs ``(n, m)``.
    partials
        Also return the partials.
    """
    n, m = u.shape
    if control_kind == "motors":
        vehicle = p.vehicle
        n_mot = vehicle.n_motors
        span = p.command_span
        c = (u[:, :n_mot] - p.command_offset) / span
        k0, k1, k2 = p.thrust_coef
        gain = p.motor_gain
        base = gain * (k0 + k1 * c + k2 * c**2)
        scale = np.ones(n)
        offset = np.zeros(n)
        has_vbat = "vbat" in columns
        if has_vbat:
            vbat = u[:, columns.index("vbat")]
            if p.vbat_mode == "power":
                scale = (vbat / p.vbat_ref_v) ** p.vbat_exponent
            elif p.vbat_mode == "offset":
                offset = p.vbat_offset * (vbat - p.vbat_ref_v)
        a = base * scale[:, None] + offset[:, None]
        geometry = motor_geometry(vehicle)
        thrust = a.sum(axis=1)
        alpha = p.moment_gain * (a @ geometry.T)
        if not partials:
            return thrust, alpha, None, None
        da_dc = gain * (k1 + 2.0 * k2 * c) * scale[:, None] / span  # (n, N)
        d_thrust = np.zeros((n, m))
        d_thrust[:, :n_mot] = da_dc
        d_alpha = np.zeros((n, 3, m))
        d_alpha[:, :, :n_mot] = p.moment_gain[None, :, None] * (
            geometry[None, :, :] * da_dc[:, None, :]
        )
        if has_vbat:
            j = columns.index("vbat")
            d_scale = p.vbat_exponent * scale / vbat if p.vbat_mode == "power" else np.zeros(n)
            da_dv = base * d_scale[:, None]
            if p.vbat_mode == "offset":
                da_dv = da_dv + p.vbat_offset
            d_thrust[:, j] = da_dv.sum(axis=1)
            d_alpha[:, :, j] = p.moment_gain * (da_dv @ geometry.T)
        return thrust, alpha, d_thrust, d_alpha
    thrust = p.collective_gain * u[:, 0]
    alpha = p.moment_gain * u[:, 1:4]
    if not partials:
        return thrust, alpha, None, None
    d_thrust = np.zeros((n, m))
    d_thrust[:, 0] = p.collective_gain
    d_alpha = np.zeros((n, 3, m))
    d_alpha[:, [0, 1, 2], [1, 2, 3]] = p.moment_gain
    return thrust, alpha, d_thrust, d_alpha


def rigid_body_kwargs(p: GreyBoxParams) -> dict[str, Any]:
    """The fitted coefficients as keywords of `sysid.rigid_body` (vectorised forms).

    Parameters
    ----------
    p
        The fitted record.
    """
    tilted = bool(np.any(p.thrust_tilt))
    return {
        "inertia_kg_m2": p.inertia_kg_m2,
        "drag_per_s": p.drag_per_s,
        "drag_quadratic_per_m": p.drag_quadratic_per_m,
        "accel_ext_m_s2": p.accel_ext_m_s2,
        # thrust along -R (t_x, t_y, 1); None keeps the cheaper e3 column
        "thrust_axis": np.array([*p.thrust_tilt, 1.0]) if tilted else None,
    }


def derivative(
    p: GreyBoxParams, control_kind: str, columns: Sequence[str], s: np.ndarray, u: np.ndarray
) -> np.ndarray:
    """State derivative ``(n, 12)`` of checked states ``(n, 12)`` and lagged inputs ``(n, m)``.

    Parameters
    ----------
    p
        The fitted record.
    control_kind
        The model's control kind.
    columns
        The input columns of `u`, in order.
    s
        States ``(n, 12)``.
    u
        Lagged inputs ``(n, m)``.
    """
    if p.loop is not None:
        return p.loop.derivative(s, u)
    thrust, alpha, _, _ = input_map(p, control_kind, columns, u, partials=False)
    alpha = alpha + p.moment_offset - p.rate_damping_per_s * s[:, 9:12]
    return rigid_body_derivative(s, thrust, alpha, **rigid_body_kwargs(p))


def derivative_row(
    p: GreyBoxParams, control_kind: str, columns: Sequence[str], s_row: list[float],
    u_row: list[float],
) -> list[float]:  # fmt: skip
    """`derivative` of one state and input row in Python floats (motor or wrench controls).

    Raises ValueError, OverflowError or ZeroDivisionError where a value is out of the
    domain of Python's float arithmetic (an inf angle, a negative voltage to a power).

    Parameters
    ----------
    p
        The fitted record.
    control_kind
        The model's control kind.
    columns
        The input columns, in order.
    s_row
        One state (12 floats).
    u_row
        One lagged input (m floats).
    """
    c = _row_constants(p)
    thrust, alpha = input_map_one(p, control_kind, columns, u_row)
    alpha = [
        a + b - d * w
        for a, b, d, w in zip(alpha, c.moment_offset, c.rate_damping, s_row[9:12], strict=True)
    ]
    return rigid_body_row(
        s_row,
        thrust,
        alpha,
        inertia_kg_m2=c.inertia,
        drag_per_s=c.drag,
        drag_quadratic_per_m=c.drag_quadratic,
        accel_ext_m_s2=c.accel_ext,
        thrust_axis=c.thrust_axis,
    )


@dataclass(frozen=True)
class _RowConstants:
    """A record's coefficients as Python floats, for the row form (a rollout calls it once a
    step: converting them each time was a third of its cost)."""

    moment_offset: list[float]
    rate_damping: list[float]
    inertia: list[float]
    drag: list[float]
    drag_quadratic: list[float]
    accel_ext: list[float]
    thrust_axis: tuple[float, float, float]
    moment_gain: list[float]
    thrust_coef: list[float]
    motor_gain: list[float]
    arms: list[list[float]]


_ROW_CONSTANTS: weakref.WeakKeyDictionary[GreyBoxParams, _RowConstants] = (
    weakref.WeakKeyDictionary()
)


def _row_constants(p: GreyBoxParams) -> _RowConstants:
    """The Python floats of `p` (its arrays are read-only, so they are converted once)."""
    c = _ROW_CONSTANTS.get(p)
    if c is None:
        tx, ty = p.thrust_tilt.tolist()
        c = _RowConstants(
            p.moment_offset.tolist(),
            p.rate_damping_per_s.tolist(),
            p.inertia_kg_m2.tolist(),
            p.drag_per_s.tolist(),
            p.drag_quadratic_per_m.tolist(),
            p.accel_ext_m_s2.tolist(),
            (tx, ty, 1.0),
            p.moment_gain.tolist(),
            p.thrust_coef.tolist(),
            p.motor_gain.tolist(),
            motor_geometry(p.vehicle).tolist(),
        )
        _ROW_CONSTANTS[p] = c
    return c


def input_map_one(
    p: GreyBoxParams, control_kind: str, columns: Sequence[str], u_row: list[float]
) -> tuple[float, list[float]]:
    """`input_map` of one input row: specific thrust and alpha ``(3,)``, Python floats.

    Parameters
    ----------
    p
        The fitted record.
    control_kind
        ``motors``, ``wrench_si`` or ``wrench_normalised``.
    columns
        The input columns, in order.
    u_row
        One lagged input (m floats).
    """
    rc = _row_constants(p)
    moment_gain = rc.moment_gain
    if control_kind != "motors":
        thrust = p.collective_gain * u_row[0]
        return thrust, [g * x for g, x in zip(moment_gain, u_row[1:4], strict=True)]
    vehicle = p.vehicle
    span, lo = p.command_span, p.command_offset
    k0, k1, k2 = rc.thrust_coef
    scale, offset = 1.0, 0.0
    if "vbat" in columns:
        vbat = u_row[columns.index("vbat")]
        if p.vbat_mode == "power":
            scale = math.pow(vbat / p.vbat_ref_v, p.vbat_exponent)
        elif p.vbat_mode == "offset":
            offset = p.vbat_offset * (vbat - p.vbat_ref_v)
    a = []
    for gain, command in zip(rc.motor_gain, u_row[: vehicle.n_motors], strict=True):
        c = (command - lo) / span
        a.append(gain * (k0 + k1 * c + k2 * c * c) * scale + offset)
    alpha = [g * sum(r * x for r, x in zip(row, a, strict=True))
             for g, row in zip(moment_gain, rc.arms, strict=True)]  # fmt: skip
    return sum(a), alpha


def jacobians(
    p: GreyBoxParams, control_kind: str, columns: Sequence[str], s: np.ndarray, u: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Analytic ``A`` ``(n, 12, 12)`` and ``B`` ``(n, 12, m)`` of checked arrays.

    Parameters
    ----------
    p
        The fitted record.
    control_kind
        The model's control kind.
    columns
        The input columns of `u`, in order.
    s
        States ``(n, 12)``.
    u
        Lagged inputs ``(n, m)``.
    """
    if p.loop is not None:
        return p.loop.jacobians(s, u)
    thrust, alpha, d_thrust, d_alpha = input_map(p, control_kind, columns, u, partials=True)
    assert d_thrust is not None and d_alpha is not None  # asked for with partials=True
    alpha = alpha + p.moment_offset - p.rate_damping_per_s * s[:, 9:12]
    terms: RigidBodyPartials = rigid_body_partials(s, thrust, alpha, **rigid_body_kwargs(p))
    # chain rule through the input map: df/du = df/dA dA/du + df/dalpha dalpha/du
    b = terms.df_dA[:, :, None] * d_thrust[:, None, :] + terms.df_dalpha @ d_alpha
    # and through the rate damping: dalpha/dw = -diag(D)
    a = terms.df_ds.copy()
    a[:, :, 9:12] -= terms.df_dalpha * p.rate_damping_per_s
    return a, b


def hover_input(p: GreyBoxParams, control_kind: str, columns: Sequence[str]) -> np.ndarray:
    """Lagged input ``(m,)`` that holds the vehicle level and still (`GreyBox.hover_input`).

    Parameters
    ----------
    p
        The fitted record.
    control_kind
        The model's control kind.
    columns
        The input columns, in order.
    """
    m = len(columns)
    if p.loop is not None:
        return p.loop.hover_input(m)
    u = np.zeros(m)
    if control_kind != "motors":
        u[0] = (GRAVITY_M_S2 - p.accel_ext_m_s2[2]) / p.collective_gain
        # alpha = G u[1:4] + offset: the moment commands that cancel the offset
        gain = np.asarray(p.moment_gain, dtype=float)
        offset = np.asarray(p.moment_offset, dtype=float)
        u[1:4] = np.divide(-offset, gain, out=np.zeros(3), where=gain != 0)
        return u
    if "vbat" in columns:
        u[columns.index("vbat")] = p.vbat_ref_v
    n_mot = p.vehicle.n_motors
    # equal thrusts give zero moments; with a moment offset, the thrusts of the least-norm
    # difference that cancels it (the same collective); each command from its own efficiency
    targets = np.full(n_mot, (GRAVITY_M_S2 - p.accel_ext_m_s2[2]) / n_mot)
    if np.any(p.moment_offset):
        rows = np.vstack([p.moment_gain[:, None] * motor_geometry(p.vehicle), np.ones(n_mot)])
        wanted = np.append(-p.moment_offset, 0.0)
        targets = targets + np.linalg.lstsq(rows, wanted, rcond=None)[0]
    for i, (g, target) in enumerate(zip(p.motor_gain, targets, strict=True)):
        k0, k1, k2 = g * p.thrust_coef
        roots = np.roots([k2, k1, k0 - target]) if k2 else np.array([(target - k0) / k1])
        real = roots[np.isreal(roots)].real
        c = real[real >= 0].min() if (real >= 0).any() else real.max()
        u[i] = p.command_offset + c * p.command_span
    return u
