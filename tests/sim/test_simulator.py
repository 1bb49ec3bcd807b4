from __future__ import annotations

import json

import numpy as np
import pytest

from sysid.dataset import DERIVATIVE_COLUMNS, STATE_COLUMNS
from sysid.errors import SysidError
from sysid.frames import GRAVITY_M_S2
from sysid.sim import (
    TRAJECTORIES,
    BatteryConfig,
    NoiseConfig,
    SimConfig,
    SimulationError,
    TrajectoryError,
    WindConfig,
    make_trajectory,
    sidecar_path,
    simulate,
)
from sysid.sim.controller import ThrustMap
from sysid.vehicles import load_vehicle

QUIET = NoiseConfig.zero()
POSITION = ["x", "y", "z"]
MOTORS = ["m1", "m2", "m3", "m4"]


def reference_positions(result):
    params = result.params["trajectory"]
    traj = make_trajectory(
        params["name"],
        result.params["duration_s"],
        seed=params["seed"],
        takeoff_land=bool(params["takeoff_land"]),
    )
    return traj.sample(result.truth.t_s).pos_m


# The chirp perturbs its hover on purpose (tests/sim/test_chirp.py bounds how far).
@pytest.mark.parametrize("trajectory", sorted(set(TRAJECTORIES) - {"chirp"}))
def test_simulator_without_noise_or_wind_follows_each_trajectory_within_a_few_cm(trajectory):
    result = simulate(SimConfig(trajectory=trajectory, duration_s=10.0, noise=QUIET))
    error_m = np.linalg.norm(result.truth.columns(POSITION) - reference_positions(result), axis=1)
    assert error_m.max() < 0.05
    assert np.sqrt(np.mean(error_m**2)) < 0.03
    assert not result.truth.frame["saturated"].any()


def test_crazyflie_follows_a_figure_eight_as_well_as_the_generic_quad():
    result = simulate(SimConfig(vehicle="crazyflie21", trajectory="figure8", duration_s=14.0,
                                noise=QUIET))  # fmt: skip
    error_m = np.linalg.norm(result.truth.columns(POSITION) - reference_positions(result), axis=1)
    assert error_m.max() < 0.05
    assert result.dataset.meta.controls.range == [0.0, 65535.0]


def test_hover_motor_thrusts_sum_to_the_weight():
    result = simulate(SimConfig(trajectory="hover", duration_s=5.0, noise=QUIET))
    vehicle = load_vehicle("generic_x")
    truth = result.truth.frame
    thrust_n = truth[[f"thrust_m{i}" for i in range(1, 5)]].to_numpy().sum(axis=1)
    np.testing.assert_allclose(thrust_n, vehicle.mass_kg * GRAVITY_M_S2, rtol=1e-6)
    np.testing.assert_allclose(truth["u1"], thrust_n, rtol=1e-12)
    np.testing.assert_allclose(truth[["u2", "u3", "u4"]], 0.0, atol=1e-9)
    np.testing.assert_allclose(result.truth.derivatives(), 0.0, atol=1e-4)


def test_imu_specific_force_at_hover_is_minus_g_along_body_z():
    result = simulate(SimConfig(trajectory="hover", duration_s=3.0, noise=QUIET))
    acc = result.dataset.columns(["acc_x", "acc_y", "acc_z"])
    np.testing.assert_allclose(acc, np.tile([0.0, 0.0, -GRAVITY_M_S2], (len(acc), 1)), atol=1e-5)


def test_truth_derivatives_agree_with_central_differences_of_truth_states_at_500_hz():
    wind = WindConfig(steady_m_s=(1.0, -0.5, 0.0), gust_std_m_s=(0.3, 0.3, 0.1))
    config = SimConfig(
        trajectory="figure8",
        trajectory_params={"yaw_rate_rad_s": 0.4},
        duration_s=8.0,
        rate_hz=500.0,
        wind=wind,
        noise=QUIET,
    )
    result = simulate(config)
    truth = result.truth
    assert truth.dt_s == pytest.approx(0.002)
    states = truth.states()
    states[:, 8] = np.unwrap(states[:, 8])
    central = (states[2:] - states[:-2]) / (2 * truth.dt_s)
    model = truth.derivatives()[1:-1]
    # Differences over +-2 ms see the commands and gusts held per step: allow a little.
    allowed = 0.01 + 0.01 * np.abs(model).max(axis=0)
    worst = np.abs(central - model).max(axis=0)
    assert {c: w for c, w, a in zip(DERIVATIVE_COLUMNS, worst, allowed, strict=True) if w > a} == {}
    assert np.abs(model[:, 3:6]).max() > 0.5 and np.abs(model[:, 11]).max() > 0.3


