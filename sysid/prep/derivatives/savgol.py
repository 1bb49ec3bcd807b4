"""Savitzky-Golay derivative: a local polynomial fit over a sliding window."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import scipy.signal

from sysid.prep.derivatives.base import DerivativeMethod, DerivativeResult
from sysid.prep.derivatives.options import positive_float, positive_int


@dataclass(frozen=True)
class SavitzkyGolay(DerivativeMethod):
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
        window_s = positive_float(self.window_s, "window_s", self.name)
        order = positive_int(self.order, "order", self.name)
        samples = max(int(round(window_s / dt_s)), order + 2)
        if samples % 2 == 0:
            samples += 1
        return samples, order

    def min_samples(self, dt_s: float) -> int:
        return self._window_samples(dt_s)[0]

    def _differentiate(self, array: np.ndarray, dt_s: float) -> DerivativeResult:
        window, order = self._window_samples(dt_s)
        derivative = scipy.signal.savgol_filter(
            array, window, order, deriv=1, delta=dt_s, axis=0, mode="interp"
        )
        settings = {
            "method": self.name,
            "window_s": float(self.window_s),
            "order": order,
            "window_samples": window,
            "mode": "interp",
        }
        return DerivativeResult(derivative, settings)
