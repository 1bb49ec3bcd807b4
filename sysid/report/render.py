"""Assemble the report: read model folders, compute what the metrics lack, render the template.

`build_report` returns one self-contained HTML document: plotly.js is embedded once in a single
``<script>``; each figure is JSON (with ``<``, ``>`` and ``&`` escaped as ``\\uXXXX``) in a
``data-figure`` attribute that one small script hands to ``Plotly.newPlot``. Nothing is fetched
from the network. Every string from a log, a dataset or a model folder reaches the page through
jinja2 with autoescape on, or through `sysid.report.figures.label` inside figures.

Without a metrics dict (``sysid validate`` writes one), the report computes one-step errors of
each model (and of the constant-velocity baseline ``naive-cv``) on the given datasets itself,
and marks the rollout and SCP parts as not computed.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import os
import platform
import shlex
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import jinja2
import numpy as np
import plotly.offline

from sysid.atomic import atomic_write_text
from sysid.dataset import FlightDataset, read_datasets, sha256_file
from sysid.errors import SysidError
from sysid.fit import rmse_of_errors
from sysid.models import ALL_MODELS, DynamicsModel, load_model, model_inputs
from sysid.models.base import MODEL_FILE, read_model_folder
from sysid.report import figures

TEMPLATES = Path(__file__).parent / "templates"
NAIVE = "naive-cv"
NOT_COMPUTED = "not computed (pass --json metrics.json from `sysid validate`)"
DYNAMIC_TARGETS = ("d_vx", "d_vy", "d_vz", "d_wx", "d_wy", "d_wz")
ROLLOUT_TARGETS_S = (0.1, 0.5, 1.0)
TABLE_DIGITS = 3  # significant digits in the comparison table
MAX_3D_PANELS = 6
MAX_COEFFICIENT_ROWS = 12
COEFFICIENT_COLUMNS = 6
LIBRARIES = ("numpy", "scipy", "pandas", "pyarrow", "torch", "plotly", "jinja2")

PathLike = str | os.PathLike[str]


# -- inputs ---------------------------------------------------------------------------------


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


def expand_model_dirs(model_dirs: Sequence[PathLike] | PathLike) -> list[Path]:
    """Model folders from folders that are one (hold model.json) or hold several.

    Raises
    ------
    SysidError
        A path that is neither, naming it and what `sysid fit` writes.
    """
    if isinstance(model_dirs, (str, os.PathLike)):
        model_dirs = [model_dirs]
    out: list[Path] = []
    for raw in model_dirs:
        path = Path(raw)
        if (path / MODEL_FILE).is_file():
            out.append(path)
            continue
        inner = sorted(p.parent for p in path.glob(f"*/{MODEL_FILE}")) if path.is_dir() else []
        if not inner:
            raise SysidError(
                f"{path}: not a model folder (no {MODEL_FILE}) nor a folder of model folders; "
                "give what `sysid fit -o MODEL_DIR` wrote"
            )
        out.extend(inner)
    return out


def _model_names(paths: Sequence[Path]) -> list[str]:
    """Folder names, made unique with their parent folder's name where two coincide."""
    names = [p.resolve().name for p in paths]
    counts = {n: names.count(n) for n in names}
    out = []
    for p, n in zip(paths, names, strict=True):
        out.append(f"{p.resolve().parent.name}/{n}" if counts[n] > 1 else n)
    return out


def load_entries(model_dirs: Sequence[PathLike] | PathLike) -> list[ModelEntry]:
    paths = expand_model_dirs(model_dirs)
    entries = []
    for path, name in zip(paths, _model_names(paths), strict=True):
        record, _ = read_model_folder(path)
        try:
            model: DynamicsModel | None = load_model(path)
            error = None
        except SysidError as err:
            model, error = None, str(err)
        entries.append(ModelEntry(name, path, record, model, error))
    return entries


def _as_datasets(datasets: Sequence[FlightDataset | PathLike]) -> list[FlightDataset]:
    out: list[FlightDataset] = []
    for item in datasets:
        out.extend([item] if isinstance(item, FlightDataset) else read_datasets(item))
    return out


