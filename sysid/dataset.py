"""The canonical flight dataset: schema, validation and Parquet storage.

A `FlightDataset` is one contiguous flight segment on a uniform time grid: a pandas DataFrame
(time on axis 0) plus a JSON-serialisable metadata record. On disk it is one Parquet file with
the metadata in the Parquet key-value metadata under the key ``sysid``. A folder of datasets is
laid out as ``OUT/vehicle=V/flight=F/segment=K/part-0.parquet``; every file carries its own
complete metadata, so each segment reads back on its own.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from sysid.atomic import atomic_path, staging_dir
from sysid.dataset_meta import DatasetMeta
from sysid.errors import SchemaError

METADATA_KEY = b"sysid"

POSITION_COLUMNS = ("x", "y", "z")
VELOCITY_COLUMNS = ("vx", "vy", "vz")
EULER_COLUMNS = ("roll", "pitch", "yaw")
RATE_COLUMNS = ("wx", "wy", "wz")
STATE_COLUMNS = POSITION_COLUMNS + VELOCITY_COLUMNS + EULER_COLUMNS + RATE_COLUMNS
QUATERNION_COLUMNS = ("qw", "qx", "qy", "qz")
DERIVATIVE_COLUMNS = tuple(f"d_{name}" for name in STATE_COLUMNS)
SPECIFIC_FORCE_COLUMNS = ("acc_x", "acc_y", "acc_z")

CONTROL_KINDS = ("motors", "wrench_si", "wrench_normalised", "attitude_thrust", "none")
WRENCH_COLUMNS = ("u1", "u2", "u3", "u4")
ATTITUDE_THRUST_COLUMNS = ("u1", "qsp_w", "qsp_x", "qsp_y", "qsp_z")
BODY_RATE_SETPOINT_COLUMNS = ("wsp_x", "wsp_y", "wsp_z")
# Preference when a log holds several kinds and the user did not pick one.
CONTROL_PREFERENCE = ("motors", "wrench_si", "wrench_normalised", "attitude_thrust", "none")

QUATERNION_NORM_TOLERANCE = 1e-4
UNIFORM_STEP_TOLERANCE = 1e-6  # relative to dt


def motor_columns(n_motors: int) -> tuple[str, ...]:
    return tuple(f"m{i}" for i in range(1, n_motors + 1))


def control_columns_for(kind: str, columns: Sequence[str] = ()) -> tuple[str, ...]:
    """The control columns a dataset of `kind` must hold.

    For ``motors`` the count is not fixed: the columns are those named in the metadata,
    which must be ``m1 .. mN``. ``attitude_thrust`` may add the body-rate setpoint.
    """
    if kind not in CONTROL_KINDS:
        raise SchemaError(f"unknown control kind {kind!r}; use one of {', '.join(CONTROL_KINDS)}")
    if kind == "motors":
        expected = motor_columns(len(columns))
        if tuple(columns) != expected or not columns:
            raise SchemaError(
                f"motor control columns must be named m1 .. mN in order, got {list(columns)}"
            )
        return expected
    if kind in ("wrench_si", "wrench_normalised"):
        return WRENCH_COLUMNS
    if kind == "attitude_thrust":
        extra = tuple(c for c in columns if c in BODY_RATE_SETPOINT_COLUMNS)
        return ATTITUDE_THRUST_COLUMNS + extra
    return ()


@dataclass
class FlightDataset:
    """One flight segment on a uniform time grid, validated on construction.

    Parameters
    ----------
    frame
        Columns ``t`` (s), the 12 states, ``qw qx qy qz``, the control columns of the kind named
        in ``meta.controls.kind``, and optionally exogenous signals, ``acc_*``, ``saturated``
        and the ``d_<state>`` derivative targets. World NED, body FRD.
    meta
        The metadata record (`DatasetMeta`): source, profile, vehicle, controls (kind,
        columns, unit, range), streams, gaps, findings, rate, derivative method and settings.
        A plain mapping (the stored JSON form) is read through `DatasetMeta.from_json`.
    """

    frame: pd.DataFrame
    meta: DatasetMeta = field(default_factory=DatasetMeta)

    def __post_init__(self) -> None:
        self.meta = _typed_meta(self.meta)
        validate_frame(self.frame, self.meta, where=self.meta.label)

    @classmethod
    def from_columns(
        cls,
        columns: Mapping[str, np.ndarray],
        meta: DatasetMeta | Mapping[str, Any] | None = None,
    ) -> FlightDataset:
        """A dataset from ``(n,)`` numpy columns, in frame order, and its metadata.

        The constructor's checks, run on the arrays before they become a DataFrame: the same
        errors, without a pandas column lookup per check.

        Parameters
        ----------
        columns
            Column name -> ``(n,)`` array, in frame order (``t`` first).
        meta
            The metadata record; a plain mapping is read through `DatasetMeta.from_json`.
        """
        meta = _typed_meta(meta)
        frame = pd.DataFrame(columns)  # unequal lengths raise here, as they would before
        validate_columns(columns, meta, where=meta.label)
        dataset = cls.__new__(cls)  # not the constructor: it would check the frame again
        dataset.frame, dataset.meta = frame, meta
        return dataset

    # -- views -------------------------------------------------------------------------------
    @property
    def n_samples(self) -> int:
        return len(self.frame)

    @property
    def t_s(self) -> np.ndarray:
        return self.frame["t"].to_numpy()

    @property
    def dt_s(self) -> float:
        t = self.t_s
        return float((t[-1] - t[0]) / (len(t) - 1)) if len(t) > 1 else float("nan")

    @property
    def duration_s(self) -> float:
        t = self.t_s
        return float(t[-1] - t[0]) if len(t) else 0.0

    @property
    def control_kind(self) -> str:
        return self.meta.controls.kind

    @property
    def control_columns(self) -> tuple[str, ...]:
        return self.meta.controls.columns

    @property
    def has_derivatives(self) -> bool:
        return all(c in self.frame.columns for c in DERIVATIVE_COLUMNS)

    @property
    def name(self) -> str:
        return f"{self.meta.flight}#{self.meta.segment}"

    def states(self) -> np.ndarray:
        """States as ``(n, 12)`` in the order of `STATE_COLUMNS`."""
        return self.frame.loc[:, list(STATE_COLUMNS)].to_numpy(dtype=float)

    def controls(self) -> np.ndarray:
        """Controls as ``(n, m)`` in the order of `control_columns`."""
        return self.frame.loc[:, list(self.control_columns)].to_numpy(dtype=float)

    def columns(self, names: Sequence[str]) -> np.ndarray:
        """The named columns as a float ``(n, len(names))`` array, in the order given.

        Parameters
        ----------
        names
            Column names, in the order wanted; each must be in the frame.
        """
        missing = [n for n in names if n not in self.frame.columns]
        if missing:
            raise SchemaError(
                f"{self.name}: no column {', '.join(missing)}; it has {list(self.frame.columns)}"
            )
        return self.frame.loc[:, list(names)].to_numpy(dtype=float)

    def derivatives(self) -> np.ndarray:
        """Derivative targets as ``(n, 12)``; raises where the dataset has none."""
        if not self.has_derivatives:
            raise SchemaError(
                f"{self.name} has no derivative targets; ingest it with --deriv METHOD"
            )
        return self.frame.loc[:, list(DERIVATIVE_COLUMNS)].to_numpy(dtype=float)

    # -- storage -----------------------------------------------------------------------------
    def to_table(self) -> pa.Table:
        table = pa.Table.from_pandas(self.frame, preserve_index=False)
        schema_meta = dict(table.schema.metadata or {})
        schema_meta[METADATA_KEY] = json.dumps(self.meta.to_json(), sort_keys=True).encode()
        return table.replace_schema_metadata(schema_meta)

    def write_parquet(self, path: str | os.PathLike[str]) -> Path:
        """Write one Parquet file atomically (temporary name, then rename).

        Parameters
        ----------
        path
            The ``.parquet`` file to write; replaced if it exists.
        """
        path = Path(path)
        with atomic_path(path) as tmp:
            pq.write_table(self.to_table(), tmp)
        return path

    @classmethod
    def from_table(cls, table: pa.Table, *, where: str = "table") -> FlightDataset:
        """A dataset from a pyarrow table written by `to_table`, validated.

        Parameters
        ----------
        table
            A pyarrow table whose schema metadata holds the record under ``sysid``.
        where
            How errors name the table (its file).
        """
        raw = (table.schema.metadata or {}).get(METADATA_KEY)
        if raw is None:
            raise SchemaError(
                f"{where} has no sysid metadata: it was not written by `sysid ingest`; "
                "ingest the original log instead"
            )
        return cls(table.to_pandas(), DatasetMeta.from_json(json.loads(raw)))

    @classmethod
    def read_parquet(cls, path: str | os.PathLike[str]) -> FlightDataset:
        """Read one dataset file, validated; an unreadable file is a `SchemaError` naming it.

        Parameters
        ----------
        path
            One Parquet file written by `write_parquet` or `write_datasets`.
        """
        path = Path(path)
        try:
            table = pq.read_table(path)
        except (OSError, pa.ArrowInvalid) as err:
            raise SchemaError(f"{path}: not a readable Parquet file ({err})") from err
        return cls.from_table(table, where=str(path))


def _typed_meta(meta: DatasetMeta | Mapping[str, Any] | None) -> DatasetMeta:
    # A plain mapping (a test's literal, stored JSON) becomes the typed record, keeping its keys.
    return meta if isinstance(meta, DatasetMeta) else DatasetMeta.from_json(meta)


def validate_frame(
    frame: pd.DataFrame, meta: DatasetMeta | Mapping[str, Any], *, where: str
) -> None:
    """Check the canonical schema; raise `SchemaError` naming the column and the fix."""
    kinds = {name: dtype.kind for name, dtype in frame.dtypes.items()}

    def column(name: str, dtype: Any = None) -> np.ndarray:
        return frame[name].to_numpy(dtype=dtype)

    _validate(column, kinds, len(frame), meta, where)


def validate_columns(
    columns: Mapping[str, np.ndarray], meta: DatasetMeta | Mapping[str, Any], *, where: str
) -> None:
    """`validate_frame` of the DataFrame that ``(n,)`` arrays `columns` would make."""
    arrays = {name: np.asarray(values) for name, values in columns.items()}
    kinds = {name: values.dtype.kind for name, values in arrays.items()}

    def column(name: str, dtype: Any = None) -> np.ndarray:
        return np.asarray(arrays[name], dtype=dtype)

    _validate(column, kinds, len(next(iter(arrays.values()), ())), meta, where)


def _validate(
    column: Callable[..., np.ndarray],
    kinds: Mapping[str, str],
    n_rows: int,
    meta: DatasetMeta | Mapping[str, Any],
    where: str,
) -> None:
    """The checks of `validate_frame`; `column(name, dtype=None)` gives a column's values and
    `kinds` every column's dtype kind, in order."""
    controls = _typed_meta(meta).controls
    kind = controls.kind
    required = ("t", *STATE_COLUMNS, *QUATERNION_COLUMNS)
    required += control_columns_for(kind, controls.columns)
    missing = [c for c in required if c not in kinds]
    if missing:
        raise SchemaError(
            f"{where}: missing column(s) {', '.join(missing)} for control kind {kind!r}; "
            "map them in the profile or pick another --controls kind"
        )
    if n_rows < 2:
        raise SchemaError(f"{where}: {n_rows} sample(s); a dataset needs at least 2")
    t = column("t", dtype=float)
    steps = np.diff(t)
    if not np.all(steps > 0):
        bad = int(np.argmax(steps <= 0))
        raise SchemaError(
            f"{where}: time goes backwards or repeats at row {bad + 1} (t={t[bad + 1]!r})"
        )
    dt = (t[-1] - t[0]) / (len(t) - 1)
    if np.max(np.abs(steps - dt)) > UNIFORM_STEP_TOLERANCE * dt + 1e-9:
        raise SchemaError(f"{where}: time step is not uniform (dt {dt:.6g} s); resample it")
    # Column by column through numpy: pandas' list indexing costs more than the checks.
    numeric = [c for c, k in kinds.items() if c != "saturated" and k in "fiu"]
    for name in numeric:
        values = column(name)
        if not np.isfinite(values).all():
            row = int(np.argmax(~np.isfinite(values)))
            raise SchemaError(
                f"{where}: column {name!r} is not finite at row {row} (t={t[row]:.3f} s); "
                "drop or fill the gap before building a dataset"
            )
    q = np.column_stack([column(c, dtype=float) for c in QUATERNION_COLUMNS])
    norms = np.sqrt(np.einsum("ij,ij->i", q, q))
    if np.max(np.abs(norms - 1.0)) > QUATERNION_NORM_TOLERANCE:
        row = int(np.argmax(np.abs(norms - 1.0)))
        raise SchemaError(
            f"{where}: quaternion qw qx qy qz is not unit at row {row} (norm {norms[row]:.6g})"
        )
    derivs = [c for c in DERIVATIVE_COLUMNS if c in kinds]
    if derivs and len(derivs) != len(DERIVATIVE_COLUMNS):
        raise SchemaError(f"{where}: derivative columns are incomplete ({derivs})")


