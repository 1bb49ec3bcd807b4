"""``sysid tune``: PX4 or ArduPilot rate-loop gains from a grey-box, with the predicted loop."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape

from sysid.cli.console import out


def tune(
    model_dir: Annotated[Path, typer.Argument(help="a greybox or greybox-wind model folder")],
    autopilot: Annotated[str, typer.Option(help="px4 or ardupilot")],
    output: Annotated[
        Path, typer.Option("-o", "--output", help="the gains file: PX4 .params, ArduPilot .parm")
    ],
    bandwidth_hz: Annotated[
        float | None,
        typer.Option(
            "--bandwidth-hz", min=0.01, help="target crossover (Hz); default 1/(2 tau) rad/s"
        ),
    ] = None,
    json_out: Annotated[
        Path | None, typer.Option("--json", help="the predicted loop and the gains as JSON")
    ] = None,
    step_deg_s: Annotated[
        float, typer.Option("--step-deg-s", min=0.1, help="step of the predicted response")
    ] = 20.0,
    force: Annotated[bool, typer.Option(help="overwrite existing output files")] = False,
) -> None:
    """Rate-loop gains for PX4 or ArduPilot designed on the model's identified angular dynamics."""
    from sysid.atomic import atomic_write_text
    from sysid.autopilot import AUTOPILOTS, suffix_for
    from sysid.cli.printing import print_tune
    from sysid.errors import SysidError
    from sysid.models import load_model
    from sysid.tune import tune_model

    if autopilot not in AUTOPILOTS:
        raise typer.BadParameter(f"--autopilot {autopilot!r}: use px4 or ardupilot")
    suffix = suffix_for(autopilot)
    if output.suffix != suffix:
        raise typer.BadParameter(
            f"-o {output}: {autopilot} gains go to a {suffix} file, e.g. -o gains{suffix}"
        )
    for path in (output, json_out):
        if path is not None and path.exists() and not force:
            raise SysidError(f"{path} exists; pass --force to overwrite it")
    result = tune_model(
        load_model(model_dir), autopilot, bandwidth_hz=bandwidth_hz, step_deg_s=step_deg_s,
        source=str(model_dir),
    )  # fmt: skip
    comments = [
        f"{autopilot} rate-loop gains by sysid tune from {model_dir}",
        *(
            f"{a.axis}: crossover {a.crossover_hz:.2f} Hz, phase margin {a.phase_margin_deg:.0f} "
            f"deg, rise {1e3 * a.rise_time_s:.0f} ms, overshoot {a.overshoot_pct:.0f} % "
            f"({result.step_deg_s:g} deg/s step)"
            for a in result.axes
        ),
        *result.notes,
    ]
    payload = result.to_json() | {"model": str(model_dir), "gains_file": str(output)}
    json_text = json.dumps(payload, indent=1, allow_nan=False) + "\n"
    atomic_write_text(output, result.tuned.render(comments))
    if json_out is not None:
        atomic_write_text(json_out, json_text)
    print_tune(result)
    written = escape(str(output)) + ("" if json_out is None else f" and {escape(str(json_out))}")
    out.print(f"wrote {written}")
