"""``sysid validate``: score models on held-out flights and write metrics.json."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape

from sysid.cli.console import out
from sysid.cli.options import Quiet
from sysid.cli.printing import print_metrics
from sysid.cli.progress_view import ProgressView
from sysid.validate.settings import DEFAULT_MAX_WINDOWS, DEFAULT_SCP_SOLVER, SCP_SOLVERS


def validate(
    model_dirs: Annotated[list[Path], typer.Argument(help="model folders (or a folder of them)")],
    data: Annotated[list[Path], typer.Option("--data", help="held-out datasets, repeatable")],
    output: Annotated[Path, typer.Option("-o", "--output", help="metrics.json")],
    horizon: Annotated[float, typer.Option(help="rollout horizon in s")] = 1.0,
    integrator: Annotated[str, typer.Option(help="euler (eq. 11) or rk4")] = "euler",
    scp_steps: Annotated[
        int, typer.Option(help="SCP window length N_H in steps; 0 skips SCP")
    ] = 50,
    scp_every: Annotated[
        int | None,
        typer.Option(help="start an SCP window every K steps (default: N_H, side by side)"),
    ] = None,
    max_windows: Annotated[
        int, typer.Option(help="at most N SCP windows per flight, spread along it; 0: all")
    ] = DEFAULT_MAX_WINDOWS,
    workers: Annotated[int, typer.Option(help="validate N models at once in worker processes")] = 1,
    quiet: Quiet = False,
    adapt_s: Annotated[
        float | None, typer.Option(help="adapt on each flight's first S s, score the rest")
    ] = None,
    adapt_mode: Annotated[str, typer.Option(help="window or online")] = "window",
    drop_near_ground: Annotated[
        bool, typer.Option("--drop-near-ground", help="score only away from the ground")
    ] = False,
    solver: Annotated[
        str, typer.Option(help=f"SCP subproblem solver: {' or '.join(SCP_SOLVERS)}")
    ] = DEFAULT_SCP_SOLVER,
    online_force_s: Annotated[
        float | None,
        typer.Option(
            help="add to each fitted model the acceleration it missed over the S s before each "
            "row and rollout window (an online force estimate; not in SCP); 0: the models "
            "alone; default: the length each model's fit chose"
        ),
    ] = None,
) -> None:
    """Validate models on held-out flights: one-step RMSE, rollouts, SCP; write metrics.json."""
    if max_windows < 0 or workers < 1:
        raise typer.BadParameter("--max-windows must be >= 0 and --workers >= 1")
    if solver not in SCP_SOLVERS:
        raise typer.BadParameter(f"--solver {solver!r}; use {' or '.join(SCP_SOLVERS)}")
    import functools

    import torch

    from sysid.validate import validate_metrics, write_metrics

    torch.set_num_threads(1)  # small batched nets: threads cost more than they save
    scp = None
    if scp_steps > 0:
        from sysid.validate.scp import scp_across_log

        scp = functools.partial(
            scp_across_log, steps=scp_steps, every=scp_every, max_windows=max_windows or None,
            solver=solver,
        )  # fmt: skip
    with ProgressView(quiet) as view:
        metrics = validate_metrics(
            [str(p) for p in model_dirs], [str(p) for p in data], horizon_s=horizon,
            integrator=integrator, scp=scp, workers=workers, progress=view,
            adapt_s=adapt_s, adapt_mode=adapt_mode, drop_near_ground=drop_near_ground,
            online_force_s=online_force_s,
        )  # fmt: skip
    write_metrics(metrics, output)
    print_metrics(metrics)
    out.print(f"wrote {escape(str(output))}")
