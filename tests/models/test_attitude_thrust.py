"""Attitude-setpoint controls in the physics families (issue 11, item 3).

The simulator logs the attitude setpoint and collective thrust its controller commands; a
mavros bag carries them as ``/mavros/setpoint_raw/target_attitude``; ingest with
``controls="attitude_thrust"`` gives ``u1, qsp_*, wsp_*``; `Linear` and `GreyBox` fit the closed
inner loop (`sysid.models.attitude_loop`), beat naive-cv on a held-out flight and recover the
simulator's loop.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sysid.dataset import FlightDataset
from sysid.frames import GRAVITY_M_S2
from sysid.ingest import IngestOptions, ingest_log
from sysid.models import GreyBox, Linear, load_model, model_inputs
from sysid.models.attitude_loop import attitude_error, step_response
from sysid.sim import simulate
from sysid.sim.export import SimulateRequest, simulate_log
from sysid.sim.setpoints import attitude_loop_truth, attitude_thrust_dataset, loop_step_response
from sysid.trajopt import TrackingProblem, solve_tracking
from sysid.validate.rollout import naive_cv, rollout_errors
from sysid.validate.scoring import one_step_rmse

# Flights that move the attitude: a yawing figure eight and brisk waypoints to train on, other
# brisk waypoints held out (the simulator's default noise).
TRAIN = (
    ("figure8", 3, {"size_m": (1.5, 0.75), "period_s": 5.0, "yaw_rate_rad_s": 0.3}),
    ("random_waypoints", 4, {"segment_s": 1.2}),
)
HELD = ("random_waypoints", 5, {"segment_s": 1.0})


def _bag(folder: Path, trajectory: str, seed: int, params: dict) -> tuple[list, dict]:
    path = simulate_log(
        SimulateRequest(
            output=folder / f"{trajectory}_{seed}.bag",
            trajectory=trajectory,
            duration_s=25.0,
            fmt="bag",
            seed=seed,
            trajectory_params=params,
        )
    )
    options = IngestOptions(rate_hz=100.0, controls="attitude_thrust")
    sidecar = json.loads(Path(str(path) + ".sim.json").read_text())
    return ingest_log(path, options).datasets, sidecar


@pytest.fixture(scope="module")
def bags(tmp_path_factory) -> dict:
    folder = tmp_path_factory.mktemp("attitude")
    train, sidecar = [], None
    for trajectory, seed, params in TRAIN:
        flights, sidecar = _bag(folder, *(trajectory, seed, params))
        train += flights
    held, _ = _bag(folder, *HELD)
    return {
        "train": train,
        "held": held,
        "sidecar": sidecar,
        "greybox": GreyBox().fit(train),
        "linear": Linear().fit(train),
    }


@pytest.fixture(scope="module")
def truth_flight():
    """A noise-free flight with its true derivatives, as attitude-thrust controls."""
    result = simulate(trajectory="figure8", duration_s=16.0, seed=1, rate_hz=100.0)
    return attitude_thrust_dataset(result.truth), result.params


def test_the_simulator_logs_the_setpoint_its_controller_flies() -> None:
    result = simulate(trajectory="hover", duration_s=4.0, seed=0)
    frame = result.dataset.frame
    thrust_max_n = result.params["attitude_setpoint"]["thrust_max_n"]
    hover = result.params["mass_kg"] * GRAVITY_M_S2 / thrust_max_n
    late = frame.iloc[len(frame) // 2 :]
    np.testing.assert_allclose(late["thrust_sp"], hover, rtol=0.02)
    q_sp = late[["qsp_w", "qsp_x", "qsp_y", "qsp_z"]].to_numpy()
    q = result.truth.frame.iloc[len(frame) // 2 :][["qw", "qx", "qy", "qz"]].to_numpy()
    assert np.all(np.abs(np.einsum("ij,ij->i", q_sp, q)) > 0.9999)


def test_a_mavros_bag_carries_the_setpoint_and_ingests_as_attitude_thrust(bags) -> None:
    ds = bags["held"][0]
    assert ds.control_kind == "attitude_thrust"
    assert ds.control_columns == (
        "u1",
        "qsp_w",
        "qsp_x",
        "qsp_y",
        "qsp_z",
        "wsp_x",
        "wsp_y",
        "wsp_z",
    )
    u1 = ds.frame["u1"].to_numpy()
    hover = (
        bags["sidecar"]["mass_kg"]
        * GRAVITY_M_S2
        / (bags["sidecar"]["attitude_setpoint"]["thrust_max_n"])
    )
    assert abs(np.median(u1) / hover - 1.0) < 0.05
    # the setpoint leads the attitude: the error to it is small but not zero
    e, _, _ = attitude_error(ds.states()[:, 6:9], ds.columns(["qsp_w", "qsp_x", "qsp_y", "qsp_z"]))
    assert 0.001 < np.median(np.linalg.norm(e[:, :2], axis=1)) < 0.05


@pytest.mark.parametrize("family", ["linear", "greybox"])
def test_both_families_beat_naive_cv_on_a_held_out_flight(bags, family) -> None:
    model, held = bags[family], bags["held"]
    scores, naive = one_step_rmse(model, held), one_step_rmse(naive_cv, held)
    assert scores["accel"] < 0.5 * naive["accel"], (scores["accel"], naive["accel"])
    assert scores["angular_accel"] < 0.9 * naive["angular_accel"]
    roll = rollout_errors(model, held, horizon_s=1.0)
    roll_naive = rollout_errors(naive_cv, held, horizon_s=1.0)
    assert roll.pos_err_m[-1] < 0.5 * roll_naive.pos_err_m[-1]
    assert roll.att_err_rad[-1] < 0.2 * roll_naive.att_err_rad[-1]


def test_the_greybox_recovers_the_thrust_map_and_the_loops_response(bags) -> None:
    model, truth = bags["greybox"], attitude_loop_truth(bags["sidecar"])
    u1 = np.concatenate([ds.frame["u1"].to_numpy() for ds in bags["train"]])
    band = np.percentile(u1, [5, 50, 95])
    fitted = np.polynomial.polynomial.polyval(band, model.thrust_coef_)
    assert np.all(np.abs(fitted / (truth["thrust_gain_m_s2"] * band) - 1.0) < 0.03)
    assert model.identification_["not_identified"] == []
    t = np.arange(0.0, 1.5, 0.002)
    lag_s = float(model.input_lag_s_[1])
    for axis in range(3):
        true = loop_step_response(truth, axis, t)
        fit = step_response(model.loop_.kp[axis], model.loop_.kd[axis], lag_s, t)
        assert np.sqrt(np.mean((true - fit) ** 2)) < 0.03  # of a unit step
        t50 = t[np.argmax(true >= 0.5)], t[np.argmax(fit >= 0.5)]
        assert abs(t50[1] / t50[0] - 1.0) < 0.1, t50


def test_a_constant_heading_names_the_feedforward_as_not_identified() -> None:
    result = simulate(trajectory="figure8", duration_s=16.0, seed=1, rate_hz=100.0)
    frame = result.dataset.frame.copy()  # the logged (noisy) states, the true derivatives
    for name in result.truth.frame.columns:
        if name.startswith("d_"):
            frame[name] = result.truth.frame[name]
    ds = attitude_thrust_dataset(FlightDataset(frame, result.dataset.meta))
    model = GreyBox().fit([ds])
    notes = model.identification_["not_identified"]
    assert [n[:11] for n in notes if n.startswith("loop_kff")] == [
        "loop_kff[0]",
        "loop_kff[1]",
        "loop_kff[2]",
    ]
    assert np.all(model.loop_.kff == 0.0)
    rse = model.loop_.stderr["kp"] / model.loop_.kp
    assert rse[2] > rse[0]  # the heading is held: yaw is the least excited axis


@pytest.mark.parametrize("family", [Linear, GreyBox])
def test_jacobians_agree_with_finite_differences(truth_flight, family) -> None:
    ds, _ = truth_flight
    model = family().fit([ds])
    rows = slice(400, 1400, 100)
    s, u = ds.states()[rows], model_inputs(model, ds)[rows]
    u[:, 1:5] *= 1.01  # a setpoint off the unit sphere, as an optimiser may give
    a, b = model.jacobians(s, u)
    h = 1e-6
    for j in range(12):
        d = np.zeros(12)
        d[j] = h
        fd = (model.derivative(s + d, u) - model.derivative(s - d, u)) / (2 * h)
        np.testing.assert_allclose(a[:, :, j], fd, atol=1e-5, rtol=1e-5)
    for j in range(u.shape[1]):
        d = np.zeros(u.shape[1])
        d[j] = h
        fd = (model.derivative(s, u + d) - model.derivative(s, u - d)) / (2 * h)
        np.testing.assert_allclose(b[:, :, j], fd, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("family", ["linear", "greybox"])
def test_a_saved_attitude_model_predicts_the_same(bags, family, tmp_path) -> None:
    model, ds = bags[family], bags["held"][0]
    model.save(tmp_path / family)
    again = load_model(tmp_path / family)
    s, u = ds.states(), model_inputs(model, ds)
    np.testing.assert_allclose(again.derivative(s, u), model.derivative(s, u), rtol=1e-12)
    np.testing.assert_allclose(model_inputs(again, ds), u)


@pytest.mark.parametrize("family", ["linear", "greybox"])
def test_scp_tracks_with_the_setpoint_as_decision(bags, family) -> None:
    model, ds = bags[family], bags["held"][0]
    problem = TrackingProblem.from_flight(model, ds, 400, 30)
    result = solve_tracking(model, problem)
    assert result.success, result.message
    assert result.cost < result.cost_history[0]
    assert np.all(result.controls >= problem.lower - 1e-9)
    assert np.all(result.controls <= problem.upper + 1e-9)


def test_a_simulated_csv_ingests_its_setpoint_as_attitude_thrust(tmp_path) -> None:
    path = simulate_log(
        SimulateRequest(output=tmp_path / "f8.csv", trajectory="figure8", duration_s=14.0)
    )
    motors = ingest_log(path, IngestOptions()).datasets[0]
    assert motors.control_kind == "motors"  # the default is unchanged
    ds = ingest_log(path, IngestOptions(controls="attitude_thrust")).datasets[0]
    assert ds.control_columns[:5] == ("u1", "qsp_w", "qsp_x", "qsp_y", "qsp_z")
    raw = pd.read_csv(path)
    logged = np.interp(ds.frame["t"], raw["t"] - raw["t"].iloc[0], raw["thrust_sp"])
    np.testing.assert_allclose(ds.frame["u1"], logged, atol=1e-9)
    assert ds.meta.controls.range[0] == [0.0, 1.0]
