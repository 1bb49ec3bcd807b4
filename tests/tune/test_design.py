"""sysid tune's design: the predicted loop against the simulator flying the same gains."""

from __future__ import annotations

import numpy as np
import pytest

from sysid.tune import tune_model
from sysid.tune.design import TuneError
from tests.tune.helpers import simulated_step, truth_greybox

STEP_DEG_S = 20.0


@pytest.fixture(scope="module")
def truth_model():
    return truth_greybox()


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_predicted_step_matches_the_simulated_vehicle(truth_model, autopilot):
    result = tune_model(truth_model, autopilot, step_deg_s=STEP_DEG_S)
    for design in result.axes:
        assert design.phase_margin_deg >= 45.0
        flown = simulated_step(result.tuned, design.axis, STEP_DEG_S)
        assert flown.rise_time_s == pytest.approx(design.rise_time_s, rel=0.2), design.axis
        assert abs(flown.overshoot_pct - design.overshoot_pct) <= 5.0, design.axis


def test_plant_gain_is_the_vehicles_moment_per_unit_torque(truth_model):
    # generic_x: 10 c^2 N per motor, so with THR_MDL_FAC = 1 the allocator's thrust t gives
    # 10 t N; a unit roll torque asks +-1/sqrt(2) of each of 4 rotors at 0.1768 m arms:
    # 4 * 0.7071 * 10 N * 0.1768 m / 0.029 kg m^2 = 172.4 rad/s^2
    result = tune_model(truth_model, "px4")
    assert result.linearisation["THR_MDL_FAC"]["value"] == pytest.approx(1.0)
    assert result.axes[0].plant_gain_rad_s2 == pytest.approx(
        4 * np.sqrt(0.5) * 10 * 0.1768 / 0.029, rel=1e-3
    )
    assert result.axes[0].lag_s == pytest.approx(0.03)


def test_a_lower_bandwidth_asked_is_kept_and_slows_the_step(truth_model):
    fast = tune_model(truth_model, "px4")
    slow = tune_model(truth_model, "px4", bandwidth_hz=1.0)
    assert slow.axes[0].crossover_hz == pytest.approx(1.0, rel=0.05)
    assert slow.axes[0].rise_time_s > 1.5 * fast.axes[0].rise_time_s


def test_unidentified_moment_gains_are_refused(truth_model):
    model = truth_greybox()
    model.identification_ = {"not_identified": ["moment_gain[2] (yaw): not identified"]}
    with pytest.raises(TuneError, match=r"not identified.*--trajectory chirp"):
        tune_model(model, "ardupilot")


def test_ardupilot_thrust_curve_suggestion_follows_the_models_map(truth_model):
    # generic_x: 10 c^2 N from c = 0, so thrust starts at output 0 and, over [0, 0.95],
    # is (0.95 x)^2 of the throttle ratio x: MOT_THST_EXPO 1, not the default 0.65
    lin = tune_model(truth_model, "ardupilot").linearisation
    assert lin["MOT_SPIN_MIN"]["value"] == pytest.approx(0.0)
    assert lin["MOT_THST_EXPO"]["value"] == pytest.approx(1.0)
    assert lin["MOT_THST_EXPO"]["differs"] and "0.65" in lin["MOT_THST_EXPO"]["why"]


def test_a_greybox_wind_is_tuned_on_the_grey_box_it_holds(truth_model):
    from sysid.models import GreyBoxWind

    wind = GreyBoxWind()
    wind.base_ = truth_model  # what fit sets: the still-air grey-box inside
    same = tune_model(wind, "px4").axes[0].gains
    assert same == tune_model(truth_model, "px4").axes[0].gains


def test_the_output_error_terms_are_left_out_of_the_plant_and_said(truth_model):
    # the rate damping and moment offset are effective terms of a half-second prediction
    # (ARCHITECTURE.md, "Grey-box: output error"), not the rotor physics a rate loop acts on
    from dataclasses import replace

    model = truth_greybox()
    model.params_ = replace(
        model.params_,
        rate_damping_per_s=np.array([17.0, 18.0, 0.0]),
        moment_offset=np.array([0.5, -0.4, 0.0]),
    )
    result = tune_model(model, "px4")
    # the same plant, up to the hover the offset moves (its torque cancelled by the motors)
    same = tune_model(truth_model, "px4").axes[0].gains
    assert result.axes[0].gains.p == pytest.approx(same.p, rel=0.01)
    assert any("left out of the plant" in n and "17, 18, 0 /s" in n for n in result.notes)
    assert not any("left out" in n for n in tune_model(truth_model, "px4").notes)
