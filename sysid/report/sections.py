"""The report's context, one function per section: data, derivatives, models, comparison,
summary cards, warnings, provenance.

Each function turns typed results (`sysid.validate.results.Metrics`, the traces of
`sysid.validate.traces`), datasets' metadata and model records into the strings and small
records the template shows. Nothing here computes on model outputs: the numbers come from
`sysid.validate`.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import platform
import shlex
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from sysid.dataset import FlightDataset, sha256_file
from sysid.dataset_meta import DatasetMeta
from sysid.models import ALL_MODELS, DynamicsModel
from sysid.models.base import MODEL_FILE
from sysid.report import figures
from sysid.report.quality_section import quality_rows
from sysid.validate.results import Metrics, ModelScores
from sysid.validate.traces import DYNAMIC_TARGETS, FlightTraces
from sysid.validate.verdict import BASELINES, DEFAULT_HORIZON_S, Verdict

NAIVE = "naive-cv"  # BASELINES (sysid.validate.verdict): scored beside the models, never picked
NOT_COMPUTED = "not computed (pass --json metrics.json from `sysid validate`)"
ROLLOUT_TARGETS_S = (0.1, 0.5, 1.0)
TABLE_DIGITS = 3  # significant digits in the comparison table
MAX_COEFFICIENT_ROWS = 12
COEFFICIENT_COLUMNS = 6
LIBRARIES = ("numpy", "scipy", "pandas", "pyarrow", "torch", "plotly", "jinja2")


@dataclass
class ModelEntry:
    """One model folder: its name in the report, its model.json and the loaded model."""

    name: str
    path: Path
    record: dict[str, Any]
    model: DynamicsModel | None
    error: str | None = None

    @property
    def family(self) -> str:
        return str(self.record.get("family", "?"))


def source_of(ds: FlightDataset) -> dict[str, Any]:
    """The ``source`` record of a dataset's metadata ({path, sha256, format}), whatever its form.

    Simulated datasets name their source as a plain string (``"sysid.sim"``): its ``path``.
    Keys the record does not hold are left out.
    """
    return ds.meta.source.to_json()


# -- formatting -----------------------------------------------------------------------------


def fmt(value: Any, digits: int = 4) -> str:
    """A number to `digits` significant digits; None and non-finite as an em dash."""
    if value is None or isinstance(value, bool):
        return "—" if value is None else str(value)
    try:
        v = float(value)
    except (TypeError, ValueError):
        return str(value)
    if not math.isfinite(v):
        return "—"
    if v != 0 and (abs(v) >= 1e5 or abs(v) < 1e-3):
        return f"{v:.{max(digits - 1, 1)}e}"
    return f"{v:.{digits}g}"


def _float(value: Any) -> float | None:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _short_json(value: Any) -> str:
    return json.dumps(value, sort_keys=True, default=str)


def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "not installed"


# -- data section ---------------------------------------------------------------------------


def _range_text(declared: Any) -> str:
    """``lo … hi`` of a control range (`ControlsMeta.range`): one pair for all columns, or
    one per column."""
    ranges = declared or []
    if not isinstance(ranges, list) or not ranges:
        return ""
    if len(ranges) == 2 and all(isinstance(v, (int, float)) for v in ranges):
        ranges = [ranges]
    pairs = [tuple(r) for r in ranges if isinstance(r, (list, tuple)) and len(r) == 2]
    if not pairs:
        return str(ranges)
    if len(set(pairs)) == 1:
        return f"{fmt(pairs[0][0])} … {fmt(pairs[0][1])}"
    return "; ".join(f"{fmt(lo)} … {fmt(hi)}" for lo, hi in pairs)


def _source_record(ds: FlightDataset) -> dict[str, Any]:
    meta = ds.meta
    source = source_of(ds)
    return {
        "path": source.get("path", "(not recorded)"),
        "sha256": source.get("sha256", "(not recorded)"),
        "format": source.get("format") or meta.format or "",
        "profile": meta.profile or "",
        "vehicle": meta.vehicle,
        "segments": 0,
        "duration_s": 0.0,
        "streams": [
            {
                "stream": s.get("stream", ""),
                "group": s.get("group", ""),
                "count": s.get("count"),
                "rate_hz": fmt(s.get("rate_hz")),
                "time_source": s.get("time_source", ""),
                "gaps": [f"{fmt(a)}–{fmt(b)} s" for a, b in s.get("gaps_s") or []],
            }
            for s in meta.streams
        ],
        "gaps": [f"{fmt(a)}–{fmt(b)} s" for a, b in meta.gaps],
        "warnings": meta.warnings,
        "clock_offsets": {k: fmt(v) for k, v in meta.clock_offsets_s.items()},
    }


def _segment_record(ds: FlightDataset, source_path: str) -> dict[str, Any]:
    meta = ds.meta
    controls = meta.controls
    t = ds.t_s
    return {
        "name": ds.name,
        "flight": meta.flight,
        "segment": meta.segment,
        "start_s": fmt(t[0]),
        "end_s": fmt(t[-1]),
        "duration_s": fmt(ds.duration_s),
        "samples": ds.n_samples,
        "rate_hz": fmt(meta.rate_hz or (1 / ds.dt_s)),
        "control_kind": controls.kind,
        "control_columns": ", ".join(map(str, controls.columns)),
        "control_unit": controls.unit or "",
        "control_range": _range_text(controls.range),
        "saturated": meta.saturated_samples,
        "near_ground": _near_ground_text(ds),
        "derivative": meta.derivative_method or "none",
        "source": source_path,
    }


def _near_ground_text(ds: FlightDataset) -> str:
    """The share of a flight's samples near the ground, or why it is not known."""
    if "near_ground" not in ds.frame.columns:
        return "no rest level"
    return f"{100 * float(ds.frame['near_ground'].mean()):.1f} %"


