"""Validation: one-step and multi-step errors of models on held-out flights, the metrics file.

The public API is re-exported here; the modules behind it may move.
"""

from __future__ import annotations

from sysid.validate.metrics import read_metrics, validate, write_metrics
from sysid.validate.rollout import (
    NaiveCV,
    RolloutResult,
    ValidationError,
    attitude_error_rad,
    naive_cv,
    rollout_errors,
)

__all__ = [
    "NaiveCV",
    "RolloutResult",
    "ValidationError",
    "attitude_error_rad",
    "naive_cv",
    "read_metrics",
    "rollout_errors",
    "validate",
    "write_metrics",
]
