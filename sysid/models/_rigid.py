"""The rigid-body model of ARCHITECTURE.md with its analytic partial derivatives.

The physics families write their dynamics as

    p_dot     = v
    v_dot     = g e3 - A R e3 - R q(R^T v) + a_ext,      q(b) = d * b + d2 * |b| * b
    euler_dot = E(roll, pitch) w
    w_dot     = alpha - J^-1 (w x J w)

with the specific thrust ``A`` (m/s^2) and the angular acceleration from the moments ``alpha``
(rad/s^2) given by each family's input map. `rigid_body_terms` returns the derivative and its
partials with respect to the state, ``A`` and ``alpha``; the family applies the chain rule
through its input map. The values equal `sysid.physics.rigid_body_derivative` exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sysid.frames import GRAVITY_M_S2


def rotation_partials(euler: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R = Rz(yaw) Ry(pitch) Rx(roll) ``(n, 3, 3)`` and dR/d(roll, pitch, yaw) ``(n, 3, 3, 3)``."""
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


def _rotation(euler: np.ndarray) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) ``(n, 3, 3)``, without its partials."""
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
    out = np.zeros((len(v), 3, 3))
    out[:, 0, 1], out[:, 0, 2] = -v[:, 2], v[:, 1]
    out[:, 1, 0], out[:, 1, 2] = v[:, 2], -v[:, 0]
    out[:, 2, 0], out[:, 2, 1] = -v[:, 1], v[:, 0]
    return out


@dataclass(frozen=True)
class RigidBodyTerms:
    """Derivative ``f`` (n, 12) and partials ``df_ds`` (n, 12, 12), ``df_dA`` (n, 12),
    ``df_dalpha`` (n, 12, 3)."""

    f: np.ndarray
    df_ds: np.ndarray | None
    df_dA: np.ndarray | None
    df_dalpha: np.ndarray | None


def rigid_body_terms(
    s: np.ndarray,
    specific_thrust_m_s2: np.ndarray,
    alpha_rad_s2: np.ndarray,
    *,
    inertia_kg_m2: np.ndarray,
    drag_per_s: np.ndarray,
    drag_quadratic_per_m: np.ndarray,
    accel_ext_m_s2: np.ndarray,
    partials: bool = True,
) -> RigidBodyTerms:
    """Evaluate the rigid-body model (module docstring) and, if asked, its partials.

    Parameters
    ----------
    s
        States ``(n, 12)``.
    specific_thrust_m_s2
        Collective thrust over mass ``(n,)`` (m/s^2, along -z body).
    alpha_rad_s2
        Angular acceleration from the moments, J^-1 tau, ``(n, 3)`` (rad/s^2, FRD).
    inertia_kg_m2
        Diagonal inertia ``(3,)``; only its ratios matter (gyroscopic term).
    drag_per_s, drag_quadratic_per_m
        Body-frame linear ``(3,)`` (1/s) and quadratic ``(3,)`` (1/m) drag coefficients.
    accel_ext_m_s2
        Constant external acceleration ``(3,)`` or ``(n, 3)`` (m/s^2, NED).
    """
    n = len(s)
    v, euler, w = s[:, 3:6], s[:, 6:9], s[:, 9:12]
    thrust = np.asarray(specific_thrust_m_s2, dtype=float).reshape(n)
    alpha = np.asarray(alpha_rad_s2, dtype=float).reshape(n, 3)
    inertia = np.asarray(inertia_kg_m2, dtype=float)
    d1 = np.asarray(drag_per_s, dtype=float)
    d2 = np.asarray(drag_quadratic_per_m, dtype=float)
    if partials:
        rot, d_rot = rotation_partials(euler)
        e_mat, d_e = euler_rate_partials(euler)
    else:
        rot, e_mat = _rotation(euler), None
    vb = np.einsum("nji,nj->ni", rot, v)
    q = d1 * vb + d2 * np.abs(vb) * vb
    z_body = rot[:, :, 2]
    accel = -thrust[:, None] * z_body - np.einsum("nij,nj->ni", rot, q) + accel_ext_m_s2
    accel[:, 2] += GRAVITY_M_S2
    jw = w * inertia
    w_dot = alpha - np.cross(w, jw) / inertia
    if e_mat is None:
        sr, cr = np.sin(euler[:, 0]), np.cos(euler[:, 0])
        tp, cp = np.tan(euler[:, 1]), np.cos(euler[:, 1])
        euler_dot = np.column_stack(
            [w[:, 0] + tp * (sr * w[:, 1] + cr * w[:, 2]),
             cr * w[:, 1] - sr * w[:, 2],
             (sr * w[:, 1] + cr * w[:, 2]) / cp]
        )  # fmt: skip
    else:
        euler_dot = np.einsum("nij,nj->ni", e_mat, w)
    f = np.hstack([v, accel, euler_dot, w_dot])
    if not partials:
        return RigidBodyTerms(f, None, None, None)

    a = np.zeros((n, 12, 12))
    a[:, 0:3, 3:6] = np.eye(3)
    dq = d1 + 2.0 * d2 * np.abs(vb)  # dq/dvb, diagonal
    a[:, 3:6, 3:6] = -np.einsum("nij,nj,nkj->nik", rot, dq, rot)
    for k in range(3):
        dr = d_rot[:, k]
        dvb = np.einsum("nji,nj->ni", dr, v)
        a[:, 3:6, 6 + k] = (
            -thrust[:, None] * dr[:, :, 2]
            - np.einsum("nij,nj->ni", dr, q)
            - np.einsum("nij,nj->ni", rot, dq * dvb)
        )
        a[:, 6:9, 6 + k] = np.einsum("nij,nj->ni", d_e[:, k], w)
    a[:, 6:9, 9:12] = e_mat
    # d(w x Jw)/dw = [w]x J - [Jw]x
    a[:, 9:12, 9:12] = -(_skew(w) * inertia[None, None, :] - _skew(jw)) / inertia[None, :, None]
    df_da = np.zeros((n, 12))
    df_da[:, 3:6] = -z_body
    df_dalpha = np.zeros((n, 12, 3))
    df_dalpha[:, 9:12] = np.eye(3)
    return RigidBodyTerms(f, a, df_da, df_dalpha)


def rigid_body_row(
    s: list[float],
    specific_thrust_m_s2: float,
    alpha_rad_s2: list[float],
    *,
    inertia_kg_m2: list[float],
    drag_per_s: list[float],
    drag_quadratic_per_m: list[float],
    accel_ext_m_s2: list[float],
    thrust_axis: tuple[float, float, float] = (0.0, 0.0, 1.0),
) -> list[float]:
    """`rigid_body_terms`' derivative of one state, in Python floats.

    A sequential rollout evaluates one state at a time, where numpy's per-call cost is some
    twenty times the arithmetic. The thrust acts along ``-R thrust_axis`` (``e3`` unless the
    family fits a tilt).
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
    v = (vx, vy, vz)
    vb = [rot[0][i] * vx + rot[1][i] * vy + rot[2][i] * vz for i in range(3)]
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
    ax, ay, az = alpha_rad_s2
    return [
        *v,
        *accel,
        wx + sr * tp * wy + cr * tp * wz,
        cr * wy - sr * wz,
        (sr * wy + cr * wz) / cp,
        ax - (wy * jz * wz - wz * jy * wy) / jx,
        ay - (wz * jx * wx - wx * jz * wz) / jy,
        az - (wx * jy * wy - wy * jx * wx) / jz,
    ]