def _finding_records(ds: FlightDataset) -> list[dict[str, Any]]:
    return [
        {
            "flight": ds.name,
            "check": f.get("check", ""),
            "signal": f.get("signal", ""),
            "axis": f.get("axis", ""),
            "factor": fmt(f.get("factor")),
            "offset_s": fmt(f.get("offset_s")),
            "correlation": fmt(f.get("correlation")),
            "problem": f.get("problem", ""),
            "message": f.get("message", ""),
        }
        for f in ds.meta.findings
    ]


def data_context(datasets: Sequence[FlightDataset]) -> dict[str, Any]:
    """Sources (one per source log), segments, consistency findings and the log-quality gate
    (once per source log) of the datasets."""
    sources: dict[str, dict[str, Any]] = {}
    segments, findings, quality = [], [], []
    for ds in datasets:
        source = source_of(ds)
        key = str(source.get("sha256") or source.get("path") or ds.name)
        first = key not in sources
        src = sources.setdefault(key, _source_record(ds))
        src["segments"] += 1
        src["duration_s"] += ds.duration_s
        segments.append(_segment_record(ds, src["path"]))
        findings.extend(_finding_records(ds))
        if first:
            quality.extend(quality_rows(ds, src["path"]))
    for src in sources.values():
        src["duration_s"] = fmt(src["duration_s"])
    return {
        "sources": list(sources.values()),
        "segments": segments,
        "findings": findings,
        "quality": quality,
    }


# -- derivatives section --------------------------------------------------------------------


def _short_settings(meta: DatasetMeta) -> list[tuple[str, str]]:
    info = meta.derivative
    return [(k, _short_json(v)) for k, v in sorted(info.items()) if k != "method"]


def derivative_context(
    with_targets: Sequence[tuple[FlightDataset, FlightTraces]], figure: dict[str, str]
) -> dict[str, Any]:
    """The first flight's targets against a forward difference (`figure`), and per flight the
    RMS of their difference, as `sysid.validate.traces` computed it."""
    ds, traces = with_targets[0]
    return {
        "dataset": ds.name,
        "method": traces.derivative_method or "?",
        "settings": _short_settings(ds.meta),
        "figure": figure,
        "columns": list(DYNAMIC_TARGETS),
        "rows": [
            {
                "name": t.name,
                "method": t.derivative_method or "?",
                "rms": [fmt(v) for v in t.target_minus_fd_rms.values()],
            }
            for _, t in with_targets
        ],
    }


