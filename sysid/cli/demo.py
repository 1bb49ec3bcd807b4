"""``sysid demo``: the bundled demo pipeline on the fixtures, written under the current
directory."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from sysid.cli.batch import print_pipeline_result
from sysid.cli.options import Workers
from sysid.cli.progress_view import ProgressView


def demo(
    output: Annotated[
        Path,
        typer.Option("-o", "--output", help="folder to write under (its report: DIR/report.html)"),
    ] = Path("reports/demo"),
    workers: Workers = None,
) -> None:
    """Run pipelines/demo.toml on the bundled fixtures (every format, every model family)."""
    from sysid.batch import run_demo

    with ProgressView() as view:
        result = run_demo(output=output, workers=workers, progress=view)
    print_pipeline_result(result)
