from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sysid.models import GreyBox
from sysid.sim import NoiseConfig, simulate
from sysid.sim.truth import greybox_parameters
from sysid.validate import (
    NaiveCV,
    ValidationError,
    attitude_error_rad,
    naive_cv,
    rollout_errors,
)
from sysid.validate.rollout import (
    STARTS_PER_FLIGHT,
    choose_online_force_s,
    online_force_at,
    window_starts,
)


def _flight(trajectory: str = "figure8", **overrides):
    """A noise-free simulated flight whose plant is exactly the 12-state model."""
    settings = {"duration_s": 10.0, "noise": NoiseConfig.zero(), "motor_lag": False, "seed": 1}
    settings.update(overrides)
    return simulate(trajectory=trajectory, **settings)


@pytest.fixture(scope="module")
def figure8():
    sim = _flight()
    return sim, GreyBox.from_params(**greybox_parameters(sim.params))


@pytest.fixture(scope="module")
def true_rollouts(figure8):
    sim, model = figure8
    return {
        integ: rollout_errors(model, [sim.truth], horizon_s=1.0, integrator=integ)
        for integ in ("euler", "rk4")
    }


class Unstable:
    """Deliberately unstable dynamics: s_dot = 50 s, no inputs."""

    name = "unstable"
    input_columns = ()

    def derivative(self, s, u):
        return 50.0 * np.asarray(s)


def _at(result, t_s: float) -> int:
    return int(np.argmin(np.abs(result.steps_s - t_s)))


def test_true_model_rollout_error_is_at_integration_error_level(figure8, true_rollouts):
    sim, _ = figure8
    euler, rk4 = true_rollouts["euler"], true_rollouts["rk4"]
    dt, horizon = euler.dt_s, euler.horizon_s
    assert horizon == pytest.approx(1.0)
    assert euler.diverged == rk4.diverged == 0
    # Forward Euler (seed eq. 11) has O(dt) global error: under a bounded acceleration a the
    # position error after T is about a T dt / 2; allow twice that.
    accel_max = np.linalg.norm(sim.truth.derivatives()[:, 3:6], axis=1).max()
    bound_m = accel_max * horizon * dt
    end = len(euler.steps_s) - 1
    assert euler.pos_err_m[end] < min(bound_m, 0.02)
    assert rk4.pos_err_m[end] < 1e-3
    assert rk4.pos_err_m[end] < euler.pos_err_m[end] / 5
    assert rk4.att_err_rad[end] < euler.att_err_rad[end] / 3
    for result in (euler, rk4):
        for curve in (result.pos_err_m, result.vel_err_m_s, result.att_err_rad):
            a, b, c = (curve[_at(result, t)] for t in (0.1, 0.5, 1.0))
            assert a < b < c


def test_euler_rollout_error_halves_with_the_step(figure8, true_rollouts):
    coarse = _flight(rate_hz=50.0)
    at_50 = rollout_errors(
        GreyBox.from_params(**greybox_parameters(coarse.params)), [coarse.truth], integrator="euler"
    )
    ratio = at_50.pos_err_m[-1] / true_rollouts["euler"].pos_err_m[-1]
    assert 1.6 < ratio < 2.4


def test_naive_cv_is_much_worse_than_the_true_model_on_a_curved_path(true_rollouts, figure8):
    sim, _ = figure8
    cv = rollout_errors(naive_cv, [sim.truth], horizon_s=1.0)
    true = true_rollouts["euler"]
    assert cv.starts == true.starts
    assert cv.model == "naive-cv"
    assert cv.pos_err_m[-1] > 0.1
    assert cv.pos_err_m[-1] > 20 * true.pos_err_m[-1]
    assert cv.att_err_rad[-1] > 10 * true.att_err_rad[-1]


def test_naive_cv_advances_position_by_velocity_and_holds_the_rest():
    rng = np.random.default_rng(3)
    s = rng.normal(size=(5, 12))
    d = NaiveCV().derivative(s, np.zeros((5, 0)))
    np.testing.assert_array_equal(d[:, 0:3], s[:, 3:6])
    np.testing.assert_array_equal(d[:, 3:], 0.0)
    a, b = naive_cv.jacobians(s, np.zeros((5, 0)))
    assert a.shape == (5, 12, 12) and b.shape == (5, 12, 0)