# -- predictions and computed metrics -------------------------------------------------------


def naive_derivative(ds: FlightDataset) -> np.ndarray:
    """Constant-velocity prediction ``(n, 12)``: p_dot = v, no linear or angular acceleration."""
    s = ds.states()
    out = np.zeros_like(s)
    out[:, 0:3] = s[:, 3:6]
    out[:, 6:9] = s[:, 9:12]
    return out


@dataclass
class Predictions:
    """One-step predictions per model name and dataset name, and what could not be predicted."""

    by_model: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)


def predict_all(entries: Sequence[ModelEntry], datasets: Sequence[FlightDataset]) -> Predictions:
    out = Predictions()
    for entry in entries:
        if entry.model is None:
            out.problems.append(f"model {entry.name} could not be loaded: {entry.error}")
            continue
        preds = {}
        for ds in datasets:
            try:
                preds[ds.name] = entry.model.derivative(ds.states(), model_inputs(entry.model, ds))
            except SysidError as err:
                out.problems.append(f"model {entry.name} cannot predict {ds.name}: {err}")
        out.by_model[entry.name] = preds
    return out


def _rmse(errors: list[np.ndarray]) -> dict[str, float]:
    return rmse_of_errors(errors)


def computed_metrics(
    entries: Sequence[ModelEntry], datasets: Sequence[FlightDataset], predictions: Predictions
) -> dict[str, Any]:
    """A metrics dict of the `sysid validate` layout with one-step errors only.

    RMSE over all samples of the datasets with derivative targets (seed eq. 7); ``rollout``
    and ``scp`` are None. ``naive-cv`` is included.
    """
    scored = [ds for ds in datasets if ds.has_derivatives]
    methods = sorted({str(ds.meta.get("derivative", {}).get("method", "?")) for ds in scored})
    models: dict[str, Any] = {}
    for entry in entries:
        preds = predictions.by_model.get(entry.name, {})
        errors = [preds[ds.name] - ds.derivatives() for ds in scored if ds.name in preds]
        models[entry.name] = {
            "family": entry.family,
            "fit_time_s": entry.record.get("fit_time_s"),
            "one_step_rmse": _rmse(errors) if errors else None,
            "rollout": None,
            "scp": None,
        }
    naive = [naive_derivative(ds) - ds.derivatives() for ds in scored]
    models[NAIVE] = {
        "family": NAIVE,
        "fit_time_s": None,
        "one_step_rmse": _rmse(naive) if naive else None,
        "rollout": None,
        "scp": None,
    }
    return {
        "sysid_version": _version("sysid"),
        "computed_by": "sysid.report (one-step only)",
        "data": [_data_entry(ds) for ds in datasets],
        "derivative_method": methods[0] if len(methods) == 1 else ", ".join(methods) or None,
        "horizon_s": None,
        "integrator": None,
        "dt_s": datasets[0].dt_s if datasets else None,
        "models": models,
    }


def source_of(ds: FlightDataset) -> dict[str, Any]:
    """The ``source`` record of a dataset's metadata ({path, sha256, format}), whatever its form.

    Simulated datasets name their source as a plain string (``"sysid.sim"``).
    """
    source = ds.meta.get("source")
    if isinstance(source, Mapping):
        return dict(source)
    return {"path": str(source)} if source else {}


def _data_entry(ds: FlightDataset) -> dict[str, Any]:
    source = source_of(ds)
    return {
        "flight": ds.meta.get("flight"),
        "segment": ds.meta.get("segment"),
        "path": source.get("path"),
        "sha256": source.get("sha256"),
        "samples": ds.n_samples,
        "duration_s": ds.duration_s,
    }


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


def _range_text(controls: Mapping[str, Any]) -> str:
    """``lo … hi`` of the control range: one pair for all columns, or one per column."""
    ranges = controls.get("range") or []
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


