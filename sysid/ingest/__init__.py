"""Ingest: one log in, canonical `FlightDataset`s out.

The log-to-dataset pipeline (`pipeline.py`): pick a profile, read and map the log through
`sysid.readers`, then align, trim, check and differentiate it through `sysid.prep`. It is the
only package that imports both.
"""

from __future__ import annotations

from sysid.ingest.pipeline import (
    SIDECAR_SUFFIX,
    IngestOptions,
    IngestResult,
    IngestSummary,
    ingest_log,
    profile_matches,
    sidecar_truth,
    sidecar_vehicle,
)

__all__ = [
    "SIDECAR_SUFFIX",
    "IngestOptions",
    "IngestResult",
    "IngestSummary",
    "ingest_log",
    "profile_matches",
    "sidecar_truth",
    "sidecar_vehicle",
]