def test_unstable_model_is_counted_as_diverged_and_outputs_stay_finite(figure8):
    sim, _ = figure8
    result = rollout_errors(Unstable(), [sim.truth], horizon_s=1.0, integrator="rk4")
    assert result.diverged == result.starts > 0
    assert result.alive[-1] == 0
    for curve in (result.pos_err_m, result.vel_err_m_s, result.att_err_rad, result.rate_err_rad_s):
        assert np.isfinite(curve).all()
    # Steps after every window diverged report the bounds.
    assert result.pos_err_m[-1] == 100.0 and result.att_err_rad[-1] == pytest.approx(math.pi)
    out = result.to_dict()
    assert out["diverged"] == result.starts and len(out["steps"]) == 100


def test_diverged_windows_leave_the_means_from_the_step_they_diverge(figure8):
    sim, _ = figure8
    bound = 0.05
    result = rollout_errors(naive_cv, [sim.truth], horizon_s=1.0, divergence={"pos_m": bound})
    assert 0 < result.diverged < result.starts
    assert np.all(np.diff(result.alive) <= 0)
    assert result.diverged == result.starts - result.alive[-1]
    live = result.alive > 0
    # Every window still in a mean is within the bound at that step.
    assert np.all(result.pos_err_m[live] <= bound)
    free = rollout_errors(naive_cv, [sim.truth], horizon_s=1.0)
    assert free.diverged == 0
    assert free.pos_err_m[-1] > result.pos_err_m[-1]


def test_rollout_uses_the_model_input_lag():
    sim = _flight("circle", motor_lag=True, duration_s=6.0)
    lagged = GreyBox.from_params(**greybox_parameters(sim.params))
    assert np.any(lagged.input_lag_s_ > 0)
    no_lag = GreyBox.from_params(**greybox_parameters(sim.params))
    no_lag.params_ = no_lag.params_.replace(input_lag_s=np.zeros_like(lagged.input_lag_s_))
    with_lag = rollout_errors(lagged, [sim.truth], horizon_s=0.5, integrator="rk4")
    without = rollout_errors(no_lag, [sim.truth], horizon_s=0.5, integrator="rk4")
    assert with_lag.pos_err_m[-1] < without.pos_err_m[-1] / 3


def test_default_stride_gives_between_100_and_200_starts_per_flight():
    for n in (250, 1001, 6000, 60_001):
        starts = window_starts(n, 100)
        assert STARTS_PER_FLIGHT // 2 <= len(starts) <= STARTS_PER_FLIGHT
        assert starts[-1] + 100 <= n - 1
    assert len(window_starts(120, 100)) == 20  # short flight: every possible start
    assert len(window_starts(100, 100)) == 0
    np.testing.assert_array_equal(window_starts(30, 10, stride=7), [0, 7, 14])
    assert len(window_starts(1001, 100, stride=1, max_starts=50)) == 50


def test_windows_of_several_flights_are_pooled(figure8):
    sim, model = figure8
    one = rollout_errors(naive_cv, [sim.truth], horizon_s=0.5)
    two = rollout_errors(naive_cv, [sim.truth, sim.truth], horizon_s=0.5)
    assert two.starts == 2 * one.starts
    np.testing.assert_allclose(two.pos_err_m, one.pos_err_m)


def test_attitude_error_is_the_rotation_angle_not_an_euler_difference():
    eps = 1e-3
    across_wrap = attitude_error_rad(
        np.array([[0.0, 0.0, math.pi - eps]]), np.array([[0.0, 0.0, -math.pi + eps]])
    )
    assert across_wrap[0] == pytest.approx(2 * eps, rel=1e-6)
    rng = np.random.default_rng(7)
    a = rng.uniform(-1.2, 1.2, size=(50, 3))
    b = rng.uniform(-1.2, 1.2, size=(50, 3))
    ra = Rotation.from_euler("ZYX", a[:, ::-1])
    rb = Rotation.from_euler("ZYX", b[:, ::-1])
    expected = (ra.inv() * rb).magnitude()
    np.testing.assert_allclose(attitude_error_rad(a, b), expected, atol=1e-9)


def test_rollout_options_are_checked(figure8):
    sim, model = figure8
    with pytest.raises(ValidationError, match="unknown integrator 'rk45'"):
        rollout_errors(model, [sim.truth], integrator="rk45")
    with pytest.raises(ValidationError, match="longer than every flight"):
        rollout_errors(model, [sim.truth], horizon_s=20.0)
    with pytest.raises(ValidationError, match="positive number of seconds"):
        rollout_errors(model, [sim.truth], horizon_s=0.0)
    with pytest.raises(ValidationError, match="unknown divergence bound"):
        rollout_errors(model, [sim.truth], divergence={"pos": 1.0})


def test_flights_with_different_steps_are_refused(figure8):
    sim, model = figure8
    other = _flight("circle", rate_hz=50.0, duration_s=3.0)
    with pytest.raises(ValidationError, match="different time steps"):
        rollout_errors(model, [sim.truth, other.truth])


