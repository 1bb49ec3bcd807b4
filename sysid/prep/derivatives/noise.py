"""Noise estimators of the ``rts`` smoother: measurement noise and jerk density per channel.

`estimate_spectral_noise` (the default) reads the noise floor and the signal-noise crossover
from each channel's spectrum; `estimate_measurement_std` and `estimate_jerk_psd` are the
difference estimators. The ``*_rows`` variants take channels on rows, as the smoother does.
"""

from __future__ import annotations

from math import comb
from typing import NamedTuple

import numpy as np
import scipy.signal

from sysid.prep.derivatives.base import check_dt, check_values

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
# Fewest samples the rts noise estimators accept.
RTS_MIN_SAMPLES_ESTIMATED = 16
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
    dt = check_dt(dt_s, "estimate_spectral_noise")
    array = check_values(values, dt, "estimate_spectral_noise", RTS_MIN_SAMPLES_ESTIMATED)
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
        crossover[channel] = _crossover_hz(psd[channel], freqs, k, level, nyquist)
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


def _crossover_hz(
    psd: np.ndarray, freqs: np.ndarray, k: int, level: float, nyquist: float
) -> float:
    """The signal-noise crossover of one channel whose floor window starts at bin ``k``."""
    # Where the spectrum crosses FLOOR_PEAK_FACTOR * level, log-log interpolated between
    # the bins about the window's start.
    threshold = FLOOR_PEAK_FACTOR * level
    above, at = psd[k - 1], psd[k]
    if above > threshold and 0.0 < at <= threshold:
        fraction = np.log(above / threshold) / np.log(above / at)
        crossing = freqs[k - 1] * (freqs[k] / freqs[k - 1]) ** fraction
    else:
        crossing = freqs[k]
    return min(nyquist, crossing * (FLOOR_PEAK_FACTOR - 1.0) ** (1 / 6))
