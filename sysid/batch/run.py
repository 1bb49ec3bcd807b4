"""Running a pipeline: each stage's jobs through an executor and the cache, then the outputs.

`run_pipeline` loads the file, picks an executor (`sysid.batch.executors`) and runs the stages
in order: ingest, fit, validate (with the per-group comparison), then ``metrics.json``, the
results table (`sysid.batch.results`) and the report page (`sysid.batch.page`).
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from sysid import __version__
from sysid.batch.cache import CACHE_FILE, Cache, digest, write_json
from sysid.batch.config import (
    SPLIT_GROUPS,
    WIND_SPEED_TAG,
    Pipeline,
    SchedulerLostError,
    load_pipeline,
)
from sysid.batch.executors import (
    Executor,
    TaskOutcome,
    error_message,
    make_executor,
    result_of,
)
from sysid.batch.metrics import BatchMetrics, ConditionMetrics, GroupMetrics, LogMetrics
from sysid.batch.page import write_batch_report
from sysid.batch.plan import (
    FitGroup,
    Job,
    PlannedLog,
    Skip,
    assign_roles,
    condition_of,
    condition_step,
    fit_groups,
    held_out_conditions,
    log_tags,
    plan_fits,
    plan_ingest,
    plan_validation,
)
from sysid.batch.results import results_rows, write_results
from sysid.batch.steps import PipelineResult, StepId, StepResult
from sysid.batch.tasks import IngestedLog
from sysid.dataset import partition_path
from sysid.progress import ProgressEvent


class _Run:
    """One run of a pipeline: the step results so far, the warnings, the fit reports."""

    def __init__(
        self,
        pipeline: Pipeline,
        executor: Executor,
        progress: Callable[[ProgressEvent], None] | None,
    ) -> None:
        self.p = pipeline
        self.ex = executor
        self.progress = progress or (lambda _event: None)
        self.out = pipeline.output
        self.cache = Cache(self.out / CACHE_FILE)
        self.steps: dict[StepId, StepResult] = {}
        self.warnings: list[str] = []
        self.fits: dict[StepId, Any] = {}

    def run(self) -> PipelineResult:
        start = time.perf_counter()
        self.out.mkdir(parents=True, exist_ok=True)
        self.progress(self.ex.describe())
        try:
            logs = self._ingest()
            groups = self._fit([log for log in logs if log.info is not None])
            validated = self._validate(groups)
        except SchedulerLostError:
            self.cache.save(self.steps)  # what finished is skipped by the next run
            raise
        metrics = self._metrics(logs, groups, validated).to_json()
        metrics_path = self.out / "metrics.json"
        write_json(metrics, metrics_path)
        rows = results_rows(metrics)
        results_path = write_results(rows, self.out / "results")
        report_path = self._report(metrics, rows)
        self.cache.save(self.steps)
        return PipelineResult(
            name=self.p.name,
            output=self.out,
            steps={step.key: result for step, result in self.steps.items()},
            report_path=report_path,
            metrics_path=metrics_path,
            results_path=results_path,
            warnings=self.warnings,
            seconds=time.perf_counter() - start,
            report_horizon_s=self.p.report_horizon_s,
        )

    # -- stages

    def _ingest(self) -> list[PlannedLog]:
        data_dir = self.out / "data"
        data_dir.mkdir(exist_ok=True)  # before the tasks: they write into it concurrently
        logs, jobs = plan_ingest(self.p, data_dir, self.cache)
        done = self._stage("ingest", jobs)
        for log in logs:
            step = StepId.ingest(log.flight)
            # What crossed the process boundary, or the cache's copy of it: plain JSON.
            info = done.get(step)
            log.info = None if info is None else IngestedLog.from_json(info)
            log.error = self.steps[step].error
            log.tags = log_tags(log, self.p.conditions)
        _prune_data(data_dir, {log.flight for log in logs if log.info is not None})
        return logs

    def _fit(self, logs: list[PlannedLog]) -> dict[str, FitGroup]:
        self.warnings += assign_roles(self.p.split, logs, self.p.path.resolve().parent)
        groups = fit_groups(logs, self.out / "models")
        jobs, skips = plan_fits(self.p, groups)
        self._skip(skips)
        self.fits = self._stage("fit", jobs)
        _prune_models(self.out / "models", groups.values(), nested=len(groups) > 1)
        return groups

    def _validate(self, groups: Mapping[str, FitGroup]) -> dict[StepId, Any]:
        fit_hashes = {step: self.steps[step].hash for step in self.fits}
        jobs, skips = plan_validation(self.p, groups, fit_hashes)
        self._skip(skips)
        return self._stage("validate", jobs)

    def _stage(self, stage: str, jobs: Sequence[Job]) -> dict[StepId, Any]:
        """Run `jobs` in parallel, skipping those cached; step -> result of each success."""
        total, done = len(jobs), 0
        results: dict[StepId, Any] = {}
        pending: dict[Any, Job] = {}
        for job in jobs:
            cached = self.cache.hit(job.step, job.hash, job.outputs)
            if cached is not None:
                done += 1
                self.steps[job.step] = StepResult(job.step.key, stage, "cached", job.hash)
                results[job.step] = cached
                self.progress(ProgressEvent(stage, job.step.key, "cached", done, total))
                continue
            self.progress(ProgressEvent(stage, job.step.key, "start", done, total))
            pending[self.ex.submit(job.fn, *job.args)] = job
        for future in self.ex.as_completed(list(pending)):
            job = pending[future]
            outcome = result_of(future)
            done += 1
            self.steps[job.step] = self._finished(stage, job, outcome)
            if outcome.ok:
                results[job.step] = outcome.value
            self.progress(
                ProgressEvent(stage, job.step.key, self.steps[job.step].status, done, total)
            )
        if pending:
            sweep_staging(self.out)  # no task of the stage runs now; a lost one's leftovers go
        return results

    def _finished(self, stage: str, job: Job, outcome: TaskOutcome) -> StepResult:
        """The step result of a task's outcome, stored in the cache (a failure too)."""
        key, seconds = job.step.key, outcome.seconds
        if outcome.ok:
            self.cache.store(job.step, job.hash, outcome.value)
            return StepResult(key, stage, "ran", job.hash, None, seconds)
        self.cache.store(job.step, job.hash, {"error": outcome.error}, ok=False)
        return StepResult(key, stage, "failed", job.hash, outcome.error, seconds)

    def _skip(self, skips: Iterable[Skip]) -> None:
        for skip in skips:
            self.steps[skip.step] = StepResult(
                skip.step.key, skip.stage, "skipped", None, skip.reason
            )

    # -- outputs

    def _metrics(
        self,
        logs: Sequence[PlannedLog],
        groups: Mapping[str, FitGroup],
        validated: Mapping[StepId, Any],
    ) -> BatchMetrics:
        """``metrics.json``: the fits and comparison of each group, the metrics of each log."""
        group_metrics = {name: self._group_metrics(g, validated) for name, g in groups.items()}
        return BatchMetrics(
            pipeline=self.p.name,
            file=str(self.p.path),
            sysid_version=__version__,
            validate=dataclasses.asdict(self.p.validate),
            groups=group_metrics,
            logs={log.flight: self._log_metrics(log, validated) for log in logs},
            failures={s.name: s.error for s in self.steps.values() if s.status == "failed"},
            warnings=list(self.warnings),  # after the groups: they add to them
        )

    def _group_metrics(self, group: FitGroup, validated: Mapping[StepId, Any]) -> GroupMetrics:
        fit = {}
        for family in self.p.families:
            step_id = StepId.fit(group.name, family)
            step = self.steps.get(step_id)
            fit[family] = self.fits.get(step_id) or {
                "status": step.status if step else "skipped",
                "error": step.error if step else None,
            }
        compare = validated.get(StepId.compare(group.name)) or {}
        held_out = group.role("val") + group.role("test")
        if compare.get("excluded"):
            self.warnings.append(
                f"group {group.name}: {', '.join(compare['excluded'])} left out of the "
                "comparison table (another time step); set [ingest] rate_hz to resample every "
                "log alike"
            )
        conditions = {}
        if self.p.conditions.given:
            train = group.role("train")
            trained = {condition_of(self.p.conditions, log.tags, log.flight) for log in train}
            trained_speeds = {log.tags.get(WIND_SPEED_TAG) for log in train} - {None}
            for condition, logs in held_out_conditions(self.p, group).items():
                result = validated.get(condition_step(group.name, condition)) or {}
                speeds = {log.tags.get(WIND_SPEED_TAG) for log in logs} - {None}
                conditions[condition] = ConditionMetrics(
                    wind_speed_m_s=float(speeds.pop()) if len(speeds) == 1 else None,
                    flights=[log.flight for log in logs],
                    roles=sorted({str(log.role) for log in logs}),
                    # neither the condition nor its wind speed is among the training flights'
                    unseen=condition not in trained
                    and not any(log.tags.get(WIND_SPEED_TAG) in trained_speeds for log in logs),
                    comparison=result.get("metrics"),
                )
        return GroupMetrics(
            models_dir=str(group.base),
            roles={role: [log.flight for log in group.role(role)] for role in SPLIT_GROUPS},
            evaluated_on="held-out" if held_out else "train",
            fit=fit,
            comparison=compare.get("metrics"),
            comparison_files=compare.get("files", []),
            comparison_excluded=compare.get("excluded", []),
            conditions=conditions,
        )

    def _log_status(self, log: PlannedLog) -> tuple[str, str | None]:
        """A log's status and error: its ingest's failure first, then its validation's."""
        ingest = self.steps[StepId.ingest(log.flight)]
        step = self.steps.get(StepId.validate(log.flight))
        if ingest.status == "failed":
            return "failed", f"ingest: {ingest.error}"
        if step is None or step.status == "skipped":
            return "skipped", step.error if step else "not validated"
        if step.status == "failed":
            return "failed", f"validate: {step.error}"
        return "ok", None

    def _log_metrics(self, log: PlannedLog, validated: Mapping[StepId, Any]) -> LogMetrics:
        status, error = self._log_status(log)
        info = log.info
        return LogMetrics(
            path=str(log.path),
            files=info.files if info else [],
            group=log.fit_group,
            role=log.role,
            tags=log.tags,
            format=info.format if info else None,
            profile=info.profile if info else None,
            conditions=info.conditions if info else {},
            status=status,
            error=error,
            metrics=validated.get(StepId.validate(log.flight)),
        )

    def _report_hash(self) -> str:
        return digest(
            {
                "step": "report",
                "title": self.p.report_title,
                "path": str(self.p.report_path),
                "steps": {
                    s.name: (s.hash, s.error if s.status in ("failed", "skipped") else None)
                    for s in self.steps.values()
                },
                "version": __version__,
            }
        )

    def _report(self, metrics: dict[str, Any], rows: list[dict[str, Any]]) -> Path | None:
        step, path = StepId.report(), self.p.report_path
        hashed = self._report_hash()
        if self.cache.hit(step, hashed, [path]) is not None:
            self.steps[step] = StepResult(step.key, "report", "cached", hashed)
            self.progress(ProgressEvent("report", step.key, "cached", 1, 1))
            return path
        self.progress(ProgressEvent("report", step.key, "start", 0, 1))
        t0 = time.perf_counter()
        try:
            write_batch_report(self.p, metrics, rows, path)
        except Exception as err:  # noqa: BLE001 - the batch's other outputs stand
            self.steps[step] = StepResult(step.key, "report", "failed", hashed, error_message(err))
            self.progress(ProgressEvent("report", step.key, "failed", 1, 1))
            return None
        seconds = time.perf_counter() - t0
        self.steps[step] = StepResult(step.key, "report", "ran", hashed, None, seconds)
        self.cache.store(step, hashed, {"path": str(path)})
        self.progress(ProgressEvent("report", step.key, "ran", 1, 1))
        return path


