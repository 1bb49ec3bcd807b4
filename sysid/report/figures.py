"""Plotly figures of the report, and their safe embedding as JSON.

Every figure is a `plotly.graph_objects.Figure` with no template (plotly.js's own plain style,
and a small JSON), arrays as float32 (plotly encodes numpy arrays as base64 typed arrays, about
5 characters per value) and at most `MAX_POINTS` samples per trace. Text that comes from a log or
a model folder (flight names, model names) goes through `label`, which HTML-escapes it: plotly
renders a subset of HTML in legends and titles, so an unescaped ``<a href=...>`` or ``<b>`` in a
flight name would be interpreted.

Figures only draw: the numbers they show (predictions, forward differences, rollout and SCP
errors) come from `sysid.validate` as typed results and traces.

Frames: positions are world NED; the 3-D view plots east on x, north on y and altitude (-z) on
z, a right-handed frame, so a flight is not shown mirrored.
"""

from __future__ import annotations

import html
from collections.abc import Mapping, Sequence
from typing import Any, Protocol

import numpy as np
import plotly.graph_objects as go
import plotly.io as pio
from plotly.subplots import make_subplots

from sysid.dataset import DERIVATIVE_COLUMNS, FlightDataset
from sysid.dataset_meta import ExcitationMeta
from sysid.validate.results import RolloutCurve, ScpSummary
from sysid.validate.traces import FlightTraces

FONT_STACK = (
    "system-ui, -apple-system, 'Segoe UI', Roboto, 'Helvetica Neue', Arial, 'Noto Sans', sans-serif"
)
MEASURED_COLOUR = "#1b1b1b"
FD_COLOUR = "#b0b0b0"
NAIVE_COLOUR = "#8c8c8c"
# Okabe-Ito, distinguishable with the common colour-vision deficiencies.
PALETTE = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#7F3C8D", "#3A7D44")
MAX_POINTS = 2000
WINDOW_S = 30.0
UNITS = {"d_v": "m/s²", "d_w": "rad/s²"}

_JSON_ESCAPES = {"<": "\\u003c", ">": "\\u003e", "&": "\\u0026", "\u2028": "\\u2028"}
_JSON_ESCAPES["\u2029"] = "\\u2029"


def label(text: object) -> str:
    """Text from a log or model folder, escaped for plotly's HTML-like labels."""
    return html.escape(str(text), quote=False)


def figure_json(fig: go.Figure) -> str:
    """The figure as JSON with ``<``, ``>``, ``&`` (and U+2028/9) escaped as ``\\uXXXX``.

    The result holds none of those characters, so it cannot close a ``<script>`` element or
    an HTML attribute wherever it is embedded; JSON.parse reads it back unchanged.
    """
    text = pio.to_json(fig, validate=False)
    for raw, escaped in _JSON_ESCAPES.items():
        text = text.replace(raw, escaped)
    return text


def model_colours(names: Sequence[str]) -> dict[str, str]:
    """One colour per model name, stable for the whole report; ``naive-cv`` is grey."""
    colours: dict[str, str] = {}
    k = 0
    for name in names:
        if name in colours:
            continue
        if name == "naive-cv":
            colours[name] = NAIVE_COLOUR
        else:
            colours[name] = PALETTE[k % len(PALETTE)]
            k += 1
    return colours


def _layout(fig: go.Figure, *, height: int, title: str | None = None, **kw: Any) -> go.Figure:
    layout: dict[str, Any] = {
        "template": "none",
        "height": height,
        "font": {"family": FONT_STACK, "size": 12, "color": "#222"},
        "margin": {"l": 70, "r": 48, "t": 56 if title else 36, "b": 48},
        "paper_bgcolor": "white",
        "plot_bgcolor": "white",
        "legend": {"orientation": "h", "y": 1.0, "x": 0.0, "yanchor": "bottom"},
        # a vertical toolbar at the right edge, clear of the legend along the top
        "modebar": {"orientation": "v"},
        "hovermode": "x unified",
    }
    if title:
        layout["title"] = {"text": title, "x": 0.0, "xanchor": "left", "font": {"size": 14}}
    layout.update(kw)
    fig.update_layout(**layout)
    fig.update_xaxes(showgrid=True, gridcolor="#e8e8e8", zeroline=False, linecolor="#999")
    fig.update_yaxes(showgrid=True, gridcolor="#e8e8e8", zeroline=False, linecolor="#999")
    return fig


