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

__all__ = ["ControlsMeta", "DatasetMeta", "ExcitationMeta", "RepairMeta", "SourceMeta"]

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
    range_in_use
        The range the saturation flags are judged against, per column ``[lo, hi]``: the
        declared range, or where the commands leave it, their span in the log (estimated);
        None for a dataset written before it was recorded. Models normalise by `range`.
    range_estimated
        Whether `range_in_use` was estimated from the data.
    """

    kind: str = "none"
    columns: tuple[str, ...] = ()
    unit: str | None = None
    range: Any = None
    streams: tuple[str, ...] = ()
    range_in_use: Any = None
    range_estimated: bool = False

    @classmethod
    def from_dict(cls, record: Mapping[str, Any] | None) -> ControlsMeta:
        """The typed view of a ``controls`` record (missing keys take their defaults).

        Parameters
        ----------
        record
            The ``controls`` entry of a metadata record, or None.
        """
        record = record or {}
        return cls(
            kind=str(record.get("kind", "none")),
            columns=tuple(record.get("columns", ())),
            unit=record.get("unit"),
            range=record.get("range"),
            streams=tuple(record.get("streams", ())),
            range_in_use=record.get("range_in_use"),
            range_estimated=bool(record.get("range_estimated", False)),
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
        """The typed view of a ``source`` record.

        Parameters
        ----------
        record
            The ``source`` entry of a metadata record, or None.
        """
        record = record or {}
        return cls(record.get("path"), record.get("sha256"), record.get("format"))


@dataclass(frozen=True)
class RepairMeta:
    """Invalid samples of one signal that ingest dropped (a gap) or normalised.

    Attributes
    ----------
    signal
        The signal group (``attitude``, ``controls``, ``position``, ...).
    stream
        The log stream (topic, ULog message, ``csv``).
    fields
        The stream's fields of the signal.
    problem
        ``time repeats``, ``time goes backwards``, ``NaN or inf``, ``NaN in every field``,
        ``quaternion not unit`` or ``quaternion norm off by less than 0.05``.
    action
        ``dropped`` or ``normalised``.
    samples, of
        How many samples, of how many of the signal inside the time window.
    times_s
        The first (at most ten) of their times, s since the log's start.
    first_s, last_s
        The first and the last of their times, s since the log's start.
    """

    signal: str = ""
    stream: str = ""
    fields: tuple[str, ...] = ()
    problem: str = ""
    action: str = ""
    samples: int = 0
    of: int = 0
    times_s: tuple[float, ...] = ()
    first_s: float | None = None
    last_s: float | None = None

    @classmethod
    def from_dict(cls, record: Mapping[str, Any] | None) -> RepairMeta:
        """The typed view of one ``repairs`` record (missing keys take their defaults).

        Parameters
        ----------
        record
            One entry of the ``repairs`` list of a metadata record.
        """
        record = record or {}
        return cls(
            signal=str(record.get("signal", "")),
            stream=str(record.get("stream", "")),
            fields=tuple(record.get("fields", ())),
            problem=str(record.get("problem", "")),
            action=str(record.get("action", "")),
            samples=int(record.get("samples", 0)),
            of=int(record.get("of", 0)),
            times_s=tuple(float(x) for x in record.get("times_s", ())),
            first_s=record.get("first_s"),
            last_s=record.get("last_s"),
        )


@dataclass(frozen=True)
class ExcitationMeta:
    """The excitation timeline of a dataset's flight segment (`sysid.prep.excitation`).

    Attributes
    ----------
    axes
        Axis names (``thrust roll pitch yaw``, or ``m1 .. mN`` without a vehicle geometry).
    regressor
        What the regressor's columns are, in words.
    window_s, step_s
        Window length and step (s).
    t_start_s
        Start of each window (s, the dataset's ``t``), ``k`` values.
    scores
        Per axis, ``k`` scores (RMS fraction of full thrust or of the command range; None
        where not finite).
    thresholds
        Per axis, the score at and above which a window is excited.
    singular_values
        Per window, the regressor's singular values over ``sqrt(L)``, largest first.
    condition_number
        Per window, the largest over the smallest singular value (None: infinite).
    summary
        Per axis: ``excited_fraction``, ``median_score``, ``best_start_s``, ``best_score``.
    """

    axes: tuple[str, ...] = ()
    regressor: str = ""
    window_s: float = 0.0
    step_s: float = 0.0
    t_start_s: tuple[float, ...] = ()
    scores: Mapping[str, list[float | None]] | None = None
    thresholds: Mapping[str, float] | None = None
    singular_values: tuple[list[float | None], ...] = ()
    condition_number: tuple[float | None, ...] = ()
    summary: Mapping[str, Mapping[str, Any]] | None = None

    @classmethod
    def from_dict(cls, record: Mapping[str, Any]) -> ExcitationMeta:
        """The typed view of an ``excitation`` record (missing keys take their defaults).

        Parameters
        ----------
        record
            The ``excitation`` entry of a metadata record.
        """
        return cls(
            axes=tuple(record.get("axes", ())),
            regressor=str(record.get("regressor", "")),
            window_s=float(record.get("window_s", 0.0)),
            step_s=float(record.get("step_s", 0.0)),
            t_start_s=tuple(record.get("t_start_s", ())),
            scores=dict(record.get("scores") or {}),
            thresholds=dict(record.get("thresholds") or {}),
            singular_values=tuple(record.get("singular_values", ())),
            condition_number=tuple(record.get("condition_number", ())),
            summary=dict(record.get("summary") or {}),
        )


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

    @property
    def tags(self) -> dict[str, str]:
        """Condition tags (``sysid ingest --tag KEY=VALUE``, a pipeline's tags)."""
        return {str(k): str(v) for k, v in (self.get("tags") or {}).items()}

    @property
    def condition(self) -> str:
        """The flight's condition: its ``condition`` tag, else the flight itself."""
        return self.tags.get("condition", self.flight)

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
    def repairs(self) -> list[RepairMeta]:
        """Samples that ingest dropped or normalised, per signal and problem."""
        return [RepairMeta.from_dict(r) for r in self.get("repairs", [])]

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
    def excitation(self) -> ExcitationMeta | None:
        """The excitation timeline of the segment's flight; None without controls or record."""
        record = self.get("excitation")
        return ExcitationMeta.from_dict(record) if isinstance(record, Mapping) else None

    @property
    def selection(self) -> dict[str, Any]:
        """What ``--select`` kept: ``mode`` (``all`` or ``excited``), ``kept_s`` spans of the
        parent segment ``segment_s``, ``min_segment_s``; ``{"mode": "all"}`` when unrecorded."""
        return dict(self.get("selection") or {"mode": "all"})

    @property
    def derivative(self) -> dict[str, Any]:
        """The derivative method (``method``) and its settings."""
        return dict(self.get("derivative") or {})

    @property
    def sim_truth(self) -> dict[str, Any] | None:
        """A simulated log's ground truth (its sidecar), for validation and reports only: no
        model reads it. None for a log that was not simulated."""
        truth = self.get("sim_truth")
        return dict(truth) if isinstance(truth, Mapping) else None

    @property
    def derivative_method(self) -> str | None:
        """The name of the method that made the ``d_*`` targets, or None."""
        return self.derivative.get("method")
