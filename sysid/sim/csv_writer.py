"""Write a flight dataset as a CSV file with the canonical column names.

The header is the dataset's own column names (``t`` in seconds, ``x y z``, ..., ``m1 .. mN``,
``vbat``, ``acc_*``, ``saturated``), in NED/FRD, so the file needs no mapping profile to be
ingested. Floats are written at full precision (shortest repr that reads back exactly),
``saturated`` as ``True``/``False``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from sysid.atomic import atomic_path
from sysid.dataset import FlightDataset
from sysid.sim.sidecar import write_sidecar


def write_csv(
    dataset: FlightDataset,
    path: str | os.PathLike[str],
    *,
    params: dict[str, Any] | None = None,
) -> Path:
    """Write ``dataset`` to ``path`` atomically, and ``params`` as ``<path>.sim.json``.

    Parameters
    ----------
    dataset
        The flight to write; every column of its frame is written, in order.
    path
        Output CSV file; its folder is created where missing.
    params
        Ground truth of a simulated flight (`SimResult.params`); written beside the file.

    Returns
    -------
    Path
        The CSV file written.
    """
    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as handle:
        dataset.frame.to_csv(handle, index=False)
    if params is not None:
        write_sidecar(params, path)
    return path
