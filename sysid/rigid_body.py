"""The rigid-body model used everywhere: simulator, grey-box, linear model, synthetic flights.

One model in three forms, side by side, so that they cannot drift apart::

    p_dot     = v                                              world NED
    v_dot     = g e3 - A R t - R q(R^T (v - v_wind)) + a_ext   R body -> world, e3 = (0, 0, 1)
    euler_dot = E(roll, pitch) w                               ZYX Euler angles
    w_dot     = alpha - J^-1 (w x J w)                         body FRD

with the specific thrust ``A = u1 / m`` (m/s^2) along the thrust axis ``t`` (``e3`` unless a
family fits a tilt), the angular acceleration from the moments ``alpha = J^-1 tau`` (rad/s^2,
``tau = (u2, u3, u4)``), body-frame drag ``q(b) = d * b + d2 * |b| * b`` (linear ``d`` in 1/s,
quadratic ``d2`` in 1/m) on the air-relative velocity and a constant external acceleration
``a_ext`` (NED, m/s^2). With ``t = e3``, ``d2 = 0`` and no wind this is the plain model
``v_dot = g e3 - (u1 / m) R e3 + a_drag + a_ext``, ``a_drag = -R diag(d) R^T v``.

- `rigid_body_derivative`: vectorised, states ``(n, 12)`` in the order of
  `sysid.dataset.STATE_COLUMNS`;
- `rigid_body_row`: one state in Python floats, for sequential rollouts and the simulator's
  integration loop, where numpy's per-call cost is some twenty times the arithmetic;
- `rigid_body_partials`: the derivative with its analytic partials with respect to the state,
  ``A`` and ``alpha`` (each family applies the chain rule through its own input map).

`wrench_accelerations` turns a wrench (N, N m) into ``(A, alpha)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sysid.frames import GRAVITY_M_S2

_ZERO3 = (0.0, 0.0, 0.0)


# -- rotations -------------------------------------------------------------------------------


def rotation_matrix(euler: np.ndarray) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), body -> world, ``(n, 3, 3)`` from euler ``(n, 3)`` (rad)."""
    euler = np.atleast_2d(euler)
    c, s = np.cos(euler), np.sin(euler)
    cr, cp, cy = c[:, 0], c[:, 1], c[:, 2]
    sr, sp, sy = s[:, 0], s[:, 1], s[:, 2]
    rot = np.empty((len(euler), 3, 3))
    rot[:, 0, 0], rot[:, 0, 1], rot[:, 0, 2] = (
        cy * cp,
        cy * sp * sr - sy * cr,
        cy * sp * cr + sy * sr,
    )
    rot[:, 1, 0], rot[:, 1, 1], rot[:, 1, 2] = (
        sy * cp,
        sy * sp * sr + cy * cr,
        sy * sp * cr - cy * sr,
    )
    rot[:, 2, 0], rot[:, 2, 1], rot[:, 2, 2] = -sp, cp * sr, cp * cr
    return rot


