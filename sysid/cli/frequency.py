"""``sysid frequency``: frequency responses per axis with coherence and a low-order fit."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape

from sysid.cli.console import out
from sysid.cli.options import Quiet

AXES_HELP = "axes to estimate, comma list or repeated: roll, pitch, yaw, thrust"


def frequency(
    data: Annotated[list[Path], typer.Argument(help="datasets (Parquet files or folders)")],
    output: Annotated[Path, typer.Option("-o", "--output", help="frf.json to write")],
    model: Annotated[
        list[Path] | None,
        typer.Option("--model", help="model folder (or a folder of them), repeatable"),
    ] = None,
    segment_s: Annotated[
        float, typer.Option(help="Welch segment length in s (resolution 1/segment)")
    ] = 5.0,
    overlap: Annotated[float, typer.Option(help="overlap of the segments, 0-1")] = 0.5,
    coherence_min: Annotated[
        float, typer.Option(help="bins below this coherence are left out of the fit")
    ] = 0.6,
    axis: Annotated[list[str] | None, typer.Option("--axis", help=AXES_HELP)] = None,
    quiet: Quiet = False,
) -> None:
    """Measure each axis' frequency response (command to body rate; collective to vertical
    acceleration), its coherence and a gain/time-constant/delay fit, beside each model's."""
    from sysid.cli.progress_view import ProgressView
    from sysid.dataset import read_datasets
    from sysid.models import load_model
    from sysid.report.render import _model_names, expand_model_dirs
    from sysid.validate.frequency import (
        AXES,
        FrequencySettings,
        frequency_responses,
        write_frequency,
    )

    axes = [a.strip() for value in axis or [] for a in value.split(",") if a.strip()] or AXES
    unknown = sorted(set(axes) - set(AXES))
    if unknown:
        raise typer.BadParameter(f"--axis {', '.join(unknown)}; use {', '.join(AXES)}")
    if not 0 <= overlap < 1 or segment_s <= 0:
        raise typer.BadParameter("--segment-s must be positive and --overlap in [0, 1)")
    datasets = read_datasets(data)
    paths = expand_model_dirs(model) if model else []
    models = {name: load_model(p) for name, p in zip(_model_names(paths), paths, strict=True)}
    settings = FrequencySettings(segment_s=segment_s, overlap=overlap, coherence_min=coherence_min)
    with ProgressView(quiet) as view:
        result = frequency_responses(
            datasets, models, settings=settings, axes=tuple(axes), progress=view
        )
    write_frequency(result, output)
    if not quiet:
        _print(result)
    out.print(f"wrote {escape(str(output))}")


def _print(result) -> None:  # noqa: ANN001 - a FrequencyResult, imported lazily
    import numpy as np
    from rich.table import Table

    table = Table(title=f"frequency responses (command: {result.command_source})")
    for column in ("axis", "estimator", "coherence 1-10 Hz", "gain", "tau ms", "delay ms"):
        table.add_column(column)
    for name, a in result.axes.items():
        band = (a.freq_hz >= 1.0) & (a.freq_hz <= 10.0)
        coherence = f"{np.median(a.coherence[band]):.2f}" if band.any() else "-"
        fit = a.fit
        row = (
            ["-", "-", "-"]
            if fit is None
            else [
                f"{fit.gain:.4g} ± {fit.gain_stderr:.2g}",
                f"{1e3 * fit.time_constant_s:.1f} ± {1e3 * fit.time_constant_stderr_s:.1f}",
                f"{1e3 * fit.delay_s:.1f} ± {1e3 * fit.delay_stderr_s:.1f}",
            ]
        )
        table.add_row(name, a.estimator, coherence, *row)
    out.print(table)
    if not result.models:
        return
    models = Table(title="models against the measured response (RMS where coherent)")
    models.add_column("model")
    for name in result.axes:
        models.add_column(f"{name} dB / deg")
    for model, per_axis in result.models.items():
        cells = []
        for name in result.axes:
            r = per_axis.get(name)
            ok = r is not None and r.mag_error_db is not None
            cells.append(f"{r.mag_error_db:.1f} / {r.phase_error_deg:.0f}" if ok else "-")
        models.add_row(model, *cells)
    out.print(models)
