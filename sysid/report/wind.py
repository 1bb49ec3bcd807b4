"""The report's wind estimates: per model and held-out flight, the wind it estimated with its
uncertainty, beside the simulator's truth where the flight carries one (``sim_truth``).

The rows come from the metrics (`sysid.validate.results.ModelScores.wind_estimate`, written by
`sysid.validate.adapt`); nothing is computed here but the formatting.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from sysid.validate.results import Metrics

__all__ = ["wind_context"]


def _vector(values: Sequence[float] | None, stderr: Sequence[float] | None = None) -> str:
    """``(n, e, d)`` to 2 decimals, each with its ``± stderr`` when given."""
    if values is None:
        return "—"
    if stderr is None:
        return "(" + ", ".join(f"{v:.2f}" for v in values) + ")"
    return "(" + ", ".join(f"{v:.2f} ± {s:.2f}" for v, s in zip(values, stderr, strict=True)) + ")"


def _speed(values: Sequence[float] | None, stderr: Sequence[float] | None = None) -> str:
    """The horizontal speed (m/s), with its first-order standard error when given."""
    if values is None:
        return "—"
    north, east = float(values[0]), float(values[1])
    speed = math.hypot(north, east)
    if stderr is None or speed == 0.0:
        return f"{speed:.2f}"
    se = math.hypot(north * float(stderr[0]), east * float(stderr[1])) / speed
    return f"{speed:.2f} ± {se:.2f}"


def wind_context(metrics: Metrics | None) -> list[dict[str, str]]:
    """Rows of the report's wind table: model, flight, estimate ± standard error, truth, error.

    Parameters
    ----------
    metrics
        Validation results; None, or one where no model estimated a wind, gives no rows.
    """
    if metrics is None:
        return []
    rows = []
    for name, scores in metrics.models.items():
        for entry in scores.wind_estimate or []:
            est: Any = entry.get("wind_m_s")
            se: Any = entry.get("stderr_m_s")
            truth: Any = entry.get("truth_m_s")
            error = entry.get("error_m_s")
            rows.append(
                {
                    "model": str(name),
                    "flight": f"{entry.get('flight')}#{entry.get('segment', 0)}",
                    "method": str(entry.get("method", "")),
                    "until_s": f"{float(entry.get('until_s', float('nan'))):.3g}",
                    "wind": _vector(est, se),
                    "speed": _speed(est, se),
                    "truth": _vector(truth),
                    "truth_speed": _speed(truth),
                    "error": "—" if error is None else f"{float(error):.2f}",
                }
            )
    return rows
