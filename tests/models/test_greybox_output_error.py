"""`sysid.models.greybox._output_error`: the output-error refinement of the rotation (moment
offset, rate damping) on simulator flights whose logged motor commands carry a known bias,
and its standard errors on window scores correlated within a flight."""

from __future__ import annotations

import numpy as np
import pytest

from sysid.dataset import DERIVATIVE_COLUMNS, FlightDataset
from sysid.models import GreyBox, load_model, model_inputs
from sysid.models.base import FlightArrays
from sysid.models.greybox import motor_geometry
from sysid.models.greybox._output_error import (
    _rotation_blocks,
    _stage,
    _Windows,
    window_score_covariance,
    window_starts,
    within_flight_hac,
)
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
    np.testing.assert_array_equal(every.flight, np.repeat([0, 1, 2], [20, 10, 40]))
    some = _Windows.of(flights, 5, max_windows=7)
    assert some.n_windows == 7 and some.n_available == 70
    assert some.flight.tolist() == [0, 0, 1, 2, 2, 2, 2]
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


def ar1(rng: np.random.Generator, n: int, rho: float, width: int = 1) -> np.ndarray:
    """A stationary AR(1) series ``(n, width)`` with unit innovations."""
    x = np.empty((n, width))
    x[0] = rng.standard_normal(width) / np.sqrt(1.0 - rho**2)
    for t in range(1, n):
        x[t] = rho * x[t - 1] + rng.standard_normal(width)
    return x


def ar1_sum_variance(n: int, rho: float) -> float:
    """Variance of the sum of `n` consecutive values of `ar1`."""
    k = np.arange(1, n)
    return (n + 2.0 * np.sum((n - k) * rho**k)) / (1.0 - rho**2)


N_FLIGHTS, N_WINDOWS, RHO = 18, 50, 0.7  # NanoBench's training sets: 15-18 flights, 713-952 windows


def test_window_scores_correlated_in_time_get_their_long_run_variance() -> None:
    rng = np.random.default_rng(3)
    flight = np.repeat(np.arange(N_FLIGHTS), N_WINDOWS)
    truth = N_FLIGHTS * ar1_sum_variance(N_WINDOWS, RHO)  # flights are independent
    hac, full, per_window, bandwidths = [], [], [], []
    for _ in range(20):
        g = np.concatenate([ar1(rng, N_WINDOWS, RHO, 2) for _ in range(N_FLIGHTS)])
        g = g - g.mean(axis=0)  # at the optimum the scores sum to zero
        within, b = within_flight_hac(g, flight)
        meat, how = window_score_covariance(g, flight)
        assert how["bandwidth_windows"] == b and how["flights"] == N_FLIGHTS
        hac.append(np.diag(within))
        full.append(np.diag(meat))
        per_window.append(np.diag(g.T @ g))  # each window one cluster
        bandwidths.append(b)
        # both are covariances: symmetric, positive semi-definite, and S is never below H
        np.testing.assert_allclose(meat, meat.T)
        assert np.linalg.eigvalsh(within).min() >= 0.0
        assert np.linalg.eigvalsh(meat - within).min() >= -1e-9 * np.trace(within)
    ratio = np.sqrt(np.mean(hac, axis=0) / truth)  # standard errors, estimated over true
    assert np.all((ratio > 0.85) & (ratio < 1.05)), ratio  # Bartlett's bias is a few % low
    ratio = np.sqrt(np.mean(full, axis=0) / truth)  # the flights' scatter adds its noise
    assert np.all((ratio > 0.9) & (ratio < 1.2)), ratio
    assert np.all(np.sqrt(np.mean(per_window, axis=0) / truth) < 0.5)
    assert 10.0 < np.mean(bandwidths) < N_WINDOWS  # windows: follows the correlation


