"""The contract of a differentiation method, and the input checks every method shares.

A method is a small frozen dataclass whose fields are its settings (stored as given), with
``min_samples(dt_s)`` (which also checks its options) and ``_differentiate(array, dt_s)``.
`DerivativeMethod.differentiate` validates the input once (`check_dt`, then `check_values`
with the method's ``min_samples``) and hands the checked float64 ``(n, c)`` array to
``_differentiate``: no method re-validates its input.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, ClassVar, NamedTuple

import numpy as np

from sysid.errors import SchemaError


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


def check_values(values: np.ndarray, dt_s: float, method: str, min_samples: int) -> np.ndarray:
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


def check_dt(dt_s: float, method: str) -> float:
    dt = float(dt_s)
    if not np.isfinite(dt) or dt <= 0.0:
        raise SchemaError(f"{method}: the sample step dt_s must be positive and finite, got {dt_s}")
    return dt


class DerivativeMethod(ABC):
    """Base of the methods: validate the input once, then differentiate the checked array."""

    name: ClassVar[str]

    @abstractmethod
    def min_samples(self, dt_s: float) -> int:
        """Fewest samples the method accepts at step ``dt_s``; raises for bad options.

        Parameters
        ----------
        dt_s
            Sample step (s); a method whose window is set in seconds (``savgol``) needs it.
        """

    @abstractmethod
    def _differentiate(self, array: np.ndarray, dt_s: float) -> DerivativeResult:
        """Differentiate a checked float64 ``(n, c)`` array sampled every ``dt_s`` seconds."""

    def _validated(self, values: np.ndarray, dt_s: float) -> tuple[np.ndarray, float]:
        """``values`` as a checked float64 ``(n, c)`` array and ``dt_s`` as a checked step."""
        dt = check_dt(dt_s, self.name)
        return check_values(values, dt, self.name, self.min_samples(dt)), dt

    def differentiate(self, values: np.ndarray, dt_s: float) -> DerivativeResult:
        """Differentiate ``values`` ``(n, c)`` sampled every ``dt_s`` seconds.

        Parameters
        ----------
        values
            ``(n_samples, n_channels)`` samples (any unit) on a uniform grid; finite, and at least
            `min_samples` rows.
        dt_s
            Sample step (s), positive and finite.
        """
        array, dt = self._validated(values, dt_s)
        return self._differentiate(array, dt)
