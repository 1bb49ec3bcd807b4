"""``sysid demo``: the bundled demo pipeline (every input format, every model family)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from sysid.batch.run import run_pipeline
from sysid.batch.steps import PipelineResult
from sysid.errors import SysidError
from sysid.progress import ProgressEvent

__all__ = ["DEMO_PIPELINE", "REPO_DIR", "run_demo"]

# The checkout the package runs from: the demo reads its fixtures and writes under reports/.
REPO_DIR = Path(__file__).resolve().parents[2]
DEMO_PIPELINE = REPO_DIR / "pipelines" / "demo.toml"


def run_demo(
    *,
    workers: int | None = None,
    progress: Callable[[ProgressEvent], None] | None = None,
) -> PipelineResult:
    """Run ``pipelines/demo.toml`` of the source checkout on the bundled fixtures.

    Parameters
    ----------
    workers
        Local worker processes (default: the cores available).
    progress
        Called with a `ProgressEvent` as each step starts and ends.

    Raises
    ------
    SysidError
        The package is not run from a source checkout (no demo pipeline beside it).
    """
    if not DEMO_PIPELINE.exists():
        raise SysidError(
            f"{DEMO_PIPELINE} not found: `sysid demo` runs from a source checkout "
            "(pip install -e .)"
        )
    return run_pipeline(DEMO_PIPELINE, workers=workers, progress=progress)
