"""The batch report page: the largest group's report with a batch section, or that section alone.

The page is rendered from ``sysid/report/templates/batch.html.j2`` with the report's own
jinja2 environment. With a compared group, the template extends ``report.html.j2`` and fills
its ``extra_sections`` block, so the report's sections stay as `sysid.report.build_report` makes
them; without one it is a standalone page of the batch tables. This module only builds the
batch section's data (plain strings; the template escapes them).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from sysid.atomic import atomic_write_text
from sysid.batch.config import Pipeline
from sysid.batch.results import ROLLOUT_HORIZONS_S, horizon_label
from sysid.batch.steps import PipelineResult
from sysid.report.figures import error_against_wind_speed, figure_json, model_colours
from sysid.report.render import environment, page_context
from sysid.validate.results import Metrics
from sysid.validate.verdict import Verdict, verdict

TEMPLATE = "batch.html.j2"
VALUE_COLUMNS = (
    "rmse_accel",
    "rmse_angular_accel",
    *(f"pos_err_m_{horizon_label(h)}" for h in ROLLOUT_HORIZONS_S),
    *(f"att_err_rad_{horizon_label(h)}" for h in ROLLOUT_HORIZONS_S),
    "diverged",
)
# the per-tag tables compare models by their mean position error at the middle horizon
BY_TAG_KEY = "pos_err_m_" + horizon_label(ROLLOUT_HORIZONS_S[1])


def _fmt(value: Any) -> str:
    """A cell's text: floats to 4 significant digits, None empty."""
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def _per_log_table(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Every (log, model) row: its columns (``left``: a text column) and cells."""
    tag_cols = sorted({k for r in rows for k in r if k.startswith("tag_")})
    head = ["flight", "group", "role", *tag_cols, "model", *VALUE_COLUMNS, "status", "error"]
    return {
        "columns": [c.removeprefix("tag_") for c in head],
        "rows": [
            {
                "failed": r.get("status") == "failed",
                "cells": [{"text": _fmt(r.get(c)), "left": c not in VALUE_COLUMNS} for c in head],
            }
            for r in rows
        ],
    }


def _mean_cell(rows: Sequence[Mapping[str, Any]], tag: str, value: Any, model: str) -> str:
    """``<mean pos error> / <mean accel RMSE>`` of a model's rows with tag value, or ""."""
    sel = [r for r in rows if r.get(tag) == value and r.get("model") == model]
    pos = [r[BY_TAG_KEY] for r in sel if r.get(BY_TAG_KEY) is not None]
    acc = [r["rmse_accel"] for r in sel if r.get("rmse_accel") is not None]
    return f"{sum(pos) / len(pos):.3g} / {sum(acc) / len(acc):.3g}" if pos and acc else ""


def _by_tag_tables(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per tag: the mean errors of each model per value of the tag (per-condition comparison)."""
    tag_cols = sorted({k for r in rows for k in r if k.startswith("tag_")})
    models = sorted({r["model"] for r in rows if r.get("model")})
    tables = []
    for tag in tag_cols:
        values = sorted({r[tag] for r in rows if r.get(tag) is not None})
        if not values:
            continue
        tables.append(
            {
                "name": tag.removeprefix("tag_"),
                "models": models,
                "rows": [
                    {"value": str(v), "cells": [_mean_cell(rows, tag, v, m) for m in models]}
                    for v in values
                ],
            }
        )
    return tables


def _condition_table(comparison: Mapping[str, Any]) -> list[dict[str, str]]:
    """A condition's rows: per model, its one-step RMSEs and diverged rollouts."""
    rows = []
    for name, scores in (comparison.get("models") or {}).items():
        rmse = scores.get("one_step_rmse") or {}
        roll = scores.get("rollout") or {}
        diverged = roll.get("diverged")
        rows.append(
            {
                "model": str(name),
                "accel": _fmt(rmse.get("accel")),
                "angular_accel": _fmt(rmse.get("angular_accel")),
                "diverged": "" if diverged is None else f"{diverged} / {roll.get('starts')}",
            }
        )
    return rows


def conditions_context(
    metrics: Mapping[str, Any], colours: Mapping[str, str] | None = None
) -> dict[str, Any]:
    """Per fit group and condition (``[conditions]``), a comparison table; and the points of
    the error-against-wind-speed plot (model -> (speed, accel RMSE)) with the training speeds.

    Parameters
    ----------
    metrics
        The batch's ``metrics.json`` content.
    colours
        Model -> colour of the report's other plots (None: `model_colours` of the models).
    """
    tables, points = [], {}
    trained = [
        float(log["tags"]["wind_speed_m_s"])
        for log in (metrics.get("logs") or {}).values()
        if log.get("role") == "train" and (log.get("tags") or {}).get("wind_speed_m_s") is not None
    ]
    for group_name, group in (metrics.get("groups") or {}).items():
        for condition, entry in (group.get("conditions") or {}).items():
            comparison = entry.get("comparison") or {}
            speed = entry.get("wind_speed_m_s")
            tables.append(
                {
                    "group": str(group_name),
                    "name": str(condition),
                    "speed": "" if speed is None else f"{float(speed):g}",
                    "flights": ", ".join(entry.get("flights") or []),
                    "adapt": comparison.get("adapt_s"),
                    "unseen": bool(entry.get("unseen")),
                    "rows": _condition_table(comparison),
                }
            )
            if speed is None:
                continue
            for name, scores in (comparison.get("models") or {}).items():
                accel = (scores.get("one_step_rmse") or {}).get("accel")
                if accel is not None:
                    points.setdefault(str(name), []).append((float(speed), float(accel)))
    figure = None
    if points:
        palette = {**model_colours(list(points)), **(colours or {})}
        fig = error_against_wind_speed(points, palette, trained_m_s=trained)
        figure = {"id": "fig-batch-wind", "json": figure_json(fig)}
    return {"tables": tables, "figure": figure}


def batch_context(
    pipeline: Pipeline, metrics: Mapping[str, Any], rows: Sequence[Mapping[str, Any]]
) -> dict[str, Any]:
    """The ``batch`` variable of ``batch.html.j2``: failures, warnings and the tables."""
    return {
        "standalone": True,
        "title": pipeline.report_title,
        "file": str(metrics.get("file")),
        "sysid_version": str(metrics.get("sysid_version")),
        "failures": [(step, str(error)) for step, error in (metrics.get("failures") or {}).items()],
        "warnings": list(metrics.get("warnings") or []),
        "per_log": _per_log_table(rows),
        "by_tag": _by_tag_tables(rows),
        "by_tag_key": BY_TAG_KEY,
        "conditions": conditions_context(metrics),
        "group": None,
    }


def _fitted_models(group: Mapping[str, Any]) -> list[dict[str, Any]]:
    return [
        m for report in group["fit"].values() for m in (report or {}).get("models", {}).values()
    ]


def _largest_compared_group(metrics: Mapping[str, Any]) -> str | None:
    """The group whose comparison has the most held-out datasets (ties: the last name)."""
    compared = [n for n, g in metrics["groups"].items() if g.get("comparison") is not None]
    if not compared:
        return None
    return max(compared, key=lambda n: (len(metrics["groups"][n]["comparison_files"]), n))


def group_model_dirs(metrics: Mapping[str, Any]) -> dict[str, Path]:
    """The model folders of the page's group (the largest compared group), by family.

    Parameters
    ----------
    metrics
        A batch's metrics.json, as read.
    """
    name = _largest_compared_group(metrics)
    if name is None:
        return {}
    models = _fitted_models(metrics["groups"][name])
    return {str(m.get("family")): Path(m["path"]) for m in models if m.get("path")}


def batch_verdict(result: PipelineResult) -> tuple[str, Verdict] | None:
    """The report page's verdict for a finished run: its group's name and `Verdict`.

    The group is the one the page shows (the largest compared group), at the pipeline's
    ``[report] horizon_s``, so the terminal and the page agree; None without a comparison.

    Parameters
    ----------
    result
        What `sysid.batch.run_pipeline` returned.
    """
    if not result.metrics_path.is_file():
        return None
    metrics = json.loads(result.metrics_path.read_text())
    name = _largest_compared_group(metrics)
    if name is None:
        return None
    comparison = Metrics.from_json(metrics["groups"][name]["comparison"])
    return name, verdict(comparison, result.report_horizon_s)


def _render(context: Mapping[str, Any]) -> str:
    # The report's own environment (loader, autoescape, strict undefined), so the batch page
    # renders exactly as the report does.
    return environment().get_template(TEMPLATE).render(**context)


def render_batch_page(
    pipeline: Pipeline,
    metrics: Mapping[str, Any],
    rows: Sequence[Mapping[str, Any]],
    control: Any = None,
) -> str:
    """The batch page's HTML (`write_batch_report`); `control` as for `build_report`."""
    batch = batch_context(pipeline, metrics, rows)
    name = _largest_compared_group(metrics)
    if name is None:
        return _render({"batch": batch})
    group = metrics["groups"][name]
    context = page_context(
        [Path(m["path"]) for m in _fitted_models(group)],
        group["comparison_files"],
        metrics=group["comparison"],
        command=f"sysid batch {pipeline.path}",
        config=pipeline.path.read_text(),
        horizon_s=pipeline.report_horizon_s,
        control=control,
    )
    batch["standalone"] = False
    batch["conditions"] = conditions_context(metrics, context.get("colours"))
    batch["group"] = {
        "name": name,
        "datasets": len(group["comparison_files"]),
        "others": [n for n in metrics["groups"] if n != name],
    }
    return _render({**context, "batch": batch})


def write_batch_report(
    pipeline: Pipeline,
    metrics: Mapping[str, Any],
    rows: Sequence[Mapping[str, Any]],
    path: Path,
    control: Any = None,
) -> Path:
    """One comparison report across the logs, conditions and models of a batch.

    The page is `sysid.report.build_report` of the largest fit group (its models on its
    held-out flights, ``metrics["groups"][name]["comparison"]``) with a batch section added:
    failures, every (log, model) row of the results table, and the mean errors of each model
    per value of each tag. Without any compared group it is the batch section alone. Given
    `control` (a control.json of ``sysid control``), the report has its closed-loop section.
    """
    text = render_batch_page(pipeline, metrics, rows, control)
    # A report is meant to be shared, so not the temporary file's private mode.
    return atomic_write_text(path, text, mode=0o644)
