"""A batch run's ``metrics.json`` as typed records: the run, each fit group, each log.

`BatchMetrics.to_json` writes the file's layout, key for key and in the same order as before
the records existed; `BatchMetrics.from_json` reads it back (missing keys take their empty
defaults). The validation results inside (``comparison``, a log's ``metrics``) stay the JSON of
`sysid.validate.Metrics`, and a family's ``fit`` entry the JSON of its fit report, as the
tasks returned them: the batch passes them through.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from sysid.batch.config import SPLIT_GROUPS

__all__ = ["BatchMetrics", "ConditionMetrics", "GroupMetrics", "LogMetrics"]


@dataclass(frozen=True)
class ConditionMetrics:
    """A group's held-out flights of one condition, and their comparison.

    Attributes
    ----------
    wind_speed_m_s
        The condition's wind speed (m/s) where its flights share one, else None.
    flights, roles
        Its flights and their split roles.
    unseen
        Neither the condition nor its wind speed is among the training flights'.
    comparison
        The `sysid.validate.Metrics` JSON of the group's models on these flights, or None.
    """

    wind_speed_m_s: float | None
    flights: list[str]
    roles: list[str]
    unseen: bool
    comparison: dict[str, Any] | None = None

    def to_json(self) -> dict[str, Any]:
        """The entry of ``groups.<group>.conditions``."""
        return {
            "wind_speed_m_s": self.wind_speed_m_s,
            "flights": list(self.flights),
            "roles": list(self.roles),
            "unseen": self.unseen,
            "comparison": self.comparison,
        }

    @classmethod
    def from_json(cls, record: Mapping[str, Any]) -> ConditionMetrics:
        """A condition's entry from its JSON.

        Parameters
        ----------
        record
            What `to_json` wrote.
        """
        return cls(
            wind_speed_m_s=record.get("wind_speed_m_s"),
            flights=list(record.get("flights", [])),
            roles=list(record.get("roles", [])),
            unseen=bool(record.get("unseen", False)),
            comparison=record.get("comparison"),
        )


@dataclass(frozen=True)
class GroupMetrics:
    """One fit group: its flights by role, its fits and its comparison table.

    Attributes
    ----------
    models_dir
        Where the group's model folders are.
    roles
        Split role (``train``, ``val``, ``test``) -> the group's flights in it.
    evaluated_on
        ``held-out`` when the group has validation or test flights, else ``train``.
    fit
        Family -> its fit report's JSON, or ``{"status", "error"}`` of a fit that did not run.
    comparison, comparison_files, comparison_excluded
        The `sysid.validate.Metrics` JSON of all the group's models on its held-out flights
        (None where not compared), the files compared, the flights left out (another step).
    conditions
        Per condition of the held-out flights (a pipeline with ``[conditions]``).
    """

    models_dir: str
    roles: dict[str, list[str]]
    evaluated_on: str
    fit: dict[str, dict[str, Any]]
    comparison: dict[str, Any] | None = None
    comparison_files: list[str] = field(default_factory=list)
    comparison_excluded: list[str] = field(default_factory=list)
    conditions: dict[str, ConditionMetrics] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """The entry of ``groups.<group>``: the roles as keys of their own."""
        return {
            "models_dir": self.models_dir,
            **{role: list(self.roles.get(role, [])) for role in SPLIT_GROUPS},
            "evaluated_on": self.evaluated_on,
            "fit": dict(self.fit),
            "comparison": self.comparison,
            "comparison_files": list(self.comparison_files),
            "comparison_excluded": list(self.comparison_excluded),
            "conditions": {name: c.to_json() for name, c in self.conditions.items()},
        }

    @classmethod
    def from_json(cls, record: Mapping[str, Any]) -> GroupMetrics:
        """A group's entry from its JSON.

        Parameters
        ----------
        record
            What `to_json` wrote.
        """
        conditions = record.get("conditions") or {}
        return cls(
            models_dir=str(record.get("models_dir", "")),
            roles={role: list(record.get(role, [])) for role in SPLIT_GROUPS},
            evaluated_on=str(record.get("evaluated_on", "train")),
            fit=dict(record.get("fit") or {}),
            comparison=record.get("comparison"),
            comparison_files=list(record.get("comparison_files", [])),
            comparison_excluded=list(record.get("comparison_excluded", [])),
            conditions={k: ConditionMetrics.from_json(v) for k, v in conditions.items()},
        )


@dataclass(frozen=True)
class LogMetrics:
    """One log of the batch: where it went, its conditions, its status and its metrics.

    Attributes
    ----------
    path, files
        The log, and the datasets ingest wrote of it.
    group, role
        Its fit group and split role (None where it has none).
    tags
        Its tags (fixed, from its name, from its metadata, its condition's wind speed).
    format, profile
        Its format and the profile that mapped it (None where ingest failed).
    conditions
        Its flight conditions (`sysid.batch.tasks.conditions`).
    status, error
        ``ok``, ``failed`` or ``skipped``, and why where not ok.
    metrics
        The `sysid.validate.Metrics` JSON of the group's models on this log, or None.
    """

    path: str
    files: list[str]
    group: str | None
    role: str | None
    tags: dict[str, Any]
    format: str | None
    profile: str | None
    conditions: dict[str, Any]
    status: str
    error: str | None = None
    metrics: dict[str, Any] | None = None

    def to_json(self) -> dict[str, Any]:
        """The entry of ``logs.<flight>`` (the keys are the attribute names)."""
        return dict(self.__dict__)

    @classmethod
    def from_json(cls, record: Mapping[str, Any]) -> LogMetrics:
        """A log's entry from its JSON.

        Parameters
        ----------
        record
            What `to_json` wrote.
        """
        return cls(
            path=str(record.get("path", "")),
            files=list(record.get("files", [])),
            group=record.get("group"),
            role=record.get("role"),
            tags=dict(record.get("tags") or {}),
            format=record.get("format"),
            profile=record.get("profile"),
            conditions=dict(record.get("conditions") or {}),
            status=str(record.get("status", "skipped")),
            error=record.get("error"),
            metrics=record.get("metrics"),
        )


@dataclass(frozen=True)
class BatchMetrics:
    """A batch run's ``metrics.json``.

    Attributes
    ----------
    pipeline, file
        The pipeline's name and its file.
    sysid_version
        The version of sysid that ran it.
    validate
        The pipeline's ``[validate]`` settings.
    groups
        Fit group -> its fits and comparison.
    logs
        Flight -> its log's entry.
    failures
        Failed step -> its error.
    warnings
        The run's warnings.
    """

    pipeline: str
    file: str
    sysid_version: str
    validate: dict[str, Any]
    groups: dict[str, GroupMetrics]
    logs: dict[str, LogMetrics]
    failures: dict[str, str | None] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        """The file's JSON, in the order the keys have always been written."""
        return {
            "pipeline": self.pipeline,
            "file": self.file,
            "sysid_version": self.sysid_version,
            "validate": dict(self.validate),
            "groups": {name: g.to_json() for name, g in self.groups.items()},
            "logs": {flight: log.to_json() for flight, log in self.logs.items()},
            "failures": dict(self.failures),
            "warnings": list(self.warnings),
        }

    @classmethod
    def from_json(cls, record: Mapping[str, Any]) -> BatchMetrics:
        """A batch run's metrics from the file's JSON.

        Parameters
        ----------
        record
            A batch ``metrics.json``, parsed.
        """
        return cls(
            pipeline=str(record.get("pipeline", "")),
            file=str(record.get("file", "")),
            sysid_version=str(record.get("sysid_version", "")),
            validate=dict(record.get("validate") or {}),
            groups={k: GroupMetrics.from_json(v) for k, v in (record.get("groups") or {}).items()},
            logs={k: LogMetrics.from_json(v) for k, v in (record.get("logs") or {}).items()},
            failures=dict(record.get("failures") or {}),
            warnings=list(record.get("warnings", [])),
        )
