"""``sysid demo``: the bundled demo pipeline (every input format, every model family), then a
short closed-loop run of the fitted grey-box (``sysid control``), shown in the same report.

The pipeline and its fixtures are read from the checkout; everything is written under the
folder the caller names (``sysid demo -o DIR``, default ``reports/demo`` under the current
directory), never into the checkout from wherever it is run.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path

from sysid.batch.config import load_pipeline
from sysid.batch.page import group_model_dirs, write_batch_report
from sysid.batch.results import results_rows
from sysid.batch.run import run_pipeline
from sysid.batch.steps import PipelineResult
from sysid.errors import SysidError
from sysid.progress import ProgressEvent

__all__ = ["DEMO_CONTROL", "DEMO_OUTPUT", "DEMO_PIPELINE", "REPO_DIR", "run_demo"]

# The checkout the package runs from: the demo reads its pipeline and fixtures there.
REPO_DIR = Path(__file__).resolve().parents[2]
DEMO_PIPELINE = REPO_DIR / "pipelines" / "demo.toml"
# Where the demo writes by default, relative to the current directory.
DEMO_OUTPUT = Path("reports") / "demo"
# The demo's closed-loop run: LQR and MPC from the grey-box on a short figure-eight, calm and
# in a 2 m/s wind; short, so that the demo stays a few minutes on two cores.
DEMO_CONTROL = {
    "family": "greybox",
    "controllers": ("lqr", "mpc"),
    "winds_m_s": (0.0, 2.0),
    "duration_s": 6.0,
}


def run_demo(
    *,
    output: str | os.PathLike[str] = DEMO_OUTPUT,
    workers: int | None = None,
    progress: Callable[[ProgressEvent], None] | None = None,
) -> PipelineResult:
    """Run ``pipelines/demo.toml`` of the source checkout on the bundled fixtures, then
    `DEMO_CONTROL` (``sysid control`` of the fitted grey-box), and add both to one report.

    Parameters
    ----------
    output
        The folder everything is written under (its report is ``<output>/report.html``);
        relative to the current directory, default `DEMO_OUTPUT`.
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
    output = Path(output).absolute()
    result = run_pipeline(DEMO_PIPELINE, workers=workers, progress=progress, output=output)
    if not result.ok or result.report_path is None:
        return result
    control = _demo_control(result, progress)
    if control is None:
        return result
    pipeline = load_pipeline(DEMO_PIPELINE).with_output(output)
    metrics = json.loads(result.metrics_path.read_text())
    write_batch_report(
        pipeline, metrics, results_rows(metrics), result.report_path, control=control
    )
    return result


def _demo_control(
    result: PipelineResult, progress: Callable[[ProgressEvent], None] | None
) -> Path | None:
    """Fly `DEMO_CONTROL` from the demo's grey-box; its control.json, or None without one."""
    from sysid.control import run_control

    models = group_model_dirs(json.loads(result.metrics_path.read_text()))
    model_dir = models.get(str(DEMO_CONTROL["family"]))
    if model_dir is None:
        return None
    path = result.output / "control.json"
    run_control(
        model_dir,
        path,
        controllers=DEMO_CONTROL["controllers"],
        winds_m_s=DEMO_CONTROL["winds_m_s"],
        duration_s=float(DEMO_CONTROL["duration_s"]),
        progress=progress,
    )
    return path
