"""Validation: one-step and multi-step errors of models on held-out flights, the metrics file.

The public API is re-exported here; the modules behind it may move.
"""

from __future__ import annotations

from sysid.validate.metrics import read_metrics, validate, validate_metrics, write_metrics
from sysid.validate.results import FORMAT_VERSION, Metrics, ModelScores, RolloutCurve, ScpSummary
from sysid.validate.rollout import (
    NaiveCV,
    RolloutResult,
    ValidationError,
    attitude_error_rad,
    naive_cv,
    rollout_errors,
)
from sysid.validate.scoring import one_step_rmse, predict_derivatives, rmse_of_errors
from sysid.validate.traces import FlightTraces, ModelUnderTest, OneStepResults, one_step_results

__all__ = [
    "FORMAT_VERSION",
    "FlightTraces",
    "Metrics",
    "ModelScores",
    "ModelUnderTest",
    "NaiveCV",
    "OneStepResults",
    "RolloutCurve",
    "ScpSummary",
    "RolloutResult",
    "ValidationError",
    "attitude_error_rad",
    "naive_cv",
    "one_step_results",
    "one_step_rmse",
    "predict_derivatives",
    "read_metrics",
    "rmse_of_errors",
    "rollout_errors",
    "validate",
    "validate_metrics",
    "write_metrics",
]