# -- models section -------------------------------------------------------------------------


def _element(value: float, stderr: float | None) -> dict[str, str]:
    rel = abs(stderr / value) * 100 if stderr is not None and value != 0 else None
    ok = stderr is not None and math.isfinite(stderr)
    return {
        "value": fmt(value),
        "stderr": fmt(stderr) if ok else "",
        "rel": f"relative standard error {fmt(rel, 2)} %" if ok and rel is not None else "",
    }


def coefficient_table(coefficients: Mapping[str, Any]) -> dict[str, Any]:
    """Coefficients as table rows: one row per coefficient (per matrix row for 2-D ones).

    Vectors and matrix rows are laid out across numbered columns (the last index), at most
    `COEFFICIENT_COLUMNS` per row; longer ones continue on further rows. Each cell holds the
    value and its standard error.
    """
    groups = []
    width = 1
    for name, coef in coefficients.items():
        if not isinstance(coef, Mapping):
            coef = {"value": coef}
        unit = str(coef.get("unit") or "")
        try:
            value = np.asarray(coef.get("value"), dtype=float)
        except (TypeError, ValueError):
            groups.append(
                {"name": name, "unit": unit, "rows": [], "text": str(coef.get("value")), "more": 0}
            )
            continue
        try:
            raw = coef.get("stderr")
            stderr = None if raw is None else np.broadcast_to(np.asarray(raw, float), value.shape)
        except (TypeError, ValueError):
            stderr = None
        matrix = value.reshape(1, -1) if value.ndim <= 1 else value.reshape(-1, value.shape[-1])
        errors = None if stderr is None else stderr.reshape(matrix.shape)
        rows = []
        for i in range(min(matrix.shape[0], MAX_COEFFICIENT_ROWS)):
            for j0 in range(0, matrix.shape[1], COEFFICIENT_COLUMNS):
                j1 = min(j0 + COEFFICIENT_COLUMNS, matrix.shape[1])
                cells = [
                    _element(float(matrix[i, j]), None if errors is None else float(errors[i, j]))
                    for j in range(j0, j1)
                ]
                if value.ndim == 0:
                    label = ""
                elif value.ndim == 1:
                    label = f"[{j0}:{j1}]" if matrix.shape[1] > COEFFICIENT_COLUMNS else ""
                else:
                    lead = ", ".join(map(str, np.unravel_index(i, value.shape[:-1])))
                    label = f"[{lead}, :]" if j1 - j0 == matrix.shape[1] else f"[{lead}, {j0}:{j1}]"
                rows.append({"label": label, "cells": cells, "offset": j0})
                width = max(width, len(cells))
        more = max(matrix.shape[0] - MAX_COEFFICIENT_ROWS, 0)
        groups.append({"name": name, "unit": unit, "rows": rows, "text": "", "more": more})
    return {"groups": groups, "width": width}


def _architecture(record: Mapping[str, Any]) -> list[str]:
    """One line per net: features -> hidden ReLU layers -> outputs, with parameter counts."""
    state = record.get("state") or {}
    arch = state.get("architecture") if isinstance(state, Mapping) else None
    groups = list((arch or {}).get("groups") or [])
    if not groups:
        hidden = (record.get("hyperparameters") or {}).get("hidden")
        cls = ALL_MODELS.get(str(record.get("family")))
        if hidden is None and cls is not None:
            hidden = getattr(cls, "hidden_default", None)
        if hidden is None or not record.get("weights"):
            return []
        return [f"hidden layers {' → '.join(map(str, hidden))} (ReLU)"]
    lines = []
    split = len(groups) == 2 and all(g.get("outputs") == 3 for g in groups)
    for k, g in enumerate(groups):
        inputs = g.get("inputs")
        n_in = len(inputs) if isinstance(inputs, list) else int(inputs or 0)
        hidden = [int(h) for h in g.get("hidden") or []]
        n_out = int(g.get("outputs") or 0)
        dims = [n_in, *hidden, n_out]
        params = sum(a * b + b for a, b in zip(dims[:-1], dims[1:], strict=False))
        if split:
            role = ("f_v: linear acceleration", "f_ω: angular acceleration")[k]
        elif n_out == 6:
            role = "linear and angular acceleration"
        else:
            role = f"net {k + 1}"
        layers = " → ".join(f"{h} ReLU" for h in hidden) or "no hidden layer"
        lines.append(
            f"{role}: {n_in} features → {layers} → {n_out} outputs ({params:,} parameters)"
        )
    return lines