# -- files and folders --------------------------------------------------------------------


def _partition_value(value: object) -> str:
    return re.sub(r"[^A-Za-z0-9_.+-]", "_", str(value)) or "_"


def flight_name(path: str | os.PathLike[str]) -> str:
    """The flight name a log gets in its datasets' metadata: its file stem, or its folder name.

    A compressed log's name drops the compression suffix too (``a.csv.gz`` is flight ``a``).
    """
    path = Path(path)
    if path.is_dir():
        return path.name
    if path.suffix.lower() == ".gz":
        path = path.with_suffix("")
    return path.stem


def partition_path(meta: DatasetMeta | Mapping[str, Any]) -> Path:
    """Relative path of a segment in a dataset folder."""
    meta = _typed_meta(meta)
    return (
        Path(f"vehicle={_partition_value(meta.vehicle)}")
        / f"flight={_partition_value(meta.flight)}"
        / f"segment={meta.segment}"
        / "part-0.parquet"
    )


def write_datasets(datasets: Sequence[FlightDataset], out: str | os.PathLike[str]) -> list[Path]:
    """Write datasets to ``out``: one ``.parquet`` file, or a partitioned folder.

    The folder is built under a temporary name beside ``out`` and moved into place when every
    file is complete, so an error leaves nothing half-written.

    Parameters
    ----------
    datasets
        The segments to write; at least one, and only one for a ``.parquet`` `out`.
    out
        A ``.parquet`` file, or a folder that receives one file per segment at
        ``vehicle=<v>/flight=<f>/segment=<k>/part-0.parquet``.
    """
    out = Path(out)
    if not datasets:
        raise SchemaError(f"nothing to write to {out}: no segment was kept")
    if out.suffix == ".parquet":
        if len(datasets) > 1:
            raise SchemaError(
                f"{out}: the result has {len(datasets)} segments but a .parquet output holds "
                "one; give a folder as -o to keep them all"
            )
        return [datasets[0].write_parquet(out)]
    relative = [partition_path(ds.meta) for ds in datasets]
    if len(set(relative)) != len(relative):
        raise SchemaError(
            f"{out}: two segments share a partition path; give each log a distinct name"
        )
    with staging_dir(out) as staging:
        for ds, rel in zip(datasets, relative, strict=True):
            (staging / rel).parent.mkdir(parents=True, exist_ok=True)
            pq.write_table(ds.to_table(), staging / rel)
        if not out.exists():
            os.replace(staging, out)
        else:  # other logs' segments stay: each file is replaced on its own
            for rel in relative:
                (out / rel).parent.mkdir(parents=True, exist_ok=True)
                os.replace(staging / rel, out / rel)
    return [out / rel for rel in relative]