def sweep_staging(out: Path) -> list[Path]:
    """Remove the staging files and folders that lost tasks left under `out`.

    `sysid.atomic` builds an output under a hidden temporary name (``.<name>.<random>.tmp``,
    and ``.<name>.old`` while a folder is swapped) and renames it into place; a worker killed
    in between leaves that name behind. Call it only while no task writes under `out`.

    Parameters
    ----------
    out
        The pipeline's output folder.

    Returns
    -------
    list of Path
        What was removed.
    """
    found = sorted(p for p in out.rglob(".*") if p.name.endswith((".tmp", ".old")))
    removed: list[Path] = []
    for path in found:
        if any(parent in removed for parent in path.parents):
            continue  # inside a folder already removed
        if path.is_dir():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)
        removed.append(path)
    return removed


def _prune_data(data_dir: Path, keep: set[str]) -> None:
    """Remove datasets of flights no longer in the pipeline (or whose ingest failed)."""
    folders = {partition_path({"flight": f}).parent.parent.name for f in keep}
    for old in data_dir.glob("vehicle=*/flight=*"):
        if old.name not in folders:
            shutil.rmtree(old, ignore_errors=True)
    for vehicle in data_dir.glob("vehicle=*"):
        if vehicle.is_dir() and not any(vehicle.iterdir()):
            vehicle.rmdir()


