"""The ``rts`` smoother by filterpy's time-varying filter: the slow baseline of `RtsSmoother`."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sysid.prep.derivatives.base import check_dt, check_values
from sysid.prep.derivatives.options import per_channel
from sysid.prep.derivatives.rts import DIFFUSE_PRIOR_STD


def rts_reference(
    values: np.ndarray,
    dt_s: float,
    measurement_std: float | Sequence[float],
    jerk_psd: float | Sequence[float],
) -> np.ndarray:
    """The ``rts`` smoother by filterpy's time-varying filter, one sample at a time.

    Slow (about 20 s for 60,000 samples of 30 channels); kept as the baseline that tests
    compare `RtsSmoother` with and that ``bench/rts.py`` times.

    Parameters
    ----------
    values
        ``(n_samples, n_channels)`` measured positions (unit) on a uniform grid.
    dt_s
        Sample step, s.
    measurement_std, jerk_psd
        r (unit) and q (unit^2/s^5), scalars or one per channel.

    Returns
    -------
    ``(n_samples, n_channels, 3)`` smoothed position, velocity and acceleration.

    Notes
    -----
    Each channel starts from x0 = [s0, 0, 0] with a diagonal covariance of 1e6 times the
    larger of r^2 and the signal variance, per s^0, s^-2 and s^-4 for position, velocity
    and acceleration (`DIFFUSE_PRIOR_STD`). Even so, its first samples carry rounding
    errors of the covariance update (1e-3 relative in velocity where the noise is large):
    the steady-state `RtsSmoother` is the more accurate of the two there.
    """
    from filterpy.kalman import KalmanFilter

    method = "rts_reference"
    dt = check_dt(dt_s, method)
    array = check_values(values, dt, method, 2)
    n_channels = array.shape[1]
    stds = per_channel(measurement_std, n_channels, "measurement_std", method)
    psds = per_channel(jerk_psd, n_channels, "jerk_psd", method)
    transition = np.array([[1.0, dt, dt**2 / 2.0], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    jerk = np.array(
        [
            [dt**5 / 20.0, dt**4 / 8.0, dt**3 / 6.0],
            [dt**4 / 8.0, dt**3 / 3.0, dt**2 / 2.0],
            [dt**3 / 6.0, dt**2 / 2.0, dt],
        ]
    )
    states = np.empty(array.shape + (3,))
    for channel in range(n_channels):
        signal = array[:, channel]
        kf = KalmanFilter(dim_x=3, dim_z=1)
        kf.F = transition
        kf.H = np.array([[1.0, 0.0, 0.0]])
        kf.R = np.array([[stds[channel] ** 2]])
        kf.Q = psds[channel] * jerk
        kf.x = np.array([[signal[0]], [0.0], [0.0]])
        spread = DIFFUSE_PRIOR_STD**2 * max(stds[channel] ** 2, float(np.var(signal)))
        kf.P = np.diag([spread, spread, spread])
        means, covariances, _, _ = kf.batch_filter(signal)
        smoothed, _, _, _ = kf.rts_smoother(means, covariances)
        states[:, channel] = smoothed.reshape(-1, 3)
    return states
