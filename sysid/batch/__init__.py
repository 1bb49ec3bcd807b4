"""Batch runs over many logs: ingest, fit, validate and report, locally or on a Dask cluster.

A pipeline file (TOML) names the logs and the settings of every stage; `run_pipeline` runs it::

    [pipeline]
    name = "nanobench"
    output = "../reports/nanobench"        # folder of every output, relative to this file

    [[logs]]                               # one table per group of logs; repeatable
    glob = "../../shared/data/nanobench/*.csv"   # relative to this file; `**` recurses
    profile = "nanobench"                  # or mapping = "my-mapping.toml"; vehicle = NAME|FILE
    tags = { lab = "vicon" }               # fixed tags of these logs
    tag_pattern = "^B\\d+_(?P<trajectory>[a-z0-9_]+?)(?:_(?P<speed>slow|medium|fast))?_rep\\d+$"
    tags_from_meta = ["vehicle"]           # dataset metadata keys ("source.format" for nesting)

    [ingest]                               # any field of sysid.ingest.IngestOptions
    deriv = "savgol"                       # rate_hz, deriv_options, keep_ground, controls, ...

    [split]                                # as a split file of sysid/fit.py: globs over flights
    train = ["B2_*", "B3_*"]
    val = ["B5_*"]
    # or by tag values:  by = "speed"; train = ["slow", "fast"]; val = ["medium"]
    # or a split file:   file = "nanobench-split.toml"
    # no [split]: every flight trains and the scores are on the training flights

    [models]
    families = "all"                       # or ["linear", "greybox"]
    [models.params.nn-deep]                # constructor arguments per family
    max_epochs = 50

    [validate]
    horizon_s = 1.0                        # rollout horizon (s)
    integrator = "rk4"                     # euler | rk4
    scp_steps = 0                          # trajectory-optimisation window (0: no SCP)
    scp_every = 0                          # one SCP window every this many samples
    solver = "qp"                          # SCP subproblem solver: qp or slsqp (the reference)

    [report]
    title = "NanoBench"
    path = "../reports/nanobench.html"     # default: <output>/report.html

Every key is checked: an unknown one is an error naming it and the allowed ones, and a log glob
that matches nothing is an error naming the glob.

Stages and tasks
    ``ingest``: one task per log, writing ``<output>/data/`` (partitioned Parquet, as
    ``sysid ingest`` writes a folder). ``fit``: the flights are grouped by vehicle and control
    kind (a model is fitted to one vehicle), split into train/val/test, and each model family of
    each group is one task, writing ``<output>/models/<family>/`` (``models/<group>/<family>/``
    when the logs hold several groups). ``validate``: one task per log, every model of the
    log's group on that log's datasets. ``report``: one comparison report across the logs.
    ``<output>/metrics.json`` gathers the fits and the per-log metrics; ``<output>/results/`` is a
    Parquet dataset (hive-partitioned by flight) with one row per (log, model): flight, tags,
    conditions, one-step RMSE, rollout errors at 0.1, 0.5 and 1 s, status and error.

Executors
    Local processes by default (``workers`` of them, one torch thread each); with ``scheduler``
    (or the environment variable ``DASK_SCHEDULER_ADDRESS``) the tasks go to an existing
    dask.distributed cluster, whose workers must see the logs and the output folder at the same
    paths (a shared file system).

Caching
    Each step's hash (SHA-256 of its input logs or upstream hashes, the relevant settings and the
    sysid version) is stored in ``<output>/.sysid-cache.json`` with the step's result, keyed by
    its `StepId` key; a re-run skips a step whose hash is unchanged and whose outputs still exist.

Failures
    A log that fails to ingest or validate, or a family that fails to fit, is recorded (status
    ``"failed"`` with its error, in the results table and the report) and the batch finishes the
    rest; `PipelineResult.ok` is then False and ``sysid batch`` exits 1.

Modules
    `config` (the file), `steps` (step identities and results), `plan` (jobs, hashes, skips),
    `cache`, `demo` (`run_demo`, the bundled demo pipeline), `executors` (and `TaskOutcome`,
    what a task came to), `tasks` (what the workers run; `IngestedLog`, the ingest task's
    result), `run` (the stages), `metrics` (the typed ``metrics.json``: `BatchMetrics`),
    `results` (the results table) and `page` (the report page).
"""

from __future__ import annotations

from sysid.batch.cache import CACHE_FILE
from sysid.batch.config import (
    LogGroup,
    Pipeline,
    PipelineError,
    SchedulerLostError,
    SplitSpec,
    ValidateSettings,
    WorkerVersionError,
    load_pipeline,
)
from sysid.batch.demo import run_demo
from sysid.batch.executors import TaskOutcome
from sysid.batch.metrics import BatchMetrics, ConditionMetrics, GroupMetrics, LogMetrics
from sysid.batch.results import read_results, results_rows, write_results
from sysid.batch.run import run_pipeline
from sysid.batch.steps import PipelineResult, StepId, StepResult
from sysid.batch.tasks import IngestedLog
from sysid.progress import ProgressEvent

__all__ = [
    "CACHE_FILE",
    "BatchMetrics",
    "ConditionMetrics",
    "GroupMetrics",
    "IngestedLog",
    "LogGroup",
    "LogMetrics",
    "Pipeline",
    "PipelineError",
    "PipelineResult",
    "ProgressEvent",
    "SchedulerLostError",
    "SplitSpec",
    "StepId",
    "StepResult",
    "TaskOutcome",
    "ValidateSettings",
    "WorkerVersionError",
    "load_pipeline",
    "read_results",
    "results_rows",
    "run_demo",
    "run_pipeline",
    "write_results",
]
