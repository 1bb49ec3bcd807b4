"""Kalman filter plus Rauch-Tung-Striebel smoother with a constant-acceleration model.

The steady-state gains are solved once per distinct process-to-noise ratio and both passes
run as linear time-invariant filters; short records use the time-varying filter. See
`RtsSmoother` for the model and `rts_reference` for the slow filterpy baseline.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import numpy as np
import scipy.linalg
import scipy.signal

from sysid.errors import SchemaError
from sysid.prep.derivatives.base import DerivativeMethod, DerivativeResult, SmoothedStates
from sysid.prep.derivatives.noise import (
    NOISE_DIFFERENCE_ORDER,
    RTS_MIN_SAMPLES_ESTIMATED,
    _jerk_psd_rows,
    _measurement_std_rows,
    _spectral_noise_rows,
)
from sysid.prep.derivatives.options import per_channel

# Gains are computed for q dt^5 / r^2 clipped to this range: beyond the top the gains no
# longer change; below the bottom the smoother is, for practical purposes, a global fit.
PROCESS_NOISE_RATIO_RANGE = (1e-24, 1e16)
# The start transient of the steady-state filter counts as decayed once the pole radius
# raised to the number of samples is below this, plus a margin for non-normal growth.
SETTLE_TOLERANCE = 1e-16
SETTLE_MARGIN = 10
# Records shorter than twice the settling length are smoothed with the time-varying filter
# (exact, one step at a time) up to this many samples; longer ones keep the splice.
TIME_VARYING_MAX_SAMPLES = 4000
# Prior standard deviation of the time-varying filters, relative to the larger of the
# measurement std and the signal's spread, per s^0, s^1 and s^2 for position, velocity
# and acceleration: diffuse against any plausible motion, yet small enough that the
# covariance updates keep their digits (1e12 in place of 1e6 for its square loses them).
DIFFUSE_PRIOR_STD = 1e3
# The noise estimators of the rts smoother, by the name of its ``noise`` option.
RTS_NOISE_ESTIMATORS = ("spectral", "difference")


def _scaled_model(ratio: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The constant-acceleration model in well-conditioned dimensionless coordinates.

    The state is ``[p, v dt / e, a dt^2 / e^2]`` with ``e = min(1, ratio^(1/6))``, which
    puts the steady-state covariances near a multiple of the identity, and the measurement
    noise variance is 1; ``ratio = q dt^5 / r^2``.

    Parameters
    ----------
    ratio
        ``(m,)`` process-to-noise ratios.

    Returns
    -------
    ``scaling`` ``(m, 3)`` (scaled state = scaling * [p, v dt, a dt^2]), F ``(m, 3, 3)`` and
    Q ``(m, 3, 3)``.
    """
    e = np.minimum(1.0, ratio ** (1.0 / 6.0))
    scaling = np.stack([np.ones_like(e), 1.0 / e, 1.0 / e**2], axis=1)
    transition = np.array([[1.0, 1.0, 0.5], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
    transition = transition * scaling[:, :, None] / scaling[:, None, :]
    jerk = np.array(
        [
            [1.0 / 20.0, 1.0 / 8.0, 1.0 / 6.0],
            [1.0 / 8.0, 1.0 / 3.0, 1.0 / 2.0],
            [1.0 / 6.0, 1.0 / 2.0, 1.0],
        ]
    )
    process = ratio[:, None, None] * jerk * scaling[:, :, None] * scaling[:, None, :]
    return scaling, transition, process


def _predicted_covariance(transition: np.ndarray, process: np.ndarray) -> np.ndarray:
    """Steady-state predicted covariance of the filter, for a stack of models.

    Solves ``P = F P F^T - F P H^T (1 + H P H^T)^-1 H P F^T + Q`` with ``H = [1, 0, 0]``
    (the DARE that ``scipy.linalg.solve_discrete_are(F^T, H^T, Q, 1)`` solves) by the
    structure-preserving doubling algorithm, batched over the stack: its 3 x 3 solves avoid
    the LAPACK triangular solves inside scipy's QZ method, which OpenBLAS multithreads and
    which cost milliseconds each on a busy 2-core machine. Doubling converges
    quadratically, in under 25 steps over the whole ratio range.

    Parameters
    ----------
    transition, process
        ``(m, 3, 3)`` F and Q.

    Returns
    -------
    ``(m, 3, 3)`` predicted covariance.
    """
    a = np.swapaxes(transition, 1, 2).copy()
    g = np.zeros_like(a)
    g[:, 0, 0] = 1.0
    h = process.copy()
    eye = np.eye(3)
    for _ in range(100):
        solved = np.linalg.solve(eye + g @ h, np.concatenate([a, g], axis=2))
        w_a, w_g = solved[:, :, :3], solved[:, :, 3:]
        a_t = np.swapaxes(a, 1, 2)
        h_next = h + a_t @ h @ w_a
        h_next = 0.5 * (h_next + np.swapaxes(h_next, 1, 2))
        g = g + a @ w_g @ a_t
        a = a @ w_a
        change = np.max(np.abs(h_next - h), axis=(1, 2))
        h = h_next
        if np.all(change <= 1e-15 * np.max(np.abs(h), axis=(1, 2))):
            return h
    # Not reached for the ratios allowed; fall back to the QZ solver rather than fail.
    measurement = np.array([[1.0], [0.0], [0.0]])
    return np.stack(
        [
            scipy.linalg.solve_discrete_are(f.T, measurement, q, np.ones((1, 1)))
            for f, q in zip(transition, process, strict=True)
        ]
    )


class _Passes(NamedTuple):
    """Per-ratio matrices of the two passes, in the coordinates of `_scaled_model`.

    Each pass ``x[k] = A x[k-1] + drive[k]`` runs in the complex Schur basis of A
    (``A = U T U^H``, T upper triangular).
    """

    scaling: np.ndarray  # (3,)
    forward_t: np.ndarray  # (3, 3) Schur form of (I - K H) F
    forward_u: np.ndarray  # (3, 3)
    forward_gain: np.ndarray  # (3,) U^H K
    backward_t: np.ndarray  # (3, 3) Schur form of G
    backward_u: np.ndarray  # (3, 3)
    backward_input: np.ndarray  # (3, 3) U^H (I - G F)
    backward_start: np.ndarray  # (3, 3) U^H F
    settle_samples: int  # samples for the start transient to decay below rounding


def _passes(ratios: np.ndarray) -> list[_Passes]:
    """Steady-state gains of filter and smoother for each ratio, ready to run."""
    scaling, transition, process = _scaled_model(ratios)
    predicted = _predicted_covariance(transition, process)
    result = []
    for i in range(len(ratios)):
        f, p_pred = transition[i], predicted[i]
        gain = p_pred[:, 0] / (p_pred[0, 0] + 1.0)
        updated = p_pred - np.outer(gain, p_pred[0])
        # G = P F^T Pp^-1, with P and Pp symmetric.
        smoother = np.linalg.solve(p_pred, f @ updated).T
        closed_loop = f - np.outer(gain, f[0])
        forward_t, forward_u = scipy.linalg.schur(closed_loop.astype(complex), output="complex")
        backward_t, backward_u = scipy.linalg.schur(smoother.astype(complex), output="complex")
        forward_uh, backward_uh = forward_u.conj().T, backward_u.conj().T
        pole_radius = float(np.max(np.abs(np.diag(forward_t))))
        settle = int(np.ceil(np.log(SETTLE_TOLERANCE) / np.log(pole_radius))) + SETTLE_MARGIN
        result.append(
            _Passes(
                scaling=scaling[i],
                forward_t=forward_t,
                forward_u=forward_u,
                forward_gain=forward_uh @ gain,
                backward_t=backward_t,
                backward_u=backward_u,
                backward_input=backward_uh @ (np.eye(3) - smoother @ f),
                backward_start=backward_uh @ f,
                settle_samples=settle,
            )
        )
    return result


def _apply(matrix: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """``matrix @ vectors`` for a small ``(m, k)`` matrix and long ``(k, n)`` vectors.

    Written as k broadcast products: a BLAS call on a long operand wakes OpenBLAS's
    thread pool, whose spinning threads then slow every later small LAPACK call several
    times over on a busy machine.
    """
    result = matrix[:, 0, None] * vectors[0]
    for j in range(1, matrix.shape[1]):
        result += matrix[:, j, None] * vectors[j]
    return result


def _run_triangular(triangular: np.ndarray, drive: np.ndarray, initial: np.ndarray) -> np.ndarray:
    """Run ``x[k] = T x[k-1] + drive[k]`` from ``x[-1] = initial`` for upper-triangular T.

    Parameters
    ----------
    triangular
        ``(3, 3)`` complex upper-triangular T, stable.
    drive
        ``(3, n_samples)`` complex input, already multiplied by its input matrix.
    initial
        ``(3,)`` complex state before the first sample.

    Returns
    -------
    ``(3, n_samples)`` complex states.

    Notes
    -----
    Each mode is a first-order recursion run by ``lfilter``, driven by the modes below it.
    A transfer-function (direct-form) realisation of the full system loses accuracy when
    heavy smoothing puts the poles near 1 (1e-3 relative error in velocity at ratio 1e-18),
    and an eigenvector basis is singular where two poles meet; the unitary Schur basis has
    neither problem.
    """
    n_state = triangular.shape[0]
    modes = np.empty_like(drive)
    for i in reversed(range(n_state)):
        forcing = drive[i].copy()
        for j in range(i + 1, n_state):
            # A mode already solved enters with its previous value.
            forcing[0] += triangular[i, j] * initial[j]
            forcing[1:] += triangular[i, j] * modes[j, :-1]
        pole = triangular[i, i]
        modes[i], _ = scipy.signal.lfilter([1.0], [1.0, -pole], forcing, zi=[pole * initial[i]])
    return modes


def _smooth_channel(signal: np.ndarray, passes: _Passes) -> np.ndarray:
    """Smoothed ``(3, n_samples)`` scaled states of one ``(n_samples,)`` channel, minus s0.

    The offset s0 = signal[0] is removed: [s0, 0, 0] is an equilibrium of both passes, so
    running them on signal - s0 from rest is exact, and large offsets (positions far from
    the origin) stay out of the rounding.
    """
    measured = signal - signal[0]
    n_state = passes.forward_t.shape[0]
    modes = _run_triangular(
        passes.forward_t, passes.forward_gain[:, None] * measured, np.zeros(n_state, complex)
    )
    filtered = _apply(passes.forward_u, modes).real
    # Backward pass x_s[k] = (I - G F) x_f[k] + G x_s[k+1] from x_s[N] = F x_f[N-1], which
    # makes x_s[N-1] = x_f[N-1].
    backward = _run_triangular(
        passes.backward_t,
        _apply(passes.backward_input, filtered[:, ::-1]),
        passes.backward_start @ filtered[:, -1],
    )
    return _apply(passes.backward_u, backward).real[:, ::-1]


def _smooth_channel_both_ends(signal: np.ndarray, passes: _Passes) -> tuple[np.ndarray, int]:
    """`_smooth_channel` with the start transient replaced by a time-reversed pass.

    The steady-state filter starts from [s0, 0, 0] with gains meant for a long past, so its
    first samples are wrong until the transient decays; the end of the record has no such
    transient. The model is time-reversible (velocity changes sign), so a pass over the
    time-reversed first ``2 * settle`` samples estimates the start as well as the end, and
    in the interior both passes give the Wiener smoother. Returns the scaled states minus s0
    and the number of leading samples taken from the reversed pass.
    """
    smoothed = _smooth_channel(signal, passes)
    n_samples = signal.shape[0]
    window = min(n_samples, 2 * passes.settle_samples + 1)
    splice = passes.settle_samples if window > 2 * passes.settle_samples else window // 2
    reverse = _smooth_channel(signal[:window][::-1], passes)[:, ::-1]
    smoothed[0, :splice] = reverse[0, :splice] + (signal[window - 1] - signal[0])
    smoothed[1, :splice] = -reverse[1, :splice]
    smoothed[2, :splice] = reverse[2, :splice]
    return smoothed, splice


def _smooth_time_varying(
    measured: np.ndarray, transition: np.ndarray, process: np.ndarray, prior_std: np.ndarray
) -> np.ndarray:
    """Time-varying Kalman filter and RTS smoother from a diffuse prior, batched.

    For records too short for the steady-state gains. Runs one step at a time over
    channels stacked on axis 0, in the coordinates of `_scaled_model`, from the prior
    [0, 0, 0] with a broad diagonal covariance, as filterpy's ``batch_filter`` and
    ``rts_smoother`` do.

    Parameters
    ----------
    measured
        ``(m, n_samples)`` signals minus their first sample, in units of their measurement
        standard deviation.
    transition, process
        ``(m, 3, 3)`` F and Q of each channel.
    prior_std
        ``(m, 3)`` prior standard deviation of each scaled state.

    Returns
    -------
    ``(m, 3, n_samples)`` smoothed scaled states.
    """
    n_channels, n_samples = measured.shape
    transition_t = np.swapaxes(transition, 1, 2)
    covariance = prior_std[:, :, None] ** 2 * np.eye(3)
    mean = np.zeros((n_channels, 3))
    filtered = np.empty((n_samples, n_channels, 3))
    filtered_cov = np.empty((n_samples, n_channels, 3, 3))
    predicted_cov = np.empty((n_samples, n_channels, 3, 3))
    for k in range(n_samples):
        mean = np.einsum("cij,cj->ci", transition, mean)
        covariance = transition @ covariance @ transition_t + process
        predicted_cov[k] = covariance
        gain = covariance[:, :, 0] / (covariance[:, 0, 0] + 1.0)[:, None]
        mean = mean + gain * (measured[:, k] - mean[:, 0])[:, None]
        # Joseph form: stays symmetric and positive from a diffuse prior.
        keep = np.eye(3) - gain[:, :, None] * np.array([1.0, 0.0, 0.0])
        covariance = keep @ covariance @ np.swapaxes(keep, 1, 2)
        covariance += gain[:, :, None] * gain[:, None, :]
        filtered[k], filtered_cov[k] = mean, covariance
    smoothed = filtered.copy()
    for k in range(n_samples - 2, -1, -1):
        # G = P F^T Pp^-1, with P and Pp symmetric.
        cross = transition @ filtered_cov[k]
        smoother = np.swapaxes(np.linalg.solve(predicted_cov[k + 1], cross), 1, 2)
        step = smoothed[k + 1] - np.einsum("cij,cj->ci", transition, filtered[k])
        smoothed[k] = filtered[k] + np.einsum("cij,cj->ci", smoother, step)
    return smoothed.transpose(1, 2, 0)


@dataclass(frozen=True)
class RtsSmoother(DerivativeMethod):
    """Kalman filter plus Rauch-Tung-Striebel smoother with a constant-acceleration model.

    Each channel is modelled as position, velocity and acceleration driven by white jerk of
    spectral density q (unit^2/s^5) and measured in position with white noise of standard
    deviation r (unit), discretised exactly::

        F = [[1, dt, dt^2/2], [0, 1, dt], [0, 0, 1]]
        Q = q [[dt^5/20, dt^4/8, dt^3/6], [dt^4/8, dt^3/3, dt^2/2], [dt^3/6, dt^2/2, dt]]

    The derivative is the smoothed velocity.

    Parameters
    ----------
    measurement_std
        r, a scalar or one value per channel; None estimates it per channel.
    jerk_psd
        q, a scalar or one value per channel; None estimates it per channel.
    noise
        The estimator of the values not given: ``"spectral"`` (default,
        `estimate_spectral_noise`: the noise floor and the signal-noise crossover read from
        each channel's spectrum) or ``"difference"`` (`estimate_measurement_std`, MAD of
        sixth differences, and `estimate_jerk_psd`, excess variance of third differences).
        A given value always overrides the estimate. With r given and q not, the spectral
        estimator's q is the signal's own, estimated apart from r, so a larger given r
        smooths more; the difference estimator estimates q from the given r.

    Notes
    -----
    Only the ratio q dt^5 / r^2 sets how much the smoother smooths: its crossover frequency
    ``(q dt^5 / r^2)^(1/6) / (2 pi dt)``. The difference estimators assume white noise; on
    coloured noise (motion-capture velocities, whose noise is strong at a few hertz and
    faint above) they see the faint high-frequency part and put the crossover tens of hertz
    too high, so that the smoother barely smooths. The spectral estimator reads the noise
    floor where the signal's spectrum meets it, so it holds for white and coloured noise
    alike; it is the default. Both record their intermediate values in the settings
    (``noise_estimator``; ``crossover_hz``, ``noise_floor`` and ``spectral_segment_samples``
    for the spectral one, ``noise_difference_order`` for the difference one).

    The filter and smoother run with their steady-state gains, which depend only on the
    ratio q dt^5 / r^2 (clipped to ``PROCESS_NOISE_RATIO_RANGE``): the Riccati equation is
    solved once per distinct ratio and both passes are linear time-invariant filters run by
    ``scipy.signal.lfilter``, about 10x-100x faster than a per-sample loop. The forward pass
    starts from [s0, 0, 0]; the backward pass starts from the last filtered state. The
    steady-state filter differs from the time-varying filter (`rts_reference`, started with
    a large covariance) only in a transient over the first samples, which decays at the
    rate of the filter's poles. That transient is removed by running the same passes over
    the time-reversed start of the record (the model is time-reversible, with velocity
    changing sign) and taking the first ``settle`` samples from them: the result then
    matches `rts_reference` over the whole record. A record shorter than twice the settling
    length (up to ``TIME_VARYING_MAX_SAMPLES``) is smoothed by the time-varying filter
    from the same broad prior as `rts_reference` instead; the settings record which
    (``gains``) and how many samples came from the reversed pass, per channel.
    """

    measurement_std: float | Sequence[float] | None = None
    jerk_psd: float | Sequence[float] | None = None
    noise: str = "spectral"

    name: ClassVar[str] = "rts"

    def min_samples(self, dt_s: float) -> int:
        if self.measurement_std is None or self.jerk_psd is None:
            return RTS_MIN_SAMPLES_ESTIMATED
        return 2

    def smooth(self, values: np.ndarray, dt_s: float) -> SmoothedStates:
        """Smoothed position, velocity and acceleration of each channel.

        Parameters
        ----------
        values
            ``(n_samples, n_channels)`` measured positions (unit) on a uniform grid.
        dt_s
            Sample step, s.

        Returns
        -------
        `SmoothedStates` with states ``(n_samples, n_channels, 3)``.
        """
        array, dt = self._validated(values, dt_s)
        return self._smooth(array, dt)

    def _differentiate(self, array: np.ndarray, dt_s: float) -> DerivativeResult:
        """Smoothed velocity ``(n, c)`` of a checked ``(n, c)`` array."""
        states, settings = self._smooth(array, dt_s)
        return DerivativeResult(np.ascontiguousarray(states[:, :, 1]), settings)

    def _smooth(self, array: np.ndarray, dt: float) -> SmoothedStates:
        """`smooth` of a checked array: noise levels, then the passes, then the settings."""
        columns = np.ascontiguousarray(array.T)
        std, psd, estimated, estimator = self._noise_levels(columns, dt)
        ratio = np.clip(psd * dt**5 / std**2, *PROCESS_NOISE_RATIO_RANGE)
        by_channel, short, splices = _smooth_columns(columns, dt, std, ratio)
        states = by_channel.transpose(2, 0, 1)
        settings = {
            "method": self.name,
            "model": "constant_acceleration",
            "measurement_std": [float(v) for v in std],
            "jerk_psd": [float(v) for v in psd],
            "measurement_std_estimated": estimated[0],
            "jerk_psd_estimated": estimated[1],
            "process_noise_ratio": [float(v) for v in ratio],
            "gains": ["time_varying" if flag else "steady_state" for flag in short],
            "start_samples_from_reversed_pass": [int(v) for v in splices],
            **estimator,
        }
        return SmoothedStates(states, settings)

    def _noise_levels(
        self, columns: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray, tuple[bool, bool], dict[str, Any]]:
        """r and q per channel (given or estimated), which were estimated, and how."""
        n_channels = columns.shape[0]
        std = per_channel(self.measurement_std, n_channels, "measurement_std", self.name)
        psd = per_channel(self.jerk_psd, n_channels, "jerk_psd", self.name)
        if self.noise not in RTS_NOISE_ESTIMATORS:
            raise SchemaError(
                f"{self.name}: option noise must be one of {', '.join(RTS_NOISE_ESTIMATORS)}, "
                f"got {self.noise!r}"
            )
        std_estimated = std is None
        psd_estimated = psd is None
        estimator: dict[str, Any] = {"noise_estimator": self.noise}
        if (std_estimated or psd_estimated) and self.noise == "spectral":
            spectral = _spectral_noise_rows(columns, dt)
            std = spectral.measurement_std if std is None else std
            psd = spectral.jerk_psd if psd is None else psd
            estimator["crossover_hz"] = [float(v) for v in spectral.crossover_hz]
            estimator["noise_floor"] = list(spectral.floor)
            estimator["spectral_segment_samples"] = spectral.segment_samples
        elif std_estimated or psd_estimated:
            if std is None:
                std = _measurement_std_rows(columns)
                estimator["noise_difference_order"] = NOISE_DIFFERENCE_ORDER
            if psd is None:
                psd = _jerk_psd_rows(columns, dt, std)
        return std, psd, (std_estimated, psd_estimated), estimator


def _smooth_columns(
    columns: np.ndarray, dt: float, std: np.ndarray, ratio: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Smoothed states ``(c, 3, n)`` of ``(c, n)`` channels, which ones took the
    time-varying filter and how many leading samples came from the reversed pass."""
    n_channels, n_samples = columns.shape
    unique_ratios, channel_ratio = np.unique(ratio, return_inverse=True)
    passes = _passes(unique_ratios)
    units = np.array([1.0, 1.0 / dt, 1.0 / dt**2])
    # Filled channel by channel in contiguous rows, handed out as an (n, c, 3) view.
    by_channel = np.empty((n_channels, 3, n_samples))
    splices = np.zeros(n_channels, dtype=int)
    short = np.array(
        [
            n_samples <= min(2 * passes[i].settle_samples, TIME_VARYING_MAX_SAMPLES)
            for i in channel_ratio
        ],
        dtype=bool,
    )
    for channel in np.flatnonzero(~short):
        chosen = passes[channel_ratio[channel]]
        smoothed, splices[channel] = _smooth_channel_both_ends(columns[channel], chosen)
        np.multiply(smoothed, (units / chosen.scaling)[:, None], out=by_channel[channel])
    if short.any():
        scaling, transition, process = _scaled_model(ratio[short])
        measured = (columns[short] - columns[short, :1]) / std[short, None]
        spread = DIFFUSE_PRIOR_STD * np.maximum(1.0, np.std(measured, axis=1))
        prior_std = spread[:, None] * scaling / units
        smoothed = _smooth_time_varying(measured, transition, process, prior_std)
        factor = std[short, None] * units / scaling
        by_channel[short] = smoothed * factor[:, :, None]
    by_channel[:, 0] += columns[:, :1]
    return by_channel, short, splices
