"""The rts smoother on whole simulated flights, against the simulator's truth: accelerations
from noisy velocities, with the simulator's white noise and with coloured noise like that of a
motion-capture system's velocities."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from sysid.prep.derivatives import differentiate
from sysid.sim import NoiseConfig, simulate

DURATION_S = 30.0
# Samples left out at each end (1 s at 100 Hz): the comparison is on the interior.
EDGE_SAMPLES = 100
VELOCITY = slice(3, 6)  # vx vy vz in FlightDataset.states()
ACCELERATIONS = ["d_vx", "d_vy", "d_vz"]


def flight(noise: NoiseConfig | None = None, **options) -> tuple[np.ndarray, np.ndarray, float]:
    """Logged states ``(n, 12)``, true accelerations ``(n, 3)`` and the step (s) of a flight."""
    extra = {} if noise is None else {"noise": noise}
    result = simulate(duration_s=DURATION_S, seed=1, **extra, **options)
    t_s = result.dataset.frame["t"].to_numpy()
    np.testing.assert_array_equal(t_s, result.truth.frame["t"].to_numpy())
    truth = result.truth.frame[ACCELERATIONS].to_numpy()
    return result.dataset.states(), truth, float(np.mean(np.diff(t_s)))


def acceleration_rmse(
    states: np.ndarray, truth: np.ndarray, dt_s: float, method: str, **options
) -> np.ndarray:
    """Per-axis RMSE ``(3,)`` of a method's accelerations over the interior samples.

    All twelve states are differentiated, as ingest does, and the vx vy vz columns compared.
    """
    estimate = differentiate(states, dt_s, method, **options).derivative[:, VELOCITY]
    if method == "fd":
        # (v[n+1] - v[n]) / dt is the central difference about n + 1/2, second-order there:
        # it is compared with the truth at n + 1/2 (the mean of the truth at n and n + 1), so
        # its half-sample lag is not counted against it. Its last row (NaN) is not interior.
        truth = truth.copy()
        truth[:-1] = 0.5 * (truth[:-1] + truth[1:])
    inner = slice(EDGE_SAMPLES, len(truth) - EDGE_SAMPLES)
    return np.sqrt(np.mean((estimate[inner] - truth[inner]) ** 2, axis=0))


@pytest.mark.parametrize(
    "options",
    [{"trajectory": "figure8"}, {"trajectory": "random_waypoints", "takeoff_land": True}],
    ids=["figure8", "random_waypoints_takeoff_land"],
)
def test_rts_has_at_least_2x_lower_acceleration_rmse_than_fd_on_a_simulated_noisy_flight(
    options,
):
    # The simulator's default noise (0.01 m/s white on the velocities); default rts settings.
    states, truth, dt_s = flight(**options)
    rts_error = acceleration_rmse(states, truth, dt_s, "rts")
    fd_error = acceleration_rmse(states, truth, dt_s, "fd")
    assert np.all(2.0 * rts_error <= fd_error), (rts_error, fd_error)


def coloured_noise(shape: tuple[int, int], std: float, rng: np.random.Generator) -> np.ndarray:
    """White noise low-passed at 15 Hz (of 50), scaled to ``std``: strong below, faint above,
    like the velocities of a motion-capture system."""
    b, a = scipy.signal.butter(4, 15.0, fs=100.0)
    noise = scipy.signal.lfilter(b, a, rng.standard_normal(shape), axis=0)
    return noise * (std / np.std(noise, axis=0))


def test_spectral_estimator_smooths_coloured_velocity_noise_that_the_difference_one_misses():
    rng = np.random.default_rng(11)
    exact, truth, dt_s = flight(NoiseConfig.zero(), trajectory="random_waypoints")
    states = exact.copy()
    states[:, VELOCITY] += coloured_noise(truth.shape, 0.01, rng)
    states[:, VELOCITY] += 1e-4 * rng.standard_normal(truth.shape)
    fd_error = acceleration_rmse(states, truth, dt_s, "fd")
    spectral_error = acceleration_rmse(states, truth, dt_s, "rts")
    difference_error = acceleration_rmse(states, truth, dt_s, "rts", noise="difference")
    # The sixth differences see only the faint noise above 15 Hz: that smoother barely
    # smooths. The spectrum shows the floor below 15 Hz, where the signal meets it.
    assert np.all(10.0 * spectral_error <= fd_error), (spectral_error, fd_error)
    assert np.all(2.0 * difference_error > fd_error), (difference_error, fd_error)
