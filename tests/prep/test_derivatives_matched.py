"""`sysid.prep.derivatives.matched`: a dataset's differentiator replayed on a prediction."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import FIXTURES
from scipy.integrate import cumulative_trapezoid

from sysid.ingest import IngestOptions, ingest_log
from sysid.prep.derivatives import differentiate, replay_differentiator, target_response

DT_S = 0.01


def _noisy_rates(n: int = 3000, seed: int = 0) -> np.ndarray:
    """Three channels of a band-limited signal plus white noise, like logged body rates."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * DT_S
    clean = np.column_stack([np.sin(2.0 * t), 0.5 * np.sin(5.0 * t + 1.0), 0.1 * t])
    return clean + 0.02 * rng.normal(size=(n, 3))


@pytest.mark.parametrize(
    ("method", "options"),
    [("rts", {}), ("savgol", {"window_s": 0.11}), ("fd", {}), ("central", {})],
)
def test_the_kernel_matches_the_differentiator_where_it_has_settled(method, options) -> None:
    settings = differentiate(_noisy_rates(), DT_S, method, **options).settings
    response = target_response(settings, [0, 1, 2], 3000, DT_S)
    x = np.random.default_rng(1).normal(size=(3000, 3))
    replayed = replay_differentiator(settings, [0, 1, 2])
    exact = replayed.differentiate(cumulative_trapezoid(x, dx=DT_S, axis=0, initial=0), DT_S)
    seen = response(x)
    ok = response.settled & np.isfinite(exact.derivative)
    assert ok.sum(axis=0).min() > 500
    error = np.abs(seen - exact.derivative)[ok].max() / exact.derivative[ok].std()
    assert error < 3e-3


def test_a_smoother_attenuates_fast_content_and_passes_slow_content() -> None:
    settings = differentiate(_noisy_rates(), DT_S, "rts").settings
    response = target_response(settings, [0], 3000, DT_S)
    assert response.kernel.sum() == pytest.approx(1.0, abs=1e-3)
    t = np.arange(3000) * DT_S
    rows = response.settled[:, 0]
    slow, fast = np.sin(2 * np.pi * 0.2 * t), np.sin(2 * np.pi * 20.0 * t)
    assert np.abs(response(slow[:, None])[rows, 0] - slow[rows]).max() < 0.01
    assert np.abs(response(fast[:, None])[rows, 0]).max() < 0.1


@pytest.mark.parametrize(
    "settings", [None, {"method": "exact"}, {"method": "truth"}, {"method": "rts"}]
)
def test_exact_or_unknown_targets_have_no_response(settings) -> None:
    assert target_response(settings, [0, 1, 2], 1000, DT_S) is None


def test_the_replay_remakes_an_ingested_flights_body_rate_targets() -> None:
    """The settings ingest records, replayed on the rate channels (9-11 of the 12 states),
    give the dataset's own angular-acceleration targets."""
    (ds,) = ingest_log(FIXTURES / "circle.csv", IngestOptions(rate_hz=100.0)).datasets
    replayed = replay_differentiator(ds.meta.derivative, [9, 10, 11])
    remade = replayed.differentiate(ds.states()[:, 9:12], ds.dt_s).derivative
    np.testing.assert_allclose(remade, ds.derivatives()[:, 9:12], rtol=1e-9, atol=1e-9)


def test_a_flight_shorter_than_its_kernel_has_no_settled_row() -> None:
    settings = differentiate(_noisy_rates(), DT_S, "rts").settings
    long = target_response(settings, [2], 3000, DT_S)
    short_rows = 2 * (len(long.kernel) - 1) // 2
    short = target_response(settings, [2], short_rows, DT_S)
    assert not short.settled.any()
