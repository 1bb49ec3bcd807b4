"""``sysid control``: fly controllers synthesised from a fitted model against the simulator."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape

from sysid.cli.console import out
from sysid.cli.options import Quiet, deprecated_options, names, numbers
from sysid.cli.printing import new_table
from sysid.cli.progress_view import ProgressView
from sysid.validate.settings import DEFAULT_SCP_SOLVER, SCP_SOLVERS


# `--horizon` was the MPC horizon in steps; a horizon is in seconds everywhere else, so steps
# are `--horizon-steps` (ARCHITECTURE.md: the command line).
@deprecated_options({"--horizon": "--horizon-steps"})
def control(
    model_dir: Annotated[Path, typer.Argument(help="a fitted model folder")],
    output: Annotated[Path, typer.Option("-o", "--output", help="control.json")],
    trajectory: Annotated[
        str, typer.Option(help="reference: figure8, circle, hover, sine_xy, ...")
    ] = "figure8",
    wind: Annotated[
        list[str] | None,
        typer.Option(
            help="mean wind speeds in m/s from the north, comma-separated or repeated; one run "
            "per speed (default 0)"
        ),
    ] = None,
    wind_profile: Annotated[
        str, typer.Option(help="steady (gusts of 20% of the speed), sinusoidal or dryden")
    ] = "steady",
    controller: Annotated[
        list[str] | None,
        typer.Option(
            help="lqr, mpc, adaptive-mpc, comma-separated or repeated (default all three)"
        ),
    ] = None,
    duration: Annotated[float, typer.Option(help="time flown per run, s")] = 20.0,
    vehicle: Annotated[
        str | None, typer.Option(help="plant vehicle (default: the model's training vehicle)")
    ] = None,
    seed: Annotated[int, typer.Option(help="seed of the wind and the sensor noise")] = 0,
    rate_hz: Annotated[float, typer.Option("--rate-hz", help="control rate, Hz")] = 50.0,
    horizon_steps: Annotated[
        int, typer.Option("--horizon-steps", help="MPC horizon, in MPC steps (of --stride periods)")
    ] = 15,
    stride: Annotated[int, typer.Option(help="control periods per MPC step")] = 2,
    mpc_iter: Annotated[int, typer.Option(help="SCP iterations per MPC step")] = 1,
    solver: Annotated[
        str, typer.Option(help=f"MPC's SCP subproblem solver: {' or '.join(SCP_SOLVERS)}")
    ] = DEFAULT_SCP_SOLVER,
    quiet: Quiet = False,
) -> None:
    """Fly LQR, MPC and adaptive MPC from a fitted model in the simulator; write control.json."""
    speeds = numbers(wind or ["0"], "--wind")
    if any(v < 0 for v in speeds):
        raise typer.BadParameter(f"wind speeds are >= 0 m/s; got {wind}", param_hint="--wind")
    controllers = names(controller or ["lqr,mpc,adaptive-mpc"], "--controller")
    if horizon_steps < 2 or stride < 1 or mpc_iter < 1:
        raise typer.BadParameter("--horizon-steps must be >= 2, --stride and --mpc-iter >= 1")
    if solver not in SCP_SOLVERS:
        raise typer.BadParameter(f"--solver {solver!r}; use {' or '.join(SCP_SOLVERS)}")
    from sysid.control import MpcSettings, run_control

    with ProgressView(quiet) as view:
        results = run_control(
            model_dir, output, trajectory=trajectory, winds_m_s=speeds, controllers=controllers,
            duration_s=duration, vehicle=vehicle, seed=seed, rate_hz=rate_hz,
            wind_profile=wind_profile, progress=view,
            mpc=MpcSettings(
                horizon_steps=horizon_steps, stride=stride, max_iter=mpc_iter, solver=solver
            ),
        )  # fmt: skip
    table = new_table(
        f"closed loop on {escape(str(results.settings['trajectory']))}",
        ("controller", "wind m/s", "pos RMSE m", "max err m", "crashed", "step p95 ms",
         "cpu p95 ms", "period ms", "wind est. RMSE m/s"),
    )  # fmt: skip
    for run in results.runs:
        west = "-" if run.wind_est_rmse_m_s is None else f"{run.wind_est_rmse_m_s:.2f}"
        table.add_row(
            escape(run.controller), f"{run.wind_m_s:g}", f"{run.pos_rmse_m:.4f}",
            f"{run.max_err_m:.4f}", "yes" if run.crashed else "no",
            f"{run.step_time_p95_s * 1e3:.1f}", f"{run.step_cpu_p95_s * 1e3:.1f}",
            f"{run.control_period_s * 1e3:.0f}", west,
        )  # fmt: skip
    out.print(table)
    out.print(f"wrote {escape(str(output))} in {results.wall_time_s:.1f} s")
