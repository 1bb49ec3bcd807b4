"""sysid: offline flight-log analysis and system identification for quadrotors."""

from __future__ import annotations

from sysid.dataset import FlightDataset, read_datasets, write_datasets
from sysid.errors import FitError, IngestError, ProfileError, SchemaError, SysidError

__version__ = "0.1.0"

__all__ = [
    "FitError",
    "FlightDataset",
    "IngestError",
    "ProfileError",
    "SchemaError",
    "SysidError",
    "__version__",
    "read_datasets",
    "write_datasets",
]