def test_motor_lag_off_makes_thrust_follow_commands_at_once_and_on_changes_the_response():
    config = SimConfig(trajectory="circle", duration_s=6.0, noise=QUIET)
    lagged, instant = simulate(config), simulate(config, motor_lag=False)
    thrust_map = ThrustMap(load_vehicle("generic_x"))
    v_nominal = lagged.params["battery"]["v_nominal_v"]

    def mapped(result):
        frame = result.truth.frame
        gain = (frame["vbat"].to_numpy() / v_nominal) ** 2
        return thrust_map.thrust_n(frame[MOTORS].to_numpy()) * gain[:, None]

    def thrust(result):
        return result.truth.frame[[f"thrust_m{i}" for i in range(1, 5)]].to_numpy()

    np.testing.assert_allclose(thrust(instant), mapped(instant), rtol=1e-12)
    assert np.abs(thrust(lagged) - mapped(lagged)).max() > 1e-3
    assert instant.params["motor_time_constant_s"] == 0.0
    assert lagged.params["motor_time_constant_s"] == pytest.approx(0.03)
    moved_m = np.abs(lagged.truth.columns(POSITION) - instant.truth.columns(POSITION)).max()
    assert 1e-4 < moved_m < 0.05


def test_noise_settings_produce_the_configured_standard_deviations():
    noise = NoiseConfig(position_m=0.01, velocity_m_s=0.02, attitude_rad=0.005, gyro_rad_s=0.03,
                        accel_m_s2=0.2, vbat_v=0.05)  # fmt: skip
    result = simulate(SimConfig(trajectory="hover", duration_s=15.0, noise=noise, seed=3))
    measured, truth = result.dataset.frame, result.truth.frame
    expected = {
        ("x", "y", "z"): noise.position_m,
        ("vx", "vy", "vz"): noise.velocity_m_s,
        ("roll", "pitch", "yaw"): noise.attitude_rad,
        ("wx", "wy", "wz"): noise.gyro_rad_s,
        ("acc_x", "acc_y", "acc_z"): noise.accel_m_s2,
        ("vbat",): noise.vbat_v,
    }
    for columns, std in expected.items():
        error = measured[list(columns)].to_numpy() - truth[list(columns)].to_numpy()
        np.testing.assert_allclose(error.std(axis=0), std, rtol=0.1, err_msg=str(columns))
        np.testing.assert_allclose(error.mean(axis=0), 0.0, atol=0.2 * std)
    np.testing.assert_array_equal(measured[MOTORS], truth[MOTORS])
    quiet = simulate(SimConfig(trajectory="hover", duration_s=2.0, noise=QUIET))
    np.testing.assert_allclose(quiet.dataset.states(), quiet.truth.states(), atol=1e-12)


def test_seeded_run_is_reproducible_and_another_seed_differs():
    config = SimConfig(trajectory="random_waypoints", duration_s=6.0, seed=11,
                       wind=WindConfig(gust_std_m_s=(0.5, 0.5, 0.2)))  # fmt: skip
    first, again, other = simulate(config), simulate(config), simulate(config, seed=12)
    assert first.dataset.frame.equals(again.dataset.frame)
    assert first.truth.frame.equals(again.truth.frame)
    assert first.params == again.params
    assert not np.allclose(first.dataset.states(), other.dataset.states())


def test_takeoff_land_idles_with_motors_off_then_spins_up_on_the_ground_and_lands():
    result = simulate(SimConfig(trajectory="hover", duration_s=14.0, takeoff_land=True,
                                noise=QUIET))  # fmt: skip
    frame = result.truth.frame
    t, airborne = frame["t"].to_numpy(), frame["airborne"].to_numpy()
    motors = frame[MOTORS].to_numpy()
    off = t < 1.0
    assert (motors[off] == 0.0).all() and (frame["z"][off] == 0.0).all()
    spinning = (t > 1.2) & (t < 2.0)
    assert (motors[spinning] > 0.0).all() and not airborne[spinning].any()
    assert np.count_nonzero(np.diff(airborne.astype(int))) == 2  # one lift-off, one touch-down
    lift_off_s, touch_down_s = t[np.argmax(airborne)], t[len(t) - np.argmax(airborne[::-1])]
    assert 2.0 <= lift_off_s < 3.0 and touch_down_s < 13.0
    assert frame["z"].min() == pytest.approx(-1.0, abs=0.03)
    assert (motors[t > touch_down_s + 0.1] == 0.0).all() and frame["z"].iloc[-1] == 0.0
    np.testing.assert_allclose(result.truth.derivatives()[~airborne], 0.0)
    assert frame.loc[~airborne, "acc_z"].to_numpy() == pytest.approx(-GRAVITY_M_S2)