def data_context(datasets: Sequence[FlightDataset]) -> dict[str, Any]:
    sources: dict[str, dict[str, Any]] = {}
    segments, findings = [], []
    for ds in datasets:
        meta = ds.meta
        source = source_of(ds)
        key = str(source.get("sha256") or source.get("path") or ds.name)
        src = sources.setdefault(
            key,
            {
                "path": source.get("path", "(not recorded)"),
                "sha256": source.get("sha256", "(not recorded)"),
                "format": source.get("format") or meta.get("format", ""),
                "profile": meta.get("profile") or "",
                "vehicle": meta.get("vehicle") or "",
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
                    for s in meta.get("streams") or []
                ],
                "gaps": [f"{fmt(a)}–{fmt(b)} s" for a, b in meta.get("gaps") or []],
                "warnings": list(meta.get("warnings") or []),
                "clock_offsets": {
                    k: fmt(v) for k, v in (meta.get("clock_offsets_s") or {}).items()
                },
            },
        )
        src["segments"] += 1
        src["duration_s"] += ds.duration_s
        controls = meta.get("controls") or {}
        t = ds.t_s
        segments.append(
            {
                "name": ds.name,
                "flight": meta.get("flight", ""),
                "segment": meta.get("segment", ""),
                "start_s": fmt(t[0]),
                "end_s": fmt(t[-1]),
                "duration_s": fmt(ds.duration_s),
                "samples": ds.n_samples,
                "rate_hz": fmt(meta.get("rate_hz") or (1 / ds.dt_s)),
                "control_kind": controls.get("kind", "none"),
                "control_columns": ", ".join(map(str, controls.get("columns") or [])),
                "control_unit": controls.get("unit") or "",
                "control_range": _range_text(controls),
                "saturated": meta.get("saturated_samples", ""),
                "derivative": (meta.get("derivative") or {}).get("method", "none"),
                "source": src["path"],
            }
        )
        for f in meta.get("findings") or []:
            findings.append(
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
            )
    for src in sources.values():
        src["duration_s"] = fmt(src["duration_s"])
    return {"sources": list(sources.values()), "segments": segments, "findings": findings}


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
            }
        )
    return out


# -- comparison -----------------------------------------------------------------------------


@dataclass
class Column:
    key: str
    label: str
    group: str
    unit: str = ""
    higher_is_better: bool = False
    markable: bool = True


def _nearest_step(rollout: Mapping[str, Any], target_s: float) -> int | None:
    steps = np.asarray(rollout.get("steps") or [], dtype=float)
    if steps.size == 0:
        return None
    k = int(np.argmin(np.abs(steps - target_s)))
    spacing = float(np.min(np.diff(steps))) if steps.size > 1 else float(steps[0])
    return k if steps[k] >= target_s - 0.5 * spacing - 1e-9 else None


