"""``sysid report``: one self-contained HTML report of models on held-out flights."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape

from sysid.cli.console import err, out
from sysid.cli.options import deprecated_options


@deprecated_options({"--horizon-s": "--horizon"})
def report(
    model_dirs: Annotated[list[Path], typer.Argument(help="model folders (or a folder of them)")],
    data: Annotated[list[Path], typer.Option("--data", help="held-out datasets, repeatable")],
    output: Annotated[Path, typer.Option("-o", "--output", help="report.html")],
    metrics_json: Annotated[
        Path | None, typer.Option("--json", help="metrics.json written by `sysid validate`")
    ] = None,
    control: Annotated[
        Path | None, typer.Option("--control", help="control.json written by `sysid control`")
    ] = None,
    frequency: Annotated[
        Path | None,
        typer.Option("--frequency", help="frf.json written by `sysid frequency`: Bode plots"),
    ] = None,
    tune: Annotated[
        Path | None, typer.Option("--tune", help="the JSON of `sysid tune --json`")
    ] = None,
    horizon_s: Annotated[
        float,
        typer.Option(
            "--horizon", min=0.01, help="horizon (s) of the primary metric that picks the model"
        ),
    ] = 0.5,
) -> None:
    """Write one self-contained HTML report: data, derivatives, models, comparison, plots."""
    from sysid.dataset import read_datasets
    from sysid.report import write_report
    from sysid.validate import read_metrics

    # Not strict: a hand-made or batch comparison file may lack some top-level keys.
    metrics = None if metrics_json is None else read_metrics(metrics_json, strict=False)
    with err.status("rendering the report"):
        path = write_report(
            [str(p) for p in model_dirs], read_datasets(data), output, metrics=metrics,
            command=["sysid", *sys.argv[1:]], control=control, frequency=frequency, tune=tune,
            horizon_s=horizon_s,
        )  # fmt: skip
    out.print(f"wrote {escape(str(path))}")