def test_a_trim_that_differs_from_flight_to_flight_counts_whole_flights() -> None:
    # scores = a constant per flight + white noise: every window of a flight correlated,
    # which a bandwidth of a few windows does not see, and the flights' scatter does
    rng = np.random.default_rng(7)
    flight = np.repeat(np.arange(N_FLIGHTS), N_WINDOWS)
    trim = 0.3  # the per-flight constant's spread, the windows' noise 1
    truth = N_FLIGHTS * (N_WINDOWS**2 * trim**2 + N_WINDOWS)
    hac, full = [], []
    for _ in range(20):
        g = trim * rng.standard_normal((N_FLIGHTS, 1, 2)) + rng.standard_normal(
            (N_FLIGHTS, N_WINDOWS, 2)
        )
        g = g.reshape(-1, 2)
        g = g - g.mean(axis=0)
        meat, how = window_score_covariance(g, flight)
        assert how["between"]
        hac.append(np.diag(within_flight_hac(g, flight)[0]))
        full.append(np.diag(meat))
    assert np.all(np.sqrt(np.mean(hac, axis=0) / truth) < 0.6)
    ratio = np.sqrt(np.mean(full, axis=0) / truth)
    assert np.all((ratio > 0.85) & (ratio < 1.15)), ratio


def test_white_window_scores_give_each_window_as_one_cluster() -> None:
    rng = np.random.default_rng(4)
    g = rng.standard_normal((900, 3))
    flight = np.repeat(np.arange(18), 50)
    within, b = within_flight_hac(g, flight)
    assert b < 3.0
    np.testing.assert_allclose(np.diag(within), np.diag(g.T @ g), rtol=0.1)
    np.testing.assert_allclose(within_flight_hac(g, flight, bandwidth=1.0)[0], g.T @ g)
    # one flight: nothing but H (a score sum over one flight is zero at the optimum)
    one = g - g.mean(axis=0)
    meat, how = window_score_covariance(one, np.zeros(900))
    np.testing.assert_array_equal(meat, within_flight_hac(one, np.zeros(900))[0])
    assert how["flights"] == 1 and not how["between"]


def test_windows_of_different_flights_are_never_crossed() -> None:
    rng = np.random.default_rng(5)
    a, b = ar1(rng, 40, 0.8, 2), ar1(rng, 30, 0.8, 2)
    b[0] = a[-1]  # the flights meet on equal scores: a cross-product would show
    labels = np.repeat(["a", "b"], [40, 30])
    both, _ = within_flight_hac(np.vstack([a, b]), labels, 8.0)
    alone = sum(within_flight_hac(x, np.zeros(len(x)), 8.0)[0] for x in (a, b))
    np.testing.assert_allclose(both, alone)
    # a flight's scores negated: every product within a flight is as it was
    c = ar1(rng, 50, 0.8, 2)
    g = np.vstack([a, b, c])
    labels = np.repeat([0, 1, 2], [40, 30, 50])
    flipped = np.where((labels == 1)[:, None], -g, g)
    np.testing.assert_allclose(
        window_score_covariance(flipped, labels, 8.0)[0], window_score_covariance(g, labels, 8.0)[0]
    )
    # flights of one window each: no window has a neighbour, whatever the bandwidth
    np.testing.assert_allclose(within_flight_hac(g, np.arange(len(g)))[0], g.T @ g)


def test_the_fit_standard_error_counts_a_slow_disturbance(fits) -> None:
    # A moment offset fitted on windows whose error is a slow AR(1) disturbance across the
    # windows of each flight: the standard error of the offset is that of the disturbance's
    # mean, which each window as one cluster puts at about half its size.
    _, output, _ = fits
    rng = np.random.default_rng(6)
    n_steps, flight = 10, np.repeat(np.arange(N_FLIGHTS), N_WINDOWS)
    slow = np.concatenate([ar1(rng, N_WINDOWS, RHO, 3) for _ in range(N_FLIGHTS)])
    errors = np.zeros((len(flight), n_steps, 6))
    errors[:, :, :3] = slow[:, None, :] + 0.1 * rng.standard_normal((len(flight), n_steps, 3))

    def run(q):
        e = errors.copy()
        e[:, :, :3] -= q.moment_offset
        return e

    _, fit, record = _stage(output.params_, _rotation_blocks()[:1], run, flight, 20)
    np.testing.assert_allclose(fit["x"], errors[:, :, :3].mean(axis=(0, 1)), atol=1e-6)
    truth = np.sqrt(N_FLIGHTS * ar1_sum_variance(N_WINDOWS, RHO)) / len(flight)
    ratio = fit["errors"]["moment_offset"] / truth
    assert np.all((ratio > 0.7) & (ratio < 1.3)), ratio
    assert record["stderr_bandwidth_windows"] > 10.0
