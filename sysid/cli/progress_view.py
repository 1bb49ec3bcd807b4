"""`ProgressView`: how the command line shows `sysid.progress.ProgressEvent` s."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

from rich.markup import escape
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    SpinnerColumn,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from sysid.cli.console import err

if TYPE_CHECKING:
    from sysid.progress import ProgressEvent

__all__ = ["PLAIN_INTERVAL_S", "ProgressView"]

PLAIN_INTERVAL_S = 10.0  # off a terminal: at most one progress line per stage this often


class ProgressView:
    """Renders `sysid.progress.ProgressEvent` s on `err`: rich bars with counts and an ETA on
    a terminal; off a terminal (CI logs) plain lines, at most one per stage every
    `PLAIN_INTERVAL_S` and one when a stage's count completes; nothing when quiet.

    Parameters
    ----------
    quiet
        Show nothing.
    interval_s
        Least time between two plain lines of one stage.
    """

    def __init__(self, quiet: bool = False, interval_s: float = PLAIN_INTERVAL_S) -> None:
        self.quiet, self.interval_s = quiet, interval_s
        self.console = err
        self.live = self.console.is_terminal and not quiet
        self.bars = Progress(
            SpinnerColumn(), TextColumn("{task.description}"), BarColumn(),
            MofNCompleteColumn(), TimeElapsedColumn(), TextColumn("eta"),
            TimeRemainingColumn(), TextColumn("{task.fields[info]}"),
            console=self.console, disable=not self.live, transient=False,
        )  # fmt: skip
        self.tasks: dict[str, Any] = {}
        self.last_line_s: dict[str, float] = {}

    def __enter__(self) -> ProgressView:
        self.bars.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.bars.stop()

    def __call__(self, event: ProgressEvent) -> None:
        if self.quiet:
            return
        info = "  ".join(f"{k} {v:.4g}" for k, v in (event.info or {}).items())
        label = f"{event.stage} {event.item}".strip()
        if self.live:
            if event.stage not in self.tasks:
                self.tasks[event.stage] = self.bars.add_task("", total=event.total, info="")
            self.bars.update(
                self.tasks[event.stage], completed=event.done, total=event.total,
                description=escape(label), info=escape(info),
            )  # fmt: skip
            return
        complete = event.total is not None and event.done >= event.total
        now = time.monotonic()
        last = self.last_line_s.get(event.stage)
        if (
            (complete and event.status != "start")
            or last is None
            or (now - last >= self.interval_s)
        ):
            total = "?" if event.total is None else str(event.total)
            line = f"{label}: {event.done}/{total} {info}".rstrip()
            self.console.print(escape(line), highlight=False)
            self.last_line_s[event.stage] = now
