"""The typed metadata record of a `FlightDataset`.

The record is stored as JSON in the Parquet key-value metadata, so it stays a ``dict`` (a
subclass): it serialises as it always did, keeps keys it does not know (datasets written by an
earlier or later sysid still load), and older code that indexes it keeps working. Every read of
a documented key goes through one typed property here, with its default, instead of
``meta.get("key", default)`` spread over the code base. ARCHITECTURE.md lists the keys.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

__all__ = ["ControlsMeta", "DatasetMeta", "SourceMeta"]

SCHEMA_VERSION = 1


@dataclass(frozen=True)
class ControlsMeta:
    """The controls of a dataset: kind, columns, unit and the declared range per column.

    Attributes
    ----------
    kind
        One of ``motors``, ``wrench_si``, ``wrench_normalised``, ``attitude_thrust``, ``none``.
    columns
        The control columns in the frame, in order.
    unit
        The unit of the commands (``us`` PWM, ``1`` normalised, ``N``...), or None.
    range
        The declared range: one ``[lo, hi]`` for all columns, one per column, or None.
    streams
        The log streams the commands came from.
    """

    kind: str = "none"
    columns: tuple[str, ...] = ()
    unit: str | None = None
    range: Any = None
    streams: tuple[str, ...] = ()

    @classmethod
    def from_dict(cls, record: Mapping[str, Any] | None) -> ControlsMeta:
        """The typed view of a ``controls`` record (missing keys take their defaults)."""
        record = record or {}
        return cls(
            kind=str(record.get("kind", "none")),
            columns=tuple(record.get("columns", ())),
            unit=record.get("unit"),
            range=record.get("range"),
            streams=tuple(record.get("streams", ())),
        )


@dataclass(frozen=True)
class SourceMeta:
    """Where a dataset came from: the log's path, its SHA-256 and its format.

    Attributes
    ----------
    path
        The source log's path as given to ingest, or None.
    sha256
        SHA-256 hex of the log file (of every file, for a folder such as a ROS 2 bag), or None.
    format
        The log's format: ``csv``, ``ulog``, ``bag1``, ``db3`` or ``mcap``; None if unknown.
    """

    path: str | None = None
    sha256: str | None = None
    format: str | None = None

    @classmethod
    def from_dict(cls, record: Mapping[str, Any] | None) -> SourceMeta:
        """The typed view of a ``source`` record."""
        record = record or {}
        return cls(record.get("path"), record.get("sha256"), record.get("format"))


class DatasetMeta(dict):
    """A dataset's metadata record with typed, documented accessors.

    A ``dict`` of JSON values, as written to Parquet. The properties below are the documented
    keys; any other key is kept as it is.

    Examples
    --------
    >>> meta = DatasetMeta({"flight": "f1", "controls": {"kind": "motors", "columns": ["m1"]}})
    >>> meta.flight, meta.segment, meta.controls.kind
    ('f1', 0, 'motors')
    """

    # -- identity ----------------------------------------------------------------------------
    @property
    def schema_version(self) -> int:
        """Version of the dataset schema the record was written with."""
        return int(self.get("schema_version", SCHEMA_VERSION))

    @property
    def flight(self) -> str:
        """The flight name (the log's file stem); ``flight`` when unnamed."""
        return str(self.get("flight", "flight"))

    @property
    def segment(self) -> int:
        """Index of this segment within its log, from 0."""
        return int(self.get("segment", 0))

    @property
    def flight_index(self) -> int | None:
        """Which flight of its log this segment is, from 0 in time order; None if not told."""
        index = self.get("flight_index")
        return None if index is None else int(index)

    @property
    def takeoff_index(self) -> int | None:
        """Grid sample of lift-off, counted from the log's origin (``t = k / rate_hz``); None
        when the flight was in the air from the segment's start (or not told)."""
        index = self.get("takeoff_index")
        return None if index is None else int(index)

    @property
    def takeoff_s(self) -> float | None:
        """Time of lift-off (s since the log's start); None as for `takeoff_index`."""
        value = self.get("takeoff_s")
        return None if value is None else float(value)

    @property
    def airborne(self) -> dict[str, Any]:
        """Which source decided the flights (``source``: ``landed_state``, ``estimate``,
        ``landed_state+estimate`` or ``keep_ground``), why (``reason``) and the thresholds."""
        return dict(self.get("airborne") or {})

    @property
    def label(self) -> str:
        """How messages name the dataset: its flight, or ``dataset``."""
        return str(self.get("flight", "dataset"))

    @property
    def vehicle(self) -> str:
        """The vehicle name, ``unknown`` when the log did not tell."""
        return str(self.get("vehicle", "unknown"))

    @property
    def vehicle_params(self) -> dict[str, Any] | None:
        """The vehicle file's parameters as ingest read them, or None."""
        return self.get("vehicle_params")

    # -- provenance --------------------------------------------------------------------------
    @property
    def source(self) -> SourceMeta:
        """The source log."""
        return SourceMeta.from_dict(self.get("source"))

    @property
    def format(self) -> str | None:
        """The log format (``csv``, ``ulog``, ``bag1``, ``db3``, ``mcap``...)."""
        return self.get("format")

    @property
    def profile(self) -> str | None:
        """The profile that mapped the log."""
        return self.get("profile")

    @property
    def streams(self) -> list[dict[str, Any]]:
        """Per stream: group, name, rate, sample count, time source and gaps."""
        return list(self.get("streams", []))

    @property
    def gaps(self) -> list[Any]:
        """The gaps of every stream, in seconds since the log's start."""
        return list(self.get("gaps", []))

    @property
    def findings(self) -> list[dict[str, Any]]:
        """The consistency findings that flag a problem."""
        return list(self.get("findings", []))

    @property
    def warnings(self) -> list[str]:
        """What ingest repaired or guessed, in words."""
        return list(self.get("warnings", []))

    @property
    def clock_offsets_s(self) -> dict[str, float]:
        """Estimated clock offset per stream, seconds."""
        return dict(self.get("clock_offsets_s", {}))

    # -- signals -----------------------------------------------------------------------------
    @property
    def controls(self) -> ControlsMeta:
        """The control kind, columns, unit and declared range."""
        return ControlsMeta.from_dict(self.get("controls"))

    @property
    def rate_hz(self) -> float | None:
        """The grid rate, Hz."""
        rate = self.get("rate_hz")
        return None if rate is None else float(rate)

    @property
    def saturated_samples(self) -> int:
        """How many samples have a command at an edge of its range."""
        return int(self.get("saturated_samples", 0))

    @property
    def derivative(self) -> dict[str, Any]:
        """The derivative method (``method``) and its settings."""
        return dict(self.get("derivative") or {})

    @property
    def derivative_method(self) -> str | None:
        """The name of the method that made the ``d_*`` targets, or None."""
        return self.derivative.get("method")
