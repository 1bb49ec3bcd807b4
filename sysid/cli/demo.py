"""``sysid demo``: the bundled demo pipeline on the fixtures."""

from __future__ import annotations

from sysid.cli.batch import print_pipeline_result
from sysid.cli.options import Workers
from sysid.cli.progress_view import ProgressView


def demo(workers: Workers = None) -> None:
    """Run pipelines/demo.toml on the bundled fixtures (every format, every model family)."""
    from sysid.batch import run_demo

    with ProgressView() as view:
        result = run_demo(workers=workers, progress=view)
    print_pipeline_result(result)