def test_attitude_error_uses_the_dataset_quaternion_convention():
    # sysid.frames.euler_to_quat (ZYX, R = Rz Ry Rx, scalar first) is the closed form that
    # rollout.py had of its own, up to the sign of each quaternion.
    from sysid.frames import euler_to_quat

    rng = np.random.default_rng(3)
    rpy = rng.uniform(-3.0, 3.0, size=(200, 3)) * np.array([1.0, 0.5, 1.0])
    half = 0.5 * rpy
    cr, cp, cy = np.cos(half).T
    sr, sp, sy = np.sin(half).T
    closed = np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=1,
    )
    q = euler_to_quat(rpy)
    sign = np.sign(np.sum(q * closed, axis=1))[:, None]
    np.testing.assert_allclose(q, sign * closed, atol=1e-12)
    # a known answer: nose up by 0.3 rad against level is 0.3 rad, whatever the heading
    assert attitude_error_rad(np.array([[0.0, 0.3, 1.0]]), np.array([[0.0, 0.0, 1.0]]))[
        0
    ] == pytest.approx(0.3)


def test_rollout_result_gives_the_typed_curve(figure8, true_rollouts):
    result = true_rollouts["rk4"]
    curve = result.curve()
    assert curve.to_json() == result.to_dict()
    assert curve.at(0.5) == pytest.approx(float(result.pos_err_m[_at(result, 0.5)]))


class Biased:
    """A model whose linear acceleration is off by a constant (a thrust map a little off)."""

    def __init__(self, model, bias_m_s2):
        self.model, self.bias = model, np.asarray(bias_m_s2, dtype=float)
        self.name, self.input_columns = "biased", model.input_columns

    def derivative(self, s, u):
        d = np.array(self.model.derivative(s, u), dtype=float)
        d[:, 3:6] += self.bias
        return d


def test_the_online_force_takes_up_what_the_model_misses(figure8, true_rollouts):
    sim, model = figure8
    biased = Biased(model, [0.5, -0.3, 0.2])
    plain = rollout_errors(biased, [sim.truth], horizon_s=1.0, integrator="rk4")
    online = rollout_errors(
        biased, [sim.truth], horizon_s=1.0, integrator="rk4", online_force_s=0.1
    )
    assert plain.pos_err_m[-1] > 0.2  # 0.5 |bias| t^2 is 0.31 m; windows at t = 0 see nothing
    assert online.pos_err_m[-1] < 0.05 * plain.pos_err_m[-1]
    assert online.starts == plain.starts
    # 0 is the model alone, exactly
    same = rollout_errors(model, [sim.truth], horizon_s=1.0, integrator="rk4", online_force_s=0)
    np.testing.assert_array_equal(same.pos_err_m, true_rollouts["rk4"].pos_err_m)
    # chosen on the flights given: some length for the biased model, the errors beside it
    best_s, errors = choose_online_force_s(biased, [sim.truth], horizon_s=1.0, integrator="rk4")
    assert best_s > 0 and errors[best_s] < 0.1 * errors[0.0]


def _changed_after(ds, row: int):
    """`ds` with every state and input column changed after `row`."""
    from sysid.dataset import STATE_COLUMNS, FlightDataset

    frame = ds.frame.copy()
    columns = [*STATE_COLUMNS, *ds.meta.controls.columns]
    frame.loc[row + 1 :, columns] = frame.loc[row + 1 :, columns].to_numpy() * 1.5 + 0.3
    return FlightDataset(frame, ds.meta)


def test_the_online_force_reads_no_sample_after_the_window_start(figure8):
    sim, model = figure8
    rows = np.array([50, 300, 700])
    for row in rows:
        later = _changed_after(sim.truth, int(row))
        before = online_force_at(model, sim.truth, [row], 0.1)
        np.testing.assert_array_equal(before, online_force_at(model, later, [row], 0.1))
        # and the row after it sees the change: the test would catch a shifted stretch
        shifted = online_force_at(model, later, [row + 2], 0.1)
        assert not np.allclose(shifted, online_force_at(model, sim.truth, [row + 2], 0.1))
    # the first row has nothing before it: no force
    np.testing.assert_array_equal(online_force_at(model, sim.truth, [0], 0.1), np.zeros((1, 3)))


