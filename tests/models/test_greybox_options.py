"""Grey-box thrust-map options (battery offset, motor gains, thrust tilt) and the touch-down cut."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sysid.models import GreyBox, ModelInputError, load_model, model_inputs
from sysid.models._synthetic import synthetic_flight
from sysid.models.base import flight_arrays, touchdown_row

NOISE = {"noise_accel_m_s2": 0.3, "noise_angular_rad_s2": 1.0}
OPTIONS = {"vbat_scaling": "offset", "motor_gains": True, "thrust_tilt": True}


@pytest.fixture(scope="module")
def with_options() -> tuple[GreyBox, list]:
    flights = [synthetic_flight(n=3000, seed=s, vbat=True, **NOISE)[0] for s in (1, 2)]
    return GreyBox(**OPTIONS).fit(flights), flights


def test_default_greybox_uses_a_polynomial_map_and_a_battery_offset() -> None:
    flights = [synthetic_flight(n=2000, seed=s, vbat=True, **NOISE)[0] for s in (1, 2)]
    model = GreyBox().fit(flights)
    assert model.input_columns == ("m1", "m2", "m3", "m4", "vbat")
    assert model.vbat_mode_ == "offset"
    assert np.all(model.thrust_coef_ != 0.0)
    without = GreyBox(vbat_scaling=False).fit(flights)
    assert without.input_columns == ("m1", "m2", "m3", "m4")


def test_battery_offset_sees_that_a_fuller_battery_gives_more_thrust(with_options) -> None:
    model, _ = with_options
    # the simulator's thrust grows as (vbat / v_nominal)^2
    assert model.vbat_offset_ > 0
    np.testing.assert_allclose(model.motor_gain_.mean(), 1.0)
    assert np.all(np.abs(model.motor_gain_ - 1.0) < 0.05)
    assert np.all(np.abs(model.thrust_tilt_) < 0.01)


def test_jacobians_with_every_option_match_central_differences(with_options) -> None:
    model, flights = with_options
    model = GreyBox(**OPTIONS).fit(flights[:1])
    # a visible tilt and unequal gains, so that their partials are exercised
    model.thrust_tilt_ = np.array([0.03, -0.02])
    model.motor_gain_ = np.array([0.9, 1.1, 1.05, 0.95])
    ds = flights[1]
    rows = np.arange(0, ds.n_samples, 397)[:6]
    s, u = ds.states()[rows], model_inputs(model, ds)[rows]
    a, b = model.jacobians(s, u)
    for x, jac, first in ((s, a, True), (u, b, False)):
        h = 1e-6 * np.maximum(np.abs(x).max(axis=0), 1.0)
        fd = np.zeros_like(jac)
        for k in range(x.shape[1]):
            step = np.zeros(x.shape[1])
            step[k] = h[k]
            plus = model.derivative(s + step, u) if first else model.derivative(s, u + step)
            minus = model.derivative(s - step, u) if first else model.derivative(s, u - step)
            fd[:, :, k] = (plus - minus) / (2 * h[k])
        np.testing.assert_allclose(jac, fd, rtol=1e-5, atol=1e-6 * (np.abs(fd).max() + 1.0))


def test_options_survive_save_and_load(with_options, tmp_path: Path) -> None:
    model, flights = with_options
    model.save(tmp_path / "gb")
    loaded = load_model(tmp_path / "gb")
    ds = flights[0]
    s, u = ds.states(), model_inputs(model, ds)
    np.testing.assert_array_equal(loaded.derivative(s, u), model.derivative(s, u))
    np.testing.assert_array_equal(loaded.motor_gain_, model.motor_gain_)
    assert loaded.vbat_mode_ == "offset"


def test_hover_input_with_motor_gains_holds_the_vehicle_still(with_options) -> None:
    model, _ = with_options
    model.motor_gain_ = np.array([0.9, 1.1, 1.05, 0.95])
    tilt, model.thrust_tilt_ = model.thrust_tilt_, np.zeros(2)
    u = model.hover_input()[None, :]
    np.testing.assert_allclose(
        model.derivative(np.zeros((1, 12)), u)[:, [3, 4, 5, 9, 10, 11]], 0.0, atol=1e-9
    )
    model.thrust_tilt_ = tilt


def test_touchdown_row_is_the_first_return_to_lift_off_height_after_the_top() -> None:
    # lift-off at 0.1 m, flight at 1 m, landing impact at 0.05 m and a bounce back to 0.15 m
    h = np.concatenate([np.linspace(0.1, 1.0, 50), np.full(100, 1.0), np.linspace(1.0, 0.05, 60)])
    h = np.concatenate([h, [0.08, 0.12, 0.15, 0.12, 0.1]])
    row = touchdown_row(h)
    assert row is not None and h[row] <= 0.1 and h[row - 1] > 0.1 and row < 210
    # a segment that never climbs, or starts in the air, is left alone
    assert touchdown_row(np.full(100, 0.12)) is None
    assert touchdown_row(np.linspace(1.5, 0.5, 100)) is None


def test_fitting_skips_rows_after_touch_down() -> None:
    ds = synthetic_flight(n=400, seed=1)[0]
    frame = ds.frame.copy()
    h = np.concatenate([np.linspace(0.1, 1.0, 100), np.full(200, 1.0), np.linspace(1.0, 0.05, 100)])
    frame["z"] = -h
    ds = type(ds)(frame, ds.meta)
    keep = flight_arrays([ds], ("m1", "m2", "m3", "m4"), family="greybox", skip_saturated=False)[
        0
    ].keep
    assert keep[:390].all() and not keep[-4:].any()
    kept_all = flight_arrays(
        [ds], ("m1", "m2", "m3", "m4"), family="greybox", skip_saturated=False, skip_touchdown=False
    )[0].keep
    assert kept_all.all()


@pytest.mark.parametrize("vbat_mode", ["offset", "power"])
def test_derivative_one_with_every_option_equals_derivative(with_options, vbat_mode) -> None:
    model, flights = with_options
    model = GreyBox(**{**OPTIONS, "vbat_scaling": vbat_mode, "drag": "quadratic"}).fit(flights[:1])
    model.thrust_tilt_ = np.array([0.03, -0.02])
    model.motor_gain_ = np.array([0.9, 1.1, 1.05, 0.95])
    model.drag_quadratic_per_m_ = np.array([0.05, 0.04, 0.1])
    ds = flights[1]
    s, u = ds.states()[::211], model_inputs(model, ds)[::211]
    rows = np.array([model.derivative_one(si, ui) for si, ui in zip(s, u, strict=True)])
    np.testing.assert_allclose(rows, model.derivative(s, u), rtol=1e-12, atol=1e-12)


def test_derivative_one_of_a_diverged_state_is_not_finite_like_derivative(with_options) -> None:
    model, flights = with_options
    ds = flights[0]
    s, u = ds.states()[0].copy(), model_inputs(model, ds)[0]
    s[6] = np.inf  # roll: math.cos raises where numpy returns nan
    with np.errstate(all="ignore"):
        expected = model.derivative(s[None, :], u[None, :])[0]
    np.testing.assert_array_equal(np.isfinite(model.derivative_one(s, u)), np.isfinite(expected))


def test_derivative_one_of_a_wrench_model_equals_derivative() -> None:
    flights = [synthetic_flight(n=1500, seed=s, kind="wrench_si", **NOISE)[0] for s in (1, 2)]
    model = GreyBox().fit(flights)
    ds = flights[1]
    s, u = ds.states()[::211], model_inputs(model, ds)[::211]
    rows = np.array([model.derivative_one(si, ui) for si, ui in zip(s, u, strict=True)])
    np.testing.assert_allclose(rows, model.derivative(s, u), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("vbat_v", [-1.0, 1e300])
def test_derivative_one_of_an_impossible_battery_voltage_does_not_raise(vbat_v) -> None:
    flights = [synthetic_flight(n=1500, seed=s, vbat=True, **NOISE)[0] for s in (1, 2)]
    model = GreyBox(vbat_scaling="power").fit(flights)
    model.vbat_exponent_ = 2.03  # a negative base to a fractional power has no real value
    ds = flights[0]
    s, u = ds.states()[0], model_inputs(model, ds)[0].copy()
    u[model.input_columns.index("vbat")] = vbat_v
    with np.errstate(all="ignore"):
        expected = model.derivative(s[None, :], u[None, :])[0]
    np.testing.assert_array_equal(np.isfinite(model.derivative_one(s, u)), np.isfinite(expected))


def test_derivative_one_rejects_inputs_of_the_wrong_length(with_options) -> None:
    model, flights = with_options
    s = flights[0].states()[0]
    with pytest.raises(ModelInputError, match="inputs must be"):
        model.derivative_one(s, np.zeros(len(model.input_columns) + 1))
