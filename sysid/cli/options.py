"""The options several commands share, and the parsing of the KEY=VALUE options."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

RosDistro = Annotated[
    str | None, typer.Option("--ros-distro", help="ROS distribution of the bag's message types")
]
MsgDir = Annotated[
    Path | None, typer.Option("--msg-dir", help="folder of custom .msg files (pkg/msg/Name.msg)")
]
Namespace = Annotated[
    str | None,
    typer.Option("--namespace", help="re-root topic names: /uav1 reads /uav1/mavros/..."),
]
Quiet = Annotated[bool, typer.Option("--quiet", "-q", help="no progress output")]
Workers = Annotated[int | None, typer.Option(help="local worker processes")]


def parse_options(pairs: list[str]) -> dict[str, Any]:
    """``KEY=VALUE`` pairs: numbers, comma-separated lists of numbers, or text."""
    options: dict[str, Any] = {}
    for pair in pairs:
        if "=" not in pair:
            raise typer.BadParameter(f"{pair!r} is not KEY=VALUE", param_hint="--deriv-opt")
        key, value = pair.split("=", 1)
        try:
            options[key.strip()] = (
                float(value) if "," not in value else [float(v) for v in value.split(",")]
            )
        except ValueError:
            options[key.strip()] = value
    return options


def parse_params(pairs: list[str], families: Any) -> dict[str, dict[str, Any]]:
    """``FAMILY.KEY=VALUE`` pairs as keyword arguments per family (ints, floats, booleans, None
    and text as written)."""
    out: dict[str, dict[str, Any]] = {}
    for pair in pairs:
        name, sep, text = pair.partition("=")
        family, dot, key = name.strip().partition(".")
        if not sep or not dot or not key:
            raise typer.BadParameter(f"{pair!r} is not FAMILY.KEY=VALUE", param_hint="--param")
        if family not in families:
            raise typer.BadParameter(
                f"{pair!r}: unknown family {family!r}; use one of {', '.join(families)}",
                param_hint="--param",
            )
        value: Any = text.strip()
        for parse in (int, float):
            try:
                value = parse(value)
                break
            except ValueError:
                pass
        value = {"true": True, "false": False, "none": None}.get(str(value).lower(), value)
        out.setdefault(family, {})[key] = value
    return out


def parse_tags(pairs: list[str]) -> dict[str, str]:
    """``KEY=VALUE`` tags, as text."""
    tags: dict[str, str] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise typer.BadParameter(f"{pair!r} is not KEY=VALUE", param_hint="--tag")
        tags[key.strip()] = value.strip()
    return tags
