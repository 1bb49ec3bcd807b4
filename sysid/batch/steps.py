"""Step identities and what each step, and a whole run, report.

A step is one unit of cached work: ``ingest:<flight>``, ``fit:<group>/<family>``,
``validate:<flight>``, ``compare:<group>`` and ``report``. `StepId` is the only place that
builds or parses those strings; they are the keys of ``.sysid-cache.json`` and of
`PipelineResult.steps`, so their spelling is part of the on-disk format (ARCHITECTURE.md).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

STEP_KINDS = ("ingest", "fit", "validate", "compare", "report")


@dataclass(frozen=True, order=True)
class StepId:
    """One step: its kind and, for all but the report, what it is of.

    Attributes
    ----------
    kind
        ``ingest``, ``fit``, ``validate``, ``compare`` or ``report``. A ``compare`` step runs
        in the ``validate`` stage of the progress events.
    name
        The flight (ingest, validate), ``<group>/<family>`` (fit), the fit group (compare), or
        ``""`` (report).
    """

    kind: str
    name: str = ""

    def __post_init__(self) -> None:
        if self.kind not in STEP_KINDS:
            raise ValueError(f"unknown step kind {self.kind!r}; one of {', '.join(STEP_KINDS)}")

    @classmethod
    def ingest(cls, flight: str) -> StepId:
        """The step that ingests one log.

        Parameters
        ----------
        flight
            The flight name (the log's stem).
        """
        return cls("ingest", flight)

    @classmethod
    def fit(cls, group: str, family: str) -> StepId:
        """The step that fits one family on one group.

        Parameters
        ----------
        group
            The fit group.
        family
            The model family fitted.
        """
        return cls("fit", f"{group}/{family}")

    @classmethod
    def validate(cls, flight: str) -> StepId:
        """The step that validates a group's models on one flight.

        Parameters
        ----------
        flight
            The held-out flight validated.
        """
        return cls("validate", flight)

    @classmethod
    def compare(cls, group: str) -> StepId:
        """The step that compares a group's models.

        Parameters
        ----------
        group
            The fit group whose models are compared on its held-out flights.
        """
        return cls("compare", group)

    @classmethod
    def report(cls) -> StepId:
        return cls("report")

    @property
    def key(self) -> str:
        """The step's string, ``<kind>:<name>`` or ``report`` (cache and result keys)."""
        return f"{self.kind}:{self.name}" if self.name else self.kind

    @classmethod
    def parse(cls, key: str) -> StepId:
        """The `StepId` whose `key` is `key` (the kind never holds a colon; a name may).

        Parameters
        ----------
        key
            A cache key as `key` writes it, ``kind:name`` (``report`` alone).
        """
        kind, _, name = key.partition(":")
        return cls(kind, name)

    def __str__(self) -> str:
        return self.key


@dataclass
class StepResult:
    """One step: ``ingest:<flight>``, ``fit:<group>/<family>``, ``validate:<flight>``, ``report``.

    ``name`` is the step's `StepId.key`. ``status`` is ``"ran"``, ``"cached"`` (hash unchanged,
    outputs kept), ``"failed"`` (with ``error``) or ``"skipped"`` (an input failed, or the
    family does not take the data). ``seconds`` is the task's wall time (s).

    Attributes
    ----------
    name
        The step's `StepId.key`, e.g. ``fit:<group>/<family>``.
    stage
        The stage it ran in: ``ingest``, ``fit``, ``validate`` (also the ``compare`` steps) or
        ``report``.
    status
        ``"ran"``, ``"cached"``, ``"failed"`` or ``"skipped"``.
    hash
        The step's cache hash (SHA-256 hex of its inputs, settings and the sysid version), or
        None when it was not computed (skipped steps).
    error
        The error message of a failed or skipped step, else None.
    seconds
        Wall time of the task (s); 0 for a cached or skipped step.
    """

    name: str
    stage: str
    status: str
    hash: str | None = None
    error: str | None = None
    seconds: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass
class PipelineResult:
    """What `run_pipeline` did and wrote; ``steps`` is keyed by `StepId.key`.

    Attributes
    ----------
    name
        The pipeline's name (`Pipeline.name`).
    output
        Folder of every output.
    steps
        Every step's result, keyed by `StepId.key`.
    report_path
        The report page written, or None when the report step failed.
    metrics_path
        ``<output>/metrics.json``.
    results_path
        ``<output>/results/``, the results table (`write_results`).
    warnings
        Warnings of the run (split patterns that match no flight, flights left out).
    seconds
        Wall time of the whole run (s).
    report_horizon_s
        The report's primary-metric horizon (``[report] horizon_s``), for `batch_verdict`.
    """

    name: str
    output: Path
    steps: dict[str, StepResult]
    report_path: Path | None
    metrics_path: Path
    results_path: Path
    warnings: list[str] = field(default_factory=list)
    seconds: float = 0.0
    report_horizon_s: float = 0.5

    @property
    def ok(self) -> bool:
        """No step failed (the CLI exits 1 otherwise)."""
        return not self.failures

    @property
    def failures(self) -> dict[str, str]:
        return {k: s.error or "failed" for k, s in self.steps.items() if s.status == "failed"}

    def status(self, stage: str | None = None) -> dict[str, str]:
        """Step name -> status, for one stage or all.

        Parameters
        ----------
        stage
            ``ingest``, ``fit``, ``validate`` or ``report``; None for every step.
        """
        return {k: s.status for k, s in self.steps.items() if stage in (None, s.stage)}

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "output": str(self.output),
            "ok": self.ok,
            "steps": {k: s.to_dict() for k, s in self.steps.items()},
            "report": str(self.report_path) if self.report_path else None,
            "metrics": str(self.metrics_path),
            "results": str(self.results_path),
            "warnings": self.warnings,
            "seconds": self.seconds,
        }
