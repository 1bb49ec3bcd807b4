"""Which model to use: one primary metric, one rule, shared by the terminal and the report.

The primary metric is the open-loop rollout's mean position error at a horizon the user sets
(`DEFAULT_HORIZON_S`, 0.5 s; ``sysid report --horizon S``, ``[report] horizon_s``): it is
what a model is for (predicting where the vehicle goes), and, unlike a one-step error at 100 Hz,
a baseline that repeats the last sample does not win it for free. One-step RMSEs are secondary
and shown beside it. Where no rollout was computed, the one-step accel RMSE is the metric, and
the verdict says so.

The rule (`verdict`):

- **prediction**: the fitted family with the lowest primary metric;
- **control**: among the families ``sysid control`` can fly (every fitted family: each commands
  motors and is synthesised into LQR or MPC), the lowest SCP tracking position RMSE where SCP
  tracking was computed (what MPC solves), else the lowest primary metric;
- **export**: the grey-box family (`GREYBOX_FAMILIES`: physical parameters that export) with
  the lowest primary metric.

The baselines (`BASELINES`) are scored for reference and never picked. Ties keep the order of
the metrics file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sysid.validate.results import Metrics, ModelScores

BASELINES = ("naive-cv", "naive-ca")
GREYBOX_FAMILIES = ("greybox", "greybox-wind")
DEFAULT_HORIZON_S = 0.5


@dataclass(frozen=True)
class VerdictRow:
    """One model's numbers behind the verdict.

    Attributes
    ----------
    name
        The model's name in the metrics (its family, or its folder's name).
    baseline
        True for ``naive-cv`` and ``naive-ca``.
    pos_err_m, att_err_rad
        Rollout errors at the horizon (m, rad); None where not computed.
    accel, angular_accel
        One-step RMSEs (m/s^2, rad/s^2); None where not computed.
    scp_pos_m
        SCP tracking position RMSE (m); None where not computed.
    """

    name: str
    baseline: bool
    pos_err_m: float | None
    att_err_rad: float | None
    accel: float | None
    angular_accel: float | None
    scp_pos_m: float | None


@dataclass(frozen=True)
class Pick:
    """The family to use for one purpose, with the number it won on.

    Attributes
    ----------
    use
        ``"prediction"``, ``"control"`` or ``"export"``.
    name
        The model picked; None where no model qualifies.
    metric
        What it was ranked on (``"pos@0.5s"``, ``"scp_pos"``, ``"accel"``).
    value
        Its value of that metric; None where no model qualifies.
    unit
        The metric's unit.
    reason
        One sentence: why this model, or why none.
    """

    use: str
    name: str | None
    metric: str
    value: float | None
    unit: str
    reason: str


@dataclass(frozen=True)
class Verdict:
    """Which model to use for prediction, control and export, and the table behind it.

    Attributes
    ----------
    horizon_s
        The horizon of the primary metric (s).
    primary
        The primary metric's key: ``"pos@<h>s"``, or ``"accel"`` where no rollout reaches it.
    primary_label
        How the page and the terminal name it.
    picks
        One `Pick` per use, in the order prediction, control, export.
    rows
        Every model's numbers, fitted ones by the primary metric (best first), then the
        baselines.
    """

    horizon_s: float
    primary: str
    primary_label: str
    picks: tuple[Pick, ...]
    rows: tuple[VerdictRow, ...]

    def pick(self, use: str) -> Pick:
        """The pick for `use` (``"prediction"``, ``"control"`` or ``"export"``).

        Parameters
        ----------
        use
            One of the uses.
        """
        for p in self.picks:
            if p.use == use:
                return p
        raise KeyError(f"no pick for {use!r}; use prediction, control or export")


def _finite(value: object) -> float | None:
    if isinstance(value, (int, float)) and math.isfinite(float(value)):
        return float(value)
    return None


def _row(name: str, scores: ModelScores, horizon_s: float) -> VerdictRow:
    one = scores.one_step_rmse or {}
    roll = scores.rollout
    return VerdictRow(
        name=name,
        baseline=scores.family in BASELINES or name in BASELINES,
        pos_err_m=_finite(roll.at(horizon_s, "pos_err_m")) if roll is not None else None,
        att_err_rad=_finite(roll.at(horizon_s, "att_err_rad")) if roll is not None else None,
        accel=_finite(one.get("accel")),
        angular_accel=_finite(one.get("angular_accel")),
        scp_pos_m=_finite(scores.scp.pos_rmse_m) if scores.scp is not None else None,
    )


def _lowest(rows: list[VerdictRow], attr: str) -> VerdictRow | None:
    scored = [r for r in rows if getattr(r, attr) is not None]
    return min(scored, key=lambda r: getattr(r, attr)) if scored else None


def verdict(metrics: Metrics, horizon_s: float = DEFAULT_HORIZON_S) -> Verdict:
    """Which family to use for prediction, control and export (the module's rule).

    Parameters
    ----------
    metrics
        Validation results (`sysid.validate.validate_metrics`, or a metrics.json read back).
    horizon_s
        Horizon of the primary metric (s), positive; a rollout shorter than it makes the
        one-step accel RMSE the metric.

    Returns
    -------
    Verdict
        The picks and the rows behind them.
    """
    if not (math.isfinite(horizon_s) and horizon_s > 0):
        raise ValueError(f"the verdict's horizon must be a positive number of seconds: {horizon_s}")
    rows = [_row(name, m, horizon_s) for name, m in metrics.models.items()]
    fitted = [r for r in rows if not r.baseline]
    by_rollout = any(r.pos_err_m is not None for r in fitted)
    attr, unit = ("pos_err_m", "m") if by_rollout else ("accel", "m/s²")
    primary = f"pos@{horizon_s:g}s" if by_rollout else "accel"
    label = (
        f"rollout position error at {horizon_s:g} s"
        if by_rollout
        else "one-step accel RMSE (no rollout reaches the horizon)"
    )
    if any(metrics.models[r.name].online_force_s for r in fitted):
        label += " (with each model's online force)"

    def pick(use: str, pool: list[VerdictRow], why: str, none: str) -> Pick:
        best = _lowest(pool, attr)
        if best is None:
            return Pick(use, None, primary, None, unit, none)
        return Pick(use, best.name, primary, getattr(best, attr), unit, why)

    picks = [pick("prediction", fitted, f"lowest {label}", "no fitted model was scored")]
    flown = _lowest(fitted, "scp_pos_m")
    if flown is not None:
        picks.append(
            Pick(
                "control",
                flown.name,
                "scp_pos",
                flown.scp_pos_m,
                "m",
                "lowest SCP tracking position RMSE (what MPC solves) of the families "
                "sysid control flies",
            )  # fmt: skip
        )
    else:
        picks.append(
            pick(
                "control",
                fitted,
                f"lowest {label} of the families sysid control flies",
                "no fitted model was scored",
            )  # fmt: skip
        )
    greybox = [
        r for r in fitted
        if r.name in GREYBOX_FAMILIES or metrics.models[r.name].family in GREYBOX_FAMILIES
    ]  # fmt: skip
    picks.append(
        pick(
            "export",
            greybox,
            f"grey-box family (physical parameters) with the lowest {label}",
            "no grey-box family was fitted: fit greybox for physical parameters",
        )  # fmt: skip
    )
    order = sorted(fitted, key=lambda r: (getattr(r, attr) is None, getattr(r, attr) or 0.0))
    return Verdict(
        horizon_s=horizon_s,
        primary=primary,
        primary_label=label,
        picks=tuple(picks),
        rows=tuple(order + [r for r in rows if r.baseline]),
    )


__all__ = [
    "BASELINES",
    "DEFAULT_HORIZON_S",
    "GREYBOX_FAMILIES",
    "Pick",
    "Verdict",
    "VerdictRow",
    "verdict",
]
