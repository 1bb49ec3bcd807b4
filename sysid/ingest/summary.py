"""The records of one ingest: its options, its summary and its result.

`IngestSummary` is what ingest read, kept, dropped and found in one log; its parts are typed
records (`SegmentReport`, `FindingReport`, `AirborneDecision`, and the stages' own
`sysid.prep.align.StreamReport` and `sysid.readers.validity.Repair`), so that the command line
prints attributes, not string keys. Each record has ``to_json()`` (the JSON that the dataset
metadata holds for the same thing) and ``from_json(dict)``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sysid.dataset import FlightDataset
from sysid.dataset_meta import ControlsMeta, QualityMeta
from sysid.prep.align import StreamReport
from sysid.prep.ground import NEAR_GROUND_M
from sysid.readers.validity import Repair

__all__ = [
    "AirborneDecision",
    "FindingReport",
    "IngestOptions",
    "IngestResult",
    "IngestSummary",
    "SegmentReport",
    "stream_report",
]


@dataclass
class IngestOptions:
    """Every setting of `sysid ingest`; the defaults are the command's."""

    profile: str = "auto"
    mapping: str | os.PathLike[str] | None = None
    vehicle: str | os.PathLike[str] | None = None
    rate_hz: float | None = None
    deriv: str = "rts"
    deriv_options: dict[str, Any] = field(default_factory=dict)
    controls: str | None = None
    start_s: float | None = None
    end_s: float | None = None
    keep_ground: bool = False
    align_clocks: bool = False
    tags: dict[str, str] = field(default_factory=dict)
    ros_distro: str | None = None
    msg_dir: str | os.PathLike[str] | None = None
    namespace: str | None = None
    select: str = "all"
    near_ground_m: float = NEAR_GROUND_M  # the `near_ground` column's threshold (m)

    def ros_options(self) -> dict[str, Any]:
        """The settings the bag readers take (`sysid.readers.dispatch.read_log`)."""
        return {
            "ros_distro": self.ros_distro,
            "msg_dir": self.msg_dir,
            "namespace": self.namespace,
        }


@dataclass(frozen=True)
class SegmentReport:
    """One kept segment (one dataset) of a log.

    Attributes
    ----------
    segment
        The dataset's segment index, from 0.
    start_s, end_s
        Its first and last grid time, s since the log's start.
    samples, saturated_samples
        Its samples, and those on a plateau at an edge of the range in use.
    flight_index
        Which flight of the log it belongs to (from 0), None where not known.
    takeoff_s
        Time of its lift-off; None when in the air from the start.
    near_ground_fraction
        The share of its samples near the ground (`sysid.prep.ground.near_ground`); None
        where the flight has no rest level to measure from.
    """

    segment: int
    start_s: float
    end_s: float
    samples: int
    saturated_samples: int
    flight_index: int | None = None
    takeoff_s: float | None = None
    near_ground_fraction: float | None = None

    def to_json(self) -> dict[str, Any]:
        """The record as JSON (the keys are the attribute names)."""
        return dict(self.__dict__)

    @classmethod
    def from_json(cls, record: Mapping[str, Any]) -> SegmentReport:
        """A segment report from its JSON.

        Parameters
        ----------
        record
            What `to_json` wrote.
        """
        return cls(**{k: record.get(k) for k in cls.__dataclass_fields__})