def models_context(entries: Sequence[ModelEntry]) -> list[dict[str, Any]]:
    out = []
    for entry in entries:
        r = entry.record
        lag = r.get("input_lag_s")
        out.append(
            {
                "name": entry.name,
                "family": entry.family,
                "path": str(entry.path),
                "control_kind": r.get("control_kind", ""),
                "input_columns": ", ".join(map(str, r.get("input_columns") or [])),
                "input_lag": ", ".join(fmt(v) for v in lag) if isinstance(lag, list) else "none",
                "fit_time_s": fmt(r.get("fit_time_s")),
                "hyperparameters": [
                    (k, _short_json(v)) for k, v in sorted((r.get("hyperparameters") or {}).items())
                ],
                "architecture": _architecture(r),
                "coefficients": coefficient_table(r.get("coefficients") or {}),
                "stderr_method": r.get("stderr_method") or "",
                "training": [
                    {
                        "name": d.get("name", ""),
                        "sha256": d.get("sha256", ""),
                        "hash_of": d.get("hash_of", ""),
                        "rows": d.get("n_rows", ""),
                    }
                    for d in r.get("training_data") or []
                ],
                "curve": r.get("training_curve"),
                "error": entry.error,
                "identification": identification_notes(r.get("identification")),
            }
        )
    return out


def identification_notes(record: Mapping[str, Any] | None) -> list[str]:
    """What a grey-box's model.json says the data did and did not identify, as sentences:
    geometry findings, quantities not identified, coefficients on a bound.

    Parameters
    ----------
    record
        The ``identification`` record of a model.json (None for other families).
    """
    if not isinstance(record, Mapping):
        return []
    notes = [str(f) for f in record.get("findings") or []]
    notes += [str(n) for n in record.get("not_identified") or []]
    notes += [f"on a bound: {b}" for b in record.get("at_bound") or []]
    return notes


def truth_context(metrics: Metrics | None) -> list[dict[str, str]]:
    """Rows of the fitted-against-truth table: the metrics' ``truth_comparison``, formatted.

    Parameters
    ----------
    metrics
        Validation results; None or one without simulated flights gives no rows.
    """
    if metrics is None:
        return []
    rows = []
    for row in metrics.truth_comparison or []:
        rel = row.rel_err
        rows.append(
            {
                "model": row.model,
                "flights": row.flights,
                "quantity": row.quantity,
                "unit": row.unit,
                "fitted": fmt(row.fitted),
                "truth": fmt(row.truth),
                "rel_err": "—" if rel is None else f"{100 * rel:+.1f} %",
                "note": "" if row.identified else "not identified from the training flights",
            }
        )
    return rows


# -- comparison -----------------------------------------------------------------------------


@dataclass
class Column:
    key: str
    label: str
    group: str
    unit: str = ""
    higher_is_better: bool = False
    markable: bool = True


def _horizons(horizon_s: float) -> tuple[float, ...]:
    """The rollout horizons of the table: 0.1, 0.5, 1 s and the primary metric's."""
    return tuple(sorted({*ROLLOUT_TARGETS_S, float(horizon_s)}))


