"""The excitation score: low at hover, high on the axes a manoeuvre drives, cheap to compute."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sysid.dataset import FlightDataset
from sysid.prep.excitation import (
    EXCITED_FLOOR,
    excitation_timeline,
    excited_spans,
    regressor,
)
from sysid.sim import NoiseConfig, simulate
from sysid.vehicles import load_vehicle

GENERIC_X = load_vehicle("generic_x").to_dict()
MOTORS = {"kind": "motors", "columns": ["m1", "m2", "m3", "m4"], "range": [[0.0, 1.0]] * 4}


def hover_then_figure8(rate_hz: float = 100.0) -> FlightDataset:
    """10 s of hover, then 12 s of a brisk figure eight at constant yaw, as one flight."""
    hover = simulate(trajectory="hover", duration_s=10.0, noise=NoiseConfig(), seed=1,
                     rate_hz=rate_hz).dataset  # fmt: skip
    eight = simulate(
        trajectory="figure8", trajectory_params={"size_m": (1.0, 0.5), "period_s": 4.0},
        duration_s=12.0, noise=NoiseConfig(), seed=2, rate_hz=rate_hz,
    ).dataset  # fmt: skip
    a, b = hover.frame, eight.frame.copy()
    b["t"] += a["t"].iloc[-1] + 1.0 / rate_hz
    return FlightDataset(pd.concat([a, b], ignore_index=True), hover.meta)


def _timeline(ds: FlightDataset):
    columns = {c: ds.frame[c].to_numpy() for c in ds.frame.columns}
    phi, axes, description = regressor(columns, ds.meta.controls.to_json(), GENERIC_X)
    return excitation_timeline(ds.frame["t"].to_numpy(), phi, axes, description)


@pytest.fixture(scope="module")
def flight() -> FlightDataset:
    return hover_then_figure8()


def test_hover_windows_score_low_and_figure_eight_windows_high(flight):
    tl = _timeline(flight)
    assert tl.axes == ("thrust", "roll", "pitch", "yaw")
    hover = tl.t_start_s + tl.window_s <= 10.0
    eight = tl.t_start_s >= 12.0  # past the figure eight's ramp-up
    roll = tl.axes.index("roll")
    assert (tl.scores[hover] < EXCITED_FLOOR).all()
    assert not tl.excited[hover].any()
    # The figure eight swings side to side (y at twice the rate of x): roll and thrust work.
    assert tl.excited[eight][:, roll].all()
    assert np.median(tl.scores[eight][:, roll]) > 10 * tl.scores[hover][:, roll].max()
    assert tl.excited[eight][:, tl.axes.index("thrust")].mean() > 0.5


def test_a_roll_doublet_excites_roll_and_leaves_yaw_and_thrust_unexcited():
    # Per-motor commands about hover with a roll pattern only (-y of generic_x's motors).
    rng = np.random.default_rng(0)
    t = np.arange(0, 10, 0.01)
    pattern = -np.sign(np.asarray(GENERIC_X["motor_positions_m"])[:, 1])
    doublet = np.where((t > 5) & (t < 7), 0.03 * np.sign(np.sin(2 * np.pi * t)), 0.0)
    c = 0.6 + doublet[:, None] * pattern[None, :] + 1e-4 * rng.normal(size=(len(t), 4))
    columns = {f"m{i + 1}": c[:, i] for i in range(4)}
    tl = excitation_timeline(t, *regressor(columns, MOTORS, GENERIC_X))
    during = (tl.t_start_s >= 5) & (tl.t_start_s + tl.window_s <= 7)
    excited = dict(zip(tl.axes, tl.excited[during].T, strict=True))
    assert excited["roll"].all()
    assert not excited["yaw"].any() and not excited["pitch"].any()
    assert not excited["thrust"].any()
    assert not tl.excited[tl.t_start_s + tl.window_s <= 5].any()


def test_window_scores_match_a_direct_least_squares_computation(flight):
    tl = _timeline(flight)
    columns = {c: flight.frame[c].to_numpy() for c in flight.frame.columns}
    phi, _, _ = regressor(columns, flight.meta.controls.to_json(), GENERIC_X)
    for k in (0, 7, len(tl.start_index) - 1):
        lo = tl.start_index[k]
        x = phi[lo : lo + tl.window_samples]
        x = x - x.mean(axis=0)
        sv = np.linalg.svd(x / np.sqrt(len(x)), compute_uv=False)
        np.testing.assert_allclose(tl.singular_values[k], sv, rtol=1e-5, atol=1e-9)
        # The part of each column that least squares on the other columns leaves.
        for j in range(x.shape[1]):
            others = np.delete(x, j, axis=1)
            residual = x[:, j] - others @ np.linalg.lstsq(others, x[:, j], rcond=None)[0]
            rms = np.sqrt(np.mean(residual**2))
            np.testing.assert_allclose(tl.scores[k, j], rms, rtol=1e-3, atol=2e-6)  # ridge


def test_the_score_does_not_depend_on_the_command_unit(flight):
    columns = {c: flight.frame[c].to_numpy() for c in flight.frame.columns}
    pwm = {c: 1000.0 + 1000.0 * v for c, v in columns.items() if c.startswith("m")}
    in_pwm = {**MOTORS, "range": [1000.0, 2000.0]}
    t = flight.frame["t"].to_numpy()
    a = excitation_timeline(t, *regressor(columns, MOTORS, GENERIC_X))
    b = excitation_timeline(t, *regressor(pwm, in_pwm, GENERIC_X))
    np.testing.assert_allclose(a.scores, b.scores, rtol=1e-6, atol=1e-9)


def test_no_controls_no_score_and_no_geometry_one_axis_per_motor(flight):
    columns = {c: flight.frame[c].to_numpy() for c in flight.frame.columns}
    assert regressor(columns, {"kind": "none", "columns": []}) is None
    phi, axes, _ = regressor(columns, MOTORS, None)
    assert axes == ("m1", "m2", "m3", "m4") and phi.shape == (len(flight.frame), 4)


def test_wrench_commands_are_normalised_by_their_declared_range():
    t = np.arange(0, 6, 0.01)
    u = {"u1": np.full_like(t, 0.5), "u2": 0.02 * np.sin(3 * t), "u3": 0 * t, "u4": 0 * t}
    controls = {"kind": "wrench_normalised", "columns": ["u1", "u2", "u3", "u4"],
                "range": [[0, 1], [-1, 1], [-1, 1], [-1, 1]]}  # fmt: skip
    tl = excitation_timeline(t, *regressor(u, controls))
    # A sine of amplitude 0.02 in [-1, 1]: RMS 0.02 / sqrt(2) / 2 of the range.
    np.testing.assert_allclose(np.median(tl.scores[:, 1]), 0.02 / np.sqrt(2) / 2, rtol=0.1)
    assert not tl.excited[:, [0, 2, 3]].any()


def test_excited_spans_keep_runs_of_excited_windows_and_drop_short_ones():
    t = np.arange(0, 20, 0.01)
    c = np.full((len(t), 4), 0.6)
    moving = (t >= 8) & (t < 14)
    c[moving] += 0.05 * np.sin(2 * np.pi * t[moving])[:, None] * np.array([1, 1, 1, 1])
    blip = (t >= 17) & (t < 17.3)
    c[blip] += 0.01
    columns = {f"m{i + 1}": c[:, i] for i in range(4)}
    tl = excitation_timeline(t, *regressor(columns, MOTORS, GENERIC_X))
    spans = excited_spans(tl, len(t), 0.01)
    assert len(spans) >= 1
    lo, hi = spans[0]
    assert 6.0 <= t[lo] <= 8.0 and 14.0 <= t[hi - 1] <= 16.0
    assert all(t[hi - 1] - t[lo] >= 2.0 - 0.01 for lo, hi in spans)