@dataclass(frozen=True)
class FindingReport:
    """One consistency finding (`sysid.prep.consistency.Finding`) or a mapping's finding
    (a sensor that never changes), as the metadata's ``findings`` list holds it.

    Attributes
    ----------
    check, signal, axis
        What was compared, the signal group in question and the axis (``all`` for a signal).
    factor, offset_s, correlation, offset_std_s
        The comparison's scale, clock offset (s), correlation and offset spread (s); None
        where not measured.
    problem
        ``""`` when consistent, else what is wrong (``weak``: too little signal to tell).
    message
        The finding in words.
    """

    check: str
    signal: str
    axis: str
    factor: float | None
    offset_s: float | None
    correlation: float | None
    offset_std_s: float | None
    problem: str
    message: str

    def to_json(self) -> dict[str, Any]:
        """The record as JSON (the keys are the attribute names)."""
        return dict(self.__dict__)

    @classmethod
    def from_json(cls, record: Mapping[str, Any]) -> FindingReport:
        """A finding from its JSON (`sysid.prep.consistency.Finding.to_dict`).

        Parameters
        ----------
        record
            A ``findings`` entry.
        """
        return cls(**{k: record.get(k) for k in cls.__dataclass_fields__})


@dataclass(frozen=True)
class AirborneDecision:
    """Which source decided the flights of one aligned segment, and why.

    Attributes
    ----------
    source
        ``landed_state``, ``estimate``, ``landed_state+estimate`` or ``keep_ground``.
    reason
        Why, in words.
    thresholds
        The rest estimate's thresholds (`sysid.prep.flights`); empty where none applied.
    start_s
        The segment's first grid time (s); None with ``--keep-ground``.
    contacts
        Ground contacts that ended or split a flight (`sysid.prep.ground`): ``t_s``,
        ``height_m``, ``peak_accel_m_s2``, ``residual_m_s2`` and the ``action`` taken.
    """

    source: str
    reason: str
    thresholds: dict[str, float] | None = None
    start_s: float | None = None
    contacts: tuple[dict[str, Any], ...] = ()

    def to_json(self) -> dict[str, Any]:
        """The record as JSON: ``start_s`` first where known, ``thresholds`` where given,
        ``contacts`` where there are any."""
        out: dict[str, Any] = {} if self.start_s is None else {"start_s": self.start_s}
        out.update(source=self.source, reason=self.reason)
        if self.thresholds is not None:
            out["thresholds"] = dict(self.thresholds)
        if self.contacts:
            out["contacts"] = [dict(c) for c in self.contacts]
        return out

    @classmethod
    def from_json(cls, record: Mapping[str, Any]) -> AirborneDecision:
        """A decision from its JSON (`sysid.prep.flights.FlightDetection.to_dict`).

        Parameters
        ----------
        record
            What `to_json` wrote.
        """
        thresholds = record.get("thresholds")
        return cls(
            source=str(record["source"]),
            reason=str(record["reason"]),
            thresholds=None if thresholds is None else dict(thresholds),
            start_s=record.get("start_s"),
            contacts=tuple(dict(c) for c in record.get("contacts", ())),
        )


def stream_report(record: Mapping[str, Any]) -> StreamReport:
    """A stream's record from its JSON (`StreamReport.to_dict`: rates and gaps rounded).

    Parameters
    ----------
    record
        A ``streams`` entry.
    """
    return StreamReport(
        stream=str(record["stream"]),
        group=str(record["group"]),
        count=int(record["count"]),
        rate_hz=float(record["rate_hz"]),
        time_source=str(record["time_source"]),
        gaps_s=[(float(a), float(b)) for a, b in record.get("gaps_s", [])],
    )


def _repair(record: Mapping[str, Any]) -> Repair:
    return Repair(
        **{
            **record,
            "fields": tuple(record.get("fields", ())),
            "times_s": tuple(record.get("times_s", ())),
        }
    )


