"""`sysid.models.greybox`: parameter recovery on synthetic and simulated flights with known
parameters and noise, the thrust-map options (battery offset, motor gains, thrust tilt), the
row form and the touch-down cut."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sysid.dataset import DERIVATIVE_COLUMNS, FlightDataset
from sysid.frames import GRAVITY_M_S2
from sysid.models import GreyBox, ModelInputError, load_model, model_inputs
from sysid.models.base import flight_arrays, touchdown_row
from sysid.sim import BatteryConfig, SimConfig, simulate
from sysid.sim.synthetic import synthetic_flight
from sysid.sim.truth import greybox_parameters

# Realistic noise on the targets: smoothed derivatives of motion-capture velocity (0.3 m/s^2)
# and of gyro rates (1 rad/s^2). Yaw accelerations are ~20 times smaller than roll ones on a
# quad, so the yaw gain sets how much data the 3 % test needs.
NOISE = {"noise_accel_m_s2": 0.3, "noise_angular_rad_s2": 1.0}


@pytest.fixture(scope="module")
def generic_x() -> tuple[list, dict, GreyBox]:
    out = [synthetic_flight(n=10000, seed=seed, **NOISE) for seed in (11, 12)]
    flights = [f for f, _, _ in out]
    params = out[0][1]
    # the simulator's generic_x thrust is k c^2: fit that map, as hover_input's check assumes
    return flights, params, GreyBox(thrust_map="quadratic").fit(flights)


def rel_err(got: np.ndarray | float, want: np.ndarray | float) -> np.ndarray:
    return np.abs(np.asarray(got) - want) / np.abs(want)


def test_greybox_recovers_generic_x_parameters_within_3_percent(generic_x) -> None:
    _, params, model = generic_x
    truth = GreyBox.from_params(**greybox_parameters(params))
    # mass-normalised thrust coefficient k_T / m (normalised command), per motor
    assert rel_err(model.thrust_coef_[2], truth.thrust_coef_[2]) < 0.03
    assert np.all(rel_err(model.moment_gain_, truth.moment_gain_) < 0.03)
    assert np.all(rel_err(model.drag_per_s_, truth.drag_per_s_) < 0.03)
    assert rel_err(model.input_lag_s_[0], params["motor_time_constant_s"]) < 0.03
    np.testing.assert_array_equal(model.input_lag_s_, np.full(4, model.input_lag_s_[0]))


def test_a_fit_that_runs_out_of_evaluations_keeps_its_iterate_and_says_so() -> None:
    flight, _, _ = synthetic_flight(n=1500, seed=5, **NOISE)
    model = GreyBox(max_nfev=3).fit([flight])
    assert np.all(np.isfinite(model.moment_gain_))
    findings = model.identification_["findings"]
    assert any("stopped at its evaluation budget (3 evaluations)" in f for f in findings)
    assert not any("budget" in f for f in GreyBox().fit([flight]).identification_["findings"])


def test_greybox_standard_errors_cover_the_truth(generic_x) -> None:
    _, params, model = generic_x
    truth = GreyBox.from_params(**greybox_parameters(params))
    se = model.stderr_
    assert np.all(np.abs(model.moment_gain_ - truth.moment_gain_) < 5 * se["moment_gain"])
    assert abs(model.thrust_coef_[2] - truth.thrust_coef_[2]) < 5 * se["thrust_k2"]
    assert np.all(np.abs(model.drag_per_s_ - truth.drag_per_s_) < 5 * se["drag"])
    assert 0 < se["input_lag"] < 0.01 * params["motor_time_constant_s"]


def test_standard_errors_grow_for_autocorrelated_residuals() -> None:
    white, _, truth = synthetic_flight(n=3000, seed=21, **NOISE)
    coloured = synthetic_flight(n=3000, seed=21, **NOISE)[0]
    # low-pass the noise, as a smoothing differentiator does: same variance, long memory
    rng = np.random.default_rng(5)
    kernel = np.ones(10) / np.sqrt(10)
    for j, col in ((3, "d_vx"), (4, "d_vy"), (5, "d_vz")):
        noise = np.convolve(rng.normal(size=len(truth) + 9), kernel, mode="valid")
        coloured.frame[col] = truth[:, j] + NOISE["noise_accel_m_s2"] * noise
    se_white = GreyBox().fit([white]).stderr_["drag"]
    se_coloured = GreyBox().fit([coloured]).stderr_["drag"]
    assert np.all(se_coloured > 2 * se_white)


def test_greybox_recovers_a_polynomial_thrust_map_of_pwm_commands() -> None:
    flights = [synthetic_flight("crazyflie21", n=6000, seed=s, **NOISE)[0] for s in (1, 2)]
    params = synthetic_flight("crazyflie21", n=10)[1]
    model = GreyBox(thrust_map="polynomial").fit(flights)
    truth = GreyBox.from_params(**greybox_parameters(params))
    # the map is what is identified: compare thrust over the flown command range
    c = np.linspace(0.35, 0.75, 9)
    fitted_map = np.polynomial.polynomial.polyval(c, model.thrust_coef_)
    true_map = np.polynomial.polynomial.polyval(c, truth.thrust_coef_)
    assert np.all(rel_err(fitted_map, true_map) < 0.01)
    assert np.all(rel_err(model.moment_gain_, truth.moment_gain_) < 0.03)
    assert rel_err(model.input_lag_s_[0], 0.05) < 0.03


def test_greybox_recovers_wrench_gains() -> None:
    flights = [synthetic_flight(n=4000, seed=s, kind="wrench_si", **NOISE)[0] for s in (1, 2)]
    model = GreyBox().fit(flights)
    truth = GreyBox.from_params(**greybox_parameters(synthetic_flight(n=10, kind="wrench_si")[1]))
    assert model.input_columns == ("u1", "u2", "u3", "u4")
    assert rel_err(model.collective_gain_, 1 / 1.5) < 0.01
    assert np.all(rel_err(model.moment_gain_, truth.moment_gain_) < 0.03)


def test_greybox_skips_saturated_samples_by_default() -> None:
    flights = [synthetic_flight(n=4000, seed=s, saturate_fraction=0.05, **NOISE)[0] for s in (1, 2)]
    for ds in flights:
        assert ds.frame["saturated"].mean() > 0.04
    truth = GreyBox.from_params(**greybox_parameters(synthetic_flight(n=10)[1]))
    # a saturated sample's command is not the thrust flown: corrupt those targets to see
    for ds in flights:
        sat = ds.frame["saturated"].to_numpy()
        ds.frame.loc[sat, "d_wx"] += 200.0
    skipping = GreyBox().fit(flights)
    keeping = GreyBox(skip_saturated=False).fit(flights)
    assert rel_err(skipping.moment_gain_[0], truth.moment_gain_[0]) < 0.01
    assert rel_err(keeping.moment_gain_[0], truth.moment_gain_[0]) > 0.05


def test_external_force_per_flight_absorbs_a_constant_wind() -> None:
    flights = []
    for seed, wind in ((1, (0.5, 0.0, 0.0)), (2, (-0.3, 0.4, 0.0))):
        ds = synthetic_flight(n=3000, seed=seed, **NOISE)[0]
        for col, a in zip(("d_vx", "d_vy", "d_vz"), wind, strict=True):
            ds.frame[col] += a
        flights.append(ds)
    model = GreyBox(external_force=True).fit(flights)
    np.testing.assert_allclose(
        model.accel_ext_per_flight_, [[0.5, 0.0, 0.0], [-0.3, 0.4, 0.0]], atol=0.03
    )
    np.testing.assert_allclose(model.accel_ext_m_s2_, [0.1, 0.2, 0.0], atol=0.03)


def test_hover_input_holds_the_vehicle_still(generic_x) -> None:
    _, _, model = generic_x
    s = np.zeros((1, 12))
    u = model.hover_input()[None, :]
    np.testing.assert_allclose(model.derivative(s, u), 0.0, atol=1e-9)
    assert 0.5 < u[0, 0] < 0.7
    np.testing.assert_allclose(4 * model.thrust_coef_[2] * u[0, 0] ** 2, GRAVITY_M_S2)


def test_vbat_scaling_recovers_the_voltage_exponent() -> None:
    flights = [synthetic_flight(n=4000, seed=s, vbat=True, **NOISE)[0] for s in (1, 2)]
    model = GreyBox(thrust_map="quadratic", vbat_scaling=True).fit(flights)
    assert model.input_columns == ("m1", "m2", "m3", "m4", "vbat")
    assert abs(model.vbat_exponent_ - 2.0) < max(3 * model.stderr_["vbat_exponent"], 0.05)
    np.testing.assert_array_equal(model.input_lag_s_[4], 0.0)
    # the thrust coefficient refers to the mean training voltage
    truth = GreyBox.from_params(**greybox_parameters(synthetic_flight(n=10, vbat=True)[1]))
    ratio = (model.vbat_ref_v_ / truth.vbat_ref_v_) ** 2
    assert rel_err(model.thrust_coef_[2], truth.thrust_coef_[2] * ratio) < 0.01
    ds = flights[0]
    exact = truth.derivative(ds.states(), model_inputs(truth, ds))
    fitted = model.derivative(ds.states(), model_inputs(model, ds))
    assert np.sqrt(np.mean((fitted - exact)[:, 3:6] ** 2)) < 0.02


# -- on the simulator ---------------------------------------------------------------------


def simulated(seed: int, **config: object) -> tuple[FlightDataset, dict]:
    """A sysid.sim flight with the true derivatives plus realistic noise as targets."""
    cfg = SimConfig(
        trajectory="random_waypoints",
        trajectory_params={"segment_s": 1.5, "half_width_m": 1.5},
        duration_s=30.0,
        seed=seed,
        **config,
    )
    result = simulate(cfg)
    frame = result.dataset.frame.copy()
    rng = np.random.default_rng(seed)
    d = result.truth.frame.loc[:, list(DERIVATIVE_COLUMNS)].to_numpy().copy()
    d[:, 3:6] += NOISE["noise_accel_m_s2"] * rng.normal(size=(len(d), 3))
    d[:, 9:12] += NOISE["noise_angular_rad_s2"] * rng.normal(size=(len(d), 3))
    for j, name in enumerate(DERIVATIVE_COLUMNS):
        frame[name] = d[:, j]
    return FlightDataset(frame, result.dataset.meta), result.params


def test_greybox_recovers_simulated_parameters_within_3_percent() -> None:
    # The controller runs at the log rate so that each logged command is the one held over
    # the sample (a faster controller changes commands between samples, which no model of
    # the logged commands sees). The simulator's flights barely excite yaw and vertical drag,
    # so the yaw gain and d_z are pinned on synthetic data above.
    config = {"battery": BatteryConfig(enabled=False), "controller_rate_hz": 100.0}
    flights = [simulated(seed, **config) for seed in (1, 2)]
    model = GreyBox(thrust_map="quadratic").fit([ds for ds, _ in flights])
    truth = GreyBox.from_params(**greybox_parameters(flights[0][1]))
    assert rel_err(model.thrust_coef_[2], truth.thrust_coef_[2]) < 0.03
    assert np.all(rel_err(model.moment_gain_[:2], truth.moment_gain_[:2]) < 0.03)
    assert np.all(rel_err(model.drag_per_s_[:2], truth.drag_per_s_[:2]) < 0.03)
    assert rel_err(model.input_lag_s_[0], flights[0][1]["motor_time_constant_s"]) < 0.03


# -- thrust-map options and the touch-down cut ---------------------------------------------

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
    model.params_ = model.params_.replace(
        thrust_tilt=np.array([0.03, -0.02]), motor_gain=np.array([0.9, 1.1, 1.05, 0.95])
    )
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
    fitted = model.params_
    model.params_ = fitted.replace(
        motor_gain=np.array([0.9, 1.1, 1.05, 0.95]), thrust_tilt=np.zeros(2)
    )
    u = model.hover_input()[None, :]
    np.testing.assert_allclose(
        model.derivative(np.zeros((1, 12)), u)[:, [3, 4, 5, 9, 10, 11]], 0.0, atol=1e-9
    )
    model.params_ = fitted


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
    model.params_ = model.params_.replace(
        thrust_tilt=np.array([0.03, -0.02]),
        motor_gain=np.array([0.9, 1.1, 1.05, 0.95]),
        drag_quadratic_per_m=np.array([0.05, 0.04, 0.1]),
    )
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
    # a negative base to a fractional power has no real value
    model.params_ = model.params_.replace(vbat_exponent=2.03)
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


def test_a_coefficient_the_data_cannot_identify_is_saved_with_a_null_stderr():
    # a motor lag from motor outputs logged at 10 Hz has an infinite standard error: model.json
    # holds no inf (json allow_nan=False), so it is stored as null
    from sysid.models.base import coefficient
    from sysid.models.greybox._record import _finite_or_none

    assert coefficient(0.03, float("inf"), "s")["stderr"] is None
    assert coefficient([1.0, 2.0], [0.1, float("nan")], "1")["stderr"] == [0.1, None]
    assert _finite_or_none(float("inf")) is None
    assert _finite_or_none(np.array([0.5, np.inf])) == [0.5, None]
