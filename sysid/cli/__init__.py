"""The `sysid` command line: a thin typer layer over the typed functions of each stage.

One module per command (`inspect`, `ingest`, `simulate`, `fit`, `validate`, `frequency`,
`control`, `report`, `batch`, `demo`, `export`, `tune`), each a plain function that parses
its options and calls its stage;
`printing` and `progress_view` show the results and the progress. This module only assembles
the app: no command module imports it.

Exit codes: 0 success, 1 a data or user error (a `SysidError`, message on stderr), 2 bad usage.
"""

from __future__ import annotations

import os
import sys

import typer
from rich.markup import escape

from sysid.cli import (
    batch,
    control,
    demo,
    export,
    fit,
    frequency,
    ingest,
    inspect,
    report,
    simulate,
    tune,
    validate,
)
from sysid.cli.console import err, out
from sysid.cli.options import SysidCommand, SysidGroup
from sysid.cli.printing import print_fit_report, print_metrics, print_summary
from sysid.cli.progress_view import ProgressView
from sysid.errors import SysidError

__all__ = [
    "ProgressView",
    "app",
    "err",
    "main",
    "out",
    "print_fit_report",
    "print_metrics",
    "print_summary",
    "run",
]

app = typer.Typer(
    name="sysid",
    help="Offline flight-log analysis and system identification for quadrotors.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    cls=SysidGroup,
    rich_markup_mode=None,
)
# Each module's function of its own name, in the order `sysid --help` lists them.
COMMANDS = (
    inspect,
    ingest,
    simulate,
    batch,
    demo,
    fit,
    validate,
    frequency,
    report,
    control,
    export,
    tune,
)
for _module in COMMANDS:
    app.command(cls=SysidCommand)(getattr(_module, _module.__name__.rpartition(".")[2]))


# numpy and scipy ship OpenBLAS; threadpoolctl finds no other BLAS here, torch loaded or not
_BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS",)


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code (tests call this directly).

    Parameters
    ----------
    argv
        The arguments after ``sysid``; default the process's own.
    """
    import contextlib

    # sysid's linear algebra is on small matrices, where BLAS threads cost far more than they
    # save (a 200x200 Cholesky: 0.2 ms on one thread, 0.3 s with two on a busy box). The
    # commands load numpy themselves (`sysid --help` stays fast), so BLAS is limited by the
    # variables it reads when it loads; where it is loaded already (tests calling `main`), in
    # place.
    for name in _BLAS_THREAD_VARIABLES:
        os.environ.setdefault(name, "1")
    limit: contextlib.AbstractContextManager[object] = contextlib.nullcontext()
    if "numpy" in sys.modules:
        from threadpoolctl import threadpool_limits

        limit = threadpool_limits(limits=1, user_api="blas")
    try:
        with limit:
            # Outside standalone mode click returns the code of a `typer.Exit` instead.
            code = app(args=argv, standalone_mode=False, prog_name="sysid")
    except SysidError as error:
        err.print(f"[red]error:[/red] {escape(str(error))}")
        return 1
    except typer.Exit as exit_:
        return int(exit_.exit_code or 0)
    except typer.Abort:
        return 1
    except typer.TyperException as usage:  # bad usage: unknown option, missing argument, ...
        usage.show(file=sys.stderr)  # type: ignore[attr-defined]
        return 2
    return code if isinstance(code, int) else 0


def run() -> None:
    """The console script ``sysid``: `main` on the process's arguments, then exit with its code."""
    sys.exit(main())
