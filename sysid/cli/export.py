"""``sysid export``: a fitted grey-box as a simulator's vehicle file (gz-sim SDF, ArduPilot
SITL frame JSON, or a YAML of every coefficient)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape

from sysid.cli.console import err, out

# the format's own field names `--set` takes (sysid.vehicle_export.SET_KEYS; a test keeps the
# two equal: the help is read without loading the models)
SET_HELP = (
    "gz-sdf: mass, ixx, iyy, izz, motorConstant, momentConstant, timeConstantUp, "
    "timeConstantDown, maxRotVelocity, rotorDragCoefficient, rollingMomentCoefficient; "
    "ardupilot-json: mass, diagonal_size, hoverThrOut, propExpo, spin_min, spin_max, slew_max, "
    "mdrag_coef, refVoltage, maxVoltage, pwmMin, pwmMax; yaml: mass, ixx, iyy, izz"
)


def export(
    model_dir: Annotated[Path, typer.Argument(help="a greybox or greybox-wind model folder")],
    fmt: Annotated[
        str, typer.Option("--format", help="gz-sdf (PX4 gz-sim), ardupilot-json (SITL) or yaml")
    ],
    output: Annotated[Path, typer.Option("-o", "--output", help="the file to write")],
    mass: Annotated[
        float | None,
        typer.Option("--mass", help="vehicle mass in kg (default: the fit's vehicle file)"),
    ] = None,
    sets: Annotated[
        list[str] | None,
        typer.Option("--set", help=f"KEY=VALUE, repeatable: a field of the format ({SET_HELP})"),
    ] = None,
    vbat: Annotated[
        float | None,
        typer.Option(
            "--vbat-v", help="battery voltage in V the thrust holds at (default: the flights' mean)"
        ),
    ] = None,
    vehicle: Annotated[
        str | None,
        typer.Option(
            help="vehicle name or TOML: mass, inertia and rotor positions for a model fitted "
            "without a vehicle file"
        ),
    ] = None,
    strict: Annotated[
        bool,
        typer.Option(help="refuse when the format's thrust curve misses the fit's by over 3 %"),
    ] = False,
    force: Annotated[bool, typer.Option(help="replace an existing output file")] = False,
) -> None:
    """Export a fitted grey-box as a simulator vehicle file, saying which values were identified."""
    from sysid.vehicle_export import export_model

    given: dict[str, float] = {}
    for pair in sets or []:
        key, sep, value = pair.partition("=")
        try:
            given[key.strip()] = float(value)
        except ValueError:
            sep = ""
        if not sep:
            raise typer.BadParameter(f"{pair!r} is not KEY=NUMBER", param_hint="--set")
    result = export_model(
        model_dir,
        fmt,
        output,
        mass_kg=mass,
        given=given,
        vbat_v=vbat,
        vehicle=vehicle,
        strict=strict,
        force=force,
    )
    q = result.quantities
    for note in result.notes:
        err.print(f"[yellow]warning:[/yellow] {escape(note)}")
    out.print(
        f"wrote {escape(str(result.path))} ({fmt}): mass {q.mass_kg.value:.4g} kg "
        f"({escape(q.mass_kg.source)}), motor lag {q.lag_s.value * 1000:.1f} ms, yaw torque per "
        f"thrust {q.yaw_torque_per_thrust_m.value:.4g} m; thrust represented within "
        f"{100 * result.representation_error:.2f} % over the flown band"
    )
