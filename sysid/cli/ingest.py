"""``sysid ingest``: logs to canonical datasets (Parquet), with a summary per log."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape

from sysid.cli.console import out
from sysid.cli.options import (
    MsgDir,
    Namespace,
    Quiet,
    RosDistro,
    deprecated_options,
    parse_options,
    parse_tags,
)
from sysid.cli.printing import print_summary
from sysid.cli.progress_view import ProgressView

# Suffixes of files that are not Parquet: `-o x.csv` must not silently make a folder "x.csv".
_FILE_SUFFIXES = {".csv", ".json", ".ulg", ".bin", ".bag", ".db3", ".mcap", ".txt", ".html"}


@deprecated_options({"--rate": "--rate-hz"})
def ingest(
    logs: Annotated[list[Path], typer.Argument(help="log files or ROS2 bag folders")],
    output: Annotated[Path, typer.Option("-o", "--output", help="OUT.parquet or a folder")],
    profile: Annotated[str, typer.Option(help="profile name, or auto")] = "auto",
    mapping: Annotated[Path | None, typer.Option(help="your own mapping profile (TOML)")] = None,
    vehicle: Annotated[str | None, typer.Option(help="vehicle name or TOML file")] = None,
    rate_hz: Annotated[
        float | None, typer.Option("--rate-hz", help="grid rate in Hz (default: from the log)")
    ] = None,
    deriv: Annotated[str, typer.Option(help="fd, central, savgol or rts")] = "rts",
    deriv_opt: Annotated[
        list[str] | None, typer.Option("--deriv-opt", help="KEY=VALUE setting of the method")
    ] = None,
    controls: Annotated[
        str | None, typer.Option(help="motors, wrench_si, wrench_normalised, attitude_thrust, none")
    ] = None,
    start: Annotated[
        float | None, typer.Option(help="window start, s since the log's start")
    ] = None,
    end: Annotated[float | None, typer.Option(help="window end, s since the log's start")] = None,
    keep_ground: Annotated[bool, typer.Option(help="keep time on the ground")] = False,
    align_clocks: Annotated[bool, typer.Option(help="apply the estimated clock offsets")] = False,
    tag: Annotated[
        list[str] | None,
        typer.Option(help="KEY=VALUE condition tag of these flights (wind_m_s=4.2), repeatable"),
    ] = None,
    ros_distro: RosDistro = None,
    msg_dir: MsgDir = None,
    namespace: Namespace = None,
    quiet: Quiet = False,
    select: Annotated[
        str, typer.Option(help="all, or excited: keep the windows that carry information")
    ] = "all",
    near_ground_m: Annotated[
        float | None,
        typer.Option(
            "--near-ground-m",
            help="mark samples below this height above the rest level (m; default 0.15)",
        ),
    ] = None,
) -> None:
    """Read logs, map them to the canonical dataset and write Parquet."""
    from sysid.dataset import write_datasets
    from sysid.ingest import IngestOptions, ingest_log
    from sysid.progress import emit

    if output.suffix.lower() in _FILE_SUFFIXES:
        raise typer.BadParameter(
            f"{output}: ingest writes Parquet, one OUT.parquet or a folder; "
            f"use {output.with_suffix('.parquet')} or a folder name without {output.suffix}",
            param_hint="-o",
        )
    resolved = {p.resolve() for p in logs}
    if output.resolve() in resolved:
        raise typer.BadParameter("the output would overwrite an input log", param_hint="-o")
    options = IngestOptions(
        profile=profile,
        mapping=mapping,
        vehicle=vehicle,
        rate_hz=rate_hz,
        deriv=deriv,
        deriv_options=parse_options(deriv_opt or []),
        controls=controls,
        start_s=start,
        end_s=end,
        keep_ground=keep_ground,
        align_clocks=align_clocks,
        tags=parse_tags(tag or []),
        ros_distro=ros_distro,
        msg_dir=msg_dir,
        namespace=namespace,
        select=select,
        **({} if near_ground_m is None else {"near_ground_m": near_ground_m}),
    )
    results = []
    with ProgressView(quiet) as view:
        for done, log in enumerate(logs):
            emit(view, "ingest", log.name, "start", done, len(logs))
            results.append(ingest_log(log, options))
            emit(view, "ingest", log.name, "ran", done + 1, len(logs))
    datasets = [ds for r in results for ds in r.datasets]
    written = write_datasets(datasets, output)
    for result in results:
        print_summary(result.summary)
    out.print(f"wrote {len(written)} segment(s) to {escape(str(output))}")