def comparison_context(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """One table: one-step RMSE, rollout error at 0.1/0.5/1 s, SCP errors, fit time.

    The best finite value of each column (lowest; highest for the converged fraction) is
    flagged; a column with fewer than two finite values marks nothing.
    """
    models: Mapping[str, Any] = metrics.get("models") or {}
    has_rollout = any((m or {}).get("rollout") for m in models.values())
    has_scp = any((m or {}).get("scp") for m in models.values())
    columns = [
        Column("accel", "accel", "One-step RMSE", "m/s²"),
        Column("angular_accel", "ang. accel", "One-step RMSE", "rad/s²"),
        *(Column(t, t, "One-step RMSE", figures.UNITS[t[:3]]) for t in DYNAMIC_TARGETS),
    ]
    if has_rollout:
        columns += [
            Column(f"pos@{h}", f"pos {h:g} s", "Rollout error", "m") for h in ROLLOUT_TARGETS_S
        ]
        columns += [
            Column(f"att@{h}", f"att {h:g} s", "Rollout error", "rad") for h in ROLLOUT_TARGETS_S
        ]
        columns.append(Column("diverged", "diverged", "Rollout error", "of starts", markable=False))
    if has_scp:
        columns += [
            Column("scp_pos", "pos", "SCP tracking", "m"),
            Column("scp_att", "att", "SCP tracking", "rad"),
            Column("scp_u", "control", "SCP tracking", "RMSE"),
            Column("scp_conv", "converged", "SCP tracking", "fraction", higher_is_better=True),
        ]
    columns.append(Column("fit_time_s", "fit time", "Fit", "s"))

    values: dict[str, dict[str, float | None]] = {}
    titles: dict[str, dict[str, str]] = {}
    texts: dict[str, dict[str, str]] = {}
    for name, m in models.items():
        m = m or {}
        one = m.get("one_step_rmse") or {}
        row: dict[str, float | None] = {c: _float(one.get(c)) for c in ("accel", "angular_accel")}
        row.update({t: _float(one.get(t)) for t in DYNAMIC_TARGETS})
        title: dict[str, str] = {}
        text: dict[str, str] = {}
        roll = m.get("rollout") or {}
        for h in ROLLOUT_TARGETS_S:
            k = _nearest_step(roll, h) if roll else None
            for prefix, key in (("pos", "pos_err_m"), ("att", "att_err_rad")):
                series = roll.get(key) or []
                row[f"{prefix}@{h}"] = (
                    _float(series[k]) if k is not None and k < len(series) else None
                )
                if k is not None:
                    title[f"{prefix}@{h}"] = f"step {fmt(roll['steps'][k])} s"
        if roll:
            row["diverged"] = None
            text["diverged"] = f"{roll.get('diverged', '—')} / {roll.get('starts', '—')}"
        scp = m.get("scp") or {}
        row["scp_pos"] = _float(scp.get("pos_rmse_m"))
        row["scp_att"] = _float(scp.get("att_rmse_rad"))
        row["scp_u"] = _float(scp.get("control_rmse"))
        row["scp_conv"] = _float(scp.get("converged_frac"))
        row["fit_time_s"] = _float(m.get("fit_time_s"))
        values[name], titles[name], texts[name] = row, title, text

    best: dict[str, set[str]] = {}
    for col in columns:
        finite = {n: v[col.key] for n, v in values.items() if v.get(col.key) is not None}
        if not col.markable or len(finite) < 2:
            best[col.key] = set()
            continue
        target = max(finite.values()) if col.higher_is_better else min(finite.values())
        tol = 1e-12 * max(abs(target), 1e-300)
        best[col.key] = {n for n, v in finite.items() if abs(v - target) <= tol}

    groups: list[dict[str, Any]] = []
    for col in columns:
        if groups and groups[-1]["label"] == col.group:
            groups[-1]["span"] += 1
        else:
            groups.append({"label": col.group, "span": 1})
    rows = []
    for name in values:
        cells = []
        for col in columns:
            v = values[name].get(col.key)
            cells.append(
                {
                    "text": texts[name].get(col.key) or fmt(v, TABLE_DIGITS),
                    "best": name in best[col.key],
                    "title": titles[name].get(col.key, ""),
                    "group_start": col is columns[0]
                    or col.group != columns[columns.index(col) - 1].group,
                }
            )
        rows.append({"name": name, "baseline": name == NAIVE, "cells": cells})
    return {
        "groups": groups,
        "columns": [
            {
                "label": c.label,
                "unit": c.unit,
                "group_start": i == 0 or c.group != columns[i - 1].group,
                "higher": c.higher_is_better,
            }
            for i, c in enumerate(columns)
        ],
        "rows": rows,
        "has_rollout": has_rollout,
        "has_scp": has_scp,
        "best": {k: sorted(v) for k, v in best.items()},
    }


# -- figures --------------------------------------------------------------------------------


class FigureSet:
    """Figures of the page, each turned into escaped JSON once, with a stable element id."""

    def __init__(self) -> None:
        self.items: list[dict[str, str]] = []

    def add(self, fig: Any, caption: str = "") -> dict[str, str]:
        item = {
            "id": f"fig-{len(self.items) + 1}",
            "json": figures.figure_json(fig),
            "caption": caption,
        }
        self.items.append(item)
        return item


def _scp_series(models: Mapping[str, Any]) -> dict[str, Mapping[str, Any]]:
    """First per-window control series of each model's SCP result, where the metrics have one."""
    out = {}
    for name, m in models.items():
        series = ((m or {}).get("scp") or {}).get("series")
        if isinstance(series, list) and series and isinstance(series[0], Mapping):
            window = series[0]
            if "u" in window and "u_logged" in window:
                out[name] = window
    return out


# -- checks ---------------------------------------------------------------------------------


def _warnings(
    entries: Sequence[ModelEntry],
    datasets: Sequence[FlightDataset],
    metrics: Mapping[str, Any] | None,
    predictions: Predictions,
) -> list[str]:
    out = list(predictions.problems)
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
    if metrics is not None:
        given = {f"{d.get('flight')}#{d.get('segment')}" for d in metrics.get("data") or []}
        here = {ds.name for ds in datasets}
        if given and given != here:
            out.append(
                "the metrics were computed on flights "
                f"{', '.join(sorted(given))}; this report's datasets are "
                f"{', '.join(sorted(here)) or '(none)'}"
            )
        method = metrics.get("derivative_method")
        mine = {str((ds.meta.get("derivative") or {}).get("method")) for ds in datasets}
        if method and mine and mine != {str(method)}:
            out.append(
                f"the metrics' derivative targets are {method}; the datasets here use "
                f"{', '.join(sorted(mine))}"
            )
        names = set(metrics.get("models") or {})
        missing = [e.name for e in entries if e.name not in names and e.family not in names]
        if missing:
            out.append(f"model(s) {', '.join(missing)} have no entry in the metrics")
    return out


# -- provenance -----------------------------------------------------------------------------


def provenance_context(
    entries: Sequence[ModelEntry],
    datasets: Sequence[FlightDataset],
    metrics: Mapping[str, Any] | None,
    command: str | Sequence[str] | None,
    config: Mapping[str, Any] | str | None,
) -> dict[str, Any]:
    if command is None:
        command_text = ""
    elif isinstance(command, str):
        command_text = command
    else:
        command_text = shlex.join(map(str, command))
    if config is None:
        config_text = ""
    elif isinstance(config, str):
        config_text = config
    else:
        config_text = json.dumps(config, indent=2, sort_keys=True, default=str)
    models = []
    for e in entries:
        file = e.path / MODEL_FILE
        weights = e.record.get("weights") or {}
        models.append(
            {
                "name": e.name,
                "path": str(e.path),
                "model_json_sha256": sha256_file(file) if file.is_file() else "",
                "weights_sha256": weights.get("sha256", "") if isinstance(weights, Mapping) else "",
                "sysid_version": e.record.get("sysid_version", ""),
            }
        )
    metrics_info = None
    if metrics is not None:
        canonical = json.dumps(metrics, sort_keys=True, default=str).encode()
        metrics_info = {
            "sha256": hashlib.sha256(canonical).hexdigest(),
            "sysid_version": metrics.get("sysid_version", ""),
            "settings": [
                (k, fmt(metrics.get(k)) if isinstance(metrics.get(k), float) else metrics.get(k))
                for k in ("derivative_method", "horizon_s", "integrator", "dt_s")
            ],
            "data": [
                {
                    "name": f"{d.get('flight')}#{d.get('segment')}",
                    "path": d.get("path", ""),
                    "sha256": d.get("sha256", ""),
                    "samples": d.get("samples", ""),
                    "duration_s": fmt(d.get("duration_s")),
                }
                for d in metrics.get("data") or []
            ],
        }
    return {
        "generated": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M:%S UTC"),
        "versions": [("sysid", _version("sysid")), ("python", platform.python_version())]
        + [(lib, _version(lib)) for lib in LIBRARIES],
        "platform": platform.platform(),
        "command": command_text,
        "config": config_text,
        "datasets": [
            {
                "name": ds.name,
                "path": source_of(ds).get("path", ""),
                "sha256": source_of(ds).get("sha256", ""),
            }
            for ds in datasets
        ],
        "models": models,
        "metrics": metrics_info,
    }


# -- the report -----------------------------------------------------------------------------


def _environment() -> jinja2.Environment:
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(TEMPLATES),
        autoescape=True,
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
    )
    return env


