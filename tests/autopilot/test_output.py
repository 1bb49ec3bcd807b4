"""The output scaling of each autopilot against worked examples from its source."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sysid.autopilot import ArduPilotOutput, Px4Output, px4_mix
from sysid.vehicles import load_vehicle


def test_px4_quad_x_allocation_follows_the_pseudo_inverse_normalisation():
    # Worked from ControlAllocationPseudoInverse::updateControlAllocationMatrixScale: for a
    # quad X the pseudo-inverse's roll column is +-a on all four rotors, so the scale is
    # sqrt(4 a^2 / (4 / 2)) = a sqrt(2) and a unit roll torque asks +-1/sqrt(2) of each
    # rotor; the yaw column is divided by its largest entry (+-1), thrust by the mean norm.
    mix = px4_mix(load_vehicle("generic_x").mixer())
    np.testing.assert_allclose(np.abs(mix[:, 0]), 1 / math.sqrt(2), rtol=1e-12)
    np.testing.assert_allclose(np.abs(mix[:, 1]), 1 / math.sqrt(2), rtol=1e-12)
    np.testing.assert_allclose(np.abs(mix[:, 2]), 1.0, rtol=1e-12)
    np.testing.assert_allclose(mix[:, 5], -1.0, rtol=1e-12)
    # a positive roll torque lifts the left rotors (y < 0), as FRD roll right needs
    y = load_vehicle("generic_x").motor_positions_m[:, 1]
    assert np.all(np.sign(mix[:, 0]) == -np.sign(y))


def test_px4_thr_mdl_fac_inverts_its_documented_thrust_curve():
    # THR_MDL_FAC: rel_thrust = f x^2 + (1 - f) x; FunctionMotors::updateValues outputs
    # x = -b/(2a) + sqrt(b^2/(4a^2) + t/a). Worked: f = 0.3, x = 0.5 -> t = 0.425.
    stage = Px4Output(px4_mix(load_vehicle("generic_x").mixer()), 0.3)
    assert stage.thrust(0.5) == pytest.approx(0.425)
    np.testing.assert_allclose(stage.commands(0.425, (0.0, 0.0, 0.0)), 0.5, rtol=1e-12)
    # f = 0 is linear: the allocation's thrust is the output
    linear = Px4Output(stage.mix, 0.0)
    out = linear.commands(0.5, (0.1, 0.0, 0.0))
    half = 0.1 / math.sqrt(2)
    np.testing.assert_allclose(np.sort(out), [0.5 - half] * 2 + [0.5 + half] * 2)


def test_ardupilot_thrust_to_actuator_matches_a_worked_example():
    # Thrust_Linearization::thrust_to_actuator with the Copter defaults (MOT_THST_EXPO 0.65,
    # MOT_SPIN_MIN 0.15, MOT_SPIN_MAX 0.95) at thrust 0.5: the curve's inverse
    # ((e - 1) + sqrt((1 - e)^2 + 4 e t)) / (2 e) = (-0.35 + 1.192686) / 1.3 = 0.648220,
    # then 0.15 + 0.8 * 0.648220 = 0.668576.
    stage = ArduPilotOutput.for_mixer(load_vehicle("generic_x").mixer(), 0.65, 0.15, 0.95)
    np.testing.assert_allclose(stage.commands(0.5, (0.0, 0.0, 0.0)), 0.668576, atol=1e-6)
    assert stage.thrust(0.668576) == pytest.approx(0.5, abs=1e-6)


def test_ardupilot_quad_x_factors_are_half_as_normalise_rpy_factors_scales_them():
    # AP_MotorsMatrix QUAD X: roll factor cos(angle + 90 deg) = +-0.707, normalised to +-0.5;
    # a roll of 0.1 at throttle 0.5 asks 0.5 +- 0.05 of each motor's thrust.
    stage = ArduPilotOutput.for_mixer(load_vehicle("generic_x").mixer(), 0.0, 0.0, 1.0)
    np.testing.assert_allclose(np.abs(stage.factors), 0.5, rtol=1e-12)
    out = stage.commands(0.5, (0.1, 0.0, 0.0))
    np.testing.assert_allclose(np.sort(out), [0.45, 0.45, 0.55, 0.55], rtol=1e-12)


def test_px4_plus_quad_allocation_counts_the_rotors_each_torque_uses():
    # A "+" quad: roll uses only the two side rotors and pitch the front and back ones, so
    # updateControlAllocationMatrixScale divides each column over its 2 rotors, not all 4:
    # the pseudo-inverse's +-1/(2 a) becomes +-1/sqrt(2) (a = the arm), as for a quad X.
    arm = 0.2
    xy = np.array([[arm, 0.0], [-arm, 0.0], [0.0, arm], [0.0, -arm]])  # front, back, right, left
    spin = np.array([1.0, 1.0, -1.0, -1.0])
    mixer = np.vstack([np.ones(4), -xy[:, 1], xy[:, 0], 0.016 * spin])
    mix = px4_mix(mixer)
    assert np.abs(mix[[2, 3], 0]) == pytest.approx([1 / math.sqrt(2)] * 2, rel=1e-12)
    assert np.abs(mix[[0, 1], 1]) == pytest.approx([1 / math.sqrt(2)] * 2, rel=1e-12)
    assert np.all(mix[[0, 1], 0] == 0.0) and np.all(mix[[2, 3], 1] == 0.0)
