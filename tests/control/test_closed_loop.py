"""Closed-loop control from a model against the simulator (`sysid control`, sysid/control/).

The model here is the simulator's own truth (`GreyBox.from_params` of its sidecar), so that
what is tested is the controllers and the loop, not a fit; short flights keep it fast.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from sysid.cli import main
from sysid.control import bryson_weights, fly, reference_states
from sysid.control.weights import BRYSON_COMMAND_SCALE, BRYSON_STATE_SCALE
from sysid.models import GreyBox
from sysid.report.control_section import control_context
from sysid.report.render import FigureSet
from sysid.sim import NoiseConfig, simulate
from sysid.sim.trajectories import make_trajectory
from sysid.sim.truth import greybox_parameters
from sysid.sim.wind import WindConfig
from sysid.vehicles import load_vehicle

VEHICLE = load_vehicle("generic_x")


@pytest.fixture(scope="module")
def truth() -> GreyBox:
    """The simulator's true model of generic_x (motor lag, drag, battery)."""
    params = simulate(duration_s=0.2, trajectory="hover", takeoff_land=False).params
    return GreyBox.from_params(**greybox_parameters(params))


def test_bryson_weights_are_one_over_the_scales_squared() -> None:
    q, r = bryson_weights(4, integral=True)
    assert q.shape == (15, 15) and r.shape == (4, 4)
    np.testing.assert_allclose(np.diag(q)[:12], 1.0 / BRYSON_STATE_SCALE**2)
    np.testing.assert_allclose(np.diag(r), 1.0 / BRYSON_COMMAND_SCALE**2)


def test_reference_attitude_points_the_thrust_along_the_acceleration() -> None:
    ref = make_trajectory("figure8", 12.0).sample(np.linspace(0.0, 12.0, 200))
    states = reference_states(ref)
    roll, pitch, yaw = states[:, 6], states[:, 7], states[:, 8]
    # -R e3 (thrust direction) times the thrust balances a - g e3
    r_e3 = np.column_stack([
        np.cos(yaw) * np.sin(pitch) * np.cos(roll) + np.sin(yaw) * np.sin(roll),
        np.sin(yaw) * np.sin(pitch) * np.cos(roll) - np.cos(yaw) * np.sin(roll),
        np.cos(pitch) * np.cos(roll),
    ])  # fmt: skip
    need = np.array([0.0, 0.0, 9.80665]) - ref.acc_m_s2
    need /= np.linalg.norm(need, axis=1, keepdims=True)
    np.testing.assert_allclose(r_e3, need, atol=1e-9)


def test_mpc_on_the_true_model_tracks_a_figure_eight_at_sensor_noise_level(truth) -> None:
    noise = NoiseConfig()
    run, frame = fly(truth, VEHICLE, "mpc", trajectory="figure8", duration_s=5.0, seed=3)
    assert not run.crashed
    # sensor noise of 2 mm per axis: 3.5 mm in 3-D; the closed loop stays within a few of it
    noise_3d_m = noise.position_m * np.sqrt(3)
    assert run.pos_rmse_m < 3 * noise_3d_m, run
    assert run.max_err_m < 6 * noise_3d_m, run
    # the controller saw the noisy state, never the true one
    measured = frame[["meas_x", "meas_y", "meas_z"]].to_numpy()
    true = frame[["x", "y", "z"]].to_numpy()
    assert 0.5 * noise.position_m < np.std(measured - true) < 2 * noise.position_m


def test_lqr_with_integral_action_holds_the_reference_in_steady_wind(truth) -> None:
    wind = WindConfig.of_speed(6.0, gust_fraction=0.0)
    run, frame = fly(truth, VEHICLE, "lqr", trajectory="hover", duration_s=6.0, wind=wind)
    assert not run.crashed
    late = frame["t"] > 4.0
    assert frame.loc[late, "err_m"].mean() < 0.02, run  # the integral took out the offset


