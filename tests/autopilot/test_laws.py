"""The rate laws: the stepped law is the transfer functions' realisation, and each keeps its
autopilot's order of integral and output."""

from __future__ import annotations

import control
import numpy as np
import pytest

from sysid.autopilot import AxisGains, LawStepper, LoopSetup, axis_law, default_setup

NO_FILTERS = {
    "px4": LoopSetup("px4", 400.0, 0.0, (0.0, 0.0, 0.0)),
    "ardupilot": LoopSetup("ardupilot", 400.0, 0.0, (0.0, 0.0, 0.0)),
}


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_stepped_law_is_the_transfer_functions(autopilot):
    setup = default_setup(autopilot)
    gains = AxisGains(0.12, 0.3, 0.003, 0.05)
    rng = np.random.default_rng(0)
    r, y = rng.standard_normal(200), rng.standard_normal(200)
    law = LawStepper(setup, 0, gains)
    stepped = np.array([law.step(a, b) for a, b in zip(r, y, strict=True)])
    c_sp, c_fb = axis_law(setup, 0, gains)
    t = np.arange(200) * setup.dt_s
    expected = (
        control.forced_response(c_sp, T=t, U=r).y[0] - control.forced_response(c_fb, T=t, U=y).y[0]
    )
    np.testing.assert_allclose(stepped, expected, atol=1e-9)


def test_px4_output_uses_the_integral_before_this_steps_update():
    # rate_control.cpp: torque = P e + _rate_int ..., then updateIntegral
    law = LawStepper(NO_FILTERS["px4"], 0, AxisGains(0.1, 2.0, 0.0))
    first, second = law.step(1.0, 0.0), law.step(1.0, 0.0)
    assert first == pytest.approx(0.1)
    assert second == pytest.approx(0.1 + 2.0 * 0.0025)


def test_ardupilot_output_includes_this_steps_integral_and_target_feed_forward():
    # AC_PID::update_all: update_i before P_out + D_out + _integrator; FF = target * kff
    law = LawStepper(NO_FILTERS["ardupilot"], 0, AxisGains(0.1, 2.0, 0.0, 0.2))
    assert law.step(1.0, 0.0) == pytest.approx(0.1 + 2.0 * 0.0025 + 0.2)
