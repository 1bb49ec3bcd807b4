"""Second-order central differences, one-sided second-order at both ends."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from sysid.prep.derivatives.base import DerivativeMethod, DerivativeResult


@dataclass(frozen=True)
class CentralDifference(DerivativeMethod):
    """Second-order central differences, one-sided second-order at both ends."""

    name: ClassVar[str] = "central"

    def min_samples(self, dt_s: float) -> int:
        return 3

    def _differentiate(self, array: np.ndarray, dt_s: float) -> DerivativeResult:
        derivative = np.gradient(array, dt_s, axis=0, edge_order=2)
        return DerivativeResult(derivative, {"method": self.name, "edge_order": 2})