def rotation_partials(euler: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R ``(n, 3, 3)`` and dR/d(roll, pitch, yaw) ``(n, 3, 3, 3)`` (axis 1 the angle)."""
    euler = np.atleast_2d(euler)
    n = len(euler)
    c, s = np.cos(euler), np.sin(euler)
    z, o = np.zeros(n), np.ones(n)

    def mat(rows: list[list[np.ndarray]]) -> np.ndarray:
        return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)

    rx = mat([[o, z, z], [z, c[:, 0], -s[:, 0]], [z, s[:, 0], c[:, 0]]])
    drx = mat([[z, z, z], [z, -s[:, 0], -c[:, 0]], [z, c[:, 0], -s[:, 0]]])
    ry = mat([[c[:, 1], z, s[:, 1]], [z, o, z], [-s[:, 1], z, c[:, 1]]])
    dry = mat([[-s[:, 1], z, c[:, 1]], [z, z, z], [-c[:, 1], z, -s[:, 1]]])
    rz = mat([[c[:, 2], -s[:, 2], z], [s[:, 2], c[:, 2], z], [z, z, o]])
    drz = mat([[-s[:, 2], -c[:, 2], z], [c[:, 2], -s[:, 2], z], [z, z, z]])
    rzy = rz @ ry
    rot = rzy @ rx
    d_rot = np.stack([rzy @ drx, rz @ dry @ rx, drz @ ry @ rx], axis=1)
    return rot, d_rot


def euler_rate_partials(euler: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """E(roll, pitch) ``(n, 3, 3)`` and dE/d(roll, pitch, yaw) ``(n, 3, 3, 3)``."""
    euler = np.atleast_2d(euler)
    n = len(euler)
    sr, cr = np.sin(euler[:, 0]), np.cos(euler[:, 0])
    tp, cp = np.tan(euler[:, 1]), np.cos(euler[:, 1])
    e = np.zeros((n, 3, 3))
    e[:, 0, 0] = 1.0
    e[:, 0, 1], e[:, 0, 2] = sr * tp, cr * tp
    e[:, 1, 1], e[:, 1, 2] = cr, -sr
    e[:, 2, 1], e[:, 2, 2] = sr / cp, cr / cp
    de = np.zeros((n, 3, 3, 3))
    de[:, 0, 0, 1], de[:, 0, 0, 2] = cr * tp, -sr * tp
    de[:, 0, 1, 1], de[:, 0, 1, 2] = -sr, -cr
    de[:, 0, 2, 1], de[:, 0, 2, 2] = cr / cp, -sr / cp
    sec2 = 1.0 / cp**2
    de[:, 1, 0, 1], de[:, 1, 0, 2] = sr * sec2, cr * sec2
    de[:, 1, 2, 1], de[:, 1, 2, 2] = sr * tp / cp, cr * tp / cp
    return e, de


def _skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices ``(n, 3, 3)`` of vectors ``(n, 3)``: ``[v]x b = v x b``."""
    out = np.zeros((len(v), 3, 3))
    out[:, 0, 1], out[:, 0, 2] = -v[:, 2], v[:, 1]
    out[:, 1, 0], out[:, 1, 2] = v[:, 2], -v[:, 0]
    out[:, 2, 0], out[:, 2, 1] = -v[:, 1], v[:, 0]
    return out


def wrench_accelerations(
    thrust_n: np.ndarray, moments_n_m: np.ndarray, *, mass_kg: float, inertia_kg_m2: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Specific thrust ``u1 / m`` ``(n,)`` (m/s^2) and ``alpha = J^-1 tau`` ``(n, 3)`` (rad/s^2).

    Parameters
    ----------
    thrust_n
        Collective thrust ``(n,)`` (N, along -z body).
    moments_n_m
        Moments ``(n, 3)`` (N m, body FRD).
    mass_kg, inertia_kg_m2
        Mass and diagonal inertia ``(3,)``.
    """
    thrust = np.asarray(thrust_n, dtype=float).reshape(-1)
    tau = np.atleast_2d(np.asarray(moments_n_m, dtype=float))
    return thrust / mass_kg, tau / np.asarray(inertia_kg_m2, dtype=float)


# -- vectorised form -------------------------------------------------------------------------


@dataclass(frozen=True)
class _Pieces:
    """Intermediate terms shared by the value and the partials."""

    v: np.ndarray  # (n, 3) inertial velocity
    w: np.ndarray  # (n, 3) body rates
    v_air: np.ndarray  # (n, 3) air-relative velocity, NED
    rot: np.ndarray  # (n, 3, 3)
    v_body: np.ndarray  # (n, 3) air-relative velocity in the body frame
    q: np.ndarray  # (n, 3) body drag per unit mass
    axis: np.ndarray  # (n, 3) thrust axis in the world frame, R t
    jw: np.ndarray  # (n, 3) J w


def _as3(value: Sequence[float] | np.ndarray | None) -> np.ndarray:
    return np.zeros(3) if value is None else np.asarray(value, dtype=float)


def _pieces(
    s: np.ndarray,
    rot: np.ndarray,
    inertia: np.ndarray,
    d1: np.ndarray,
    d2: np.ndarray,
    thrust_axis: np.ndarray | None,
    wind: np.ndarray | None,
) -> _Pieces:
    v, w = s[:, 3:6], s[:, 9:12]
    v_air = v if wind is None else v - wind
    vb = np.einsum("nji,nj->ni", rot, v_air)
    q = d1 * vb + d2 * np.abs(vb) * vb
    axis = rot[:, :, 2] if thrust_axis is None else rot @ thrust_axis
    return _Pieces(v, w, v_air, rot, vb, q, axis, w * inertia)


def _value(
    s: np.ndarray,
    p: _Pieces,
    thrust: np.ndarray,
    alpha: np.ndarray,
    inertia: np.ndarray,
    accel_ext: np.ndarray,
    e_mat: np.ndarray | None,
) -> np.ndarray:
    """The derivative ``(n, 12)`` from the shared pieces (``e_mat`` None: E inline)."""
    accel = -thrust[:, None] * p.axis - np.einsum("nij,nj->ni", p.rot, p.q) + accel_ext
    accel[:, 2] += GRAVITY_M_S2
    w_dot = alpha - np.cross(p.w, p.jw) / inertia
    if e_mat is None:
        w = p.w
        sr, cr = np.sin(s[:, 6]), np.cos(s[:, 6])
        tp, cp = np.tan(s[:, 7]), np.cos(s[:, 7])
        euler_dot = np.column_stack(
            [w[:, 0] + tp * (sr * w[:, 1] + cr * w[:, 2]),
             cr * w[:, 1] - sr * w[:, 2],
             (sr * w[:, 1] + cr * w[:, 2]) / cp]
        )  # fmt: skip
    else:
        euler_dot = np.einsum("nij,nj->ni", e_mat, p.w)
    return np.hstack([p.v, accel, euler_dot, w_dot])


def _prepare(
    s: np.ndarray, specific_thrust_m_s2: np.ndarray, alpha_rad_s2: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    s = np.atleast_2d(np.asarray(s, dtype=float))
    n = len(s)
    thrust = np.asarray(specific_thrust_m_s2, dtype=float).reshape(n)
    alpha = np.asarray(alpha_rad_s2, dtype=float).reshape(n, 3)
    return s, thrust, alpha


def rigid_body_derivative(
    s: np.ndarray,
    specific_thrust_m_s2: np.ndarray,
    alpha_rad_s2: np.ndarray,
    *,
    inertia_kg_m2: Sequence[float] | np.ndarray,
    drag_per_s: Sequence[float] | np.ndarray | None = None,
    drag_quadratic_per_m: Sequence[float] | np.ndarray | None = None,
    accel_ext_m_s2: Sequence[float] | np.ndarray | None = None,
    thrust_axis: Sequence[float] | np.ndarray | None = None,
    wind_m_s: np.ndarray | None = None,
) -> np.ndarray:
    """State derivatives ``(n, 12)`` of the model in the module docstring (SI units).

    Parameters
    ----------
    s
        States ``(n, 12)`` in the order of `sysid.dataset.STATE_COLUMNS`.
    specific_thrust_m_s2
        Collective thrust over mass ``A`` ``(n,)`` (m/s^2, along ``-R t``).
    alpha_rad_s2
        Angular acceleration from the moments, J^-1 tau, ``(n, 3)`` (rad/s^2, body FRD).
    inertia_kg_m2
        Diagonal inertia ``(3,)`` (kg m^2); only its ratios matter (gyroscopic term).
    drag_per_s, drag_quadratic_per_m
        Body-frame linear ``(3,)`` (1/s) and quadratic ``(3,)`` (1/m) drag; None for none.
    accel_ext_m_s2
        Constant external acceleration ``(3,)`` or ``(n, 3)`` (m/s^2, NED); None for none.
    thrust_axis
        Thrust direction ``t`` ``(3,)`` in the body frame; None for ``e3``.
    wind_m_s
        Air velocity ``(3,)`` or ``(n, 3)`` (m/s, NED) on which the drag acts; None for still air.
    """
    s, thrust, alpha = _prepare(s, specific_thrust_m_s2, alpha_rad_s2)
    inertia = np.asarray(inertia_kg_m2, dtype=float)
    axis = None if thrust_axis is None else np.asarray(thrust_axis, dtype=float)
    wind = None if wind_m_s is None else np.asarray(wind_m_s, dtype=float)
    rot = rotation_matrix(s[:, 6:9])
    p = _pieces(s, rot, inertia, _as3(drag_per_s), _as3(drag_quadratic_per_m), axis, wind)
    return _value(s, p, thrust, alpha, inertia, _as3(accel_ext_m_s2), None)


# -- row form --------------------------------------------------------------------------------


def rigid_body_row(
    s: Sequence[float],
    specific_thrust_m_s2: float,
    alpha_rad_s2: Sequence[float],
    *,
    inertia_kg_m2: Sequence[float],
    drag_per_s: Sequence[float] = _ZERO3,
    drag_quadratic_per_m: Sequence[float] = _ZERO3,
    accel_ext_m_s2: Sequence[float] = _ZERO3,
    thrust_axis: Sequence[float] = (0.0, 0.0, 1.0),
    wind_m_s: Sequence[float] = _ZERO3,
) -> list[float]:
    """`rigid_body_derivative` of one state ``(12,)`` in Python floats (same arguments, per row).

    A sequential rollout or the simulator's RK4 loop evaluates one state at a time, where
    numpy's per-call cost is some twenty times the arithmetic: this form is their hot path.
    Pass plain lists or tuples; math errors (a pitch of +-pi/2, inf) raise as Python's do.
    """
    _, _, _, vx, vy, vz, roll, pitch, yaw, wx, wy, wz = s
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rot = (
        (cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
        (sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
        (-sp, cp * sr, cp * cr),
    )
    ax, ay, az = vx - wind_m_s[0], vy - wind_m_s[1], vz - wind_m_s[2]
    vb = [rot[0][i] * ax + rot[1][i] * ay + rot[2][i] * az for i in range(3)]
    q = [drag_per_s[i] * vb[i] + drag_quadratic_per_m[i] * abs(vb[i]) * vb[i] for i in range(3)]
    tx, ty, tz = thrust_axis
    accel = [
        -specific_thrust_m_s2 * (r[0] * tx + r[1] * ty + r[2] * tz)
        - (r[0] * q[0] + r[1] * q[1] + r[2] * q[2])
        + accel_ext_m_s2[i]
        for i, r in enumerate(rot)
    ]
    accel[2] += GRAVITY_M_S2
    tp = sp / cp
    jx, jy, jz = inertia_kg_m2
    alx, aly, alz = alpha_rad_s2
    return [
        vx,
        vy,
        vz,
        *accel,
        wx + sr * tp * wy + cr * tp * wz,
        cr * wy - sr * wz,
        (sr * wy + cr * wz) / cp,
        alx - (wy * jz * wz - wz * jy * wy) / jx,
        aly - (wz * jx * wx - wx * jz * wz) / jy,
        alz - (wx * jy * wy - wy * jx * wx) / jz,
    ]


# -- partials --------------------------------------------------------------------------------


@dataclass(frozen=True)
class RigidBodyPartials:
    """The derivative and its partials (module docstring).

    Attributes
    ----------
    f
        Derivative ``(n, 12)``.
    df_ds
        d f / d s ``(n, 12, 12)``.
    df_dA
        d f / d A ``(n, 12)`` (per m/s^2 of specific thrust).
    df_dalpha
        d f / d alpha ``(n, 12, 3)``.
    """

    f: np.ndarray
    df_ds: np.ndarray
    df_dA: np.ndarray
    df_dalpha: np.ndarray


def _state_partials(
    s: np.ndarray,
    p: _Pieces,
    thrust: np.ndarray,
    inertia: np.ndarray,
    d1: np.ndarray,
    d2: np.ndarray,
    axis_body: np.ndarray | None,
    d_rot: np.ndarray,
    e_mat: np.ndarray,
    d_e: np.ndarray,
) -> np.ndarray:
    """d f / d s ``(n, 12, 12)``."""
    n = len(s)
    rot, w = p.rot, p.w
    a = np.zeros((n, 12, 12))
    a[:, 0:3, 3:6] = np.eye(3)
    dq = d1 + 2.0 * d2 * np.abs(p.v_body)  # dq/dvb, diagonal
    a[:, 3:6, 3:6] = -np.einsum("nij,nj,nkj->nik", rot, dq, rot)
    for k in range(3):
        dr = d_rot[:, k]
        dvb = np.einsum("nji,nj->ni", dr, p.v_air)
        d_axis = dr[:, :, 2] if axis_body is None else dr @ axis_body
        a[:, 3:6, 6 + k] = (
            -thrust[:, None] * d_axis
            - np.einsum("nij,nj->ni", dr, p.q)
            - np.einsum("nij,nj->ni", rot, dq * dvb)
        )
        a[:, 6:9, 6 + k] = np.einsum("nij,nj->ni", d_e[:, k], w)
    a[:, 6:9, 9:12] = e_mat
    # d(w x Jw)/dw = [w]x J - [Jw]x
    a[:, 9:12, 9:12] = -(_skew(w) * inertia[None, None, :] - _skew(p.jw)) / inertia[None, :, None]
    return a


def rigid_body_partials(
    s: np.ndarray,
    specific_thrust_m_s2: np.ndarray,
    alpha_rad_s2: np.ndarray,
    *,
    inertia_kg_m2: Sequence[float] | np.ndarray,
    drag_per_s: Sequence[float] | np.ndarray | None = None,
    drag_quadratic_per_m: Sequence[float] | np.ndarray | None = None,
    accel_ext_m_s2: Sequence[float] | np.ndarray | None = None,
    thrust_axis: Sequence[float] | np.ndarray | None = None,
    wind_m_s: np.ndarray | None = None,
) -> RigidBodyPartials:
    """`rigid_body_derivative` (same arguments) with its analytic partials.

    Returns
    -------
    RigidBodyPartials
        ``f`` ``(n, 12)``, ``df_ds`` ``(n, 12, 12)``, ``df_dA`` ``(n, 12)``, ``df_dalpha``
        ``(n, 12, 3)``; the wind and ``a_ext`` are held constant.
    """
    s, thrust, alpha = _prepare(s, specific_thrust_m_s2, alpha_rad_s2)
    n = len(s)
    inertia = np.asarray(inertia_kg_m2, dtype=float)
    d1, d2 = _as3(drag_per_s), _as3(drag_quadratic_per_m)
    axis = None if thrust_axis is None else np.asarray(thrust_axis, dtype=float)
    wind = None if wind_m_s is None else np.asarray(wind_m_s, dtype=float)
    rot, d_rot = rotation_partials(s[:, 6:9])
    e_mat, d_e = euler_rate_partials(s[:, 6:9])
    p = _pieces(s, rot, inertia, d1, d2, axis, wind)
    f = _value(s, p, thrust, alpha, inertia, _as3(accel_ext_m_s2), e_mat)
    df_ds = _state_partials(s, p, thrust, inertia, d1, d2, axis, d_rot, e_mat, d_e)
    df_da = np.zeros((n, 12))
    df_da[:, 3:6] = -p.axis
    df_dalpha = np.zeros((n, 12, 3))
    df_dalpha[:, 9:12] = np.eye(3)
    return RigidBodyPartials(f, df_ds, df_da, df_dalpha)