def dataset_files(path: str | os.PathLike[str]) -> list[Path]:
    path = Path(path)
    if path.is_file():
        return [path]
    if path.is_dir():
        files = sorted(p for p in path.rglob("*.parquet") if not p.name.startswith("."))
        if files:
            return files
        raise SchemaError(f"{path}: folder holds no .parquet file; write one with `sysid ingest`")
    raise SchemaError(f"{path}: no such file or folder")


def read_datasets(
    paths: str | os.PathLike[str] | Iterable[str | os.PathLike[str]],
) -> list[FlightDataset]:
    """Read every dataset in the given files or folders, in path order.

    Parameters
    ----------
    paths
        A file or folder, or several; a folder is searched recursively for ``.parquet`` files
        (names starting with ``.`` are skipped).
    """
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    return [FlightDataset.read_parquet(f) for p in paths for f in dataset_files(p)]


def sha256_file(path: str | os.PathLike[str], chunk_bytes: int = 1 << 16) -> str:
    # 64 KiB chunks come from reused heap memory; 1 MiB ones were fresh pages every read and
    # made hashing a 4 MB log ~30 % slower.
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        while chunk := handle.read(chunk_bytes):
            digest.update(chunk)
    return digest.hexdigest()


def sha256_path(path: str | os.PathLike[str]) -> str:
    """SHA-256 of a file, or of every file in a folder (names and contents, sorted)."""
    path = Path(path)
    if path.is_file():
        return sha256_file(path)
    digest = hashlib.sha256()
    for f in sorted(p for p in path.rglob("*") if p.is_file()):
        digest.update(str(f.relative_to(path)).encode())
        digest.update(sha256_file(f).encode())
    return digest.hexdigest()
