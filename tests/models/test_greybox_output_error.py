"""`sysid.models.greybox._output_error`: the output-error refinement of the rotation (moment
offset, rate damping) on simulator flights whose logged motor commands carry a known bias."""

from __future__ import annotations

import numpy as np
import pytest

from sysid.dataset import DERIVATIVE_COLUMNS, FlightDataset
from sysid.models import GreyBox, load_model, model_inputs
from sysid.models.base import FlightArrays
from sysid.models.greybox import motor_geometry
from sysid.models.greybox._output_error import _Windows, window_starts
from sysid.sim import BatteryConfig, SimConfig, simulate
from sysid.validate.rollout import rollout_errors
from sysid.vehicles import load_vehicle


def command_bias() -> np.ndarray:
    """A zero-sum change of the logged commands (normalised units) along the roll and pitch
    arms of the simulator's vehicle: miscalibrated motors, whose moment no equation-error
    grey-box (no offset term) can explain."""
    arms = motor_geometry(load_vehicle(SimConfig().vehicle))
    pattern = arms[0] / np.abs(arms[0]).max() + arms[1] / np.abs(arms[1]).max()
    return 0.015 * (pattern - pattern.mean())


COMMAND_BIAS = command_bias()


def biased(seed: int) -> FlightDataset:
    """A simulator flight (exact derivatives as targets) whose logged commands are shifted by
    `COMMAND_BIAS` of the declared range: the model sees a constant moment it must learn."""
    cfg = SimConfig(
        trajectory="random_waypoints",
        trajectory_params={"segment_s": 1.5, "half_width_m": 1.5},
        duration_s=20.0,
        seed=seed,
        battery=BatteryConfig(enabled=False),
        controller_rate_hz=100.0,
    )
    result = simulate(cfg)
    frame = result.dataset.frame.copy()
    for name in DERIVATIVE_COLUMNS:
        frame[name] = result.truth.frame[name].to_numpy()
    lo, hi = result.dataset.meta.controls.range
    for j, col in enumerate(result.dataset.meta.controls.columns):
        frame[col] = frame[col] + COMMAND_BIAS[j] * (hi - lo)
    return FlightDataset(frame, result.dataset.meta)


@pytest.fixture(scope="module")
def fits() -> tuple[GreyBox, GreyBox, FlightDataset]:
    train = [biased(seed) for seed in (1, 2)]
    equation = GreyBox(thrust_map="polynomial", objective="equation").fit(train)
    output = GreyBox(thrust_map="polynomial", objective="output").fit(train)
    return equation, output, biased(3)


def test_window_starts_are_disjoint_and_skip_left_out_rows() -> None:
    keep = np.ones(30, dtype=bool)
    keep[12] = False
    assert window_starts(keep, 5).tolist() == [0, 5, 13, 18, 23]


def test_the_window_budget_spreads_over_every_flight() -> None:
    def flight(n: int, offset: float) -> FlightArrays:
        states = offset + np.arange(n, dtype=float)[:, None] * np.ones((1, 12))
        keep = np.ones(n, dtype=bool)
        return FlightArrays("f", 0.01, states, np.zeros((n, 4)), states, keep)

    flights = [flight(101, 0.0), flight(51, 1000.0), flight(201, 2000.0)]  # 20, 10, 40 windows
    every = _Windows.of(flights, 5, max_windows=1000)
    assert every.n_windows == every.n_available == 70
    # under the budget: every flight's windows as window_starts finds them, rows and log alike
    for f, rows in zip(flights, every.rows, strict=True):
        np.testing.assert_array_equal(rows[0], window_starts(f.keep, 5))
        np.testing.assert_array_equal(rows, rows[0] + np.arange(6)[:, None])
    np.testing.assert_array_equal(
        every.logged,
        np.concatenate([f.states[r] for f, r in zip(flights, every.rows, strict=True)], axis=1),
    )
    some = _Windows.of(flights, 5, max_windows=7)
    assert some.n_windows == 7 and some.n_available == 70
    firsts = some.logged[0, :, 0]
    assert [int(np.sum((firsts >= a) & (firsts < a + 1000))) for a in (0, 1000, 2000)] == [2, 1, 4]
    # each kept window is the logged rows from its start, as without the budget
    np.testing.assert_array_equal(
        some.logged[:, :, 0] - firsts, np.arange(6.0)[:, None] + 0 * firsts
    )
    assert _Windows.of([flight(4, 0.0)], 5, max_windows=7) is None


def test_output_error_learns_the_moment_the_commands_miss(fits) -> None:
    equation, output, held_out = fits
    # the constant moment the bias hides: what the equation-error model predicts from the
    # biased commands, less what it predicts from the true ones, on the held-out flight
    s = held_out.states()
    u = model_inputs(equation, held_out)
    shift = np.zeros_like(u)
    shift[:, :4] = COMMAND_BIAS
    hidden = np.mean(
        equation.derivative(s, u - shift)[:, 9:12] - equation.derivative(s, u)[:, 9:12], axis=0
    )
    assert np.abs(hidden[:2]).max() > 0.3  # rad/s^2: the bias matters
    err = np.abs(output.moment_offset_ - hidden)
    assert np.all(err[:2] < 0.25 * np.abs(hidden[:2]).max()), (output.moment_offset_, hidden)
    assert np.all(output.rate_damping_per_s_ >= 0.0) and output.rate_damping_per_s_[2] == 0.0
    record = output.identification_["objective"]
    assert record["objective"] == "output error" and record["fitted"]["windows"] > 10
    assert record["fitted"]["windows_available"] == record["fitted"]["windows"]
    assert equation.identification_["objective"]["objective"] == "equation error"
    assert np.all(np.isfinite(output.stderr_["moment_offset"]))
    # and it predicts the held-out flight's rotation better half a second ahead
    scores = [
        rollout_errors(m, [held_out], horizon_s=0.5, integrator="rk4") for m in (equation, output)
    ]
    assert scores[1].att_err_rad[-1] < 0.9 * scores[0].att_err_rad[-1]
    assert scores[1].pos_err_m[-1] < scores[0].pos_err_m[-1]


def test_moment_offset_and_damping_survive_save_and_load(fits, tmp_path) -> None:
    _, output, held_out = fits
    output.save(tmp_path / "m")
    loaded = load_model(tmp_path / "m")
    np.testing.assert_allclose(loaded.moment_offset_, output.moment_offset_)
    np.testing.assert_allclose(loaded.rate_damping_per_s_, output.rate_damping_per_s_)
    s, u = held_out.states()[:50], model_inputs(output, held_out)[:50]
    np.testing.assert_allclose(loaded.derivative(s, u), output.derivative(s, u))
    # the row form and the Jacobians carry the two terms too
    np.testing.assert_allclose(output.derivative_one(s[7], u[7]), output.derivative(s, u)[7])
    a, _ = output.jacobians(s[:1], u[:1])
    step = 1e-6
    for k in range(9, 12):
        hi, lo = s[:1].copy(), s[:1].copy()
        hi[0, k] += step
        lo[0, k] -= step
        numeric = (output.derivative(hi, u[:1]) - output.derivative(lo, u[:1]))[0] / (2 * step)
        np.testing.assert_allclose(a[0, :, k], numeric, atol=1e-5)
    # hover holds still: the moment offset cancelled by the commands
    hover = output.hover_input()
    assert np.abs(output.derivative(np.zeros((1, 12)), hover[None, :])[0, 9:12]).max() < 1e-6
