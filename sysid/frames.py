"""World and body frame conversions and attitude representations.

Conventions (ARCHITECTURE.md): world NED, body FRD, quaternions scalar first ``(w, x, y, z)``
describing the rotation body -> world, Euler angles ZYX with R = Rz(yaw) Ry(pitch) Rx(roll).
Arrays are ``(n, ...)`` with samples on axis 0.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from sysid.errors import ProfileError

# Rotation taking a vector expressed in the named world frame to NED.
WORLD_TO_NED = {
    "ned": np.eye(3),
    "enu": np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]),
    # z-up world that keeps x (motion capture, NanoBench): 180 degrees about x.
    "zup": np.diag([1.0, -1.0, -1.0]),
}
# Rotation taking a vector expressed in the named body frame to FRD.
BODY_TO_FRD = {
    "frd": np.eye(3),
    "flu": np.diag([1.0, -1.0, -1.0]),
}

GRAVITY_M_S2 = 9.80665
E3 = np.array([0.0, 0.0, 1.0])


def world_rotation(world: str) -> np.ndarray:
    try:
        return WORLD_TO_NED[world]
    except KeyError:
        raise ProfileError(
            f"unknown world frame {world!r}; use one of {', '.join(WORLD_TO_NED)}"
        ) from None


def body_rotation(body: str) -> np.ndarray:
    try:
        return BODY_TO_FRD[body]
    except KeyError:
        raise ProfileError(
            f"unknown body frame {body!r}; use one of {', '.join(BODY_TO_FRD)}"
        ) from None


def vectors_to_ned(v: np.ndarray, world: str) -> np.ndarray:
    """World-frame vectors ``(n, 3)`` in `world` expressed in NED."""
    return np.asarray(v, dtype=float) @ world_rotation(world).T


def vectors_to_frd(v: np.ndarray, body: str) -> np.ndarray:
    """Body-frame vectors ``(n, 3)`` in `body` expressed in FRD."""
    return np.asarray(v, dtype=float) @ body_rotation(body).T


def attitude_to_ned_frd(q_wxyz: np.ndarray, world: str, body: str) -> np.ndarray:
    """Re-express attitudes ``(n, 4)`` (body -> world) as FRD -> NED.

    R_ned_frd = C_world R_world_body D_body^T, with C and D the fixed frame rotations.
    """
    if world == "ned" and body == "frd":
        return canonical_sign(np.asarray(q_wxyz, dtype=float))
    c = Rotation.from_matrix(world_rotation(world))
    d = Rotation.from_matrix(body_rotation(body))
    r = Rotation.from_quat(np.asarray(q_wxyz, dtype=float), scalar_first=True)
    return canonical_sign((c * r * d.inv()).as_quat(scalar_first=True))


def canonical_sign(q_wxyz: np.ndarray) -> np.ndarray:
    """Pick the sign of each quaternion that keeps consecutive samples on one hemisphere.

    q and -q are the same attitude; a continuous sign makes interpolation and differences sane.
    """
    q = np.array(q_wxyz, dtype=float, copy=True)
    if len(q) == 0:
        return q
    if q[0, 0] < 0:
        q[0] = -q[0]
    flips = np.einsum("ij,ij->i", q[1:], q[:-1]) < 0
    sign = np.cumprod(np.where(flips, -1.0, 1.0))
    q[1:] *= sign[:, None]
    return q


def normalise_quaternions(q_wxyz: np.ndarray) -> np.ndarray:
    q = np.asarray(q_wxyz, dtype=float)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def quat_to_euler(q_wxyz: np.ndarray) -> np.ndarray:
    """Quaternions ``(n, 4)`` to ZYX Euler angles ``(n, 3)`` as (roll, pitch, yaw) in rad."""
    ypr = Rotation.from_quat(np.asarray(q_wxyz, dtype=float), scalar_first=True).as_euler("ZYX")
    return ypr[:, ::-1].copy()


def euler_to_quat(rpy_rad: np.ndarray) -> np.ndarray:
    """ZYX Euler angles ``(n, 3)`` (roll, pitch, yaw) in rad to quaternions ``(n, 4)``."""
    rpy = np.asarray(rpy_rad, dtype=float)
    q = Rotation.from_euler("ZYX", rpy[:, ::-1]).as_quat(scalar_first=True)
    return canonical_sign(q)


def quat_to_matrix(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(n, 3, 3)`` body -> world."""
    return Rotation.from_quat(np.asarray(q_wxyz, dtype=float), scalar_first=True).as_matrix()


