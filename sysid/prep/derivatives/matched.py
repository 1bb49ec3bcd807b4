"""What a dataset's differentiator makes of a true derivative, as a convolution.

A smoother's targets are the true derivative low-passed: a model fitted to them without the
same low pass fits its gains low by as much as the pass attenuates (ARCHITECTURE.md,
"Grey-box"). `target_response` replays the differentiator a flight's targets were made with
(`replay_differentiator`: the method and the noise levels its settings record) on the
integral of a unit impulse; the response is the kernel that a predicted derivative is
convolved with to be compared with those targets.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.signal

from sysid.prep.derivatives.base import DerivativeMethod
from sysid.prep.derivatives.central import CentralDifference
from sysid.prep.derivatives.fd import ForwardDifference
from sysid.prep.derivatives.rts import RtsSmoother
from sysid.prep.derivatives.savgol import SavitzkyGolay

# The record the impulse response is measured on: a smoother's has long decayed within it
# (its half-width is a few hundred samples at the lowest crossover the noise estimator
# gives).
KERNEL_MAX_SAMPLES = 8193
# The kernel's half-width: its tails beyond it hold this fraction of its mass. Farther than
# that from a record's ends, the convolution matches the differentiator to about this
# fraction of the signal (a smoother's gains have settled, a stencil has its interior form).
KERNEL_TAIL = 1e-3


def replay_differentiator(settings: Any, channels: Sequence[int]) -> DerivativeMethod | None:
    """The differentiator that made a dataset's targets, as a fixed linear operator: an
    ``rts`` smoother keeps the noise levels it estimated on each channel.

    Parameters
    ----------
    settings
        The dataset's ``meta.derivative``.
    channels
        State channels (indices into the 12 states), one column each of the operator's input.

    Returns
    -------
    The method, or None for exact targets (a simulator's truth) and for settings of no
    known method.
    """
    if not isinstance(settings, Mapping):
        return None
    method = settings.get("method")
    try:
        if method == RtsSmoother.name:
            std, psd = settings["measurement_std"], settings["jerk_psd"]
            return RtsSmoother(
                measurement_std=[float(std[c]) for c in channels],
                jerk_psd=[float(psd[c]) for c in channels],
            )
        if method == SavitzkyGolay.name:
            return SavitzkyGolay(window_s=float(settings["window_s"]), order=int(settings["order"]))
    except (KeyError, IndexError, TypeError, ValueError):
        return None
    if method == ForwardDifference.name:
        return ForwardDifference()
    if method == CentralDifference.name:
        return CentralDifference()
    return None


@dataclass(frozen=True)
class TargetResponse:
    """How one flight's differentiator sees a true derivative, per channel.

    Parameters
    ----------
    kernel
        ``(2 w + 1, c)`` impulse response, centred on row ``w``.
    settled
        ``(n, c)`` the rows farther than a channel's half-width from the flight's ends,
        where `__call__` matches the differentiator to `KERNEL_TAIL`.
    """

    kernel: np.ndarray
    settled: np.ndarray

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """The differentiator's view ``(n, c)`` of derivatives `x` ``(n, c)``."""
        w = (len(self.kernel) - 1) // 2
        full = scipy.signal.fftconvolve(x, self.kernel, axes=0)
        return full[w : w + len(x)]


def target_response(
    settings: Any, channels: Sequence[int], n_samples: int, dt_s: float
) -> TargetResponse | None:
    """The `TargetResponse` of one flight.

    Parameters
    ----------
    settings
        The flight's ``meta.derivative``.
    channels
        State channels whose derivatives are the targets.
    n_samples
        The flight's rows.
    dt_s
        Its sample step, s.

    Returns
    -------
    The response, or None where `replay_differentiator` is.
    """
    method = replay_differentiator(settings, channels)
    if method is None:
        return None
    n = int(n_samples)
    # measured on a record long enough for any kernel, not the flight's: on a flight shorter
    # than its support the kernel would be cut by the flight's ends
    length = max(KERNEL_MAX_SAMPLES, method.min_samples(dt_s))
    length += 1 - length % 2
    centre = (length - 1) // 2
    # the cumulative trapezoid of a unit impulse at the centre, in every channel
    step = np.where(np.arange(length) > centre, dt_s, 0.0)
    step[centre] = 0.5 * dt_s
    values = np.repeat(step[:, None], len(channels), axis=1)
    kernel = np.nan_to_num(method.differentiate(values, dt_s).derivative)
    mass = np.abs(kernel)
    # the mass beyond centre +- w, for every w: the sums of each side's far tail
    left = np.vstack([np.zeros(len(channels)), np.cumsum(mass[:centre][::-1], axis=0)])
    right = np.vstack([np.zeros(len(channels)), np.cumsum(mass[centre + 1 :], axis=0)])
    outside = (left[-1] - left) + (right[-1] - right)
    widths = np.argmax(outside <= KERNEL_TAIL * mass.sum(axis=0), axis=0)
    w = int(widths.max())
    rows = np.arange(n)[:, None]
    settled = (rows >= widths) & (rows < n - widths)
    return TargetResponse(kernel[centre - w : centre + w + 1], settled)
