"""``sysid batch``: run a pipeline file; what a run prints (also for ``sysid demo``)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.markup import escape

from sysid.cli.console import err, out
from sysid.cli.options import Quiet, Workers
from sysid.cli.printing import print_batch_verdict
from sysid.cli.progress_view import ProgressView

if TYPE_CHECKING:
    from sysid.batch import PipelineResult


def print_pipeline_result(result: PipelineResult) -> None:
    """A run's failures and warnings on stderr, its report's path; exit 1 unless all went well.

    Parameters
    ----------
    result
        What `sysid.batch.run_pipeline` returned.
    """
    for step, error in result.failures.items():
        err.print(f"[red]failed[/red] {escape(step)}: {escape(str(error))}")
    for warning in result.warnings:
        err.print(f"[yellow]warning[/yellow]: {escape(str(warning))}")
    print_batch_verdict(result)
    if result.report_path:
        out.print(f"report: {escape(str(result.report_path))}")
    if not result.ok:
        raise typer.Exit(1)


def batch(
    pipeline: Annotated[Path, typer.Argument(help="pipeline file (TOML)")],
    scheduler: Annotated[
        str | None,
        typer.Option(
            help="dask.distributed scheduler, tcp://host:8786 (or DASK_SCHEDULER_ADDRESS)"
        ),
    ] = None,
    workers: Workers = None,
    quiet: Quiet = False,
) -> None:
    """Run a batch pipeline: ingest, fit, validate and report many logs."""
    from sysid.batch import run_pipeline

    with ProgressView(quiet) as view:
        result = run_pipeline(pipeline, scheduler=scheduler, workers=workers, progress=view)
    print_pipeline_result(result)
