"""Signals and helpers shared by the derivative tests (``tests/prep/test_derivatives_*.py``)."""

from __future__ import annotations

import numpy as np

from sysid.prep.derivatives import (
    DERIVATIVE_METHODS,
)

DT_S = 0.01  # 100 Hz, the usual resampling rate


ALL_METHODS = tuple(DERIVATIVE_METHODS)


def sines(n_samples: int, freqs_hz: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Unit sines ``(n, c)`` of the given frequencies and their exact derivatives."""
    t_s = np.arange(n_samples)[:, None] * DT_S
    omega = 2.0 * np.pi * np.asarray(freqs_hz)
    return np.sin(omega * t_s), omega * np.cos(omega * t_s)


def white_jerk_track(
    n_samples: int, jerk_psd: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Position and velocity ``(n,)`` of the exactly discretised white-jerk model."""
    transition = np.array([[1.0, DT_S, DT_S**2 / 2], [0.0, 1.0, DT_S], [0.0, 0.0, 1.0]])
    d = DT_S
    process = jerk_psd * np.array(
        [[d**5 / 20, d**4 / 8, d**3 / 6], [d**4 / 8, d**3 / 3, d**2 / 2], [d**3 / 6, d**2 / 2, d]]
    )
    kicks = rng.standard_normal((n_samples, 3)) @ np.linalg.cholesky(process).T
    state = np.zeros(3)
    track = np.empty((n_samples, 3))
    for k in range(n_samples):
        state = transition @ state + kicks[k]
        track[k] = state
    return track[:, 0], track[:, 1]


def rmse(estimate: np.ndarray, truth: np.ndarray) -> float:
    return float(np.sqrt(np.nanmean((estimate - truth) ** 2)))