def euler_to_matrix(rpy_rad: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(n, 3, 3)`` body -> world from (roll, pitch, yaw)."""
    rpy = np.asarray(rpy_rad, dtype=float)
    return Rotation.from_euler("ZYX", rpy[:, ::-1]).as_matrix()


def euler_rate_matrix(roll_rad: np.ndarray, pitch_rad: np.ndarray) -> np.ndarray:
    """E(roll, pitch) ``(n, 3, 3)`` with euler_dot = E w for body rates w (FRD)."""
    sr, cr = np.sin(roll_rad), np.cos(roll_rad)
    tp, cp = np.tan(pitch_rad), np.cos(pitch_rad)
    e = np.zeros((np.size(roll_rad), 3, 3))
    e[:, 0, 0] = 1.0
    e[:, 0, 1] = sr * tp
    e[:, 0, 2] = cr * tp
    e[:, 1, 1] = cr
    e[:, 1, 2] = -sr
    e[:, 2, 1] = sr / cp
    e[:, 2, 2] = cr / cp
    return e


def quat_multiply(a_wxyz: np.ndarray, b_wxyz: np.ndarray) -> np.ndarray:
    """Hamilton products ``a b`` of quaternion arrays ``(n, 4)``, scalar first."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a_wxyz, dtype=float), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b_wxyz, dtype=float), -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_conjugate(q_wxyz: np.ndarray) -> np.ndarray:
    return np.asarray(q_wxyz, dtype=float) * np.array([1.0, -1.0, -1.0, -1.0])


def quat_to_rotvec(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation vectors ``(n, 3)`` (axis times angle, rad) of unit quaternions."""
    q = np.asarray(q_wxyz, dtype=float)
    q = np.where(q[:, :1] < 0, -q, q)  # the shorter way round
    sin_half = np.linalg.norm(q[:, 1:], axis=1)
    angle = 2.0 * np.arctan2(sin_half, q[:, 0])
    # angle / sin(angle / 2) tends to 2 as the angle goes to zero.
    scale = np.where(sin_half > 1e-12, angle / np.maximum(sin_half, 1e-300), 2.0)
    return q[:, 1:] * scale[:, None]


def slerp(t_s: np.ndarray, q_wxyz: np.ndarray, t_new_s: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation of unit quaternions ``(n, 4)`` at times inside their span."""
    t = np.asarray(t_s, dtype=float)
    q = canonical_sign(q_wxyz)
    g = np.clip(np.asarray(t_new_s, dtype=float), t[0], t[-1])
    hi = np.clip(np.searchsorted(t, g, side="right"), 1, len(t) - 1)
    lo = hi - 1
    w = ((g - t[lo]) / (t[hi] - t[lo]))[:, None]
    q0, q1 = q[lo], q[hi]
    cos = np.clip(np.einsum("ij,ij->i", q0, q1), -1.0, 1.0)[:, None]
    theta = np.arccos(cos)
    sin = np.sin(theta)
    small = sin < 1e-9  # nearly equal: linear interpolation is exact to rounding
    safe = np.where(small, 1.0, sin)
    a = np.where(small, 1.0 - w, np.sin((1.0 - w) * theta) / safe)
    b = np.where(small, w, np.sin(w * theta) / safe)
    out = a * q0 + b * q1
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def body_rates_from_quaternions(t_s: np.ndarray, q_wxyz: np.ndarray) -> np.ndarray:
    """Body rates ``(n, 3)`` in rad/s implied by a sampled attitude, by central differences.

    w(n) is the rotation vector of q(n-1)^-1 q(n+1) over 2 dt, expressed in the body frame;
    the end samples use one-sided differences.
    """
    q = np.asarray(q_wxyz, dtype=float)
    t = np.asarray(t_s, dtype=float)
    n = len(t)
    if n < 2:
        return np.zeros((n, 3))
    lo = np.r_[0, np.arange(n - 2), n - 2]
    hi = np.r_[1, np.arange(2, n), n - 1]
    delta = quat_to_rotvec(quat_multiply(quat_conjugate(q[lo]), q[hi]))
    return delta / (t[hi] - t[lo])[:, None]