def _plotly_js() -> str:
    # The bundle holds no "</script"; guard anyway so a future one cannot end the element.
    return plotly.offline.get_plotlyjs().replace("</script", "<\\/script")


def _summary_cards(
    datasets: Sequence[FlightDataset], metrics: Mapping[str, Any], comparison: Mapping[str, Any]
) -> list[dict[str, str]]:
    models = metrics.get("models") or {}
    fitted = [n for n in models if n != NAIVE]
    cards = [
        {
            "label": "Held-out flights",
            "value": str(len(datasets)),
            "detail": f"{fmt(sum(ds.duration_s for ds in datasets), 3)} s in total",
        },
        {"label": "Models", "value": str(len(fitted)), "detail": f"plus the {NAIVE} baseline"},
    ]

    def best_of(key: str, title: str, unit: str) -> dict[str, str]:
        best = comparison["best"].get(key) or []
        if not best:
            return {"label": title, "value": "—", "detail": NOT_COMPUTED if "@" in key else ""}
        name = best[0]
        m = models[name]
        if key == "accel":
            v = (m.get("one_step_rmse") or {}).get("accel")
        else:
            roll = m.get("rollout") or {}
            k = _nearest_step(roll, 1.0)
            v = roll["pos_err_m"][k] if k is not None else None
        return {"label": title, "value": name, "detail": f"{fmt(v)} {unit}"}

    cards.append(best_of("accel", "Best one-step accel RMSE", "m/s²"))
    cards.append(best_of("pos@1.0", "Best 1 s rollout position error", "m"))
    return cards