def test_adaptive_mpc_learns_a_steady_wind_that_plain_mpc_does_not_know(truth) -> None:
    wind = WindConfig.of_speed(8.5, gust_fraction=0.0)
    plain, _ = fly(truth, VEHICLE, "mpc", trajectory="hover", duration_s=4.0, wind=wind)
    adaptive, frame = fly(
        truth, VEHICLE, "adaptive-mpc", trajectory="hover", duration_s=4.0, wind=wind
    )
    assert not plain.crashed and not adaptive.crashed
    assert plain.pos_rmse_m > 0.1  # the model's calm air: a steady offset downwind
    assert adaptive.pos_rmse_m < 0.2 * plain.pos_rmse_m, (adaptive, plain)
    # its disturbance estimate converges to what the wind adds
    late = frame["t"] > 2.0
    est = frame.loc[late, ["accel_est_x", "accel_est_y", "accel_est_z"]].to_numpy()
    true = frame.loc[late, ["wind_accel_x", "wind_accel_y", "wind_accel_z"]].to_numpy()
    assert np.abs(true[:, 0]).mean() > 2.0  # 8.5 m/s x 0.3 /s from the north
    assert np.sqrt(np.mean(np.sum((est - true) ** 2, axis=1))) < 0.5, adaptive


def test_sysid_control_writes_json_and_parquet_for_every_run(truth, tmp_path, capsys) -> None:
    model_dir = tmp_path / "truth-model"
    truth.save(model_dir)
    out = tmp_path / "control.json"
    code = main([
        "control", str(model_dir), "--trajectory", "figure8", "--wind", "0,4.2",
        "--controller", "lqr,mpc,adaptive-mpc", "--duration", "3", "-o", str(out), "--quiet",
    ])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    record = json.loads(out.read_text())
    runs = record["runs"]
    assert [(r["controller"], r["wind_m_s"]) for r in runs] == [
        (c, w) for w in (0.0, 4.2) for c in ("lqr", "mpc", "adaptive-mpc")
    ]
    keys = {"controller", "wind_m_s", "pos_rmse_m", "max_err_m", "crashed", "control_period_s",
            "step_time_median_s", "step_time_p95_s", "trajectory"}  # fmt: skip
    assert record["vehicle"] == "generic_x" and record["rate_hz"] == 50.0
    for run in runs:
        assert keys <= set(run)
        assert not run["crashed"] and run["control_period_s"] == pytest.approx(0.02)
        frame = pd.read_parquet(out.parent / run["trajectory"])
        assert len(frame) == 150
        assert {"t", "ref_x", "x", "meas_x", "m1", "err_m", "wind_x"} <= set(frame.columns)
        has_estimate = {"accel_est_x", "wind_accel_x"} <= set(frame.columns)
        assert has_estimate == (run["controller"] == "adaptive-mpc")
        assert run["pos_rmse_m"] == pytest.approx(
            np.sqrt(np.mean(frame.loc[frame["t"] >= 2.0, "err_m"] ** 2))
        )
    # the report's section renders the same runs: the table, a 3-D path and an error plot per wind
    figures = FigureSet()
    section = control_context(out, figures.add)
    assert [(r["controller"], r["wind"]) for r in section["rows"]] == [
        (c, w) for w in ("0", "4.2") for c in ("lqr", "mpc", "adaptive-mpc")
    ]
    assert len(section["paths"]) == len(section["errors"]) == 2 and not section["missing"]
    assert len(figures.items) == 4


def test_sysid_control_rejects_an_unknown_controller(truth, tmp_path, capsys) -> None:
    model_dir = tmp_path / "truth-model"
    truth.save(model_dir)
    code = main(["control", str(model_dir), "--controller", "pid", "-o", str(tmp_path / "c.json")])
    assert code == 1
    assert "unknown controller" in capsys.readouterr().err


def test_every_family_knows_the_vehicle_it_was_trained_on(tmp_path) -> None:
    # `sysid control`'s default plant is the training vehicle: a linear model keeps no vehicle
    # of its own, so it is read from its training flights, through a save and a load.
    from sysid.control import training_vehicle
    from sysid.models import Linear, load_model
    from sysid.sim.synthetic import synthetic_flight

    model = Linear().fit([synthetic_flight(n=600, seed=1)[0]])
    model.save(tmp_path / "lin")
    assert training_vehicle(load_model(tmp_path / "lin")) == "generic_x"