def _stride(n: int, max_points: int = MAX_POINTS) -> int:
    return max(1, int(np.ceil(n / max_points)))


def _f32(values: np.ndarray) -> np.ndarray:
    return np.asarray(values, dtype=np.float32)


class _Sampled(Protocol):
    @property
    def n_samples(self) -> int: ...
    @property
    def dt_s(self) -> float: ...


def display_window(ds: _Sampled, window_s: float = WINDOW_S) -> slice:
    """Rows of at most `window_s` seconds from the middle of a flight (all of a short one).

    `ds` is a `FlightDataset` or a `FlightTraces` (anything with ``n_samples`` and ``dt_s``).
    """
    n = ds.n_samples
    dt = ds.dt_s
    rows = int(round(window_s / dt)) + 1 if np.isfinite(dt) and dt > 0 else n
    if rows >= n:
        return slice(0, n)
    start = (n - rows) // 2
    return slice(start, start + rows)


# -- data -----------------------------------------------------------------------------------


def trajectory_3d(datasets: Sequence[FlightDataset], *, title: str | None = None) -> go.Figure:
    """Flight paths in 3-D: east, north, altitude (-z of NED), coloured by time for one flight.

    Parameters
    ----------
    datasets
        One flight (coloured by time, start and end marked) or several (one colour each).
    """
    fig = go.Figure()
    single = len(datasets) == 1
    ranges = []
    for k, ds in enumerate(datasets):
        step = _stride(ds.n_samples)
        f = ds.frame.iloc[::step]
        north, east = f["x"].to_numpy(), f["y"].to_numpy()
        alt = -f["z"].to_numpy()
        t = f["t"].to_numpy()
        ranges.append(np.ptp(np.column_stack([east, north, alt]), axis=0))
        line: dict[str, Any] = {"width": 5}
        if single:
            line.update(color=_f32(t), colorscale="Viridis", colorbar={"title": {"text": "t (s)"}})
        else:
            line["color"] = PALETTE[k % len(PALETTE)]
        fig.add_trace(
            go.Scatter3d(
                x=_f32(east),
                y=_f32(north),
                z=_f32(alt),
                mode="lines",
                line=line,
                name=label(ds.name),
                customdata=_f32(t),
                hovertemplate="t %{customdata:.2f} s<br>east %{x:.2f} m<br>north %{y:.2f} m"
                "<br>altitude %{z:.2f} m<extra></extra>",
            )
        )
        if single:
            fig.add_trace(
                go.Scatter3d(
                    x=_f32(east[[0, -1]]),
                    y=_f32(north[[0, -1]]),
                    z=_f32(alt[[0, -1]]),
                    mode="markers+text",
                    marker={"size": 4, "color": ["#009E73", "#D55E00"]},
                    text=["start", "end"],
                    textposition="top center",
                    hoverinfo="skip",
                    showlegend=False,
                )
            )
    span = np.max(ranges, axis=0) if ranges else np.ones(3)
    span = np.maximum(span, 0.15 * max(float(span.max()), 1e-9))
    aspect = span / span.max()
    fig.update_layout(
        scene={
            "xaxis": {"title": {"text": "east y (m)"}},
            "yaxis": {"title": {"text": "north x (m)"}},
            "zaxis": {"title": {"text": "altitude −z (m)"}},
            "aspectmode": "manual",
            "aspectratio": {"x": aspect[0], "y": aspect[1], "z": aspect[2]},
            "camera": {"eye": {"x": -1.4, "y": -1.6, "z": 0.9}},
        },
        showlegend=not single,
    )
    _layout(fig, height=420, title=title, hovermode="closest")
    fig.update_layout(margin={"l": 0, "r": 0, "t": 40 if title else 8, "b": 0})
    return fig


# -- derivatives ----------------------------------------------------------------------------


DERIVATIVE_PLOT_COLUMNS = ("d_vx", "d_vz", "d_wx")


