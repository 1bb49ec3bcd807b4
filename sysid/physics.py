"""The rigid-body model used everywhere (simulator, grey-box, linearisation, kinematics).

    p_dot     = v                                        world NED
    v_dot     = g e3 - (u1 / m) R e3 + a_drag + a_ext    R body -> world, e3 = (0, 0, 1)
    euler_dot = E(roll, pitch) w
    w_dot     = J^-1 (tau - w x J w)                     tau = (u2, u3, u4), FRD

with linear drag in the body frame, a_drag = -R diag(d) R^T v. States are ``(n, 12)`` in the
order of `sysid.dataset.STATE_COLUMNS`.
"""

from __future__ import annotations

import numpy as np

from sysid.frames import GRAVITY_M_S2, euler_rate_matrix, euler_to_matrix


def rigid_body_derivative(
    states: np.ndarray,
    thrust_n: np.ndarray,
    moments_n_m: np.ndarray,
    *,
    mass_kg: float,
    inertia_kg_m2: np.ndarray,
    drag_per_s: np.ndarray | None = None,
    accel_ext_m_s2: np.ndarray | None = None,
) -> np.ndarray:
    """Derivatives ``(n, 12)`` from states ``(n, 12)``, thrust ``(n,)`` and moments ``(n, 3)``."""
    s = np.atleast_2d(np.asarray(states, dtype=float))
    thrust = np.asarray(thrust_n, dtype=float).reshape(-1)
    tau = np.atleast_2d(np.asarray(moments_n_m, dtype=float))
    v, euler, w = s[:, 3:6], s[:, 6:9], s[:, 9:12]
    rot = euler_to_matrix(euler)
    accel = np.zeros_like(v)
    accel[:, 2] = GRAVITY_M_S2
    accel -= (thrust / mass_kg)[:, None] * rot[:, :, 2]
    if drag_per_s is not None:
        v_body = np.einsum("nji,nj->ni", rot, v)
        accel -= np.einsum("nij,nj->ni", rot, v_body * np.asarray(drag_per_s, dtype=float))
    if accel_ext_m_s2 is not None:
        accel += accel_ext_m_s2
    euler_dot = np.einsum("nij,nj->ni", euler_rate_matrix(euler[:, 0], euler[:, 1]), w)
    inertia = np.asarray(inertia_kg_m2, dtype=float)
    w_dot = (tau - np.cross(w, w * inertia)) / inertia
    return np.hstack([v, accel, euler_dot, w_dot])