@dataclass
class IngestSummary:
    """What ingest read, kept, dropped and found, for one log.

    Attributes
    ----------
    path, format
        The log and its format.
    profile, profile_reason
        The profile that mapped it, and why that one.
    vehicle
        The vehicle's name (``unknown`` without one).
    controls
        The control kind, columns, unit and ranges (the metadata's ``controls``).
    rate_hz, rate_source
        The grid rate (Hz) and where it came from.
    streams
        What alignment saw of each stream used.
    segments
        One record per kept segment (dataset).
    dropped, derived, warnings
        What was dropped, the signals derived, the warnings, in words.
    findings
        The consistency checks' findings, the mapping's after them.
    clock_offsets_s, clock_offsets_applied
        Estimated clock offsets per signal (s), and whether they were applied.
    derivative
        The derivative method and its settings (the metadata's ``derivative``).
    repairs
        Invalid samples dropped or normalised.
    airborne
        Per aligned segment, which source decided the flights.
    quality
        The log-quality gate (`sysid.prep.quality`), as the metadata's ``quality`` holds it;
        its findings are also in `findings`. None when not assessed.
    """

    path: Path
    format: str
    profile: str
    profile_reason: str
    vehicle: str
    controls: ControlsMeta
    rate_hz: float
    rate_source: str
    streams: list[StreamReport]
    segments: list[SegmentReport]
    dropped: list[str]
    derived: list[str]
    findings: list[FindingReport]
    clock_offsets_s: dict[str, float]
    clock_offsets_applied: bool
    warnings: list[str]
    derivative: dict[str, Any]
    repairs: list[Repair] = field(default_factory=list)
    airborne: list[AirborneDecision] = field(default_factory=list)
    quality: QualityMeta | None = None

    @property
    def derivative_method(self) -> str:
        """The derivative method's name (``?`` where the settings do not say)."""
        return str(self.derivative.get("method", "?"))

    def to_json(self) -> dict[str, Any]:
        """The summary as JSON: every attribute, records as their JSON."""
        return {
            "path": str(self.path),
            "format": self.format,
            "profile": self.profile,
            "profile_reason": self.profile_reason,
            "vehicle": self.vehicle,
            "controls": self.controls.to_json(),
            "rate_hz": self.rate_hz,
            "rate_source": self.rate_source,
            "streams": [s.to_dict() for s in self.streams],
            "segments": [s.to_json() for s in self.segments],
            "dropped": list(self.dropped),
            "derived": list(self.derived),
            "findings": [f.to_json() for f in self.findings],
            "clock_offsets_s": dict(self.clock_offsets_s),
            "clock_offsets_applied": self.clock_offsets_applied,
            "warnings": list(self.warnings),
            "derivative": dict(self.derivative),
            "repairs": [r.to_dict() for r in self.repairs],
            "airborne": [a.to_json() for a in self.airborne],
            "quality": None if self.quality is None else self.quality.to_json(),
        }

    @classmethod
    def from_json(cls, record: Mapping[str, Any]) -> IngestSummary:
        """A summary from what `to_json` wrote.

        Parameters
        ----------
        record
            The summary's JSON.
        """
        return cls(
            path=Path(record["path"]),
            format=record["format"],
            profile=record["profile"],
            profile_reason=record["profile_reason"],
            vehicle=record["vehicle"],
            controls=ControlsMeta.from_json(record.get("controls")),
            rate_hz=float(record["rate_hz"]),
            rate_source=record["rate_source"],
            streams=[stream_report(s) for s in record.get("streams", [])],
            segments=[SegmentReport.from_json(s) for s in record.get("segments", [])],
            dropped=list(record.get("dropped", [])),
            derived=list(record.get("derived", [])),
            findings=[FindingReport.from_json(f) for f in record.get("findings", [])],
            clock_offsets_s=dict(record.get("clock_offsets_s", {})),
            clock_offsets_applied=bool(record.get("clock_offsets_applied", False)),
            warnings=list(record.get("warnings", [])),
            derivative=dict(record.get("derivative", {})),
            repairs=[_repair(r) for r in record.get("repairs", [])],
            airborne=[AirborneDecision.from_json(a) for a in record.get("airborne", [])],
            quality=None
            if record.get("quality") is None
            else QualityMeta.from_json(record["quality"]),
        )


@dataclass
class IngestResult:
    """The datasets of one log (one per kept segment) and its summary."""

    datasets: list[FlightDataset]
    summary: IngestSummary