def test_battery_voltage_falls_with_time_and_sags_under_load():
    result = simulate(SimConfig(trajectory="hover", duration_s=14.0, takeoff_land=True,
                                noise=QUIET))  # fmt: skip
    frame = result.truth.frame
    vbat, t = frame["vbat"].to_numpy(), frame["t"].to_numpy()
    battery = result.params["battery"]
    assert vbat[0] == pytest.approx(battery["cells"] * battery["v_full_per_cell"])
    hovering = (t > 6.0) & (t < 8.0)
    assert vbat[hovering].max() < vbat[0] - 0.2  # sag under the hover current
    assert vbat[t > 13.0].min() < vbat[0]  # charge drawn: the rested voltage is lower
    assert np.polyfit(t[hovering], vbat[hovering], 1)[0] < 0
    steady = simulate(SimConfig(trajectory="hover", duration_s=2.0, noise=QUIET,
                                battery=BatteryConfig(enabled=False)))  # fmt: skip
    np.testing.assert_allclose(steady.truth.frame["vbat"], steady.params["battery"]["v_nominal_v"])


def test_steady_wind_from_the_north_tilts_the_hovering_vehicle_nose_down_into_it():
    result = simulate(SimConfig(trajectory="hover", duration_s=8.0, noise=QUIET,
                                wind=WindConfig.of_speed(4.0)))  # fmt: skip
    frame = result.truth.frame
    settled = frame["t"] > 5.0
    assert (frame.loc[settled, "pitch"] < -0.05).all()
    # Drag pulls it south until the position integrator catches up.
    offset_m = frame.loc[settled, POSITION].to_numpy() - [0.0, 0.0, -1.0]
    assert np.abs(offset_m).max() < 0.1
    wind_m_s = frame[["wind_x", "wind_y", "wind_z"]].to_numpy()
    np.testing.assert_allclose(wind_m_s.mean(axis=0), [-4.0, 0.0, 0.0], atol=0.8)
    assert wind_m_s.std(axis=0)[0] > 0.1  # gusts


def test_dataset_holds_the_measured_signals_with_motor_controls_and_truth_adds_targets():
    result = simulate(SimConfig(trajectory="circle", duration_s=3.0))
    ds, truth = result.dataset, result.truth
    assert ds.meta.controls.to_json() == {"kind": "motors", "columns": MOTORS,
                                          "unit": "normalised", "range": [0.0, 1.0]}  # fmt: skip
    assert ds.dt_s == pytest.approx(0.01) and ds.n_samples == 301
    for column in ("vbat", "acc_x", "acc_y", "acc_z", "saturated", *STATE_COLUMNS):
        assert column in ds.frame.columns
    assert not ds.has_derivatives and truth.has_derivatives
    assert truth.meta.derivative_method == "truth"
    for column in ("u1", "u2", "u3", "u4", "thrust_m1", "wind_x", "airborne"):
        assert column in truth.frame.columns
    assert ds.frame["saturated"].dtype == bool


def test_params_are_json_and_the_sidecar_is_written_beside_the_output(tmp_path):
    result = simulate(SimConfig(trajectory="sine_yz", duration_s=3.0, seed=5))
    params = result.params
    assert params["vehicle"]["name"] == "generic_x" and params["mass_kg"] == 1.5
    assert params["thrust_map"]["coefficients"] == [0.0, 0.0, 10.0]
    for key in ("inertia_kg_m2", "motor_time_constant_s", "drag_per_s", "wind", "battery",
                "noise", "seed", "trajectory"):  # fmt: skip
        assert key in params
    path = result.write_sidecar(tmp_path / "flight.csv")
    assert path == sidecar_path(tmp_path / "flight.csv") == tmp_path / "flight.csv.sim.json"
    assert json.loads(path.read_text()) == params


def test_output_rate_must_divide_the_internal_rate():
    with pytest.raises(SimulationError, match="rate_hz 30 Hz must divide internal_rate_hz"):
        simulate(SimConfig(duration_s=1.0, rate_hz=30.0))


def test_unknown_trajectory_or_parameter_is_a_user_error_naming_the_choices():
    with pytest.raises(TrajectoryError, match="unknown trajectory 'spiral'; use one of hover"):
        simulate(SimConfig(trajectory="spiral"))
    with pytest.raises(SysidError, match="has no parameter radius_m"):
        simulate(SimConfig(trajectory="hover", trajectory_params={"radius_m": 2.0}))
    with pytest.raises(TrajectoryError, match="takeoff_land needs duration_s"):
        simulate(SimConfig(duration_s=5.0, takeoff_land=True))