def derivative_comparison(
    ds: FlightTraces, *, window_s: float = 4.0, columns: Sequence[str] = DERIVATIVE_PLOT_COLUMNS
) -> go.Figure:
    """A flight's derivative targets against a forward difference of its states.

    A window of `window_s` seconds from the middle of the flight, one row per target; `ds`
    carries both (`sysid.validate.traces.FlightTraces` with targets).
    """
    method = ds.derivative_method or "dataset"
    rows = display_window(ds, window_s)
    t = ds.t_s[rows]
    fd = ds.forward_difference[rows]
    targets = ds.targets if ds.targets is not None else np.full_like(fd, np.nan)
    fig = make_subplots(rows=len(columns), cols=1, shared_xaxes=True, vertical_spacing=0.06)
    for r, name in enumerate(columns, start=1):
        j = DERIVATIVE_COLUMNS.index(name)
        first = r == 1
        fig.add_trace(
            go.Scatter(
                x0=float(t[0]),
                dx=ds.dt_s,
                y=_f32(fd[:, j]),
                name="fd (forward difference)",
                legendgroup="fd",
                showlegend=first,
                line={"color": FD_COLOUR, "width": 1},
            ),
            row=r,
            col=1,
        )
        fig.add_trace(
            go.Scatter(
                x0=float(t[0]),
                dx=ds.dt_s,
                y=_f32(targets[rows, j]),
                name=f"{label(method)} (dataset)",
                legendgroup="method",
                showlegend=first,
                line={"color": PALETTE[0], "width": 2},
            ),
            row=r,
            col=1,
        )
        fig.update_yaxes(title={"text": f"{name} ({UNITS[name[:3]]})"}, row=r, col=1)
    fig.update_xaxes(title={"text": "t (s)"}, row=len(columns), col=1)
    return _layout(fig, height=170 * len(columns) + 90)


# -- models ---------------------------------------------------------------------------------


def training_curves(
    curves: Mapping[str, Mapping[str, Any]], colours: Mapping[str, str]
) -> go.Figure:
    """Training and validation loss per epoch for each trained model, log scale.

    Parameters
    ----------
    curves
        Model name -> ``training_curve`` of its model.json (``epoch``, ``train_loss``,
        ``val_loss``, optionally ``best_epoch``).
    """
    fig = go.Figure()
    for name, curve in curves.items():
        colour = colours.get(name, PALETTE[0])
        epoch = list(curve.get("epoch") or [])
        for key, dash, suffix in (("train_loss", "dot", "train"), ("val_loss", "solid", "val")):
            values = curve.get(key)
            if not values:
                continue
            x = epoch if len(epoch) == len(values) else list(range(1, len(values) + 1))
            fig.add_trace(
                go.Scatter(
                    x=x,
                    y=_f32(values),
                    name=f"{label(name)} {suffix}",
                    legendgroup=label(name),
                    line={"color": colour, "dash": dash, "width": 2 if suffix == "val" else 1.5},
                )
            )
        best = curve.get("best_epoch")
        values = curve.get("val_loss") or curve.get("train_loss")
        if best is not None and values and best in epoch:
            fig.add_trace(
                go.Scatter(
                    x=[best],
                    y=[values[epoch.index(best)]],
                    mode="markers",
                    marker={"symbol": "star", "size": 12, "color": colour},
                    name=f"{label(name)} best epoch",
                    legendgroup=label(name),
                    showlegend=False,
                    hovertemplate=f"{label(name)}: best epoch %{{x}}<extra></extra>",
                )
            )
    fig.update_yaxes(type="log", title={"text": "loss"})
    fig.update_xaxes(title={"text": "epoch"})
    return _layout(fig, height=380, hovermode="closest")


# -- predictions ----------------------------------------------------------------------------


def measured_vs_predicted(
    ds: FlightTraces,
    predictions: Mapping[str, np.ndarray],
    colours: Mapping[str, str],
    columns: Sequence[str],
) -> go.Figure:
    """Measured derivative targets against each model's one-step prediction, one row each.

    Parameters
    ----------
    ds
        The flight's traces, with targets.
    predictions
        Model name -> predicted derivative ``(n, 12)`` on `ds`, columns of `STATE_COLUMNS`.
    columns
        Targets to plot, e.g. ``("d_vx", "d_vy", "d_vz")``.
    """
    rows = display_window(ds)
    n = rows.stop - rows.start
    step = _stride(n)
    take = slice(rows.start, rows.stop, step)
    t0 = float(ds.t_s[rows.start])
    dt = ds.dt_s * step
    fig = make_subplots(rows=len(columns), cols=1, shared_xaxes=True, vertical_spacing=0.05)
    for r, name in enumerate(columns, start=1):
        j = DERIVATIVE_COLUMNS.index(name)
        first = r == 1
        fig.add_trace(
            go.Scatter(
                x0=t0,
                dx=dt,
                y=_f32(ds.targets[take, j]),
                name="measured",
                legendgroup="measured",
                showlegend=first,
                line={"color": MEASURED_COLOUR, "width": 2.5},
            ),
            row=r,
            col=1,
        )
        for model, pred in predictions.items():
            fig.add_trace(
                go.Scatter(
                    x0=t0,
                    dx=dt,
                    y=_f32(pred[take, j]),
                    name=label(model),
                    legendgroup=label(model),
                    showlegend=first,
                    line={"color": colours.get(model, PALETTE[0]), "width": 1.5},
                ),
                row=r,
                col=1,
            )
        fig.update_yaxes(title={"text": f"{name} ({UNITS[name[:3]]})"}, row=r, col=1)
    fig.update_xaxes(title={"text": "t (s)"}, row=len(columns), col=1)
    return _layout(fig, height=180 * len(columns) + 100)


