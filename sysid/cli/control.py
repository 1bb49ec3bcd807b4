"""``sysid control``: fly controllers synthesised from a fitted model against the simulator."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape
from rich.table import Table

from sysid.cli.console import out
from sysid.cli.options import Quiet
from sysid.cli.progress_view import ProgressView
from sysid.validate.settings import DEFAULT_SCP_SOLVER, SCP_SOLVERS


def _numbers(text: str, option: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise typer.BadParameter(
            f"{option} takes comma-separated numbers, e.g. 0,4.2,8.5; got {text!r}"
        ) from None
    if not values or any(v < 0 for v in values):
        raise typer.BadParameter(f"{option} needs at least one speed, none negative; got {text!r}")
    return values


def control(
    model_dir: Annotated[Path, typer.Argument(help="a fitted model folder")],
    output: Annotated[Path, typer.Option("-o", "--output", help="control.json")],
    trajectory: Annotated[
        str, typer.Option(help="reference: figure8, circle, hover, sine_xy, ...")
    ] = "figure8",
    wind: Annotated[
        str, typer.Option(help="mean wind speeds in m/s from the north, comma-separated")
    ] = "0",
    wind_profile: Annotated[
        str, typer.Option(help="steady (gusts of 20% of the speed), sinusoidal or dryden")
    ] = "steady",
    controller: Annotated[
        str, typer.Option(help="comma-separated: lqr, mpc, adaptive-mpc")
    ] = "lqr,mpc,adaptive-mpc",
    duration: Annotated[float, typer.Option(help="time flown per run, s")] = 20.0,
    vehicle: Annotated[
        str | None, typer.Option(help="plant vehicle (default: the model's training vehicle)")
    ] = None,
    seed: Annotated[int, typer.Option(help="seed of the wind and the sensor noise")] = 0,
    rate_hz: Annotated[float, typer.Option("--rate-hz", help="control rate, Hz")] = 50.0,
    horizon: Annotated[int, typer.Option(help="MPC horizon, steps")] = 15,
    stride: Annotated[int, typer.Option(help="control periods per MPC step")] = 2,
    mpc_iter: Annotated[int, typer.Option(help="SCP iterations per MPC step")] = 1,
    solver: Annotated[
        str, typer.Option(help=f"MPC's SCP subproblem solver: {' or '.join(SCP_SOLVERS)}")
    ] = DEFAULT_SCP_SOLVER,
    quiet: Quiet = False,
) -> None:
    """Fly LQR, MPC and adaptive MPC from a fitted model in the simulator; write control.json."""
    from sysid.control import MpcSettings, run_control

    speeds = _numbers(wind, "--wind")
    names = [c.strip() for c in controller.split(",") if c.strip()]
    if horizon < 2 or stride < 1 or mpc_iter < 1:
        raise typer.BadParameter("--horizon must be >= 2, --stride and --mpc-iter >= 1")
    if solver not in SCP_SOLVERS:
        raise typer.BadParameter(f"--solver {solver!r}; use {' or '.join(SCP_SOLVERS)}")
    with ProgressView(quiet) as view:
        results = run_control(
            model_dir, output, trajectory=trajectory, winds_m_s=speeds, controllers=names,
            duration_s=duration, vehicle=vehicle, seed=seed, rate_hz=rate_hz,
            wind_profile=wind_profile, progress=view,
            mpc=MpcSettings(
                horizon_steps=horizon, stride=stride, max_iter=mpc_iter, solver=solver
            ),
        )  # fmt: skip
    table = Table(title=f"closed loop on {results.settings['trajectory']}", title_justify="left")
    for column in ("controller", "wind m/s", "pos RMSE m", "max err m", "crashed",
                   "step p95 ms", "period ms", "wind est. RMSE m/s"):  # fmt: skip
        table.add_column(column, justify="left" if column == "controller" else "right")
    for run in results.runs:
        west = "-" if run.wind_est_rmse_m_s is None else f"{run.wind_est_rmse_m_s:.2f}"
        table.add_row(
            escape(run.controller), f"{run.wind_m_s:g}", f"{run.pos_rmse_m:.4f}",
            f"{run.max_err_m:.4f}", "yes" if run.crashed else "no",
            f"{run.step_time_p95_s * 1e3:.1f}", f"{run.control_period_s * 1e3:.0f}", west,
        )  # fmt: skip
    out.print(table)
    out.print(f"wrote {escape(str(output))} in {results.wall_time_s:.1f} s")
