"""The report's log-quality table: per source log and signal group, how it was logged.

The rows come from the datasets' metadata (``quality``, `sysid.dataset_meta.QualityMeta`,
written by ingest from `sysid.prep.quality`); the gate's findings are among the dataset's
findings and shown with them. Nothing is computed here but the formatting.
"""

from __future__ import annotations

from typing import Any

from sysid.dataset import FlightDataset

__all__ = ["quality_rows"]


def _percent(fraction: float | None) -> str:
    return "—" if fraction is None else f"{100 * fraction:.1f} %"


def _number(value: float | None, digits: int) -> str:
    return "—" if value is None else f"{value:.{digits}f}"


def quality_rows(ds: FlightDataset, source: str) -> list[dict[str, Any]]:
    """The log-quality rows of the log `ds` came from, one per signal group's stream.

    Parameters
    ----------
    ds
        A dataset of the log (every dataset of a log holds the same record).
    source
        How the report names the log.
    """
    quality = ds.meta.quality
    if quality is None:
        return []
    return [
        {
            "source": source,
            "group": g.group,
            "stream": g.stream,
            "rate_hz": _number(g.rate_hz, 1),
            "dropped": _percent(g.dropped_fraction),
            "jitter_ms": _number(g.jitter_ms, 2),
            "saturated": _percent(g.saturated_fraction),
        }
        for g in quality.groups
    ]
