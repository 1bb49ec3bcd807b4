from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sysid.frames import (
    attitude_to_ned_frd,
    body_rates_from_quaternions,
    euler_to_matrix,
    euler_to_quat,
    quat_to_euler,
    quat_to_matrix,
    vectors_to_frd,
    vectors_to_ned,
)

DEG = np.pi / 180


def body_axes_in_world(q_wxyz):
    """Columns: body x, y, z expressed in the world frame."""
    return quat_to_matrix(np.atleast_2d(q_wxyz))[0]


def test_vehicle_pointing_north_has_identity_attitude():
    q = euler_to_quat(np.array([[0.0, 0.0, 0.0]]))
    np.testing.assert_allclose(q, [[1, 0, 0, 0]], atol=1e-15)


def test_vehicle_pointing_east_has_yaw_plus_90_degrees_and_nose_along_east():
    r = body_axes_in_world(euler_to_quat(np.array([[0.0, 0.0, 90 * DEG]])))
    np.testing.assert_allclose(r[:, 0], [0, 1, 0], atol=1e-12)  # nose east (NED y)
    np.testing.assert_allclose(r[:, 1], [-1, 0, 0], atol=1e-12)  # right wing south


def test_pitched_nose_up_points_body_x_upwards_in_ned():
    r = body_axes_in_world(euler_to_quat(np.array([[0.0, 30 * DEG, 0.0]])))
    np.testing.assert_allclose(r[:, 0], [np.cos(30 * DEG), 0, -np.sin(30 * DEG)], atol=1e-12)


def test_rolled_right_points_right_wing_down():
    r = body_axes_in_world(euler_to_quat(np.array([[20 * DEG, 0.0, 0.0]])))
    np.testing.assert_allclose(r[:, 1], [0, np.cos(20 * DEG), np.sin(20 * DEG)], atol=1e-12)


def test_enu_position_maps_east_north_up_to_ned():
    np.testing.assert_allclose(vectors_to_ned(np.array([[1.0, 2.0, 3.0]]), "enu"), [[2, 1, -3]])
    np.testing.assert_allclose(vectors_to_ned(np.array([[1.0, 2.0, 3.0]]), "zup"), [[1, -2, -3]])
    np.testing.assert_allclose(vectors_to_frd(np.array([[1.0, 2.0, 3.0]]), "flu"), [[1, -2, -3]])


def test_enu_flu_vehicle_facing_east_is_yaw_90_in_ned_frd():
    # In ENU/FLU, identity attitude means the nose points along ENU x = east.
    q = attitude_to_ned_frd(np.array([[1.0, 0, 0, 0]]), "enu", "flu")
    np.testing.assert_allclose(quat_to_euler(q), [[0, 0, 90 * DEG]], atol=1e-12)


def test_enu_flu_vehicle_rolled_right_stays_rolled_right():
    # Rolling right is a positive rotation about the forward axis in FLU as in FRD.
    q_enu = euler_to_quat(np.array([[20 * DEG, 0.0, 0.0]]))
    q = attitude_to_ned_frd(q_enu, "enu", "flu")
    np.testing.assert_allclose(quat_to_euler(q), [[20 * DEG, 0, 90 * DEG]], atol=1e-12)


def test_zup_motion_capture_nose_up_stays_nose_up():
    # z-up world, FLU body: nose up is a negative rotation about y (left axis).
    q_zup = euler_to_quat(np.array([[0.0, -15 * DEG, 0.0]]))
    q = attitude_to_ned_frd(q_zup, "zup", "flu")
    np.testing.assert_allclose(quat_to_euler(q), [[0, 15 * DEG, 0]], atol=1e-12)


angles = st.tuples(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1)).map(
    lambda a: np.array([a])
)


@settings(max_examples=200, deadline=None)
@given(angles)
def test_euler_quaternion_round_trip_is_exact(rpy):
    np.testing.assert_allclose(quat_to_euler(euler_to_quat(rpy)), rpy, atol=1e-9)
    np.testing.assert_allclose(quat_to_matrix(euler_to_quat(rpy)), euler_to_matrix(rpy), atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(angles, st.sampled_from(["ned", "enu", "zup"]), st.sampled_from(["frd", "flu"]))
def test_frame_conversion_of_attitude_and_vectors_agree(rpy, world, body):
    # Rotating a body vector by the source attitude then converting the world vector must equal
    # converting the body vector then rotating by the converted attitude.
    q_src = euler_to_quat(rpy)
    v_body = np.array([[0.3, -1.2, 2.0]])
    lhs = vectors_to_ned(np.einsum("nij,nj->ni", quat_to_matrix(q_src), v_body), world)
    q = attitude_to_ned_frd(q_src, world, body)
    rhs = np.einsum("nij,nj->ni", quat_to_matrix(q), vectors_to_frd(v_body, body))
    np.testing.assert_allclose(lhs, rhs, atol=1e-12)


def test_body_rates_from_quaternions_recovers_a_constant_rate():
    t = np.arange(0, 2, 0.01)
    w_true = np.array([0.2, -0.5, 1.0])
    from scipy.spatial.transform import Rotation

    q = (Rotation.from_rotvec(t[:, None] * w_true)).as_quat(scalar_first=True)
    np.testing.assert_allclose(body_rates_from_quaternions(t, q), np.tile(w_true, (len(t), 1)),
                               atol=1e-9)  # fmt: skip


def test_unknown_frame_names_are_refused():
    from sysid.errors import ProfileError

    with pytest.raises(ProfileError, match="unknown world frame 'nwu'"):
        vectors_to_ned(np.zeros((1, 3)), "nwu")


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 10_000))
def test_numpy_slerp_and_rotation_vectors_match_scipy(seed):
    from scipy.spatial.transform import Rotation, Slerp

    from sysid.frames import quat_multiply, quat_to_rotvec, slerp

    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.01, 0.1, 20))
    r = Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.3, (20, 3)), axis=0))
    q = r.as_quat(scalar_first=True)
    t_new = rng.uniform(t[0], t[-1], 50)
    expected = Slerp(t, r)(t_new).as_quat(scalar_first=True)
    got = slerp(t, q, t_new)
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", got, expected)), 1.0, atol=1e-12)
    np.testing.assert_allclose(quat_to_rotvec(q), r.as_rotvec(), atol=1e-12)
    np.testing.assert_allclose(
        np.abs(np.einsum("ij,ij->i", quat_multiply(q[:-1], q[1:]),
                         (r[:-1] * r[1:]).as_quat(scalar_first=True))), 1.0, atol=1e-12
    )  # fmt: skip
