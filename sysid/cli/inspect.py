"""``sysid inspect``: a log's streams and rates, the profiles that match, its excitation and
its quality gate (what the log cannot identify)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape

from sysid.cli.console import out
from sysid.cli.options import MsgDir, Namespace, RosDistro
from sysid.cli.printing import (
    print_excitation,
    print_log_overview,
    print_profile_matches,
    print_quality,
    print_suggestion,
)
from sysid.errors import SysidError


def inspect(
    log: Annotated[Path, typer.Argument(help="a .csv, .ulg, .bag, .db3, .mcap or ROS2 bag folder")],
    ros_distro: RosDistro = None,
    msg_dir: MsgDir = None,
    namespace: Namespace = None,
    suggest_mapping: Annotated[
        Path | None,
        typer.Option(
            "--suggest-mapping", help="write a starting mapping profile (TOML) for this log"
        ),
    ] = None,
) -> None:
    """List a log's topics or columns with their rates, and which profiles match."""
    from sysid.ingest import IngestOptions, excitation_table, profile_matches
    from sysid.readers.overview import log_overview

    options = IngestOptions(ros_distro=ros_distro, msg_dir=msg_dir, namespace=namespace)
    print_log_overview(log, log_overview(log, ros_options=options.ros_options()))
    usable = print_profile_matches(profile_matches(log, options))
    if suggest_mapping is not None:
        from sysid.readers.suggest import write_suggested_mapping

        suggestion = write_suggested_mapping(
            log, suggest_mapping, ros_options=options.ros_options()
        )
        print_suggestion(suggest_mapping, suggestion)
    if usable:
        try:
            table = excitation_table(log, options)
        except SysidError as error:
            out.print(f"excitation: not available ({escape(str(error))})")
            return
        print_excitation(table)
        print_quality(table.quality)