def _comparison_columns(has_rollout: bool, has_scp: bool, horizon_s: float) -> list[Column]:
    columns = [
        Column("accel", "accel", "One-step RMSE", "m/s²"),
        Column("angular_accel", "ang. accel", "One-step RMSE", "rad/s²"),
        *(Column(t, t, "One-step RMSE", figures.UNITS[t[:3]]) for t in DYNAMIC_TARGETS),
    ]
    if has_rollout:  # the primary metric's column (the position error at the horizon) is ◆
        horizons = _horizons(horizon_s)
        columns += [Column(f"pos@{h}", f"pos {h:g} s", "Rollout error", "m") for h in horizons]
        columns += [Column(f"att@{h}", f"att {h:g} s", "Rollout error", "rad") for h in horizons]
        columns.append(Column("diverged", "diverged", "Rollout error", "of starts", markable=False))
    if has_scp:
        columns += [
            Column("scp_pos", "pos", "SCP tracking", "m"),
            Column("scp_att", "att", "SCP tracking", "rad"),
            Column("scp_u", "control", "SCP tracking", "RMSE"),
            Column("scp_conv", "converged", "SCP tracking", "fraction", higher_is_better=True),
        ]
    columns.append(Column("fit_time_s", "fit time", "Fit", "s"))
    return columns


def _comparison_row(
    m: ModelScores, horizon_s: float = DEFAULT_HORIZON_S
) -> tuple[dict[str, float | None], dict[str, str], dict[str, str]]:
    """Values, cell titles and cell texts of one model's row, by column key."""
    one = m.one_step_rmse or {}
    row: dict[str, float | None] = {c: _float(one.get(c)) for c in ("accel", "angular_accel")}
    row.update({t: _float(one.get(t)) for t in DYNAMIC_TARGETS})
    title: dict[str, str] = {}
    text: dict[str, str] = {}
    roll = m.rollout
    if roll is not None:
        for h in _horizons(horizon_s):
            for prefix, key in (("pos", "pos_err_m"), ("att", "att_err_rad")):
                row[f"{prefix}@{h}"] = _float(roll.at(h, key))
            step = roll.step_at(h)
            if step is not None:
                title[f"pos@{h}"] = title[f"att@{h}"] = f"step {fmt(step)} s"
        row["diverged"] = None
        diverged = "—" if roll.diverged is None else roll.diverged
        starts = "—" if roll.starts is None else roll.starts
        text["diverged"] = f"{diverged} / {starts}"
    scp = m.scp
    row["scp_pos"] = _float(scp.pos_rmse_m if scp else None)
    row["scp_att"] = _float(scp.att_rmse_rad if scp else None)
    row["scp_u"] = _float(scp.control_rmse if scp else None)
    row["scp_conv"] = _float(scp.converged_frac if scp else None)
    row["fit_time_s"] = _float(m.fit_time_s)
    return row, title, text


def _best(
    columns: Sequence[Column],
    values: Mapping[str, Mapping[str, float | None]],
    baselines: Sequence[str] = BASELINES,
) -> dict[str, set[str]]:
    """Per column the fitted models with the best finite value; none with fewer than two.

    The baselines are shown for reference and never marked.
    """
    best: dict[str, set[str]] = {}
    for col in columns:
        finite = {
            n: v[col.key]
            for n, v in values.items()
            if v.get(col.key) is not None and n not in baselines
        }
        if not col.markable or len(finite) < 2:
            best[col.key] = set()
            continue
        target = max(finite.values()) if col.higher_is_better else min(finite.values())
        tol = 1e-12 * max(abs(target), 1e-300)
        best[col.key] = {n for n, v in finite.items() if abs(v - target) <= tol}
    return best


def _column_groups(columns: Sequence[Column]) -> list[dict[str, Any]]:
    groups: list[dict[str, Any]] = []
    for col in columns:
        if groups and groups[-1]["label"] == col.group:
            groups[-1]["span"] += 1
        else:
            groups.append({"label": col.group, "span": 1})
    return groups