# -- validation metrics ---------------------------------------------------------------------

ROLLOUT_PANELS = (("pos_err_m", "position error (m)"), ("att_err_rad", "attitude error (rad)"))


def rollout_errors(rollouts: Mapping[str, RolloutCurve], colours: Mapping[str, str]) -> go.Figure:
    """Mean open-loop rollout error against horizon, one line per model, position and attitude."""
    fig = make_subplots(rows=1, cols=len(ROLLOUT_PANELS), horizontal_spacing=0.1)
    for c, (key, title) in enumerate(ROLLOUT_PANELS, start=1):
        for name, roll in rollouts.items():
            steps, values = list(roll.steps), list(getattr(roll, key))
            if not values:
                continue
            fig.add_trace(
                go.Scatter(
                    x=_f32(steps[: len(values)]),
                    y=_f32([np.nan if v is None else v for v in values]),
                    name=label(name),
                    legendgroup=label(name),
                    showlegend=c == 1,
                    line={
                        "color": colours.get(name, PALETTE[0]),
                        "dash": "dash" if name == "naive-cv" else "solid",
                        "width": 2,
                    },
                ),
                row=1,
                col=c,
            )
        fig.update_xaxes(title={"text": "horizon (s)"}, row=1, col=c)
        fig.update_yaxes(title={"text": title}, row=1, col=c)
    return _layout(fig, height=400)


SCP_SUMMARY_PANELS = (
    ("pos_rmse_m", "position RMSE (m)"),
    ("att_rmse_rad", "attitude RMSE (rad)"),
    ("control_rmse", "control RMSE"),
    ("converged_frac", "converged fraction"),
    ("median_solve_s", "median solve (s)"),
)


def scp_summary(scp: Mapping[str, ScpSummary], colours: Mapping[str, str]) -> go.Figure:
    """SCP summary numbers per model as bars, one small panel per number."""
    fig = make_subplots(
        rows=1,
        cols=len(SCP_SUMMARY_PANELS),
        subplot_titles=[t for _, t in SCP_SUMMARY_PANELS],
        horizontal_spacing=0.05,
    )
    names = list(scp)
    for c, (key, _) in enumerate(SCP_SUMMARY_PANELS, start=1):
        values = [scp[n].get(key) for n in names]
        fig.add_trace(
            go.Bar(
                x=[label(n) for n in names],
                y=[np.nan if v is None else float(v) for v in values],
                marker={"color": [colours.get(n, PALETTE[0]) for n in names]},
                showlegend=False,
                hovertemplate="%{x}: %{y:.4g}<extra></extra>",
            ),
            row=1,
            col=c,
        )
    fig.update_annotations(font={"size": 12})
    _layout(fig, height=340, hovermode="closest")
    fig.update_layout(margin={"t": 64})
    return fig


def scp_controls(series: Mapping[str, Mapping[str, Any]], colours: Mapping[str, str]) -> go.Figure:
    """SCP controls of one window against the logged controls, one row per control column.

    Parameters
    ----------
    series
        Model name -> one window ``{"t_s": [...], "columns": [...], "u": [[...]],
        "u_logged": [[...]]}`` (``u`` and ``u_logged`` are ``(N_H, m)``).
    """
    first = next(iter(series.values()))
    columns = list(first.get("columns") or [f"u{i + 1}" for i in range(np.shape(first["u"])[1])])
    fig = make_subplots(rows=len(columns), cols=1, shared_xaxes=True, vertical_spacing=0.05)
    logged = np.asarray(first["u_logged"], dtype=float)
    t_logged = np.asarray(first.get("t_s") or np.arange(len(logged)), dtype=float)
    for r, col in enumerate(columns, start=1):
        fig.add_trace(
            go.Scatter(
                x=_f32(t_logged),
                y=_f32(logged[:, r - 1]),
                name="logged",
                legendgroup="logged",
                showlegend=r == 1,
                line={"color": MEASURED_COLOUR, "width": 2.5},
            ),
            row=r,
            col=1,
        )
        for name, window in series.items():
            u = np.asarray(window["u"], dtype=float)
            t = np.asarray(window.get("t_s") or np.arange(len(u)), dtype=float)
            fig.add_trace(
                go.Scatter(
                    x=_f32(t),
                    y=_f32(u[:, r - 1]),
                    name=label(name),
                    legendgroup=label(name),
                    showlegend=r == 1,
                    line={"color": colours.get(name, PALETTE[0]), "width": 1.5, "shape": "hv"},
                ),
                row=r,
                col=1,
            )
        fig.update_yaxes(title={"text": label(col)}, row=r, col=1)
    fig.update_xaxes(title={"text": "t (s)"}, row=len(columns), col=1)
    return _layout(fig, height=160 * len(columns) + 100)


