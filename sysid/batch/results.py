"""The results table: one row per (log, model) of a batch, as a Parquet dataset by flight.

Columns: flight, log, format, profile, group, role, ``tag_<name>`` per tag, the flight
conditions, model, fit_time_s, one-step RMSE (``rmse_accel`` in m/s², ``rmse_angular_accel``
in rad/s²), rollout errors ``<group>_<ms>ms`` at `ROLLOUT_HORIZONS_S`, diverged, starts, SCP
tracking, status and error.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from sysid.validate.results import Metrics, ModelScores

ROLLOUT_HORIZONS_S = (0.1, 0.5, 1.0)
ROLLOUT_GROUPS = ("pos_err_m", "vel_err_m_s", "att_err_rad", "rate_err_rad_s")


def horizon_label(h: float) -> str:
    """A horizon (s) as a column suffix: 0.5 -> ``500ms``."""
    return f"{int(round(h * 1000))}ms"


def _model_entries(metrics: Mapping[str, Any] | None) -> dict[str, ModelScores]:
    """Model name -> its typed scores, from a log's validate metrics (None: not validated)."""
    if not metrics:
        return {}
    return dict(Metrics.from_json(metrics).models)


def _str_or_none(value: Any) -> str | None:
    return None if value is None else str(value)


def _row(
    base: Mapping[str, Any], model: str | None, scores: ModelScores | None, status: str, error: Any
) -> dict[str, Any]:
    """`base` (the log's columns) with one model's errors; a model's own error fails the row."""
    row = dict(base)
    row["model"] = model
    row["fit_time_s"] = scores.fit_time_s if scores else None
    one = (scores.one_step_rmse if scores else None) or {}
    row["rmse_accel"] = one.get("accel")
    row["rmse_angular_accel"] = one.get("angular_accel")
    curve = scores.rollout if scores else None
    for group in ROLLOUT_GROUPS:
        for h in ROLLOUT_HORIZONS_S:
            row[f"{group}_{horizon_label(h)}"] = curve.at(h, group) if curve else None
    row["diverged"] = curve.diverged if curve else None
    row["starts"] = curve.starts if curve else None
    scp = scores.scp if scores else None
    row["scp_pos_rmse_m"] = scp.pos_rmse_m if scp else None
    row["scp_att_rmse_rad"] = scp.att_rmse_rad if scp else None
    row["scp_converged_frac"] = scp.converged_frac if scp else None
    own_error = scores.extra.get("error") if scores else None
    row["status"] = status if own_error is None else "failed"
    row["error"] = error if own_error is None else str(own_error)
    return row


def results_rows(metrics: Mapping[str, Any]) -> list[dict[str, Any]]:
    """One row per (log, model) of a pipeline's metrics (a failed log: one row, model None).

    Parameters
    ----------
    metrics
        A pipeline's ``metrics.json`` content: ``logs`` maps each flight to its path, format,
        profile, group, role, tags, conditions, status, error and validate ``metrics`` (None
        when the log was not validated).
    """
    tag_names = sorted({k for log in metrics["logs"].values() for k in log["tags"]})
    cond_names = sorted({k for log in metrics["logs"].values() for k in log["conditions"]})
    rows = []
    for flight, log in metrics["logs"].items():
        base: dict[str, Any] = {
            "flight": flight,
            "log": log["path"],
            "format": log["format"],
            "profile": log["profile"],
            "group": log["group"],
            "role": log["role"],
        }
        base.update({f"tag_{k}": _str_or_none(log["tags"].get(k)) for k in tag_names})
        base.update({k: log["conditions"].get(k) for k in cond_names})
        entries = _model_entries(log["metrics"])
        if not entries:
            rows.append(_row(base, None, None, log["status"], log["error"]))
            continue
        for model, entry in entries.items():
            rows.append(_row(base, model, entry, log["status"], log["error"]))
    return rows


def write_results(rows: Sequence[Mapping[str, Any]], folder: Path) -> Path:
    """Write the rows as a Parquet dataset partitioned by flight (``flight=<name>/...``).

    Parameters
    ----------
    rows
        Rows of `results_rows`; a key missing from a row is written as null.
    folder
        The dataset's folder; replaced if it exists.
    """
    import pyarrow as pa
    import pyarrow.dataset as pads

    folder = Path(folder)
    if folder.exists():
        shutil.rmtree(folder)
    if not rows:
        folder.mkdir(parents=True)
        return folder
    names = list(dict.fromkeys(k for r in rows for k in r))
    table = pa.Table.from_pylist([{k: r.get(k) for k in names} for r in rows])
    pads.write_dataset(
        table,
        folder,
        format="parquet",
        partitioning=pads.partitioning(pa.schema([("flight", pa.string())]), flavor="hive"),
        basename_template="part-{i}.parquet",
    )
    return folder


def read_results(folder: str | os.PathLike[str]) -> Any:
    """The results dataset of a pipeline as a pyarrow Table (flight restored as a column).

    Parameters
    ----------
    folder
        A folder written by `write_results`.
    """
    import pyarrow.dataset as pads

    return pads.dataset(str(folder), format="parquet", partitioning="hive").to_table()
