"""The report's rate-loop section, from the JSON of ``sysid tune --json``.

It renders what `sysid.tune.tune_model` predicted: the gains and margins per axis, the
open-loop Bode plot and the step response of the rate. Nothing is computed here.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import plotly.graph_objects as go
from plotly.subplots import make_subplots

from sysid.errors import SysidError
from sysid.report.figures import PALETTE, _layout

__all__ = ["tune_context"]


def tune_context(
    source: str | os.PathLike[str] | dict[str, Any], add_figure: Callable[..., dict[str, str]]
) -> dict[str, Any]:
    """The template context of the rate-loop section.

    Parameters
    ----------
    source
        The JSON of ``sysid tune --json`` (its path or its dict).
    add_figure
        The page's figure collector (``FigureSet.add``): takes a figure and a caption.
    """
    if not isinstance(source, dict):
        path = Path(source)
        try:
            source = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as err:
            raise SysidError(f"{path}: not a readable JSON of `sysid tune --json` ({err})") from err
    if "axes" not in source or "autopilot" not in source:
        raise SysidError(
            "--tune: the file has no 'axes' or 'autopilot'; write it with `sysid tune --json`"
        )
    axes = source["axes"]
    rows = [
        {
            "axis": name,
            "p": f"{a['gains']['p']:.4g}",
            "i": f"{a['gains']['i']:.4g}",
            "d": f"{a['gains']['d']:.4g}",
            "crossover": f"{a['crossover_hz']:.2f}",
            "pm": f"{a['phase_margin_deg']:.1f}",
            "gm": "inf" if a["gain_margin_db"] is None else f"{a['gain_margin_db']:.1f}",
            "rise": f"{1e3 * a['rise_time_s']:.0f}",
            "overshoot": f"{a['overshoot_pct']:.1f}",
        }
        for name, a in axes.items()
    ]
    return {
        "rows": rows,
        "summary": f"{source['autopilot']} rate loop at {source.get('loop_rate_hz', '?')} Hz; "
        f"{source.get('bandwidth_rule', '')}",
        "linearisation": [v["why"] for v in source.get("linearisation", {}).values()],
        "notes": source.get("notes", []),
        "bode": add_figure(_bode(axes), caption="open loop P C_fb per axis"),
        "step": add_figure(
            _step(axes, source.get("step_deg_s", 0)), caption="predicted rate step response"
        ),
    }


def _bode(axes: dict[str, Any]) -> go.Figure:
    fig = make_subplots(rows=2, cols=1, shared_xaxes=True, vertical_spacing=0.06)
    for k, (name, a) in enumerate(axes.items()):
        colour = PALETTE[k % len(PALETTE)]
        b = a["bode"]
        fig.add_trace(go.Scatter(x=b["freq_hz"], y=b["mag_db"], name=name,
                                 line={"color": colour}), row=1, col=1)  # fmt: skip
        fig.add_trace(go.Scatter(x=b["freq_hz"], y=b["phase_deg"], name=name, showlegend=False,
                                 line={"color": colour}), row=2, col=1)  # fmt: skip
    fig.update_xaxes(type="log", title_text="frequency (Hz)", row=2, col=1)
    fig.update_xaxes(type="log", row=1, col=1)
    fig.update_yaxes(title_text="magnitude (dB)", row=1, col=1)
    fig.update_yaxes(title_text="phase (deg)", row=2, col=1)
    return _layout(fig, height=520)


def _step(axes: dict[str, Any], step_deg_s: float) -> go.Figure:
    fig = go.Figure()
    for k, (name, a) in enumerate(axes.items()):
        fig.add_trace(go.Scatter(x=a["step"]["t_s"], y=a["step"]["rate_deg_s"], name=name,
                                 line={"color": PALETTE[k % len(PALETTE)]}))  # fmt: skip
    fig.add_hline(y=step_deg_s, line_dash="dash", line_color="#444444")
    fig.update_xaxes(title_text="time from the step (s)")
    fig.update_yaxes(title_text="rate (deg/s)")
    return _layout(fig, height=380)
