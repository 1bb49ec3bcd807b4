"""Numerical differentiation of uniformly sampled signals, as swappable methods.

Every method is a small frozen dataclass whose fields are its settings (stored as given) with
one method, ``differentiate(values, dt_s) -> DerivativeResult``. ``values`` is
``(n_samples, n_channels)`` float64 on a uniform grid with step ``dt_s`` seconds, time on
axis 0; the derivative has the same shape and unit/s, and rows a method cannot estimate
are NaN. The result also carries a JSON-serialisable record of every setting used,
including noise levels estimated from the data, for the dataset metadata.

``DERIVATIVE_METHODS`` maps the names used on the command line (``fd``, ``central``,
``savgol``, ``rts``) to the classes; ``differentiate(values, dt_s, method, **options)`` is
the checked entry point. ``rts_reference`` is a slow filterpy implementation of the ``rts``
smoother, kept as the baseline for tests and ``bench/rts.py``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from math import comb
from typing import Any, ClassVar, NamedTuple

import numpy as np
import scipy.linalg
import scipy.signal

from sysid.errors import SchemaError

__all__ = [
    "DERIVATIVE_METHODS",
    "CentralDifference",
    "DerivativeResult",
    "ForwardDifference",
    "RtsSmoother",
    "SavitzkyGolay",
    "SmoothedStates",
    "SpectralNoise",
    "differentiate",
    "estimate_jerk_psd",
    "estimate_measurement_std",
    "estimate_spectral_noise",
    "rts_reference",
]

# Difference order of the noise estimator: high enough that smooth, oversampled signals
# vanish from it, low enough that an outlier spoils only a few differences.
NOISE_DIFFERENCE_ORDER = 6
# Gaussian consistency factor of the median absolute deviation.
MAD_TO_STD = 1.482602218505602
# Variance of the third difference of white noise, in units of its variance: 1 + 9 + 9 + 1.
THIRD_DIFFERENCE_NOISE_GAIN = 20.0
# Variance of the third difference of a white-jerk process with spectral density q, in
# units of q * h**5 (h the lag in seconds): the integral of the squared quadratic B-spline.
THIRD_DIFFERENCE_JERK_GAIN = 11.0 / 20.0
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
# Fewest samples the rts noise estimators accept.
RTS_MIN_SAMPLES_ESTIMATED = 16
# The noise estimators of the rts smoother, by the name of its ``noise`` option.
RTS_NOISE_ESTIMATORS = ("spectral", "difference")
# Spectral estimator (`estimate_spectral_noise`). Welch segments of the largest power of two
# up to a quarter of the record (at least 7 segments with half overlap), within these bounds:
# 1024 samples resolve 0.1 Hz at 100 Hz, finer than any crossover of interest.
SPECTRAL_SEGMENT_RANGE = (16, 1024)
# A floor window spans this fraction of the band (and at least the minimum number of bins):
# wide enough that a noise floor is told from a shoulder of the signal, and that a median
# over it is a steady noise level.
FLOOR_WINDOW_FRACTION = 1.0 / 8.0
FLOOR_WINDOW_MIN_BINS = 4
# A window is flat if no bin in it exceeds this times its median (the signal's tail stops
# at this level; a Welch bin of noise averaged over 7 or more segments almost never does) ...
FLOOR_PEAK_FACTOR = 3.0
# ... and its first half's median is at most this times its second half's (no steep decay).
FLOOR_SLOPE_FACTOR = 2.0
# A flat window is the noise floor under a signal if the spectrum below it rises to this
# times its median: a shoulder of the signal itself (a broadband rate signal) does not.
SIGNAL_STAND_OUT_FACTOR = 10.0


class DerivativeResult(NamedTuple):
    """The output of a differentiation method.

    Attributes
    ----------
    derivative
        ``(n_samples, n_channels)`` time derivative in unit/s; rows the method cannot
        estimate (the last row for ``fd``) are NaN.
    settings
        JSON-serialisable record of every setting used, with ``"method"`` and any values
        estimated from the data (per-channel lists).
    """

    derivative: np.ndarray
    settings: dict[str, Any]


class SmoothedStates(NamedTuple):
    """The smoothed constant-acceleration states of the ``rts`` method.

    Attributes
    ----------
    states
        ``(n_samples, n_channels, 3)``: position (unit), velocity (unit/s) and
        acceleration (unit/s^2) of each channel.
    settings
        As in `DerivativeResult`.
    """

    states: np.ndarray
    settings: dict[str, Any]


# ----------------------------------------------------------------------------------------
# Input checks shared by all methods


def _check_values(values: np.ndarray, dt_s: float, method: str, min_samples: int) -> np.ndarray:
    """Return ``values`` as float64 ``(n, c)`` after checking shape, length and finiteness."""
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != 2:
        raise SchemaError(
            f"{method}: values must be a 2-D array (n_samples, n_channels), got shape "
            f"{array.shape}; reshape a single channel with values[:, None]"
        )
    if array.shape[0] < min_samples:
        raise SchemaError(
            f"{method}: needs at least {min_samples} samples, got {array.shape[0]}; "
            "use a longer segment or a method with a shorter stencil"
        )
    bad = ~np.isfinite(array)
    if bad.any():
        row, channel = np.argwhere(bad)[0]
        raise SchemaError(
            f"{method}: values hold NaN or infinite samples (first at row {row}, channel "
            f"{channel}); fill or cut the gaps before differentiating"
        )
    return array


def _check_dt(dt_s: float, method: str) -> float:
    dt = float(dt_s)
    if not np.isfinite(dt) or dt <= 0.0:
        raise SchemaError(f"{method}: the sample step dt_s must be positive and finite, got {dt_s}")
    return dt


def _positive_float(value: Any, name: str, method: str) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError) as err:
        raise SchemaError(f"{method}: option {name} must be a number, got {value!r}") from err
    if not np.isfinite(number) or number <= 0.0:
        raise SchemaError(f"{method}: option {name} must be positive and finite, got {value!r}")
    return number


def _positive_int(value: Any, name: str, method: str) -> int:
    try:
        number = float(value)
    except (TypeError, ValueError) as err:
        raise SchemaError(f"{method}: option {name} must be an integer, got {value!r}") from err
    if not number.is_integer() or number < 1:
        raise SchemaError(f"{method}: option {name} must be a positive integer, got {value!r}")
    return int(number)


def _per_channel(value: Any, n_channels: int, name: str, method: str) -> np.ndarray | None:
    """A scalar or per-channel option as a ``(n_channels,)`` array, or None to estimate."""
    if value is None:
        return None
    if isinstance(value, str) or np.ndim(value) == 0:
        return np.full(n_channels, _positive_float(value, name, method))
    items = list(value)
    if len(items) != n_channels:
        raise SchemaError(
            f"{method}: option {name} has {len(items)} values for {n_channels} channels; "
            "give one value, one per channel, or None to estimate it from the data"
        )
    return np.array([_positive_float(item, name, method) for item in items])


# ----------------------------------------------------------------------------------------
# Finite differences and Savitzky-Golay


@dataclass(frozen=True)
class ForwardDifference:
    """Forward difference ``d[n] = (s[n+1] - s[n]) / dt``; the last row is NaN."""

    name: ClassVar[str] = "fd"

    def min_samples(self, dt_s: float) -> int:
        return 2

    def differentiate(self, values: np.ndarray, dt_s: float) -> DerivativeResult:
        """Differentiate ``values`` ``(n, c)`` sampled every ``dt_s`` seconds."""
        dt = _check_dt(dt_s, self.name)
        array = _check_values(values, dt, self.name, self.min_samples(dt))
        derivative = np.full_like(array, np.nan)
        derivative[:-1] = np.diff(array, axis=0) / dt
        return DerivativeResult(derivative, {"method": self.name})


@dataclass(frozen=True)
class CentralDifference:
    """Second-order central differences, one-sided second-order at both ends."""

    name: ClassVar[str] = "central"

    def min_samples(self, dt_s: float) -> int:
        return 3

    def differentiate(self, values: np.ndarray, dt_s: float) -> DerivativeResult:
        """Differentiate ``values`` ``(n, c)`` sampled every ``dt_s`` seconds."""
        dt = _check_dt(dt_s, self.name)
        array = _check_values(values, dt, self.name, self.min_samples(dt))
        derivative = np.gradient(array, dt, axis=0, edge_order=2)
        return DerivativeResult(derivative, {"method": self.name, "edge_order": 2})


@dataclass(frozen=True)
class SavitzkyGolay:
    """Savitzky-Golay derivative: a local polynomial fit over a sliding window.

    Parameters
    ----------
    window_s
        Window length in seconds, rounded to an odd number of samples of at least
        ``order + 2``.
    order
        Degree of the local polynomial (at least 1).

    Notes
    -----
    The ends use scipy's ``mode="interp"``: the polynomial fitted to the first (last)
    window is differentiated there, so no row is NaN.
    """

    window_s: float = 0.11
    order: int = 2

    name: ClassVar[str] = "savgol"

    def _window_samples(self, dt_s: float) -> tuple[int, int]:
        window_s = _positive_float(self.window_s, "window_s", self.name)
        order = _positive_int(self.order, "order", self.name)
        samples = max(int(round(window_s / dt_s)), order + 2)
        if samples % 2 == 0:
            samples += 1
        return samples, order

    def min_samples(self, dt_s: float) -> int:
        return self._window_samples(dt_s)[0]

    def differentiate(self, values: np.ndarray, dt_s: float) -> DerivativeResult:
        """Differentiate ``values`` ``(n, c)`` sampled every ``dt_s`` seconds."""
        dt = _check_dt(dt_s, self.name)
        window, order = self._window_samples(dt)
        array = _check_values(values, dt, self.name, window)
        derivative = scipy.signal.savgol_filter(
            array, window, order, deriv=1, delta=dt, axis=0, mode="interp"
        )
        settings = {
            "method": self.name,
            "window_s": float(self.window_s),
            "order": order,
            "window_samples": window,
            "mode": "interp",
        }
        return DerivativeResult(derivative, settings)


# ----------------------------------------------------------------------------------------
# Noise estimators for the RTS smoother


# Exact (simulated, noise-free) data has no noise to estimate; a floor far below any sensor's
# resolution keeps the smoother well conditioned without smoothing such data visibly.
RELATIVE_NOISE_FLOOR = 1e-10


def estimate_measurement_std(values: np.ndarray) -> np.ndarray:
    """Robust estimate of white measurement noise, per channel.

    Parameters
    ----------
    values
        ``(n_samples, n_channels)`` signal on a uniform grid, at least 8 samples.

    Returns
    -------
    ``(n_channels,)`` noise standard deviation in the unit of ``values``.

    Notes
    -----
    The sixth difference of a smooth, oversampled signal is negligible, while that of white
    noise of standard deviation sigma is Gaussian with variance C(12, 6) sigma^2 =
    924 sigma^2. So sigma = 1.4826 MAD(diff6) / sqrt(924), the MAD making it robust to
    outliers and to brief fast manoeuvres. Where the MAD is zero (quantised or exact data)
    the root mean square of diff6 is used instead, and the result is floored at
    ``RELATIVE_NOISE_FLOOR * max|s|``, so that it is always positive and the smoother stays
    well conditioned on exact data.
    """
    # Channels on rows: the reductions then run over contiguous memory.
    return _measurement_std_rows(np.ascontiguousarray(np.asarray(values, dtype=np.float64).T))


def _measurement_std_rows(rows: np.ndarray) -> np.ndarray:
    """`estimate_measurement_std` of ``(n_channels, n_samples)`` rows."""
    k = NOISE_DIFFERENCE_ORDER
    noise_gain = np.sqrt(comb(2 * k, k))
    diffs = np.diff(rows, n=k, axis=1)
    rms = np.sqrt(np.mean(diffs**2, axis=1)) / noise_gain
    diffs -= np.median(diffs, axis=1, keepdims=True)
    np.abs(diffs, out=diffs)
    sigma = MAD_TO_STD * np.median(diffs, axis=1) / noise_gain
    sigma = np.where(sigma > 0.0, sigma, rms)
    scale = np.max(np.abs(rows), axis=1)
    floor = np.where(scale > 0.0, RELATIVE_NOISE_FLOOR * scale, 1.0)
    return np.maximum(sigma, floor)


def estimate_jerk_psd(
    values: np.ndarray, dt_s: float, measurement_std: float | np.ndarray
) -> np.ndarray:
    """Estimate the white-jerk spectral density of each channel.

    Parameters
    ----------
    values
        ``(n_samples, n_channels)`` signal on a uniform grid, at least 16 samples.
    dt_s
        Sample step, s.
    measurement_std
        Measurement noise standard deviation (unit), scalar or ``(n_channels,)``.

    Returns
    -------
    ``(n_channels,)`` jerk power spectral density q in unit^2 / s^5.

    Notes
    -----
    The third difference at a lag of L samples (h = L dt) of a white-jerk process has
    variance (11/20) q h^5 (the integral of the squared quadratic B-spline), and the
    measurement noise adds 20 sigma^2. So
    ``q = (mean(diff3_L^2) - 20 sigma^2) / ((11/20) h^5)``. Lags L = 1, 2, 4, ... are tried
    and the first one at which the signal part is at least the noise part is used: for a
    white-jerk signal every lag gives the same q, and for a smoother signal (a sine, a
    manoeuvre) the finest scale at which it stands out of the noise sets a bandwidth that
    passes it. If the signal never stands out up to a lag of n/6 (a constant, a straight
    line or a parabola, plus noise), q is floored at the value at which it would at that
    lag, the longest scale the record resolves.
    """
    rows = np.ascontiguousarray(np.asarray(values, dtype=np.float64).T)
    return _jerk_psd_rows(rows, float(dt_s), measurement_std)


def _jerk_psd_rows(
    rows: np.ndarray, dt_s: float, measurement_std: float | np.ndarray
) -> np.ndarray:
    """`estimate_jerk_psd` of ``(n_channels, n_samples)`` rows."""
    n_channels, n_samples = rows.shape
    noise_part = np.broadcast_to(
        THIRD_DIFFERENCE_NOISE_GAIN * np.asarray(measurement_std, dtype=np.float64) ** 2,
        (n_channels,),
    )
    jerk_psd = np.full(n_channels, np.nan)
    max_lag = max(1, n_samples // 6)
    lag = 1
    while True:
        pending = np.flatnonzero(np.isnan(jerk_psd))
        block = rows if pending.size == n_channels else rows[pending]
        third = (
            block[:, 3 * lag :]
            - 3.0 * block[:, 2 * lag : n_samples - lag]
            + 3.0 * block[:, lag : n_samples - 2 * lag]
            - block[:, : n_samples - 3 * lag]
        )
        signal_part = np.mean(third**2, axis=1) - noise_part[pending]
        jerk_gain = THIRD_DIFFERENCE_JERK_GAIN * (lag * dt_s) ** 5
        found = signal_part >= noise_part[pending]
        jerk_psd[pending[found]] = signal_part[found] / jerk_gain
        if found.all() or 2 * lag > max_lag:
            break
        lag *= 2
    unresolved = np.isnan(jerk_psd)
    jerk_psd[unresolved] = noise_part[unresolved] / jerk_gain
    return jerk_psd


class SpectralNoise(NamedTuple):
    """Noise levels of the ``rts`` smoother read from each channel's spectrum.

    Attributes
    ----------
    measurement_std
        ``(n_channels,)`` r (unit): the white noise whose spectral density is the noise
        floor where the signal meets it.
    jerk_psd
        ``(n_channels,)`` q (unit^2/s^5): the white jerk whose spectrum meets that floor
        at the crossover.
    crossover_hz
        ``(n_channels,)`` the crossover frequency f_c, Hz.
    floor
        Per channel, how the floor was found: ``"knee"`` (a flat floor under a signal that
        stands out of it), ``"faint"`` (a flat floor that holds to the top of the band,
        under a signal that stands out less), ``"white"`` (flat from the lowest frequency
        resolved, which is then f_c: noise about a constant, line or parabola) or
        ``"none"`` (no floor above the rounding level: exact data; f_c is the Nyquist
        frequency).
    segment_samples
        Length of the Welch segments.
    """

    measurement_std: np.ndarray
    jerk_psd: np.ndarray
    crossover_hz: np.ndarray
    floor: list[str]
    segment_samples: int


def estimate_spectral_noise(values: np.ndarray, dt_s: float) -> SpectralNoise:
    """Estimate the noise floor and the signal-noise crossover of each channel's spectrum.

    Parameters
    ----------
    values
        ``(n_samples, n_channels)`` signal on a uniform grid, at least 16 samples.
    dt_s
        Sample step, s.

    Returns
    -------
    `SpectralNoise`: r (unit), q (unit^2/s^5) and the crossover frequency (Hz) per channel.

    Raises
    ------
    SchemaError
        For fewer than 16 samples, non-finite values or a bad ``dt_s``.

    Notes
    -----
    In its steady state the smoother is a low-pass filter, 1 / (1 + (f / f_c)^6) for the
    smoothed signal, whose crossover f_c (the Wiener frequency, where the model's signal
    spectrum q / (2 pi f)^6 meets the noise's r^2 dt) is
    ``(q dt^5 / r^2)^(1/6) / (2 pi dt)``: that frequency alone sets how much it smooths.
    The estimator reads it from the one-sided Welch density P (Hann segments of a quarter
    of the record, at most ``SPECTRAL_SEGMENT_RANGE[1]`` samples, linear detrend; computed
    on the first difference and divided by its gain, so that the steep spectrum of a smooth
    signal does not leak into the floor, or on the signal itself where that is lower)
    instead of assuming white noise. Coloured noise (a motion-capture system's filtered
    velocities, strong at a few hertz and faint above) is then judged where the crossover
    happens, not by its faint high-frequency part, which is all that a difference estimator
    sees: that puts the crossover tens of hertz too high.

    A window of ``FLOOR_WINDOW_FRACTION`` of the band starting at bin k is *flat* if no bin
    in it exceeds ``FLOOR_PEAK_FACTOR`` times its median m_k and its first half's median is
    at most ``FLOOR_SLOPE_FACTOR`` times its second half's. The floor starts at the first
    flat window that either has the spectrum below it rise to ``SIGNAL_STAND_OUT_FACTOR``
    m_k (a knee: a signal stood out of the floor) or whose level holds to the top of the
    band (m_k at most ``SIGNAL_STAND_OUT_FACTOR`` times the upper half's median). A flat
    shoulder of the signal itself (a broadband rate signal) has neither: nothing stands out
    below it and the spectrum falls away above it. The floor's level N is the median of the
    window half a window on, clear of the signal's tail. The signal's spectrum falls to
    ``FLOOR_PEAK_FACTOR`` N (log-log interpolated between the bins about the window's start)
    where it is ``FLOOR_PEAK_FACTOR - 1`` times the noise; a white-jerk signal meets the
    noise ``(FLOOR_PEAK_FACTOR - 1)^(1/6)`` times higher, and that is f_c (capped at the
    Nyquist frequency); a window flat from the lowest bin gives f_c at that bin. Then
    ``r^2 = N / (2 dt)`` (white noise of variance r^2 has the density 2 r^2 dt; N is
    corrected for the median of the chi-square spread of Welch bins) and
    ``q = r^2 dt (2 pi f_c)^6``.

    If no window qualifies (the spectrum never flattens), or r is below
    ``RELATIVE_NOISE_FLOOR * max|s|`` (a floor at the rounding level), the data are exact:
    f_c is the Nyquist frequency and r is floored there, as in `estimate_measurement_std`,
    so that the smoother stays well conditioned and leaves such data as they are.

    Limits: band-limited noise whose plateau is narrower than a floor window (1/8 of the
    band: 6.25 Hz at 100 Hz), or band-limited noise with no signal standing out of it, has
    the shape of a signal's shoulder and is kept as signal: there the estimator errs towards
    too little smoothing. On the shared NanoBench flight the velocity noise is flat from
    about 4 to 16 Hz and is found.
    """
    dt = _check_dt(dt_s, "estimate_spectral_noise")
    array = _check_values(values, dt, "estimate_spectral_noise", RTS_MIN_SAMPLES_ESTIMATED)
    return _spectral_noise_rows(np.ascontiguousarray(array.T), dt)


def _welch_rows(rows: np.ndarray, dt_s: float, segment: int) -> tuple[np.ndarray, np.ndarray, int]:
    """One-sided Welch density of ``(n_channels, n_samples)`` rows, linear detrend per segment.

    The same as ``scipy.signal.welch(rows, 1 / dt_s, "hann", segment, detrend="linear")``
    (half-overlapping periodic Hann segments), but with the detrend done in closed form:
    scipy's least-squares detrend takes most of a second on 30 channels of 60,000 samples.

    Returns
    -------
    Frequencies ``(segment // 2 + 1,)`` in Hz, density ``(n_channels, segment // 2 + 1)``
    in unit^2/Hz and the number of segments.
    """
    step = segment // 2 if segment > 1 else 1
    segments = np.lib.stride_tricks.sliding_window_view(rows, segment, axis=1)[:, ::step]
    ramp = np.arange(segment) - 0.5 * (segment - 1)
    # The ramp is orthogonal to a constant: removing the mean and the projection on the
    # ramp is the least-squares linear detrend.
    detrended = segments - segments.mean(axis=-1, keepdims=True)
    slope = (detrended * ramp).sum(axis=-1, keepdims=True) / (ramp @ ramp)
    detrended -= slope * ramp
    window = scipy.signal.get_window("hann", segment)
    spectra = np.fft.rfft(detrended * window, axis=-1)
    psd = np.mean(spectra.real**2 + spectra.imag**2, axis=1)
    psd *= 2.0 * dt_s / (window @ window)
    psd[:, 0] *= 0.5
    if segment % 2 == 0:
        psd[:, -1] *= 0.5
    return np.fft.rfftfreq(segment, dt_s), psd, segments.shape[1]


def _spectral_noise_rows(rows: np.ndarray, dt_s: float) -> SpectralNoise:
    """`estimate_spectral_noise` of ``(n_channels, n_samples)`` rows."""
    n_channels, n_samples = rows.shape
    low, high = SPECTRAL_SEGMENT_RANGE
    n_diffs = n_samples - 1
    segment = min(n_diffs, high, max(low, 2 ** int(np.floor(np.log2(max(n_diffs // 4, 1))))))
    # The spectrum of the first difference divided by the difference's gain (prewhitened:
    # the steep low-frequency spectrum of a smooth signal no longer leaks through the
    # window's sidelobes, whose power falls as f^-6, as fast as the model's signal, into
    # the band where the floor is read), or that of the signal where lower: the detrend of
    # the difference leaves power in the lowest bins that the small gain there inflates.
    # Leakage and detrend residue only add power, so the lower of the two is the better.
    freqs, psd, n_segments = _welch_rows(np.diff(rows, axis=1), dt_s, segment)
    psd[:, 1:] /= (2.0 * np.sin(np.pi * freqs[1:] * dt_s)) ** 2
    np.minimum(psd, _welch_rows(rows[:, 1:], dt_s, segment)[1], out=psd)
    # A Welch bin of noise is about chi-square with 2 n_segments degrees of freedom (the
    # half overlap of Hann segments correlates them only slightly), whose median is below
    # its mean by the factor (1 - 2 / (9 dof))^3 (Wilson-Hilferty, 1 % at 2 dof).
    dof = 2.0 * n_segments
    median_bias = (1.0 - 2.0 / (9.0 * dof)) ** 3
    # Windows of w bins starting at bins 1 ... (the DC bin carries nothing).
    body = psd[:, 1:]
    width = min(
        body.shape[1], max(FLOOR_WINDOW_MIN_BINS, round(FLOOR_WINDOW_FRACTION * body.shape[1]))
    )
    windows = np.lib.stride_tricks.sliding_window_view(body, width, axis=1)
    median = np.median(windows, axis=-1)
    half = width // 2
    flat = np.all(windows <= FLOOR_PEAK_FACTOR * median[..., None], axis=-1)
    flat &= np.median(windows[..., :half], axis=-1) <= FLOOR_SLOPE_FACTOR * np.median(
        windows[..., half:], axis=-1
    )
    # Largest bin strictly below each window's start.
    below = np.zeros_like(median)
    below[:, 1:] = np.maximum.accumulate(body, axis=1)[:, : median.shape[1] - 1]
    knee = flat & (below >= SIGNAL_STAND_OUT_FACTOR * median)
    # Without a knee, a flat window is still the floor if the spectrum holds at its level up
    # to the top of the band (a faint signal in noise); a flat shoulder of a signal whose
    # spectrum then falls away (noise-free data) is not.
    upper = np.median(body[:, body.shape[1] // 2 :], axis=1)
    holds = flat & (median <= SIGNAL_STAND_OUT_FACTOR * upper[:, None])
    nyquist = 0.5 / dt_s
    floor_psd = np.empty(n_channels)
    crossover = np.full(n_channels, nyquist)
    kinds = []
    floor = knee | holds
    for channel in range(n_channels):
        if floor[channel].any():
            start = int(np.argmax(floor[channel]))
            kind = "white" if start == 0 else "knee" if knee[channel, start] else "faint"
        else:
            floor_psd[channel] = median[channel, -1]
            kinds.append("none")
            continue
        kinds.append(kind)
        # The floor's level is read half a window on, clear of the signal's tail.
        level = floor_psd[channel] = median[channel, min(start + half, median.shape[1] - 1)]
        k = start + 1
        if k == 1:
            crossover[channel] = freqs[1]
            continue
        # Where the spectrum crosses FLOOR_PEAK_FACTOR * level, log-log interpolated between
        # the bins about the window's start.
        threshold = FLOOR_PEAK_FACTOR * level
        above, at = psd[channel, k - 1], psd[channel, k]
        if above > threshold and 0.0 < at <= threshold:
            fraction = np.log(above / threshold) / np.log(above / at)
            crossing = freqs[k - 1] * (freqs[k] / freqs[k - 1]) ** fraction
        else:
            crossing = freqs[k]
        crossover[channel] = min(nyquist, crossing * (FLOOR_PEAK_FACTOR - 1.0) ** (1 / 6))
    std = np.sqrt(floor_psd / (2.0 * dt_s * median_bias))
    scale = np.max(np.abs(rows), axis=1)
    least = np.where(scale > 0.0, RELATIVE_NOISE_FLOOR * scale, 1.0)
    # A floor at the rounding level is no noise to smooth away: exact data.
    exact = std <= least
    crossover[exact] = nyquist
    kinds = ["none" if flag else kind for flag, kind in zip(exact, kinds, strict=True)]
    std = np.maximum(std, least)
    jerk_psd = std**2 * dt_s * (2.0 * np.pi * crossover) ** 6
    return SpectralNoise(std, jerk_psd, crossover, kinds, int(segment))


# ----------------------------------------------------------------------------------------
# Steady-state Kalman filter and RTS smoother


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
class RtsSmoother:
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
        dt = _check_dt(dt_s, self.name)
        array = _check_values(values, dt, self.name, self.min_samples(dt))
        n_channels = array.shape[1]
        std = _per_channel(self.measurement_std, n_channels, "measurement_std", self.name)
        psd = _per_channel(self.jerk_psd, n_channels, "jerk_psd", self.name)
        if self.noise not in RTS_NOISE_ESTIMATORS:
            raise SchemaError(
                f"{self.name}: option noise must be one of {', '.join(RTS_NOISE_ESTIMATORS)}, "
                f"got {self.noise!r}"
            )
        std_estimated = std is None
        psd_estimated = psd is None
        columns = np.ascontiguousarray(array.T)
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
        ratio = np.clip(psd * dt**5 / std**2, *PROCESS_NOISE_RATIO_RANGE)
        unique_ratios, channel_ratio = np.unique(ratio, return_inverse=True)
        passes = _passes(unique_ratios)
        n_samples = array.shape[0]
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
        states = by_channel.transpose(2, 0, 1)
        settings = {
            "method": self.name,
            "model": "constant_acceleration",
            "measurement_std": [float(v) for v in std],
            "jerk_psd": [float(v) for v in psd],
            "measurement_std_estimated": std_estimated,
            "jerk_psd_estimated": psd_estimated,
            "process_noise_ratio": [float(v) for v in ratio],
            "gains": ["time_varying" if flag else "steady_state" for flag in short],
            "start_samples_from_reversed_pass": [int(v) for v in splices],
            **estimator,
        }
        return SmoothedStates(states, settings)

    def differentiate(self, values: np.ndarray, dt_s: float) -> DerivativeResult:
        """Smoothed velocity ``(n, c)`` of ``values`` ``(n, c)`` sampled every ``dt_s`` s."""
        states, settings = self.smooth(values, dt_s)
        return DerivativeResult(np.ascontiguousarray(states[:, :, 1]), settings)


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
    dt = _check_dt(dt_s, method)
    array = _check_values(values, dt, method, 2)
    n_channels = array.shape[1]
    stds = _per_channel(measurement_std, n_channels, "measurement_std", method)
    psds = _per_channel(jerk_psd, n_channels, "jerk_psd", method)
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


# ----------------------------------------------------------------------------------------
# Registry and entry point

DERIVATIVE_METHODS: dict[str, type] = {
    ForwardDifference.name: ForwardDifference,
    CentralDifference.name: CentralDifference,
    SavitzkyGolay.name: SavitzkyGolay,
    RtsSmoother.name: RtsSmoother,
}


def differentiate(
    values: np.ndarray, dt_s: float, method: str = "rts", **options: Any
) -> DerivativeResult:
    """Differentiate uniformly sampled signals with a named method.

    Parameters
    ----------
    values
        ``(n_samples, n_channels)`` float64 signals, time on axis 0, finite.
    dt_s
        Sample step, s.
    method
        A key of `DERIVATIVE_METHODS`: ``fd``, ``central``, ``savgol`` or ``rts``.
    **options
        Settings of that method (its constructor arguments).

    Returns
    -------
    `DerivativeResult`: derivative ``(n_samples, n_channels)`` in unit/s and the settings.

    Raises
    ------
    SchemaError
        For an unknown method or option, too few samples for the method, or non-finite
        values.
    """
    if method not in DERIVATIVE_METHODS:
        raise SchemaError(
            f"unknown derivative method {method!r}; use one of {', '.join(DERIVATIVE_METHODS)}"
        )
    cls = DERIVATIVE_METHODS[method]
    valid = [field.name for field in dataclasses.fields(cls)]
    unknown = sorted(set(options) - set(valid))
    if unknown:
        listing = ", ".join(valid) if valid else "none"
        raise SchemaError(
            f"unknown option {', '.join(unknown)} for derivative method {method!r}; "
            f"valid options: {listing}"
        )
    return cls(**options).differentiate(values, dt_s)
