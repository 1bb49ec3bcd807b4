"""The tasks the workers run; their arguments and results are plain data (paths as str).

Each task is a module-level function so that spawned processes and Dask workers can import it.
A result crosses the process boundary and the cache as JSON; `IngestedLog` is the typed view of
the ingest task's.

Test hook: with the environment variable ``SYSID_TEST_KILL_MARKER`` set to a path (in a
worker's environment), the first ingest task to have its datasets staged, and not yet in place,
creates that file and ends its process (`_kill_point`): a worker lost mid-write, at a
deterministic point. Without the variable the hook does nothing.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sysid.atomic import replace_tree, staging_dir
from sysid.batch.cache import jsonable
from sysid.dataset import flight_name, partition_path
from sysid.ingest import IngestOptions

KILL_MARKER_ENV = "SYSID_TEST_KILL_MARKER"
KILL_EXIT_CODE = 71  # what a worker killed by the hook exits with


def _kill_point(point: str) -> None:
    """Test hook: end this process at `point` if ``$SYSID_TEST_KILL_MARKER`` names a new file.

    The marker is created with ``O_EXCL``, so across all workers that share its folder only the
    first task to get here dies; it holds the point and the process id. Inert unless the
    variable is set.
    """
    marker = os.environ.get(KILL_MARKER_ENV)
    if not marker:
        return
    try:
        fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
    except FileExistsError:  # another task already died here
        return
    with os.fdopen(fd, "w") as handle:
        handle.write(f"{point} pid={os.getpid()}\n")
    os._exit(KILL_EXIT_CODE)  # no cleanup, no finally: as a worker killed by the OS


@dataclass(frozen=True)
class IngestedLog:
    """What the ingest task made of one log (`ingest_task`).

    Attributes
    ----------
    files
        The Parquet files written, one per segment.
    flight, vehicle, control_kind, format, profile
        The log's flight name, its vehicle, control kind, format and the profile that mapped it.
    warnings
        Ingest's warnings.
    meta
        The first dataset's metadata record, without ``streams`` (for ``tags_from_meta``).
    conditions
        The flight conditions of the results table (`conditions`).
    """

    files: list[str]
    flight: str
    vehicle: str
    control_kind: str
    format: str | None = None
    profile: str | None = None
    warnings: list[str] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)
    conditions: dict[str, float | None] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """The record as the task returns it (the keys are the attribute names)."""
        return dict(self.__dict__)

    @classmethod
    def from_json(cls, record: Mapping[str, Any]) -> IngestedLog:
        """The record from the task's result (or the cache's copy of it).

        Parameters
        ----------
        record
            What `ingest_task` returned.
        """
        return cls(
            files=list(record["files"]),
            flight=str(record["flight"]),
            vehicle=str(record["vehicle"]),
            control_kind=str(record["control_kind"]),
            format=record.get("format"),
            profile=record.get("profile"),
            warnings=list(record.get("warnings", [])),
            meta=dict(record.get("meta") or {}),
            conditions=dict(record.get("conditions") or {}),
        )


def ingest_task(log: str, options: dict[str, Any], data_dir: str) -> dict[str, Any]:
    """Ingest one log into `data_dir` (partitioned Parquet), replacing its earlier datasets.

    Returns
    -------
    dict
        `IngestedLog.to_json`: the written ``files``, the ``flight``, ``vehicle``,
        ``control_kind``, ``format``, ``profile``, ingest ``warnings``, the first dataset's
        ``meta`` (without streams) and the flight ``conditions`` (`conditions`).
    """
    from sysid.dataset import write_datasets
    from sysid.ingest import ingest_log

    path = Path(log)
    result = ingest_log(path, IngestOptions(**options))
    data = Path(data_dir)
    flight = flight_name(path)
    # Built whole under a temporary name, then one rename per flight folder: a task lost
    # mid-write leaves only its staging folder (the run sweeps it), never half a flight.
    with staging_dir(data / f"flight={flight}") as staging:
        built = write_datasets(result.datasets, staging / "data")
        _kill_point(f"ingest:{flight}")
        relative = [f.relative_to(staging / "data") for f in built]
        folders = sorted({Path(*rel.parts[:2]) for rel in relative})  # vehicle=<v>/flight=<f>
        clear_flight(data, flight, keep={data / f for f in folders})  # another vehicle's
        for folder in folders:  # the old folder of this vehicle is swapped out by one rename
            (data / folder).parent.mkdir(parents=True, exist_ok=True)
            replace_tree(staging / "data" / folder, data / folder)
    files = [data / rel for rel in relative]
    s = result.summary
    first = result.datasets[0]
    return {
        "files": [str(f) for f in files],
        "flight": flight_name(path),
        "vehicle": s.vehicle,
        "control_kind": first.control_kind,
        "format": s.format,
        "profile": s.profile,
        "warnings": list(s.warnings),
        "meta": jsonable({k: v for k, v in first.meta.to_json().items() if k != "streams"}),
        "conditions": conditions(result.datasets),
    }


def clear_flight(data: Path, flight: str, keep: Collection[Path] = ()) -> None:
    """Remove a flight's partitions under every vehicle (its vehicle may have changed).

    Parameters
    ----------
    data
        The partitioned folder.
    flight
        The flight's name.
    keep
        Flight folders to leave (``data/vehicle=<v>/flight=<f>``), replaced by the caller.
    """
    folder = partition_path({"flight": flight}).parent.parent.name
    for old in data.glob(f"vehicle=*/{folder}"):
        if old not in keep:
            shutil.rmtree(old, ignore_errors=True)


def conditions(datasets: Sequence[Any]) -> dict[str, float | None]:
    """Flight conditions of a log for the results table (speeds, battery, saturation).

    Returns
    -------
    dict
        ``segments``, ``duration_s`` (s), ``samples``, ``rate_hz`` (Hz), mean and max speed
        (m/s), mean body rate (rad/s), the saturated fraction of samples, and the mean battery
        voltage (V; None without ``vbat``).
    """
    import numpy as np

    frames = [ds.frame for ds in datasets]
    v = np.concatenate([np.linalg.norm(f[["vx", "vy", "vz"]].to_numpy(), axis=1) for f in frames])
    w = np.concatenate([np.linalg.norm(f[["wx", "wy", "wz"]].to_numpy(), axis=1) for f in frames])
    n = sum(len(f) for f in frames)
    sat = sum(int(f["saturated"].sum()) for f in frames if "saturated" in f)
    vbat = [f["vbat"].to_numpy() for f in frames if "vbat" in f]
    return {
        "segments": len(frames),
        "duration_s": float(sum(ds.duration_s for ds in datasets)),
        "samples": int(n),
        "rate_hz": float(1.0 / datasets[0].dt_s),
        "mean_speed_m_s": float(np.mean(v)),
        "max_speed_m_s": float(np.max(v)),
        "mean_body_rate_rad_s": float(np.mean(w)),
        "saturated_fraction": float(sat / n) if n else 0.0,
        "mean_vbat_v": float(np.mean(np.concatenate(vbat))) if vbat else None,
    }


def fit_task(
    family: str,
    params: dict[str, Any],
    train_files: list[str],
    val_files: list[str],
    out_dir: str,
) -> dict[str, Any]:
    """Fit one family into a fresh `out_dir`; the fit report as plain data."""
    from sysid.dataset import read_datasets
    from sysid.fit import fit_models

    train = read_datasets(train_files)
    val = read_datasets(val_files) if val_files else []
    out = Path(out_dir)
    if out.exists():
        shutil.rmtree(out)
    report = fit_models(train, val, model=family, out_dir=out, params={family: params})
    return jsonable(report.to_dict())


def validate_task(
    model_dirs: list[str], files: list[str], settings: dict[str, Any]
) -> dict[str, Any]:
    """Validate models on datasets with `ValidateSettings` (as a dict); the metrics dict."""
    from sysid.dataset import read_datasets
    from sysid.validate.metrics import validate_metrics

    datasets = read_datasets(files)
    scp = None
    if settings["scp_steps"] > 0:
        from functools import partial

        from sysid.validate.scp import scp_across_log

        scp = partial(
            scp_across_log,
            steps=settings["scp_steps"],
            every=settings["scp_every"] or None,
            solver=settings.get("solver", "qp"),
        )
    # A flight shorter than the horizon (a hop that touches down early) is still scored, on
    # the horizon it has; the metrics say so.
    horizon_s = settings["horizon_s"]
    longest_s = max(ds.duration_s for ds in datasets)
    shortened = longest_s <= horizon_s
    if shortened:
        horizon_s = max(datasets[0].dt_s, 0.5 * longest_s)
    metrics = validate_metrics(
        [Path(d) for d in model_dirs],
        datasets,
        horizon_s=horizon_s,
        integrator=settings["integrator"],
        scp=scp,
        adapt_s=settings.get("adapt_s"),
        adapt_mode=settings.get("adapt_mode", "window"),
        online_force_s=settings.get("online_force_s"),
    )
    if shortened:
        metrics.extra["horizon_shortened_from_s"] = settings["horizon_s"]
    return jsonable(metrics.to_json())


def compare_task(
    model_dirs: list[str], files: list[str], settings: dict[str, Any]
) -> dict[str, Any]:
    """Validate a group's models on all its held-out flights at once (the report's table).

    Flights at another time step than the most common one are left out (named in
    ``excluded``): rollouts need one step.
    """
    from collections import Counter

    from sysid.dataset import read_datasets

    datasets = read_datasets(files)
    steps = Counter(round(ds.dt_s, 9) for ds in datasets)
    dt = steps.most_common(1)[0][0]
    kept = [f for f, ds in zip(files, datasets, strict=True) if round(ds.dt_s, 9) == dt]
    excluded = sorted({ds.name for ds in datasets if round(ds.dt_s, 9) != dt})
    metrics = validate_task(model_dirs, kept, settings)
    return {"metrics": metrics, "files": kept, "excluded": excluded}
