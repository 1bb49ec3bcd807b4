"""sysid: offline flight-log analysis and system identification for quadrotors.

The dataset names load on first use (PEP 562), so that importing the package, as the command
line does before it knows which command runs, does not load pandas and pyarrow.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from sysid.errors import FitError, IngestError, ProfileError, SchemaError, SysidError

if TYPE_CHECKING:
    from sysid.dataset import FlightDataset, read_datasets, write_datasets

__version__ = "0.1.0"
_DATASET_NAMES = ("FlightDataset", "read_datasets", "write_datasets")


def __getattr__(name: str) -> Any:
    if name not in _DATASET_NAMES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    from sysid import dataset

    value = getattr(dataset, name)
    globals()[name] = value  # looked up once
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_DATASET_NAMES})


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