def _prune_models(models: Path, groups: Iterable[FitGroup], nested: bool) -> None:
    """Remove model folders of families or groups no longer in the pipeline."""
    groups = list(groups)
    if not models.is_dir():
        return
    wanted = {folder for g in groups for folder in g.families.values()}
    bases = {g.base for g in groups} if nested else set()
    for child in [c for c in models.iterdir() if c.is_dir()]:
        if child in bases:
            for sub in [s for s in child.iterdir() if s.is_dir() and s not in wanted]:
                shutil.rmtree(sub, ignore_errors=True)
        elif child not in wanted:
            shutil.rmtree(child, ignore_errors=True)


def run_pipeline(
    path: str | os.PathLike[str],
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: Callable[[ProgressEvent], None] | None = None,
    output: str | os.PathLike[str] | None = None,
) -> PipelineResult:
    """Run a pipeline file: ingest, fit, validate and report (`sysid.batch`).

    Parameters
    ----------
    path
        The pipeline file (TOML).
    scheduler
        Address of a dask.distributed scheduler (``tcp://host:8786``); default the environment
        variable ``DASK_SCHEDULER_ADDRESS``, else local processes.
    workers
        Local worker processes (default: the cores available); ignored with a scheduler.
    progress
        Called with a `ProgressEvent` as each step starts and ends (the CLI's progress bars).
    output
        Output folder instead of the file's ``[pipeline] output`` (the report then goes to
        ``<output>/report.html``).

    Returns
    -------
    PipelineResult
        Every step's status; ``ok`` is False when a log, fit or validation failed.

    Raises
    ------
    PipelineError
        A malformed pipeline file, a glob that matches nothing, or an unreachable scheduler
        (within a few seconds).
    WorkerVersionError
        A scheduler whose workers run another sysid version (checked at connect time).
    SchedulerLostError
        The scheduler went away mid-run; the finished steps are cached for the next run.
    """
    pipeline = load_pipeline(path)
    if output is not None:
        pipeline = pipeline.with_output(output)
    executor = make_executor(scheduler, workers)
    try:
        return _Run(pipeline, executor, progress).run()
    finally:
        executor.close()