__all__ = [
    "derivative_comparison",
    "display_window",
    "figure_json",
    "label",
    "measured_vs_predicted",
    "model_colours",
    "rollout_errors",
    "scp_controls",
    "scp_summary",
    "training_curves",
    "trajectory_3d",
]


def excitation_timeline(
    excitation: ExcitationMeta, *, kept_s: Sequence[Sequence[float]] = ()
) -> go.Figure:
    """Excitation score per axis against window start, each axis's threshold dashed.

    Parameters
    ----------
    excitation
        The segment's timeline as ingest recorded it (`FlightDataset.meta.excitation`).
    kept_s
        ``[start, end]`` spans (s) that ``--select excited`` kept, shaded.
    """
    fig = go.Figure()
    t = _f32([np.nan if v is None else v for v in excitation.t_start_s])
    scores, thresholds = excitation.scores or {}, excitation.thresholds or {}
    for k, axis in enumerate(excitation.axes):
        colour = PALETTE[k % len(PALETTE)]
        y = _f32([np.nan if v is None else v for v in scores.get(axis, [])])
        fig.add_trace(
            go.Scatter(x=t, y=y, name=label(axis), legendgroup=label(axis),
                       line={"color": colour, "width": 2}, mode="lines+markers")
        )  # fmt: skip
        if thresholds.get(axis) is not None and len(t):
            fig.add_trace(
                go.Scatter(x=_f32([t[0], t[-1]]), y=_f32([thresholds[axis]] * 2),
                           name=f"{label(axis)} threshold", legendgroup=label(axis),
                           showlegend=False, line={"color": colour, "dash": "dash", "width": 1})
            )  # fmt: skip
    for lo, hi in kept_s:
        fig.add_vrect(x0=lo, x1=hi, fillcolor="#009E73", opacity=0.08, line_width=0)
    fig.update_xaxes(title={"text": f"window start (s); windows of {excitation.window_s:g} s"})
    fig.update_yaxes(title={"text": "score (RMS, fraction of range)"}, type="log")
    return _layout(fig, height=320)


def error_against_wind_speed(
    points: Mapping[str, Sequence[tuple[float, float]]],
    colours: Mapping[str, str],
    *,
    trained_m_s: Sequence[float] = (),
) -> go.Figure:
    """One-step accel RMSE against the wind speed of each condition, one line per model.

    Parameters
    ----------
    points
        Model -> ``(wind speed (m/s), accel RMSE (m/s²))`` per condition.
    colours
        Model -> colour (`model_colours`).
    trained_m_s
        Wind speeds of the training conditions, marked by vertical dotted lines.
    """
    fig = go.Figure()
    for name, pairs in points.items():
        pairs = sorted(pairs)
        fig.add_trace(
            go.Scatter(
                x=_f32([p[0] for p in pairs]),
                y=_f32([p[1] for p in pairs]),
                mode="lines+markers",
                name=label(name),
                line={
                    "color": colours.get(name, PALETTE[0]),
                    "dash": "dash" if name.startswith("naive") else "solid",
                    "width": 2,
                },
            )
        )
    for speed in sorted(set(trained_m_s)):
        fig.add_vline(x=float(speed), line={"color": "#999", "dash": "dot", "width": 1})
    fig.update_xaxes(title={"text": "wind speed (m/s); dotted: trained on"})
    fig.update_yaxes(title={"text": "one-step accel RMSE (m/s²)"}, rangemode="tozero")
    return _layout(fig, height=380, hovermode="closest")