def build_report(
    model_dirs: Sequence[PathLike] | PathLike,
    datasets: Sequence[FlightDataset | PathLike],
    *,
    metrics: Mapping[str, Any] | None = None,
    command: str | Sequence[str] | None = None,
    config: Mapping[str, Any] | str | None = None,
) -> str:
    """One self-contained HTML report of data, derivatives, models and their comparison.

    `report_context` rendered with ``report.html.j2`` (its parameters); returns the document.
    """
    context = report_context(model_dirs, datasets, metrics=metrics, command=command, config=config)
    return _environment().get_template("report.html.j2").render(**context)


def report_context(
    model_dirs: Sequence[PathLike] | PathLike,
    datasets: Sequence[FlightDataset | PathLike],
    *,
    metrics: Mapping[str, Any] | None = None,
    command: str | Sequence[str] | None = None,
    config: Mapping[str, Any] | str | None = None,
) -> dict[str, Any]:
    """The template context of `build_report`, for pages that extend ``report.html.j2``.

    Parameters
    ----------
    model_dirs
        Model folders written by ``sysid fit``, or folders of them (``fit --model all``). A
        model's name in the report is its folder's name.
    datasets
        Held-out `FlightDataset`s (or Parquet files/folders of them).
    metrics
        What `sysid.validate.metrics.validate` returns (``metrics.json``); None computes
        one-step errors here and marks rollouts and SCP as not computed.
    command
        The command line that made the report, for the provenance section.
    config
        Configuration to record (a mapping shown as JSON, or text such as a TOML file).

    Returns
    -------
    The context of ``report.html.j2``; the page it renders opens offline: plotly.js is embedded
    once, nothing is fetched.
    """
    entries = load_entries(model_dirs)
    datasets = _as_datasets(datasets)
    predictions = predict_all(entries, datasets)
    given_metrics = metrics
    metrics = (
        dict(metrics) if metrics is not None else computed_metrics(entries, datasets, predictions)
    )
    metric_names = list(metrics.get("models") or {})
    colours = figures.model_colours(
        [n for n in metric_names if n != NAIVE] + [e.name for e in entries] + [NAIVE]
    )
    for e in entries:  # a metrics key that is the family of a folder keeps the folder's colour
        if e.name not in metric_names and e.family in metric_names:
            colours[e.family] = colours[e.name]

    figs = FigureSet()
    data = data_context(datasets)
    if len(datasets) <= MAX_3D_PANELS:
        data["trajectories"] = [
            figs.add(figures.trajectory_3d([ds]), caption=ds.name) for ds in datasets
        ]
    else:
        data["trajectories"] = [
            figs.add(figures.trajectory_3d(datasets), caption=f"{len(datasets)} flights")
        ]

    derivative = None
    with_targets = [ds for ds in datasets if ds.has_derivatives and ds.n_samples > 3]
    if with_targets:
        ds = with_targets[0]
        derivative = {
            "dataset": ds.name,
            "method": (ds.meta.get("derivative") or {}).get("method", "?"),
            "settings": [
                (k, _short_json(v))
                for k, v in sorted((ds.meta.get("derivative") or {}).items())
                if k != "method"
            ],
            "figure": figs.add(figures.derivative_comparison(ds)),
            "columns": list(DYNAMIC_TARGETS),
            "rows": [
                {
                    "name": d.name,
                    "method": (d.meta.get("derivative") or {}).get("method", "?"),
                    "rms": [fmt(v) for v in figures.derivative_difference_rms(d).values()],
                }
                for d in with_targets
            ],
        }

    models = models_context(entries)
    curves = {m["name"]: m["curve"] for m in models if isinstance(m["curve"], Mapping)}
    training = figs.add(figures.training_curves(curves, colours)) if curves else None

    comparison = comparison_context(metrics)

    plots: dict[str, Any] = {"predicted": [], "rollout": None, "scp": None, "scp_kind": None}
    shown = next(
        (ds for ds in with_targets if all(ds.name in p for p in predictions.by_model.values())),
        with_targets[0] if with_targets else None,
    )
    if shown is not None:
        preds = {name: p[shown.name] for name, p in predictions.by_model.items() if shown.name in p}
        window = figures.display_window(shown)
        plots["dataset"] = shown.name
        plots["window"] = f"{fmt(shown.t_s[window.start])}–{fmt(shown.t_s[window.stop - 1])} s"
        for title, cols in (
            ("Linear acceleration", DYNAMIC_TARGETS[:3]),
            ("Angular acceleration", DYNAMIC_TARGETS[3:]),
        ):
            plots["predicted"].append(
                figs.add(figures.measured_vs_predicted(shown, preds, colours, cols), caption=title)
            )
    model_metrics = metrics.get("models") or {}
    rollouts = {n: m["rollout"] for n, m in model_metrics.items() if (m or {}).get("rollout")}
    if rollouts:
        plots["rollout"] = figs.add(figures.rollout_errors(rollouts, colours))
    series = _scp_series(model_metrics)
    if series:
        plots["scp"], plots["scp_kind"] = figs.add(figures.scp_controls(series, colours)), "series"
    else:
        scp = {n: m["scp"] for n, m in model_metrics.items() if (m or {}).get("scp")}
        if scp:
            plots["scp"], plots["scp_kind"] = figs.add(figures.scp_summary(scp, colours)), "summary"

    context = {
        "title": "sysid report",
        "subtitle": ", ".join(ds.name for ds in datasets[:4])
        + (f" and {len(datasets) - 4} more" if len(datasets) > 4 else ""),
        "cards": _summary_cards(datasets, metrics, comparison),
        "warnings": _warnings(entries, datasets, given_metrics, predictions),
        "metrics_given": given_metrics is not None,
        "not_computed": NOT_COMPUTED,
        "data": data,
        "derivative": derivative,
        "models": models,
        "training": training,
        "comparison": comparison,
        "plots": plots,
        "provenance": provenance_context(entries, datasets, given_metrics, command, config),
        "colours": colours,
        "figures": figs.items,
        "plotly_js": _plotly_js(),
    }
    return context


def write_report(
    model_dirs: Sequence[PathLike] | PathLike,
    datasets: Sequence[FlightDataset | PathLike],
    path: PathLike,
    *,
    metrics: Mapping[str, Any] | None = None,
    command: str | Sequence[str] | None = None,
    config: Mapping[str, Any] | str | None = None,
) -> Path:
    """`build_report` written to `path` atomically (temporary file beside it, then rename)."""
    text = build_report(model_dirs, datasets, metrics=metrics, command=command, config=config)
    # A report is meant to be shared, so not the temporary file's private mode.
    return atomic_write_text(path, text, mode=0o644)
