"""Hover linearisation: agreement with the grey-box Jacobians, python-control systems."""

from __future__ import annotations

import control
import numpy as np
import pytest

from sysid.frames import GRAVITY_M_S2
from sysid.models import GreyBox, Linear
from sysid.sim.synthetic import synthetic_flight

NEAR_HOVER = {
    "lag_s": 0.0,
    "tilt_rad": 0.03,
    "speed_m_s": 0.5,
    "rate_rad_s": 0.1,
    "yaw_span_rad": 0.02,
    "command_spread": 0.03,
    "noise_accel_m_s2": 0.1,
    "noise_angular_rad_s2": 0.5,
}


@pytest.fixture(scope="module")
def hover_flights() -> list:
    return [synthetic_flight(n=6000, seed=s, **NEAR_HOVER)[0] for s in (1, 2)]


@pytest.fixture(scope="module")
def linear(hover_flights: list) -> Linear:
    return Linear().fit(hover_flights)


def test_linear_matrices_match_greybox_jacobians_at_hover(linear: Linear, hover_flights) -> None:
    greybox = GreyBox(input_lag="none").fit(hover_flights)
    u0 = greybox.hover_input()
    a, b = greybox.jacobians(np.zeros((1, 12)), u0[None, :])
    np.testing.assert_allclose(linear.input_hover_, u0, rtol=0.01)
    np.testing.assert_allclose(linear.A_, a[0], rtol=0.03, atol=0.01)
    np.testing.assert_allclose(linear.B_, b[0], rtol=0.03, atol=0.03 * np.abs(b).max())


def test_linear_gravity_coupling_tilts_the_thrust(linear: Linear) -> None:
    # NED: pitch up (theta > 0) accelerates backwards, roll right accelerates right
    assert linear.A_[3, 7] == pytest.approx(-GRAVITY_M_S2)
    assert linear.A_[4, 6] == pytest.approx(GRAVITY_M_S2)
    np.testing.assert_array_equal(linear.A_[6:9, 9:12], np.eye(3))


def test_linear_derivative_is_zero_at_the_hover_point(linear: Linear) -> None:
    out = linear.derivative(linear.state_hover_[None, :], linear.input_hover_[None, :])
    np.testing.assert_allclose(out, 0.0, atol=1e-12)


def test_statespace_is_a_python_control_system_usable_for_lqr(linear: Linear) -> None:
    sys = linear.to_statespace()
    assert isinstance(sys, control.StateSpace)
    assert sys.isctime()
    np.testing.assert_array_equal(sys.A, linear.A_)
    k, _, poles = control.lqr(sys.A, sys.B, np.eye(12), np.eye(4))
    assert k.shape == (4, 12)
    assert np.all(poles.real < 0)


def test_discretised_statespace_is_the_zero_order_hold_of_the_continuous_one(
    linear: Linear,
) -> None:
    dt = 0.01
    sysd = linear.to_statespace(dt_s=dt)
    assert sysd.dt == dt
    # first-order check: A_d = I + A dt + O(dt^2)
    np.testing.assert_allclose(sysd.A, np.eye(12) + linear.A_ * dt, atol=(dt**2) * 200)
    k, _, _ = control.dlqr(sysd.A, sysd.B, np.eye(12), np.eye(4))
    assert np.all(np.abs(np.linalg.eigvals(sysd.A - sysd.B @ k)) < 1)


def test_linear_fits_horizontal_drag_in_the_hover_yaw_frame(linear: Linear) -> None:
    np.testing.assert_allclose(linear.drag_per_s_, [0.3, 0.3, 0.5], rtol=0.05)
    assert Linear(drag=False).fit([synthetic_flight(n=300, seed=4)[0]]).drag_per_s_.sum() == 0