def comparison_context(metrics: Metrics, horizon_s: float = DEFAULT_HORIZON_S) -> dict[str, Any]:
    """One table: rollout error at 0.1/0.5/1 s and `horizon_s`, one-step RMSE, SCP, fit time.

    The best finite value of each column among the fitted models (lowest; highest for the
    converged fraction) is flagged; baselines never are, and a column with fewer than two
    finite values marks nothing. Rollout errors at a horizon are `RolloutCurve.at`.

    Parameters
    ----------
    metrics
        Validation results.
    horizon_s
        The primary metric's horizon (s): its position column is marked ◆.
    """
    models = metrics.models
    has_rollout = any(m.rollout is not None for m in models.values())
    has_scp = any(m.scp is not None for m in models.values())
    columns = _comparison_columns(has_rollout, has_scp, horizon_s)
    values, titles, texts = {}, {}, {}
    for name, m in models.items():
        values[name], titles[name], texts[name] = _comparison_row(m, horizon_s)
    best = _best(columns, values)
    rows = []
    for name in values:
        cells = []
        for i, col in enumerate(columns):
            value = values[name].get(col.key)
            cells.append(
                {
                    "text": texts[name].get(col.key) or fmt(value, TABLE_DIGITS),
                    "best": name in best[col.key],
                    "title": titles[name].get(col.key, ""),
                    "group_start": i == 0 or col.group != columns[i - 1].group,
                }
            )
        force_s = models[name].online_force_s or None  # 0: the model alone
        rows.append(
            {"name": name, "baseline": name in BASELINES, "cells": cells, "force_s": force_s}
        )
    return {
        "groups": _column_groups(columns),
        "columns": [
            {
                "label": c.label,
                "unit": c.unit,
                "group_start": i == 0 or c.group != columns[i - 1].group,
                "higher": c.higher_is_better,
                "primary": c.key == f"pos@{float(horizon_s)}",
            }
            for i, c in enumerate(columns)
        ],
        "rows": rows,
        "has_rollout": has_rollout,
        "has_scp": has_scp,
        "has_force": any(r["force_s"] for r in rows),
        "best": {k: sorted(v) for k, v in best.items()},
    }


# -- summary cards and warnings -------------------------------------------------------------


def summary_cards(
    datasets: Sequence[FlightDataset], metrics: Metrics, verdict: Verdict
) -> list[dict[str, str]]:
    """Flights, models, and the family to use for prediction, control and export.

    The "Best for ..." cards are `sysid.validate.verdict.verdict`'s picks (never a baseline),
    each with the number it won on.
    """
    models = metrics.models
    fitted = [n for n in models if n not in BASELINES]
    cards = [
        {
            "label": "Held-out flights",
            "value": str(len(datasets)),
            "detail": f"{fmt(sum(ds.duration_s for ds in datasets), 3)} s in total",
        },
        {
            "label": "Models",
            "value": str(len(fitted)),
            "detail": "plus the baselines " + ", ".join(b for b in BASELINES if b in models),
        },
    ]
    for pick in verdict.picks:
        detail = (
            f"{fmt(pick.value)} {pick.unit}, "
            + ("SCP tracking" if pick.metric == "scp_pos" else verdict.primary_label)
            if pick.name is not None
            else pick.reason
        )
        cards.append({"label": f"Best for {pick.use}", "value": pick.name or "—", "detail": detail})
    return cards


def _training_warnings(
    entries: Sequence[ModelEntry], datasets: Sequence[FlightDataset]
) -> list[str]:
    out = []
    for entry in entries:
        trained = {
            (d.get("name"), d.get("sha256")) for d in entry.record.get("training_data") or []
        }
        for ds in datasets:
            sha = source_of(ds).get("sha256")
            if (ds.name, sha) in trained:
                out.append(
                    f"{ds.name} was used to fit {entry.name}: its errors on that flight are "
                    "training errors, not held-out ones"
                )
    return out


