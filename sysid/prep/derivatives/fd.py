"""The forward difference: ``s_dot[n] = (s[n+1] - s[n]) / dt``, the last row NaN.

`forward_difference` is the one implementation in sysid; other layers (the report's
comparison of a dataset's targets with the raw difference) call it rather than copy it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from sysid.prep.derivatives.base import DerivativeMethod, DerivativeResult


def forward_difference(values: np.ndarray, dt_s: float) -> np.ndarray:
    """Forward difference ``(s[n+1] - s[n]) / dt_s`` along axis 0; the last row is NaN.

    Parameters
    ----------
    values
        Signals sampled every `dt_s` seconds, time on axis 0 (``(n,)`` or ``(n, c)``).
    dt_s
        Sample step, s.

    Returns
    -------
    Array of the shape of `values`, float64, in unit/s. No checks: callers that need them
    go through `differentiate` (``method="fd"``).
    """
    array = np.asarray(values, dtype=np.float64)
    derivative = np.full_like(array, np.nan)
    derivative[:-1] = np.diff(array, axis=0) / dt_s
    return derivative


@dataclass(frozen=True)
class ForwardDifference(DerivativeMethod):
    """Forward difference ``d[n] = (s[n+1] - s[n]) / dt``; the last row is NaN."""

    name: ClassVar[str] = "fd"

    def min_samples(self, dt_s: float) -> int:
        return 2

    def _differentiate(self, array: np.ndarray, dt_s: float) -> DerivativeResult:
        return DerivativeResult(forward_difference(array, dt_s), {"method": self.name})
