"""Progress of long computations, as events: library code reports, the command line renders.

A long function (validation, fitting, ingest of many logs, a batch pipeline) takes
``progress: ProgressCallback | None`` and calls it with a `ProgressEvent` as its work advances.
Library code never imports a terminal library; ``sysid.cli`` turns the events into rich
progress bars on a terminal and into plain lines elsewhere (ARCHITECTURE.md, "progress").

Events of one ``stage`` share a counter: ``done`` of ``total`` items are finished after the
event. Nested work uses its own stage name (``validate`` counts models, ``scp`` the windows
of the model being validated), so a renderer keeps one bar per stage.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import NamedTuple


class ProgressEvent(NamedTuple):
    """One item of a stage started, advanced, finished, was cached or failed.

    Attributes
    ----------
    stage
        What is counted: ``ingest``, ``fit``, ``epoch``, ``validate``, ``scp``, ``report``, ...
    item
        What the event is about (a model, a flight, a step key).
    status
        ``"start"``, ``"ran"`` (finished), ``"cached"``, ``"failed"`` or ``"done"`` (the
        whole stage finished).
    done
        Items of the stage finished after this event.
    total
        Items of the stage in all (None: not known).
    info
        Figures to show beside the bar (``{"val_loss": 0.12}``), or None.
    """

    stage: str
    item: str
    status: str
    done: int
    total: int | None
    info: Mapping[str, float] | None = None


ProgressCallback = Callable[[ProgressEvent], None]


def emit(
    progress: ProgressCallback | None,
    stage: str,
    item: str,
    status: str,
    done: int,
    total: int | None,
    info: Mapping[str, float] | None = None,
) -> None:
    """Call `progress` with one event, if it is given (the library's one way to report).

    Parameters
    ----------
    progress
        The caller's callback, or None for no reporting.
    stage, item, status, done, total, info
        The fields of the `ProgressEvent`.
    """
    if progress is not None:
        progress(ProgressEvent(stage, item, status, int(done), total, info))
