"""The report's closed-loop control section, from a control.json of `sysid control`.

It renders what `sysid.control.run_control` wrote: the tracking table (one row per run), the
3-D paths of each wind against the reference, and the position error against time. The
numbers come from control.json and the runs' Parquet files; nothing is computed here but
the plots' decimation.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pandas as pd
import plotly.graph_objects as go

from sysid.control.results import ControlResults, read_control_results
from sysid.report.figures import PALETTE, _layout, label

__all__ = ["control_context"]

MAX_POINTS = 1500
REFERENCE_COLOUR = "#444444"


def control_context(
    source: ControlResults | str | os.PathLike[str],
    add_figure: Callable[..., dict[str, str]],
    *,
    base_dir: str | os.PathLike[str] | None = None,
) -> dict[str, Any]:
    """The template context of the control section.

    Parameters
    ----------
    source
        `ControlResults`, or the path of a control.json (its folder is then `base_dir`).
    add_figure
        The page's figure collector (``FigureSet.add``): takes a figure and a caption.
    base_dir
        Folder the runs' trajectory paths are relative to.
    """
    if not isinstance(source, ControlResults):
        base_dir = Path(source).parent if base_dir is None else base_dir
        source = read_control_results(source)
    base = Path(base_dir or ".")
    results = source
    rows = [
        {
            "controller": run.controller,
            "wind": f"{run.wind_m_s:g}",
            "rmse_cm": f"{100 * run.pos_rmse_m:.2f}",
            "max_cm": f"{100 * run.max_err_m:.1f}",
            "crashed": run.crash_reason or ("yes" if run.crashed else "no"),
            "p95_ms": f"{1e3 * run.step_time_p95_s:.1f}",
            "period_ms": f"{1e3 * run.control_period_s:.0f}",
            "realtime": run.step_time_p95_s < run.control_period_s,
            "wind_est": "-" if run.wind_est_rmse_m_s is None else f"{run.wind_est_rmse_m_s:.2f}",
        }
        for run in results.runs
    ]
    controllers = list(dict.fromkeys(run.controller for run in results.runs))
    colours = {c: PALETTE[i % len(PALETTE)] for i, c in enumerate(controllers)}
    paths, errors, missing = [], [], []
    for wind in dict.fromkeys(run.wind_m_s for run in results.runs):
        frames = {}
        for run in results.runs:
            if run.wind_m_s != wind:
                continue
            file = base / run.trajectory
            if file.is_file():
                frames[run.controller] = pd.read_parquet(file)
            else:
                missing.append(str(file))
        if not frames:
            continue
        caption = f"wind {wind:g} m/s"
        paths.append(add_figure(_paths_3d(frames, colours), caption=caption))
        errors.append(add_figure(_error_vs_time(frames, colours), caption=caption))
    settings = results.settings
    return {
        "rows": rows,
        "paths": paths,
        "errors": errors,
        "missing": missing,
        "summary": (
            f"{settings.get('family', '?')} model {settings.get('model', '')}, "
            f"{settings.get('trajectory', '?')} on {settings.get('vehicle', '?')}, "
            f"{settings.get('duration_s', '?')} s per run at {settings.get('rate_hz', '?')} Hz, "
            f"{settings.get('wind_profile', 'steady')} wind, seed {settings.get('seed', '?')}; "
            f"errors after {settings.get('settling_s', 2.0)} s; the whole command took "
            f"{results.wall_time_s:.0f} s"
        ),
    }


def _every(frame: pd.DataFrame) -> pd.DataFrame:
    step = max(1, len(frame) // MAX_POINTS)
    return frame.iloc[::step]


def _paths_3d(frames: dict[str, pd.DataFrame], colours: dict[str, str]) -> go.Figure:
    """Each controller's path and the reference (NED drawn with up positive)."""
    fig = go.Figure()
    first = _every(next(iter(frames.values())))
    fig.add_trace(
        go.Scatter3d(
            x=first["ref_x"], y=first["ref_y"], z=-first["ref_z"], mode="lines",
            name="reference", line={"color": REFERENCE_COLOUR, "width": 3, "dash": "dash"},
        )
    )  # fmt: skip
    for name, frame in frames.items():
        f = _every(frame)
        fig.add_trace(
            go.Scatter3d(
                x=f["x"], y=f["y"], z=-f["z"], mode="lines", name=label(name),
                line={"color": colours[name], "width": 3},
            )
        )  # fmt: skip
    _layout(fig, height=520, hovermode="closest")
    fig.update_layout(scene=_framed_scene(frames), margin={"l": 0, "r": 48, "t": 36, "b": 0})
    return fig


def _framed_scene(frames: dict[str, pd.DataFrame]) -> dict[str, object]:
    """Axes framed to every path and the reference (10 % margin), true to scale on the
    horizontal axes, the vertical one at least a third of the widest so a flat path stays
    readable, and the camera far enough out that nothing runs off the plot."""
    import numpy as np

    cols = {"x": ("x", "ref_x"), "y": ("y", "ref_y"), "z": ("z", "ref_z")}
    lo, hi = {}, {}
    for axis, names in cols.items():
        values = np.concatenate([f[n].to_numpy(float) for f in frames.values() for n in names])
        values = values[np.isfinite(values)]
        if axis == "z":
            values = -values  # drawn with up positive
        lo[axis], hi[axis] = (float(values.min()), float(values.max())) if values.size else (0, 1)
    span = {a: max(hi[a] - lo[a], 0.2) for a in cols}
    widest = max(span["x"], span["y"])
    ranges = {a: [lo[a] - 0.1 * span[a], hi[a] + 0.1 * span[a]] for a in cols}
    ratio = {"x": span["x"] / widest, "y": span["y"] / widest, "z": max(span["z"] / widest, 1 / 3)}
    return {
        "xaxis": {"title": {"text": "north (m)"}, "range": ranges["x"]},
        "yaxis": {"title": {"text": "east (m)"}, "range": ranges["y"]},
        "zaxis": {"title": {"text": "up (m)"}, "range": ranges["z"]},
        "aspectmode": "manual",
        "aspectratio": ratio,
        "camera": {"eye": {"x": 1.6, "y": -1.6, "z": 1.0}},
    }


def _error_vs_time(frames: dict[str, pd.DataFrame], colours: dict[str, str]) -> go.Figure:
    fig = go.Figure()
    for name, frame in frames.items():
        f = _every(frame)
        fig.add_trace(
            go.Scatter(
                x=f["t"], y=100 * f["err_m"], mode="lines", name=label(name),
                line={"color": colours[name], "width": 1.5},
            )
        )  # fmt: skip
    _layout(fig, height=320)
    fig.update_xaxes(title_text="time (s)")
    fig.update_yaxes(title_text="position error (cm)", rangemode="tozero")
    return fig
