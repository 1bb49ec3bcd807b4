"""Parsing of the command line's KEY=VALUE options."""

from __future__ import annotations

from typing import Any

import typer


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
