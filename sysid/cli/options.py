"""The options several commands share, the parsing of list and KEY=VALUE options, and the
deprecated names of renamed options.

The command line is a contract: a renamed option keeps its old name for one release, as a
deprecated alias that works and warns on stderr. A command lists its old names with
`deprecated_options`; `SysidCommand` (the class of every command) rewrites them to the new
names before parsing, and shows no ``<bool>`` for an option that takes no value.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer
from rich.markup import escape
from typer.core import TyperCommand, TyperGroup

from sysid.cli.console import err

# `sysid.models.ALL_MODELS`'s names, here so that `--model` is checked before torch loads (a
# test keeps the two equal).
MODEL_FAMILIES = (
    "linear", "greybox", "nn-bansal", "nn-deep", "hybrid", "greybox-wind", "nn-adaptive",
)  # fmt: skip
_Command = TypeVar("_Command", bound=Callable[..., Any])
_DEPRECATED = "sysid_deprecated_options"  # the attribute `deprecated_options` sets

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


def deprecated_options(aliases: Mapping[str, str]) -> Callable[[_Command], _Command]:
    """Mark a command's renamed options: each old name still works for one release, with a
    warning on stderr naming the new one.

    Parameters
    ----------
    aliases
        Old option name -> new option name, e.g. ``{"--rate": "--rate-hz"}``; the new name must
        be an option of the command.

    Examples
    --------
    >>> @deprecated_options({"--rate": "--rate-hz"})
    ... def ingest(rate_hz: float | None = None) -> None: ...
    """

    def mark(command: _Command) -> _Command:
        # typer copies the function's __dict__ onto the callback it registers (update_wrapper)
        setattr(command, _DEPRECATED, {**getattr(command, _DEPRECATED, {}), **aliases})
        return command

    return mark


def rename_deprecated(
    args: list[str], aliases: Mapping[str, str], warn: Callable[[str], None]
) -> list[str]:
    """`args` with each deprecated option name (``--old`` or ``--old=VALUE``) replaced by its new
    name, and a `warn` call per use; nothing after ``--`` is touched.

    Parameters
    ----------
    args
        A command's arguments, after the command's name.
    aliases
        Old option name -> new option name (`deprecated_options`).
    warn
        Called with one message per deprecated name used.
    """
    renamed: list[str] = []
    for i, arg in enumerate(args):
        if arg == "--":
            return renamed + args[i:]
        name, equals, value = arg.partition("=")
        if name in aliases:
            new = aliases[name]
            warn(f"{name} is deprecated and goes in the next release; use {new}")
            arg = f"{new}{equals}{value}"
        renamed.append(arg)
    return renamed


def _flags_without_values(params: list[Any]) -> list[Any]:
    for param in params:
        if getattr(param, "is_flag", False):
            if param.metavar is None:  # typer's help shows "<bool>", as if a flag took a value
                param.metavar = ""
            if param.name == "help" and param.default is None:
                param.default = False  # typer coerces a None through pydantic, slow to import
    return params


def _warn(message: str) -> None:
    err.print(f"[yellow]warning[/yellow]: {escape(message)}")


class SysidCommand(TyperCommand):
    """A typer command whose deprecated option names (`deprecated_options`) still parse, with a
    warning, and whose flags show no value in ``--help``."""

    def parse_args(self, ctx: Any, args: list[str]) -> list[str]:
        aliases = getattr(self.callback, _DEPRECATED, None)
        if aliases:
            args = rename_deprecated(args, aliases, _warn)
        return super().parse_args(ctx, args)

    def get_params(self, ctx: Any) -> list[Any]:
        return _flags_without_values(super().get_params(ctx))


class SysidGroup(TyperGroup):
    """The ``sysid`` group: its ``--help`` flag shows no value either."""

    def get_params(self, ctx: Any) -> list[Any]:
        return _flags_without_values(super().get_params(ctx))


def names(values: Iterable[str] | None, option: str) -> list[str]:
    """A list option given as comma lists, repeats or both, in order: ``--model linear,greybox
    --model hybrid`` is ``["linear", "greybox", "hybrid"]``; repeats add up, duplicates go.

    Parameters
    ----------
    values
        The option's values as typer collected them (None when not given).
    option
        The option's name, for the error when an entry is empty.
    """
    found: list[str] = []
    for value in values or ():
        for item in value.split(","):
            item = item.strip()
            if not item:
                raise typer.BadParameter(
                    f"{value!r} has an empty entry; give names separated by commas",
                    param_hint=option,
                )
            if item not in found:
                found.append(item)
    return found


def numbers(values: Iterable[str] | None, option: str) -> list[float]:
    """A list option of numbers given as comma lists, repeats or both (``--wind 0,4.2 --wind
    8.5``), in order.

    Parameters
    ----------
    values
        The option's values as typer collected them (None when not given).
    option
        The option's name, for the error.
    """
    found = []
    for value in values or ():
        try:
            found.extend(float(v) for v in value.split(","))
        except ValueError:
            raise typer.BadParameter(
                f"takes numbers, comma-separated or repeated ({option} 0,4.2 or "
                f"{option} 0 {option} 4.2); got {value!r}",
                param_hint=option,
            ) from None
    return found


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


def parse_params(pairs: list[str], families: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """``FAMILY.KEY=VALUE`` pairs as keyword arguments per family, each key checked against the
    family's constructor.

    A key whose constructor argument is text only (``input_lag: str``, whose values include
    ``"none"``) keeps its value as written; any other value is an int, a float, true/false,
    none (None) or else text.

    Parameters
    ----------
    pairs
        The ``--param`` values.
    families
        Family name -> model class (`sysid.models.ALL_MODELS`).
    """
    import inspect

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
        arguments = inspect.signature(families[family].__init__).parameters
        keys = [k for k in arguments if k != "self"]
        if key not in keys:
            raise typer.BadParameter(
                f"{pair!r}: {family} has no hyperparameter {key!r}; its keys are {', '.join(keys)}",
                param_hint="--param",
            )
        text_only = arguments[key].annotation in (str, "str")
        out.setdefault(family, {})[key] = text.strip() if text_only else _value(text.strip())
    return out


def _value(text: str) -> Any:
    for parse in (int, float):
        try:
            return parse(text)
        except ValueError:
            pass
    return {"true": True, "false": False, "none": None}.get(text.lower(), text)


def parse_tags(pairs: list[str]) -> dict[str, str]:
    """``KEY=VALUE`` tags, as text."""
    tags: dict[str, str] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise typer.BadParameter(f"{pair!r} is not KEY=VALUE", param_hint="--tag")
        tags[key.strip()] = value.strip()
    return tags