def test_the_online_force_never_reads_the_flight_before(figure8):
    from sysid.dataset import FlightDataset

    sim, model = figure8
    biased = Biased(model, [0.5, -0.3, 0.2])
    # a flight too short for a window, stacked before: every window is the second flight's,
    # and its first windows must not average the first flight's last rows
    short = FlightDataset(_changed_after(sim.truth, -1).frame.iloc[:40].copy(), sim.truth.meta)
    settings = {"horizon_s": 0.5, "integrator": "rk4", "online_force_s": 0.2}
    alone = rollout_errors(biased, [sim.truth], **settings)
    stacked = rollout_errors(biased, [short, sim.truth], **settings)
    assert stacked.starts == alone.starts
    np.testing.assert_allclose(stacked.pos_err_m, alone.pos_err_m, rtol=1e-9)


def test_validate_scores_the_fitted_models_with_the_online_force(figure8):
    from sysid.validate import validate_metrics

    sim, model = figure8
    biased = Biased(model, [0.5, -0.3, 0.2])
    plain = validate_metrics([biased], [sim.truth], horizon_s=0.5, integrator="rk4")
    online = validate_metrics(
        [biased], [sim.truth], horizon_s=0.5, integrator="rk4", online_force_s=0.1
    )
    for key in ("accel", "pos_m"):
        get = (
            (lambda m: m.models["biased"].one_step_rmse["accel"])
            if key == "accel"
            else (lambda m: m.models["biased"].rollout.at(0.5, "pos_err_m"))
        )
        assert get(online) < 0.2 * get(plain), key
    # the baselines stay as defined, and the file says what was done
    assert online.models["naive-cv"].to_json() == plain.models["naive-cv"].to_json()
    assert online.to_json()["online_force_s"] == 0.1 and "online_force_s" not in plain.to_json()
    assert online.models["biased"].online_force_s == 0.1
    assert type(online).from_json(online.to_json()).online_force_s == 0.1
    with pytest.raises(ValidationError, match="adapt-s"):
        validate_metrics([biased], [sim.truth], adapt_s=2.0, online_force_s=0.1)


def test_validate_scores_each_model_with_the_length_its_fit_chose(figure8):
    from sysid.validate import validate_metrics

    sim, model = figure8
    biased = Biased(model, [0.5, -0.3, 0.2])
    settings = {"horizon_s": 0.5, "integrator": "rk4"}
    given = validate_metrics([biased], [sim.truth], online_force_s=0.1, **settings)
    biased.online_force_ = {"length_s": 0.1, "chosen_on": "training flights"}
    own = validate_metrics([biased], [sim.truth], **settings)
    alone = validate_metrics([biased], [sim.truth], online_force_s=0, **settings)
    assert own.models["biased"].to_json() == given.models["biased"].to_json()
    assert own.models["biased"].online_force_s == 0.1 and "online_force_s" not in own.to_json()
    assert alone.models["biased"].online_force_s == 0 and alone.to_json()["online_force_s"] == 0
    at = lambda m: m.models["biased"].rollout.at(0.5, "pos_err_m")  # noqa: E731
    assert at(own) < 0.2 * at(alone)
    # the baselines are scored as defined whatever the models carry
    assert own.models["naive-cv"].online_force_s is None
    assert own.models["naive-cv"].to_json() == alone.models["naive-cv"].to_json()
    # adapting replaces the model's own force; a given length beside it is refused
    adapted = validate_metrics([biased], [sim.truth], adapt_s=2.0, **settings)
    assert adapted.models["biased"].online_force_s is None


def test_the_online_force_is_chosen_over_flights_of_different_rates(figure8):
    from sysid.validate.rollout import online_force_record

    sim, model = figure8
    biased = Biased(model, [0.5, -0.3, 0.2])
    slow = _flight(rate_hz=50, seed=2).truth
    settings = {"horizon_s": 0.5, "integrator": "rk4"}
    pooled, errors = choose_online_force_s(biased, [sim.truth, slow], **settings)
    # each rate's windows count: the pooled error lies between the two rates' own
    for c in (0.0, pooled):
        own = [choose_online_force_s(biased, [f], **settings)[1][c] for f in (sim.truth, slow)]
        assert min(own) <= errors[c] <= max(own)
    assert pooled > 0 and errors[pooled] < 0.2 * errors[0.0]
    record = online_force_record(biased, [sim.truth, slow])
    assert record["length_s"] == pooled and "not_chosen" not in record
    # flights all shorter than the horizon: no choice, said so, the model alone
    short = online_force_record(biased, [_flight(duration_s=0.3).truth])
    assert short["length_s"] == 0.0 and "0.5 s window" in short["not_chosen"]


def test_an_online_force_record_of_a_model_that_always_diverges_is_valid_json(figure8):
    import json

    from sysid.validate.rollout import online_force_record

    sim, _ = figure8
    record = online_force_record(Unstable(), [sim.truth])
    assert set(record["pos_err_m"].values()) == {None}  # every window diverged: no infinity
    json.dumps(record, allow_nan=False)  # as model.json is written
