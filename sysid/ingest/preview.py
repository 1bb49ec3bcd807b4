"""What `sysid inspect` shows of a log's excitation and its quality gate: an in-memory ingest,
nothing written."""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from sysid.errors import SysidError
from sysid.ingest.pipeline import ingest_log
from sysid.ingest.summary import IngestOptions

if TYPE_CHECKING:
    from sysid.dataset_meta import ExcitationMeta, QualityMeta

__all__ = ["ExcitationTable", "SegmentExcitation", "excitation_table"]


@dataclass(frozen=True)
class SegmentExcitation:
    """The excitation of one kept segment.

    Attributes
    ----------
    segment
        The segment index.
    start_s, end_s
        Its first and last grid time, s since the log's start.
    excitation
        Its excitation timeline and summary per axis; None for a segment without controls.
    """

    segment: int
    start_s: float
    end_s: float
    excitation: ExcitationMeta | None


@dataclass(frozen=True)
class ExcitationTable:
    """The excitation per segment of a log, and whether the whole log was scored.

    Attributes
    ----------
    segments
        One entry per segment that ingest kept.
    whole_log_because
        None when the flights were scored as ingest trims them; else the error of that ingest,
        and the segments are those of the whole log (``keep_ground``).
    quality
        The log-quality gate of the same ingest (`sysid.prep.quality`), or None.
    """

    segments: tuple[SegmentExcitation, ...]
    whole_log_because: str | None = None
    quality: QualityMeta | None = None


def excitation_table(
    path: str | os.PathLike[str], options: IngestOptions | None = None
) -> ExcitationTable:
    """The excitation per axis of each flight segment of a log, from an in-memory ingest.

    A log that the trim keeps nothing of (a bench run on the ground, say) is scored whole
    (``keep_ground``), and the table says why.

    Parameters
    ----------
    path
        The log.
    options
        The ingest settings; the derivative is forced to ``fd``, the cheapest (the score does
        not use it).

    Raises
    ------
    SysidError
        The log cannot be ingested even whole.
    """
    fast = replace(options or IngestOptions(), deriv="fd")
    because = None
    try:
        result = ingest_log(path, fast)
    except SysidError as error:
        result = ingest_log(path, replace(fast, keep_ground=True))
        because = str(error)
    segments = tuple(
        SegmentExcitation(ds.meta.segment, float(ds.t_s[0]), float(ds.t_s[-1]), ds.meta.excitation)
        for ds in result.datasets
    )
    return ExcitationTable(segments, because, result.summary.quality)
