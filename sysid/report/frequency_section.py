"""The report's frequency-response section, from a frf.json of `sysid frequency`.

One Bode plot per axis (magnitude, phase, coherence on a shared logarithmic frequency axis):
the measured response, its low-order fit and each model's response; the bins whose coherence
is below the file's threshold are shaded as too noisy to judge. Everything drawn comes from
frf.json (`sysid.validate.frequency`); nothing is computed here but the fit's curve from its
three numbers and the shaded spans.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from sysid.prep.align import true_runs
from sysid.report.figures import PALETTE, _layout, label
from sysid.validate.frequency import AxisResponse, FrequencyResult, read_frequency

__all__ = ["frequency_context"]

MEASURED_COLOUR = "#222222"
FIT_COLOUR = "#888888"
LOW_COHERENCE_FILL = "rgba(120, 120, 120, 0.15)"


def frequency_context(
    source: FrequencyResult | str | os.PathLike[str],
    add_figure: Callable[..., dict[str, str]],
    colours: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """The template context of the frequency section.

    Parameters
    ----------
    source
        A `FrequencyResult`, or the path of a frf.json.
    add_figure
        The page's figure collector (``FigureSet.add``): takes a figure and a caption.
    colours
        Model name -> colour (the report's); others get the palette in turn.
    """
    result = source if isinstance(source, FrequencyResult) else read_frequency(source)
    colours = dict(colours or {})
    for k, name in enumerate(n for n in result.models if n not in colours):
        colours[name] = PALETTE[k % len(PALETTE)]
    threshold = result.settings.coherence_min
    rows, plots = [], []
    for name, axis in result.axes.items():
        band = (axis.freq_hz >= 1.0) & (axis.freq_hz <= 10.0)
        rows.append(
            {
                "axis": name,
                "estimator": "injected signal" if axis.estimator == "reference" else "H1",
                "coherence": f"{np.median(axis.coherence[band]):.2f}" if band.any() else "-",
                **_fit_cells(axis),
                "notes": "; ".join(axis.notes),
            }
        )
        models = {m: per_axis[name] for m, per_axis in result.models.items() if name in per_axis}
        caption = f"{name}: {axis.command} to {axis.response}"
        plots.append(add_figure(bode_figure(axis, models, colours, threshold), caption=caption))
    return {
        "rows": rows,
        "plots": plots,
        "settings": (
            f"Welch, Hann segments of {result.settings.segment_s:g} s overlapping "
            f"{100 * result.settings.overlap:.0f} %; shaded: coherence below {threshold:g}"
        ),
        "command_source": result.command_source,
        "notes": list(result.notes),
    }


def _fit_cells(axis: AxisResponse) -> dict[str, str]:
    fit = axis.fit
    if fit is None:
        return {"gain": "-", "tau_ms": "-", "delay_ms": "-", "band": "-"}
    return {
        "gain": f"{fit.gain:.4g} ± {fit.gain_stderr:.2g}",
        "tau_ms": f"{1e3 * fit.time_constant_s:.1f} ± {1e3 * fit.time_constant_stderr_s:.1f}",
        "delay_ms": f"{1e3 * fit.delay_s:.1f} ± {1e3 * fit.delay_stderr_s:.1f}",
        "band": f"{fit.band_hz[0]:.2g}-{fit.band_hz[1]:.3g}",
    }


def bode_figure(
    axis: AxisResponse,
    models: Mapping[str, Any],
    colours: Mapping[str, str],
    coherence_min: float,
) -> go.Figure:
    """Magnitude, phase and coherence of one axis against frequency (log).

    Parameters
    ----------
    axis
        The measured response with its fit.
    models
        Model name -> its `ModelResponse` on this axis.
    colours
        Model name -> colour.
    coherence_min
        Bins below it are shaded as too noisy to judge.
    """
    fig = make_subplots(rows=3, cols=1, shared_xaxes=True, vertical_spacing=0.04,
                        row_heights=[0.42, 0.38, 0.2])  # fmt: skip
    f = axis.freq_hz
    lines: list[tuple[str, np.ndarray, np.ndarray, str, str]] = [
        ("measured", axis.mag_db, axis.phase_deg, MEASURED_COLOUR, "solid")
    ]
    if axis.fit is not None:
        g = axis.fit.response(f, axis.integrating)
        phase = np.rad2deg(np.unwrap(np.angle(g)))
        phase += 360.0 * np.round((axis.phase_deg[0] - phase[0]) / 360.0)  # same branch
        lines.append(("low-order fit", 20 * np.log10(np.abs(g)), phase, FIT_COLOUR, "dash"))
    for name, response in models.items():
        lines.append((label(name), response.mag_db, response.phase_deg, colours[name], "solid"))
    for name, mag, phase, colour, dash in lines:
        style = {"color": colour, "dash": dash, "width": 1.6}
        fig.add_trace(go.Scatter(x=f, y=mag, name=name, legendgroup=name, line=style), 1, 1)
        fig.add_trace(go.Scatter(x=f, y=phase, name=name, legendgroup=name, line=style,
                                 showlegend=False), 2, 1)  # fmt: skip
    fig.add_trace(go.Scatter(x=f, y=axis.coherence, name="coherence", showlegend=False,
                             line={"color": MEASURED_COLOUR, "width": 1.4}), 3, 1)  # fmt: skip
    fig.add_hline(y=coherence_min, line={"color": FIT_COLOUR, "dash": "dot", "width": 1}, row=3)
    for lo, hi in true_runs(axis.coherence < coherence_min):
        x0 = f[max(lo - 1, 0)] if lo else f[0]
        x1 = f[min(hi, len(f) - 1)]
        fig.add_vrect(x0=x0, x1=x1, fillcolor=LOW_COHERENCE_FILL, line_width=0, layer="below",
                      row="all", col=1)  # fmt: skip
    unit = "dB (rad/s per unit)" if axis.integrating else "dB (m/s² per unit)"
    fig.update_yaxes(title_text=unit, row=1, col=1)
    fig.update_yaxes(title_text="phase (deg)", row=2, col=1)
    fig.update_yaxes(title_text="coherence", range=[0, 1.05], row=3, col=1)
    fig.update_xaxes(type="log", row=3, col=1, title_text="frequency (Hz)")
    fig.update_xaxes(type="log", row=1, col=1)
    fig.update_xaxes(type="log", row=2, col=1)
    return _layout(fig, height=620)