def _metrics_warnings(
    entries: Sequence[ModelEntry], datasets: Sequence[FlightDataset], metrics: Metrics
) -> list[str]:
    out = []
    given = {f"{d.get('flight')}#{d.get('segment')}" for d in metrics.data}
    here = {ds.name for ds in datasets}
    if given and given != here:
        out.append(
            "the metrics were computed on flights "
            f"{', '.join(sorted(given))}; this report's datasets are "
            f"{', '.join(sorted(here)) or '(none)'}"
        )
    method = metrics.derivative_method
    mine = {str(ds.meta.derivative_method) for ds in datasets}
    if method and mine and mine != {str(method)}:
        out.append(
            f"the metrics' derivative targets are {method}; the datasets here use "
            f"{', '.join(sorted(mine))}"
        )
    names = set(metrics.models)
    missing = [e.name for e in entries if e.name not in names and e.family not in names]
    if missing:
        out.append(f"model(s) {', '.join(missing)} have no entry in the metrics")
    return out


def warnings_context(
    entries: Sequence[ModelEntry],
    datasets: Sequence[FlightDataset],
    given: Metrics | None,
    problems: Sequence[str],
) -> list[str]:
    """Problems of the predictions, flights used for training, metrics that do not match."""
    out = [*problems, *_training_warnings(entries, datasets)]
    if given is not None:
        out += _metrics_warnings(entries, datasets, given)
    return out


# -- provenance -----------------------------------------------------------------------------


def _text_of(value: Mapping[str, Any] | str | Sequence[str] | None, *, command: bool) -> str:
    if value is None:
        return ""
    if isinstance(value, str):
        return value
    if command:
        return shlex.join(map(str, value))
    return json.dumps(value, indent=2, sort_keys=True, default=str)


def _model_provenance(e: ModelEntry) -> dict[str, Any]:
    file = e.path / MODEL_FILE
    weights = e.record.get("weights") or {}
    return {
        "name": e.name,
        "path": str(e.path),
        "model_json_sha256": sha256_file(file) if file.is_file() else "",
        "weights_sha256": weights.get("sha256", "") if isinstance(weights, Mapping) else "",
        "sysid_version": e.record.get("sysid_version", ""),
    }


def _metrics_provenance(metrics: Metrics) -> dict[str, Any]:
    canonical = json.dumps(metrics.to_json(), sort_keys=True, default=str).encode()
    settings = {
        "derivative_method": metrics.derivative_method,
        "horizon_s": metrics.horizon_s,
        "integrator": metrics.integrator,
        "dt_s": metrics.dt_s,
    }
    return {
        "sha256": hashlib.sha256(canonical).hexdigest(),
        "sysid_version": metrics.sysid_version or "",
        "settings": [(k, fmt(v) if isinstance(v, float) else v) for k, v in settings.items()],
        "data": [
            {
                "name": f"{d.get('flight')}#{d.get('segment')}",
                "path": d.get("path", ""),
                "sha256": d.get("sha256", ""),
                "samples": d.get("samples", ""),
                "duration_s": fmt(d.get("duration_s")),
            }
            for d in metrics.data
        ],
    }


def provenance_context(
    entries: Sequence[ModelEntry],
    datasets: Sequence[FlightDataset],
    metrics: Metrics | None,
    command: str | Sequence[str] | None,
    config: Mapping[str, Any] | str | None,
) -> dict[str, Any]:
    """Versions, platform, command, configuration, hashes of data, models and metrics."""
    return {
        "generated": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M:%S UTC"),
        "versions": [("sysid", _version("sysid")), ("python", platform.python_version())]
        + [(lib, _version(lib)) for lib in LIBRARIES],
        "platform": platform.platform(),
        "command": _text_of(command, command=True),
        "config": _text_of(config, command=False),
        "datasets": [
            {
                "name": ds.name,
                "path": source_of(ds).get("path", ""),
                "sha256": source_of(ds).get("sha256", ""),
            }
            for ds in datasets
        ],
        "models": [_model_provenance(e) for e in entries],
        "metrics": None if metrics is None else _metrics_provenance(metrics),
    }


__all__ = [
    "NAIVE",
    "NOT_COMPUTED",
    "TABLE_DIGITS",
    "ModelEntry",
    "coefficient_table",
    "comparison_context",
    "data_context",
    "derivative_context",
    "fmt",
    "models_context",
    "provenance_context",
    "source_of",
    "summary_cards",
    "warnings_context",
]
