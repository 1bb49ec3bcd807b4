"""The typed metadata record of a `FlightDataset`.

The record is stored as JSON in the Parquet key-value metadata (under ``sysid``). In memory it
is a `DatasetMeta`: a frozen dataclass with one typed field per documented key (ARCHITECTURE.md
lists them), a typed sub-record where a key holds one (`SourceMeta`, `ControlsMeta`,
`RepairMeta`, `ExcitationMeta`, `SystemIdMeta`), and the keys it does not know in ``extra``.

`DatasetMeta.from_json` builds it from the stored dict and `DatasetMeta.to_json` gives that dict
back. A record remembers which keys it was given, so that a dataset read and written again
keeps exactly its keys and values: an older file's missing keys read as their defaults and
stay missing, and a record built in code writes the keys it was built with. Make a changed copy
with `DatasetMeta.replace` (or `dataclasses.replace`).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Self

__all__ = [
    "ControlsMeta",
    "DatasetMeta",
    "ExcitationMeta",
    "RepairMeta",
    "SourceMeta",
    "SystemIdMeta",
]

SCHEMA_VERSION = 1


class _Absent:
    """The value of a field its record was not given, until `_Record` puts the default in."""

    __slots__ = ()

    def __repr__(self) -> str:
        return "<absent>"


# Typed Any: it stands in, as the dataclass default, for a value of any field's type.
_ABSENT: Any = _Absent()


def _plain(value: Any) -> Any:
    """`value` in its JSON form: records as their stored form, tuples as lists, a fresh copy."""
    if isinstance(value, _Record):
        return value._stored()
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def _tuple(value: Any) -> tuple[Any, ...]:
    return () if value is None else tuple(_plain(v) for v in value)


def _key(
    default: Any = None,
    *,
    factory: Callable[[], Any] | None = None,
    load: Callable[[Any], Any] = _plain,
    always: bool = False,
) -> Any:
    """A field that is one key of the stored record.

    `default` (or `factory`, for a mutable one) is what the field reads when the record does
    not hold the key; `load` turns a given value (JSON, or already typed) into the field's
    type; an `always` key is written even when not given (as a dataset always wrote it).
    """
    metadata = {"default": factory or (lambda: default), "load": load, "always": always}
    return field(default=_ABSENT, metadata=metadata)


@functools.cache
def _key_fields(cls: type) -> tuple[dataclasses.Field[Any], ...]:
    return tuple(f for f in dataclasses.fields(cls) if "load" in f.metadata)


def _differs(value: Any, default: Any) -> bool:
    try:
        return bool(value != default)
    except (TypeError, ValueError):  # an array compared elementwise: not the default
        return True


@dataclass(frozen=True, kw_only=True)
class _Record:
    """A frozen record of JSON keys: typed fields, the unknown keys in `extra`.

    ``_present`` names the keys the record holds; `to_json` writes those. Built with keyword
    arguments, the record holds the ones given; `from_json`, the stored ones; a copy made by
    `replace`, the original's and the changed ones (by `dataclasses.replace`, the original's
    and those that differ from their default).
    """

    extra: Mapping[str, Any] = field(default_factory=dict)
    _present: frozenset[str] | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        present = set(self._present or ())
        for f in _key_fields(type(self)):
            value, default = getattr(self, f.name), f.metadata["default"]()
            if value is _ABSENT:
                object.__setattr__(self, f.name, default)
                if f.metadata["always"]:
                    present.add(f.name)
                continue
            value = f.metadata["load"](value)
            object.__setattr__(self, f.name, value)
            if self._present is None or f.metadata["always"] or _differs(value, default):
                present.add(f.name)
        object.__setattr__(self, "extra", _plain(dict(self.extra)))
        object.__setattr__(self, "_present", frozenset(present))

    @classmethod
    def from_json(cls, record: Mapping[str, Any] | None) -> Self:
        """The record of a stored JSON object; keys it does not know go to ``extra``.

        Parameters
        ----------
        record
            The stored object (a dict of JSON values), or None for an empty record.
        """
        record = dict(record or {})
        names = {f.name for f in _key_fields(cls)}
        known = {k: v for k, v in record.items() if k in names}
        return cls(**known, extra={k: v for k, v in record.items() if k not in names})

    def to_json(self) -> dict[str, Any]:
        """The stored JSON object: the keys the record holds and its ``extra`` ones (a copy)."""
        present = self._present or frozenset()
        record = {
            f.name: _plain(getattr(self, f.name))
            for f in _key_fields(type(self))
            if f.name in present
        }
        record.update(_plain(self.extra))
        return record

    def replace(self, **changes: Any) -> Self:
        """A copy with the given fields changed; the record then holds those keys.

        Parameters
        ----------
        **changes
            Field name -> new value (JSON, or the field's type); ``extra`` replaces the
            unknown keys.
        """
        names = {f.name for f in _key_fields(type(self))}
        unknown = sorted(set(changes) - names - {"extra"})
        if unknown:
            raise TypeError(
                f"{type(self).__name__} has no field {', '.join(unknown)}; "
                "put keys it does not know in extra"
            )
        present = (self._present or frozenset()) | (changes.keys() & names)
        return dataclasses.replace(self, _present=present, **changes)

    def _stored(self) -> Any:
        """The value the record stores as, inside its parent record."""
        return self.to_json()

    @classmethod
    def _load(cls, value: Any) -> Self:
        """A field's `load`: a record as it is, a JSON object through `from_json`."""
        return value if isinstance(value, cls) else cls.from_json(value)


@dataclass(frozen=True, kw_only=True)
class ControlsMeta(_Record):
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
        The declared range, as stored: one ``[lo, hi]`` for all columns, one per column, or
        None.
    streams
        The log streams the commands came from.
    range_in_use
        The range the saturation flags are judged against, per column ``[lo, hi]``: the
        declared range, or where the commands leave it, their span in the log (estimated);
        None for a dataset written before it was recorded. Models normalise by `range`.
    range_estimated
        Whether `range_in_use` was estimated from the data.
    extra
        Keys of the stored record that this class does not know.
    """

    kind: str = _key("none")
    columns: tuple[str, ...] = _key((), load=_tuple)
    unit: str | None = _key()
    range: Any = _key()
    streams: tuple[str, ...] = _key((), load=_tuple)
    range_in_use: Any = _key()
    range_estimated: bool = _key(False)


def _no_controls() -> ControlsMeta:
    # What a dataset without controls has always stored.
    return ControlsMeta(kind="none", columns=())


@dataclass(frozen=True, kw_only=True)
class SourceMeta(_Record):
    """Where a dataset came from: the log's path, its SHA-256 and its format.

    Attributes
    ----------
    path
        The source log's path as given to ingest, or None.
    sha256
        SHA-256 hex of the log file (of every file, for a folder such as a ROS 2 bag), or None.
    format
        The log's format: ``csv``, ``ulog``, ``bag1``, ``db3`` or ``mcap``; None if unknown.
    extra
        Keys of the stored record that this class does not know.
    """

    path: str | None = _key()
    sha256: str | None = _key()
    format: str | None = _key()

    @classmethod
    def from_json(cls, record: Mapping[str, Any] | str | None) -> SourceMeta:
        """The record of a stored ``source``: an object, or a name (``"sysid.sim"``).

        Parameters
        ----------
        record
            The ``source`` entry of a metadata record; a string becomes the `path`.
        """
        if isinstance(record, str):
            return _SourceName(path=record)
        return super().from_json(record)


class _SourceName(SourceMeta):
    """A source stored as a plain string (a simulated dataset's ``"sysid.sim"``)."""

    def _stored(self) -> Any:
        # Written back as the string it was, unless a copy has added to it.
        if self._present == {"path"} and not self.extra:
            return self.path
        return self.to_json()


@dataclass(frozen=True, kw_only=True)
class RepairMeta(_Record):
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
    extra
        Keys of the stored record that this class does not know.
    """

    signal: str = _key("")
    stream: str = _key("")
    fields: tuple[str, ...] = _key((), load=_tuple)
    problem: str = _key("")
    action: str = _key("")
    samples: int = _key(0)
    of: int = _key(0)
    times_s: tuple[float, ...] = _key((), load=_tuple)
    first_s: float | None = _key()
    last_s: float | None = _key()


@dataclass(frozen=True, kw_only=True)
class ExcitationMeta(_Record):
    """The excitation timeline of a dataset's flight segment (`sysid.prep.excitation`).

    Attributes
    ----------
    method
        The scoring method's name.
    regressor
        What the regressor's columns are, in words.
    axes
        Axis names (``thrust roll pitch yaw``, or ``m1 .. mN`` without a vehicle geometry).
    window_s, step_s
        Window length and step (s).
    floor, fraction_of_best
        The threshold rule: a window is excited at a score of at least `floor` and
        `fraction_of_best` of the axis' best.
    thresholds
        Per axis, the score at and above which a window is excited.
    t_start_s
        Start of each window (s, the dataset's ``t``), ``k`` values.
    scores
        Per axis, ``k`` scores (RMS fraction of full thrust or of the command range; None
        where not finite).
    singular_values
        Per window, the regressor's singular values over ``sqrt(L)``, largest first.
    condition_number
        Per window, the largest over the smallest singular value (None: infinite).
    summary
        Per axis: ``excited_fraction``, ``median_score``, ``best_start_s``, ``best_score``.
    extra
        Keys of the stored record that this class does not know.
    """

    method: str = _key("")
    regressor: str = _key("")
    axes: tuple[str, ...] = _key((), load=_tuple)
    window_s: float = _key(0.0)
    step_s: float = _key(0.0)
    floor: float | None = _key()
    fraction_of_best: float | None = _key()
    thresholds: dict[str, float] = _key(factory=dict)
    t_start_s: tuple[float | None, ...] = _key((), load=_tuple)
    scores: dict[str, list[float | None]] = _key(factory=dict)
    singular_values: tuple[list[float | None], ...] = _key((), load=_tuple)
    condition_number: tuple[float | None, ...] = _key((), load=_tuple)
    summary: dict[str, dict[str, Any]] = _key(factory=dict)


def _repairs(value: Any) -> tuple[RepairMeta, ...]:
    return tuple(RepairMeta._load(r) for r in value or ())


def _excitation(value: Any) -> ExcitationMeta | None:
    return None if value is None else ExcitationMeta._load(value)


@dataclass(frozen=True, kw_only=True)
class SystemIdMeta(_Record):
    """The SystemID chirp a flight carries (ArduPilot's ``SIDS``, or the simulator's).

    Its samples are the dataset's ``sid_input`` column, in `unit`.

    Attributes
    ----------
    axis
        ``roll``, ``pitch``, ``yaw`` or ``thrust``; ``other`` for an axis sysid does not use
        (ArduPilot's angle and mixer roll/pitch/yaw injections).
    ardupilot_axis
        ArduCopter's ``SID_AXIS`` value (7-9 rate roll/pitch/yaw, 13 mixer thrust ...).
    injection
        Where it enters the loop: ``rate`` (body-rate setpoint), ``mixer_thrust``, ``angle``,
        ``mixer`` (ArduPilot's other axes).
    band_hz
        ``[start, stop]`` of the sweep (Hz).
    magnitude, unit
        The chirp's amplitude and its unit (``deg/s``, ``deg``, ``throttle``, ``mixer``).
    record_s, fade_in_s, fade_out_s, const_freq_s
        The waveform's record, fades and dwell at the start frequency (s).
    delay_s
        From the mode's start to the waveform's time 0 (s); None where the log does not say.
    start_s
        Log time of the mode's start (s since the log's start), as the settings record's.
    source
        ``SIDS`` (a DataFlash log) or ``sysid.sim``.
    extra
        Keys of the stored record that this class does not know.
    """

    axis: str = _key("")
    ardupilot_axis: int | None = _key()
    injection: str = _key("")
    band_hz: tuple[float, ...] = _key((), load=_tuple)
    magnitude: float | None = _key()
    unit: str = _key("")
    record_s: float | None = _key()
    fade_in_s: float | None = _key()
    fade_out_s: float | None = _key()
    const_freq_s: float | None = _key()
    delay_s: float | None = _key()
    start_s: float | None = _key()
    source: str = _key("")


def _system_id(value: Any) -> SystemIdMeta | None:
    return None if value is None else SystemIdMeta._load(value)


@dataclass(frozen=True, kw_only=True)
class DatasetMeta(_Record):
    """A dataset's metadata record: one typed field per documented key (ARCHITECTURE.md).

    Frozen: make a changed copy with `replace`. Fields that hold JSON objects or lists are
    plain values in their stored form; treat them as read-only.

    Attributes
    ----------
    schema_version
        Version of the dataset schema the record was written with.
    source
        The source log.
    format
        The log format (``csv``, ``ulog``, ``dataflash``, ``bag1``, ``db3``, ``mcap``,
        ``sim``), or None.
    profile
        The profile that mapped the log, or None.
    vehicle
        The vehicle name, ``unknown`` when the log did not tell.
    vehicle_params
        The vehicle file's parameters as ingest read them, or None.
    flight
        The flight name (the log's file stem); ``flight`` when unnamed.
    segment
        Index of this segment within its log, from 0.
    controls
        The control kind, columns, unit and declared range.
    rate_hz
        The grid rate (Hz), or None.
    streams
        Per stream: group, name, rate, sample count, time source and gaps.
    gaps
        The gaps of every stream, in seconds since the log's start.
    clock_offsets_s
        Estimated clock offset per stream, seconds.
    clock_offsets_applied
        Whether ingest re-aligned the streams by `clock_offsets_s`.
    findings
        The consistency findings that flag a problem.
    warnings
        What ingest repaired or guessed, in words.
    derived
        The signals ingest derived (velocity from positions...), in words.
    derivative
        The derivative method (``method``) and its settings.
    saturated_samples
        How many samples have a command at an edge of its range in use.
    repairs
        Samples that ingest dropped or normalised, per signal and problem.
    sim_truth
        A simulated log's ground truth (its sidecar), for validation and reports only: no
        model reads it. None for a log that was not simulated.
    excitation
        The excitation timeline of the segment's flight; None without controls or record.
    system_id
        The SystemID chirp the flight carries (`SystemIdMeta`; samples in ``sid_input``), or
        None.
    selection
        What ``--select`` kept: ``mode`` (``all`` or ``excited``), ``kept_s`` spans of the
        parent segment ``segment_s``, ``min_segment_s``; ``{"mode": "all"}`` when unrecorded.
    flight_index
        Which flight of its log this segment is, from 0 in time order; None if not told.
    takeoff_index
        Grid sample of lift-off, counted from the log's origin (``t = k / rate_hz``); None
        when the flight was in the air from the segment's start (or not told).
    takeoff_s
        Time of lift-off (s since the log's start); None as for `takeoff_index`.
    airborne
        Which source decided the flights (``source``: ``landed_state``, ``estimate``,
        ``landed_state+estimate`` or ``keep_ground``), why (``reason``) and the thresholds.
    tags
        Condition tags (``sysid ingest --tag KEY=VALUE``, a pipeline's tags).
    defects
        The defects `sysid.sim.defects` injected into the flight, or None.
    motor_range
        A bag writer's ``[lo, hi]`` range of the motor outputs, or None (``[0, 1]``).
    sim
        A simulated flight's seed, trajectory and noise (`sysid.sim.simulate`), or None.
    path
        The file the dataset came from, where a caller recorded it; None otherwise.
    extra
        Keys of the stored record that this class does not know (a later sysid's), kept.

    Examples
    --------
    >>> meta = DatasetMeta.from_json({"flight": "f1", "controls": {"kind": "motors"}})
    >>> meta.flight, meta.segment, meta.controls.kind
    ('f1', 0, 'motors')
    >>> meta.replace(segment=2).to_json()["segment"]
    2
    """

    # -- identity ----------------------------------------------------------------------------
    schema_version: int = _key(SCHEMA_VERSION, always=True)
    source: SourceMeta = _key(factory=SourceMeta, load=SourceMeta._load)
    format: str | None = _key()
    profile: str | None = _key()
    vehicle: str = _key("unknown")
    vehicle_params: dict[str, Any] | None = _key()
    flight: str = _key("flight")
    segment: int = _key(0)
    # -- signals -----------------------------------------------------------------------------
    controls: ControlsMeta = _key(factory=_no_controls, load=ControlsMeta._load, always=True)
    rate_hz: float | None = _key()
    streams: tuple[dict[str, Any], ...] = _key((), load=_tuple)
    gaps: tuple[Any, ...] = _key((), load=_tuple)
    clock_offsets_s: dict[str, float] = _key(factory=dict)
    clock_offsets_applied: bool = _key(False)
    # -- what ingest found and did -----------------------------------------------------------
    findings: tuple[dict[str, Any], ...] = _key((), load=_tuple)
    warnings: tuple[str, ...] = _key((), load=_tuple)
    derived: tuple[str, ...] = _key((), load=_tuple)
    derivative: dict[str, Any] = _key(factory=dict)
    saturated_samples: int = _key(0)
    repairs: tuple[RepairMeta, ...] = _key((), load=_repairs)
    sim_truth: dict[str, Any] | None = _key()
    excitation: ExcitationMeta | None = _key(load=_excitation)
    system_id: SystemIdMeta | None = _key(load=_system_id)
    selection: dict[str, Any] = _key(factory=lambda: {"mode": "all"})
    # -- the flight within its log -----------------------------------------------------------
    flight_index: int | None = _key()
    takeoff_index: int | None = _key()
    takeoff_s: float | None = _key()
    airborne: dict[str, Any] = _key(factory=dict)
    tags: dict[str, str] = _key(factory=dict)
    # -- written by the simulator and its writers --------------------------------------------
    defects: dict[str, Any] | None = _key()
    motor_range: list[float] | None = _key()
    sim: dict[str, Any] | None = _key()
    path: str | None = _key()

    @property
    def label(self) -> str:
        """How messages name the dataset: its flight, or ``dataset`` when it has none."""
        return str(self.flight) if "flight" in (self._present or ()) else "dataset"

    @property
    def condition(self) -> str:
        """The flight's condition: its ``condition`` tag, else the flight itself."""
        return str(self.tags.get("condition", self.flight))

    @property
    def derivative_method(self) -> str | None:
        """The name of the method that made the ``d_*`` targets, or None."""
        return self.derivative.get("method")
