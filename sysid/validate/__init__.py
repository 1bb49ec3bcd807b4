"""Validation: one-step and multi-step errors of models on held-out flights, the metrics file.

The public API is re-exported here; the modules behind it may move. The names load on first
use (PEP 562), so that a light module of the package (`sysid.validate.settings`, the defaults
the command line's help shows) can be imported without the models behind the others.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sysid.validate.metrics import read_metrics, validate, validate_metrics, write_metrics
    from sysid.validate.results import (
        FORMAT_VERSION,
        Metrics,
        ModelScores,
        RolloutCurve,
        ScpSummary,
    )
    from sysid.validate.rollout import (
        NaiveCV,
        RolloutResult,
        ValidationError,
        attitude_error_rad,
        naive_cv,
        rollout_errors,
    )
    from sysid.validate.scoring import one_step_rmse, predict_derivatives, rmse_of_errors
    from sysid.validate.traces import (
        FlightTraces,
        ModelUnderTest,
        OneStepResults,
        one_step_results,
    )

# Public name -> the module that defines it.
_EXPORTS = {
    **dict.fromkeys(("read_metrics", "validate", "validate_metrics", "write_metrics"), "metrics"),
    **dict.fromkeys(
        ("FORMAT_VERSION", "Metrics", "ModelScores", "RolloutCurve", "ScpSummary"), "results"
    ),
    **dict.fromkeys(
        (
            "NaiveCV",
            "RolloutResult",
            "ValidationError",
            "attitude_error_rad",
            "naive_cv",
            "rollout_errors",
        ),
        "rollout",
    ),
    **dict.fromkeys(("one_step_rmse", "predict_derivatives", "rmse_of_errors"), "scoring"),
    **dict.fromkeys(
        ("FlightTraces", "ModelUnderTest", "OneStepResults", "one_step_results"), "traces"
    ),
}


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value  # looked up once
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})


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
