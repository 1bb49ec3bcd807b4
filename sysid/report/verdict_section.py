"""The report's first screen: which family to use for what, and the numbers behind it.

Renders `sysid.validate.verdict.Verdict` (the one rule, which the terminal prints too); it
computes nothing.
"""

from __future__ import annotations

from typing import Any

from sysid.report.sections import fmt
from sysid.validate.verdict import Verdict

USES = {
    "prediction": "predicting the vehicle's motion",
    "control": "synthesising a controller (sysid control)",
    "export": "exporting physical parameters",
}


def verdict_context(verdict: Verdict) -> dict[str, Any]:
    """The verdict's sentences and its key table, as the template shows them.

    Parameters
    ----------
    verdict
        What `sysid.validate.verdict.verdict` returned for the report's metrics.
    """
    picks = [
        {
            "use": p.use,
            "purpose": USES.get(p.use, p.use),
            "name": p.name,
            "value": None if p.value is None else f"{fmt(p.value)} {p.unit}",
            "reason": p.reason,
        }
        for p in verdict.picks
    ]
    rows = [
        {
            "name": r.name,
            "baseline": r.baseline,
            "cells": [fmt(v) for v in (r.pos_err_m, r.att_err_rad, r.accel, r.angular_accel)],
            "picked": sorted(p.use for p in verdict.picks if p.name == r.name),
        }
        for r in verdict.rows
    ]
    return {
        "horizon_s": f"{verdict.horizon_s:g}",
        "primary": verdict.primary_label,
        "by_rollout": verdict.primary.startswith("pos@"),
        "picks": picks,
        "rows": rows,
    }


__all__ = ["USES", "verdict_context"]
