"""Ingest: one log in, canonical `FlightDataset`s out.

The log-to-dataset pipeline (`pipeline.py`): pick a profile, read and map the log through
`sysid.readers`, then align, trim, check and differentiate it through `sysid.prep`. It is the
only package that imports both. `summary.py` holds its typed records (options, summary,
result); `preview.py` the excitation table of `sysid inspect`.
"""

from __future__ import annotations

from sysid.ingest.pipeline import (
    SIDECAR_SUFFIX,
    ingest_log,
    profile_matches,
    sidecar_truth,
    sidecar_vehicle,
)
from sysid.ingest.preview import ExcitationTable, SegmentExcitation, excitation_table
from sysid.ingest.summary import (
    AirborneDecision,
    FindingReport,
    IngestOptions,
    IngestResult,
    IngestSummary,
    SegmentReport,
)

__all__ = [
    "SIDECAR_SUFFIX",
    "AirborneDecision",
    "ExcitationTable",
    "FindingReport",
    "IngestOptions",
    "IngestResult",
    "IngestSummary",
    "SegmentExcitation",
    "SegmentReport",
    "excitation_table",
    "ingest_log",
    "profile_matches",
    "sidecar_truth",
    "sidecar_vehicle",
]
