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

    [ingest]                               # any field of sysid.ingest.run.IngestOptions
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
    sysid version) is stored in ``<output>/.sysid-cache.json`` with the step's result; a re-run
    skips a step whose hash is unchanged and whose outputs still exist.

Failures
    A log that fails to ingest or validate, or a family that fails to fit, is recorded (status
    ``"failed"`` with its error, in the results table and the report) and the batch finishes the
    rest; `PipelineResult.ok` is then False and ``sysid batch`` exits 1.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import glob
import hashlib
import html
import inspect
import json
import os
import re
import shutil
import time
import traceback
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures import as_completed as _futures_as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from sysid import __version__
from sysid.atomic import atomic_write_text
from sysid.dataset import flight_name, partition_path
from sysid.errors import SysidError
from sysid.ingest_log import SIDECAR_SUFFIX, IngestOptions
from sysid.tomlfile import read_toml

CACHE_FILE = ".sysid-cache.json"
SCHEDULER_ENV = "DASK_SCHEDULER_ADDRESS"
CONNECT_TIMEOUT_S = 5.0
ROLLOUT_HORIZONS_S = (0.1, 0.5, 1.0)
ROLLOUT_GROUPS = ("pos_err_m", "vel_err_m_s", "att_err_rad", "rate_err_rad_s")
SPLIT_GROUPS = ("train", "val", "test")
NETWORK_FAMILIES = ("nn-bansal", "nn-deep", "hybrid")
THREAD_ENV_VARS = (
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "NUMEXPR_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
)

_TABLE_KEYS: dict[str, tuple[str, ...]] = {
    "": ("pipeline", "logs", "ingest", "split", "models", "validate", "report"),
    "pipeline": ("name", "output"),
    "logs": ("glob", "profile", "mapping", "vehicle", "tags", "tag_pattern", "tags_from_meta"),
    "ingest": tuple(f.name for f in dataclasses.fields(IngestOptions)),
    "split": ("train", "val", "test", "by", "file"),
    "models": ("families", "params"),
    "validate": ("horizon_s", "integrator", "scp_steps", "scp_every"),
    "report": ("title", "path"),
}
_INGEST_PATH_KEYS = ("mapping", "msg_dir")
INTEGRATORS = ("euler", "rk4")


class PipelineError(SysidError, ValueError):
    """A pipeline file is malformed, names logs that do not exist, or a scheduler is unreachable."""


# -- the pipeline file ----------------------------------------------------------------------


@dataclass(frozen=True)
class LogGroup:
    """One ``[[logs]]`` table: the files its glob matched and how to ingest and tag them."""

    glob: str
    paths: tuple[Path, ...]
    profile: str | None = None
    mapping: Path | None = None
    vehicle: str | None = None
    tags: dict[str, Any] = field(default_factory=dict)
    tag_pattern: str | None = None
    tags_from_meta: tuple[str, ...] = ()


@dataclass(frozen=True)
class SplitSpec:
    """``[split]``: globs over flight names (``by=None``) or over the values of tag ``by``."""

    train: tuple[str, ...] = ()
    val: tuple[str, ...] = ()
    test: tuple[str, ...] = ()
    by: str | None = None
    file: Path | None = None

    @property
    def given(self) -> bool:
        return bool(self.train or self.val or self.test)


@dataclass(frozen=True)
class ValidateSettings:
    horizon_s: float = 1.0
    integrator: str = "rk4"
    scp_steps: int = 0
    scp_every: int = 0


@dataclass(frozen=True)
class Pipeline:
    """A parsed pipeline file (module docstring); paths are resolved against its folder."""

    path: Path
    name: str
    output: Path
    logs: tuple[LogGroup, ...]
    ingest: dict[str, Any]
    split: SplitSpec
    families: tuple[str, ...]
    params: dict[str, dict[str, Any]]
    validate: ValidateSettings
    report_title: str
    report_path: Path
    raw: dict[str, Any]

    def log_paths(self) -> list[Path]:
        return [p for group in self.logs for p in group.paths]


def _check_keys(table: Mapping[str, Any], kind: str, where: str, path: Path) -> None:
    allowed = _TABLE_KEYS[kind]
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise PipelineError(
            f"{path}: unknown key{'s' if len(unknown) > 1 else ''} "
            f"{', '.join(repr(k) for k in unknown)} in {where}; allowed keys are "
            f"{', '.join(allowed)}"
        )


def _table(raw: Mapping[str, Any], key: str, path: Path) -> dict[str, Any]:
    value = raw.get(key, {})
    if not isinstance(value, dict):
        raise PipelineError(f"{path}: [{key}] must be a table, not {type(value).__name__}")
    _check_keys(value, key, f"[{key}]", path)
    return value


def _expect(value: Any, types: type | tuple[type, ...], where: str, what: str, path: Path) -> Any:
    if isinstance(value, bool) and bool not in (types if isinstance(types, tuple) else (types,)):
        raise PipelineError(f"{path}: {where} must be {what}, not {value!r}")
    if not isinstance(value, types):
        raise PipelineError(f"{path}: {where} must be {what}, not {value!r}")
    return value


def _strings(value: Any, where: str, path: Path) -> tuple[str, ...]:
    if isinstance(value, str):
        return (value,)
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise PipelineError(f"{path}: {where} must be a string or a list of strings")
    return tuple(value)


def _resolve(base: Path, value: str) -> Path:
    p = Path(os.path.expanduser(value))
    return Path(os.path.normpath(p if p.is_absolute() else base / p))


def _glob(base: Path, pattern: str) -> list[Path]:
    full = pattern if os.path.isabs(pattern) else str(base / pattern)
    hits = sorted({Path(h) for h in glob.glob(os.path.expanduser(full), recursive=True)})
    return [h for h in hits if not h.name.endswith(SIDECAR_SUFFIX)]


def load_pipeline(path: str | os.PathLike[str]) -> Pipeline:
    """Read and check a pipeline file (module docstring).

    Raises
    ------
    PipelineError
        The file is missing or not TOML, a key is unknown (the message names it and the allowed
        ones), a value has the wrong type, a glob matches no file, two logs share a flight name,
        or a family or hyperparameter is unknown.
    """
    from sysid.models import ALL_MODELS

    path = Path(path)
    raw = read_toml(path, PipelineError, "pipeline file")
    base = path.resolve().parent
    _check_keys(raw, "", "the top level", path)

    head = _table(raw, "pipeline", path)
    name = _expect(head.get("name", path.stem), str, "pipeline.name", "a string", path)
    output = _resolve(
        base,
        _expect(
            head.get("output", f"{path.stem}-output"), str, "pipeline.output", "a folder", path
        ),
    )

    ingest = dict(_table(raw, "ingest", path))
    defaults = IngestOptions()
    for key, value in ingest.items():
        default = getattr(defaults, key)
        if key in ("deriv_options",):
            _expect(value, dict, f"ingest.{key}", "a table", path)
        elif isinstance(default, bool):
            _expect(value, bool, f"ingest.{key}", "true or false", path)
        elif key in ("rate_hz", "start_s", "end_s"):
            ingest[key] = float(_expect(value, (int, float), f"ingest.{key}", "a number", path))
        else:
            _expect(value, str, f"ingest.{key}", "a string", path)
        if key in _INGEST_PATH_KEYS:
            ingest[key] = str(_resolve(base, value))
        if key == "vehicle" and value.endswith(".toml"):
            ingest[key] = str(_resolve(base, value))

    entries = raw.get("logs")
    if not isinstance(entries, list) or not entries:
        raise PipelineError(
            f'{path}: no [[logs]] table; add one or more, each with glob = "path/*.ulg"'
        )
    logs = []
    for i, entry in enumerate(entries):
        where = f"[[logs]] #{i + 1}"
        if not isinstance(entry, dict):
            raise PipelineError(f"{path}: {where} must be a table")
        _check_keys(entry, "logs", where, path)
        pattern = _expect(entry.get("glob"), str, f"{where}.glob", "a glob (string)", path)
        paths = _glob(base, pattern)
        if not paths:
            raise PipelineError(
                f"{path}: {where}: glob {pattern!r} matches no file (relative to {base}); "
                "check the path, which is relative to the pipeline file"
            )
        if "profile" in entry and "mapping" in entry:
            raise PipelineError(f"{path}: {where} gives both profile and mapping; give one")
        profile = entry.get("profile")
        if profile is not None:
            _expect(profile, str, f"{where}.profile", "a profile name", path)
        mapping = entry.get("mapping")
        if mapping is not None:
            mapping = _resolve(base, _expect(mapping, str, f"{where}.mapping", "a file", path))
        vehicle = entry.get("vehicle")
        if vehicle is not None:
            _expect(vehicle, str, f"{where}.vehicle", "a vehicle name or file", path)
            if vehicle.endswith(".toml"):
                vehicle = str(_resolve(base, vehicle))
        tags = _expect(entry.get("tags", {}), dict, f"{where}.tags", "a table", path)
        for key, value in tags.items():
            _expect(value, (str, int, float, bool), f"{where}.tags.{key}", "a scalar", path)
        tag_pattern = entry.get("tag_pattern")
        if tag_pattern is not None:
            _expect(tag_pattern, str, f"{where}.tag_pattern", "a regular expression", path)
            try:
                compiled = re.compile(tag_pattern)
            except re.error as err:
                raise PipelineError(f"{path}: {where}.tag_pattern: {err}") from err
            if not compiled.groupindex:
                raise PipelineError(
                    f"{path}: {where}.tag_pattern has no named group; write "
                    "(?P<tag>...) for each tag"
                )
        from_meta = _strings(entry.get("tags_from_meta", []), f"{where}.tags_from_meta", path)
        logs.append(
            LogGroup(
                pattern,
                tuple(paths),
                profile,
                mapping,
                vehicle,
                dict(tags),
                tag_pattern,
                from_meta,
            )  # fmt: skip
        )
    seen: dict[str, Path] = {}
    for group in logs:
        for p in group.paths:
            flight = flight_name(p)
            if flight in seen and seen[flight] != p:
                raise PipelineError(
                    f"{path}: logs {seen[flight]} and {p} have the same flight name {flight!r}; "
                    "flights are named after their files, so rename one"
                )
            seen[flight] = p

    split_raw = _table(raw, "split", path)
    groups = {g: _strings(split_raw.get(g, []), f"split.{g}", path) for g in SPLIT_GROUPS}
    by = split_raw.get("by")
    if by is not None:
        _expect(by, str, "split.by", "a tag name", path)
    split_file = split_raw.get("file")
    if split_file is not None:
        _expect(split_file, str, "split.file", "a split file", path)
        if any(groups.values()) or by is not None:
            raise PipelineError(
                f"{path}: [split] gives a file and also train/val/test or by; give one of them"
            )
        from sysid.fit import read_split

        file_path = _resolve(base, split_file)
        read = read_split(file_path)
        split = SplitSpec(read.train, read.val, read.test, None, file_path)
    else:
        if by is not None and not groups["train"]:
            raise PipelineError(f"{path}: [split] by = {by!r} needs train = [tag values]")
        if split_raw and not groups["train"]:
            raise PipelineError(f"{path}: [split] needs train = [...] (flight names or globs)")
        split = SplitSpec(groups["train"], groups["val"], groups["test"], by)

    models_raw = _table(raw, "models", path)
    families_raw = models_raw.get("families", "all")
    if families_raw == "all":
        families = tuple(ALL_MODELS)
    else:
        families = _strings(families_raw, "models.families", path)
    unknown = [f for f in families if f not in ALL_MODELS]
    if unknown or not families:
        raise PipelineError(
            f"{path}: models.families: unknown family {', '.join(unknown) or '(none)'}; use "
            f'"all" or some of {", ".join(ALL_MODELS)}'
        )
    params_raw = _expect(models_raw.get("params", {}), dict, "models.params", "a table", path)
    params: dict[str, dict[str, Any]] = {}
    for family, table in params_raw.items():
        if family not in ALL_MODELS:
            raise PipelineError(
                f"{path}: unknown key {family!r} in [models.params]; allowed keys are "
                f"{', '.join(ALL_MODELS)}"
            )
        _expect(table, dict, f"models.params.{family}", "a table", path)
        allowed = [
            p for p in inspect.signature(ALL_MODELS[family].__init__).parameters if p != "self"
        ]
        _check_keys_list(table, allowed, f"[models.params.{family}]", path)
        params[family] = dict(table)

    val_raw = _table(raw, "validate", path)

    def number(key: str, default: Any, types: Any, what: str) -> Any:
        return _expect(val_raw.get(key, default), types, f"validate.{key}", what, path)

    settings = ValidateSettings(
        horizon_s=float(number("horizon_s", 1.0, (int, float), "a number")),
        integrator=number("integrator", "rk4", str, "a string"),
        scp_steps=number("scp_steps", 0, int, "an integer"),
        scp_every=number("scp_every", 0, int, "an integer"),
    )
    if settings.horizon_s <= 0:
        raise PipelineError(f"{path}: validate.horizon_s must be positive")
    if settings.integrator not in INTEGRATORS:
        raise PipelineError(
            f"{path}: validate.integrator {settings.integrator!r}; use one of "
            f"{', '.join(INTEGRATORS)}"
        )
    if settings.scp_steps < 0 or settings.scp_every < 0:
        raise PipelineError(f"{path}: validate.scp_steps and scp_every must be >= 0")

    report_raw = _table(raw, "report", path)
    title = _expect(report_raw.get("title", name), str, "report.title", "a string", path)
    report_path = (
        _resolve(base, _expect(report_raw["path"], str, "report.path", "a file", path))
        if "path" in report_raw
        else output / "report.html"
    )
    return Pipeline(
        path=path,
        name=name,
        output=output,
        logs=tuple(logs),
        ingest=ingest,
        split=split,
        families=families,
        params=params,
        validate=settings,
        report_title=title,
        report_path=report_path,
        raw=raw,
    )


def _check_keys_list(table: Mapping[str, Any], allowed: Sequence[str], where: str, path: Path):
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise PipelineError(
            f"{path}: unknown key{'s' if len(unknown) > 1 else ''} "
            f"{', '.join(repr(k) for k in unknown)} in {where}; allowed keys are "
            f"{', '.join(allowed)}"
        )


# -- results --------------------------------------------------------------------------------


class ProgressEvent(NamedTuple):
    """One step of a stage started, finished, was cached or failed.

    ``done`` of ``total`` steps of ``stage`` (``ingest``, ``fit``, ``validate``, ``report``)
    are finished after this event; ``status`` is ``"start"``, ``"ran"``, ``"cached"`` or
    ``"failed"``.
    """

    stage: str
    item: str
    status: str
    done: int
    total: int


@dataclass
class StepResult:
    """One step: ``ingest:<flight>``, ``fit:<group>/<family>``, ``validate:<flight>``, ``report``.

    ``status`` is ``"ran"``, ``"cached"`` (hash unchanged, outputs kept), ``"failed"`` (with
    ``error``) or ``"skipped"`` (an input failed, or the family does not take the data).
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
    """What `run_pipeline` did and wrote."""

    name: str
    output: Path
    steps: dict[str, StepResult]
    report_path: Path | None
    metrics_path: Path
    results_path: Path
    warnings: list[str] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        """No step failed (the CLI exits 1 otherwise)."""
        return not self.failures

    @property
    def failures(self) -> dict[str, str]:
        return {k: s.error or "failed" for k, s in self.steps.items() if s.status == "failed"}

    def status(self, stage: str | None = None) -> dict[str, str]:
        """Step name -> status, for one stage or all."""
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


# -- hashing and the cache ------------------------------------------------------------------


def _digest(obj: Any) -> str:
    text = json.dumps(obj, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def _file_sha(path: Path | str | None) -> str | None:
    from sysid.dataset import sha256_path

    if path is None:
        return None
    p = Path(path)
    return sha256_path(p) if p.exists() else None


def _jsonable(obj: Any) -> Any:
    return json.loads(json.dumps(obj, default=_json_default))


def _json_default(obj: Any) -> Any:
    try:
        import numpy as np

        if isinstance(obj, np.generic):
            return obj.item()
        if isinstance(obj, np.ndarray):
            return obj.tolist()
    except ImportError:  # pragma: no cover - numpy is a dependency
        pass
    if isinstance(obj, Path):
        return str(obj)
    return str(obj)


class _Cache:
    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            data = json.loads(path.read_text())
            ok = isinstance(data, dict) and data.get("sysid_version") == __version__
            self.steps: dict[str, Any] = data.get("steps", {}) if ok else {}
        except (OSError, ValueError):
            self.steps = {}

    def hit(self, name: str, digest: str, outputs: Iterable[Path] = ()) -> dict[str, Any] | None:
        entry = self.steps.get(name)
        if not entry or entry.get("hash") != digest or entry.get("status") != "ok":
            return None
        if not all(Path(p).exists() for p in outputs):
            return None
        return entry.get("result")

    def store(self, name: str, digest: str, result: Any, ok: bool = True) -> None:
        self.steps[name] = {"hash": digest, "status": "ok" if ok else "failed", "result": result}

    def save(self, keep: Iterable[str]) -> None:
        keep = set(keep)
        data = {
            "sysid_version": __version__,
            "steps": {k: v for k, v in self.steps.items() if k in keep},
        }
        atomic_write_text(
            self.path, json.dumps(data, indent=1, sort_keys=True, default=_json_default)
        )


# -- executors ------------------------------------------------------------------------------


def _limit_threads() -> None:
    """One thread per worker for torch and the BLAS libraries: the workers are the parallelism."""
    for var in THREAD_ENV_VARS:
        os.environ[var] = "1"
    try:  # BLAS already loaded (a Dask worker): limit it in place where threadpoolctl is there
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except ImportError:
        pass
    import torch

    if torch.get_num_threads() != 1:
        torch.set_num_threads(1)


def _worker_init() -> None:
    for var in THREAD_ENV_VARS:
        os.environ[var] = "1"
    _limit_threads()


def _guarded(fn: Callable[..., Any], *args: Any) -> dict[str, Any]:
    """Run a task; its failure becomes a value, so one bad log never stops the batch."""
    _limit_threads()
    start = time.perf_counter()
    try:
        value = fn(*args)
    except Exception as err:  # noqa: BLE001 - recorded per task, the batch goes on
        message = f"{err}" if isinstance(err, SysidError) else f"{type(err).__name__}: {err}"
        return {
            "ok": False,
            "error": message,
            "traceback": traceback.format_exc(limit=8),
            "seconds": time.perf_counter() - start,
        }
    return {"ok": True, "value": value, "seconds": time.perf_counter() - start}


class _LocalExecutor:
    """A lazily started pool of spawned worker processes, one BLAS/OpenMP/torch thread each.

    The thread variables are set in this process's environment while the pool lives, so that
    each worker starts with them: BLAS reads them when numpy is first imported, which happens
    in a spawned worker before its initializer runs.
    """

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self._pool: ProcessPoolExecutor | None = None
        self._saved_env: dict[str, str | None] = {}

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future[Any]:
        if self._pool is None:
            import multiprocessing

            self._saved_env = {var: os.environ.get(var) for var in THREAD_ENV_VARS}
            os.environ.update({var: "1" for var in THREAD_ENV_VARS})
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_worker_init,
            )
        return self._pool.submit(_guarded, fn, *args)

    def as_completed(self, futures: Sequence[Any]) -> Iterator[Any]:
        return _futures_as_completed(futures)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
            for var, value in self._saved_env.items():
                if value is None:
                    os.environ.pop(var, None)
                else:
                    os.environ[var] = value


class _DaskExecutor:
    """Tasks sent to an existing dask.distributed scheduler."""

    def __init__(self, address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
        try:
            import distributed
        except ImportError as err:
            raise PipelineError(
                f'a scheduler ({address}) needs dask.distributed: pip install "dask[distributed]"'
            ) from err
        self._distributed = distributed
        try:
            self.client = distributed.Client(address, timeout=timeout_s, set_as_default=False)
        except (OSError, TimeoutError) as err:
            raise PipelineError(
                f"cannot reach the Dask scheduler at {address} within {timeout_s:g} s ({err}); "
                f"start one (`dask scheduler`), check the address, or leave out --scheduler "
                f"and {SCHEDULER_ENV} to run on local processes"
            ) from err

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        return self.client.submit(_guarded, fn, *args, pure=False)

    def as_completed(self, futures: Sequence[Any]) -> Iterator[Any]:
        return iter(self._distributed.as_completed(list(futures), loop=self.client.loop))

    def close(self) -> None:
        self.client.close()


def _result_of(future: Any) -> dict[str, Any]:
    try:
        return future.result()
    except Exception as err:  # noqa: BLE001 - a worker that died, a lost task
        return {"ok": False, "error": f"task lost: {type(err).__name__}: {err}", "seconds": 0.0}


# -- tasks (run in the workers; arguments and results are plain data) -----------------------


def _ingest_task(log: str, options: dict[str, Any], data_dir: str) -> dict[str, Any]:
    from sysid.dataset import write_datasets
    from sysid.ingest_log import ingest_log

    path = Path(log)
    result = ingest_log(path, IngestOptions(**options))
    data = Path(data_dir)
    _clear_flight(data, flight_name(path))
    files = write_datasets(result.datasets, data)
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
        "meta": _jsonable({k: v for k, v in first.meta.items() if k not in ("streams",)}),
        "conditions": _conditions(result.datasets),
    }


def _clear_flight(data: Path, flight: str) -> None:
    folder = partition_path({"flight": flight}).parent.parent.name
    for old in data.glob(f"vehicle=*/{folder}"):
        shutil.rmtree(old, ignore_errors=True)


def _conditions(datasets: Sequence[Any]) -> dict[str, float | None]:
    """Flight conditions of a log for the results table (speeds, battery, saturation)."""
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


def _fit_task(
    family: str,
    params: dict[str, Any],
    train_files: list[str],
    val_files: list[str],
    out_dir: str,
) -> dict[str, Any]:
    from sysid.dataset import read_datasets
    from sysid.fit import fit_models

    train = read_datasets(train_files)
    val = read_datasets(val_files) if val_files else []
    out = Path(out_dir)
    if out.exists():
        shutil.rmtree(out)
    report = fit_models(train, val, model=family, out_dir=out, params={family: params})
    return _jsonable(report.to_dict())


def _validate_task(
    model_dirs: list[str], files: list[str], settings: dict[str, Any]
) -> dict[str, Any]:
    from sysid.dataset import read_datasets
    from sysid.validate.metrics import validate

    datasets = read_datasets(files)
    scp = None
    if settings["scp_steps"] > 0:
        from functools import partial

        from sysid.validate.scp import scp_across_log

        scp = partial(
            scp_across_log, steps=settings["scp_steps"], every=settings["scp_every"] or None
        )
    # A flight shorter than the horizon (a hop that touches down early) is still scored, on
    # the horizon it has; the metrics say so.
    horizon_s = settings["horizon_s"]
    longest_s = max(ds.duration_s for ds in datasets)
    shortened = longest_s <= horizon_s
    if shortened:
        horizon_s = max(datasets[0].dt_s, 0.5 * longest_s)
    metrics = validate(
        [Path(d) for d in model_dirs],
        datasets,
        horizon_s=horizon_s,
        integrator=settings["integrator"],
        scp=scp,
    )
    if shortened:
        metrics["horizon_shortened_from_s"] = settings["horizon_s"]
    return _jsonable(metrics)


def _compare_task(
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
    metrics = _validate_task(model_dirs, kept, settings)
    return {"metrics": metrics, "files": kept, "excluded": excluded}


# -- planning -------------------------------------------------------------------------------


@dataclass
class _Log:
    path: Path
    group: LogGroup
    flight: str
    options: dict[str, Any]
    hash: str = ""
    info: dict[str, Any] | None = None  # the ingest task's result
    error: str | None = None
    tags: dict[str, Any] = field(default_factory=dict)
    role: str | None = None
    fit_group: str | None = None


def _ingest_options(pipeline: Pipeline, group: LogGroup) -> dict[str, Any]:
    options = dict(pipeline.ingest)
    if group.profile is not None:
        options["profile"] = group.profile
        options.pop("mapping", None)
    if group.mapping is not None:
        options["mapping"] = str(group.mapping)
        options.pop("profile", None)
    if group.vehicle is not None:
        options["vehicle"] = group.vehicle
    return options


def _ingest_hash(log: _Log) -> str:
    sidecar = log.path.with_name(log.path.name + SIDECAR_SUFFIX)
    opts = log.options
    vehicle = opts.get("vehicle")
    return _digest(
        {
            "step": "ingest",
            "log": _file_sha(log.path),
            "sidecar": _file_sha(sidecar) if sidecar.exists() else None,
            "mapping": _file_sha(opts.get("mapping")),
            "vehicle_file": _file_sha(vehicle) if vehicle and vehicle.endswith(".toml") else None,
            "options": opts,
            "version": __version__,
        }
    )


def _tags(log: _Log) -> dict[str, Any]:
    tags: dict[str, Any] = dict(log.group.tags)
    if log.group.tag_pattern:
        match = re.search(log.group.tag_pattern, log.path.name) or re.search(
            log.group.tag_pattern, log.flight
        )
        if match:
            tags.update({k: v for k, v in match.groupdict().items() if v is not None})
    meta = (log.info or {}).get("meta", {})
    for key in log.group.tags_from_meta:
        value: Any = meta
        for part in key.split("."):
            value = value.get(part) if isinstance(value, dict) else None
        if value is not None and not isinstance(value, (dict, list)):
            tags[key] = value
    return tags


def _assign_roles(split: SplitSpec, logs: Sequence[_Log], base: Path) -> list[str]:
    """Set each ingested log's split role; return warnings (patterns or flights left out)."""
    from sysid.fit import SplitError

    warnings = []
    used: set[str] = set()
    for log in logs:
        if not split.given:
            log.role = "train"
            continue
        if split.by is not None:
            value = log.tags.get(split.by)
            if value is None:
                warnings.append(
                    f"{log.flight}: no tag {split.by!r} for [split] by; the flight is left out"
                )
                continue
            names = [str(value)]
        else:
            names = [log.flight, *(f"{log.flight}#{k}" for k in range(8)), str(log.path)]
            try:
                names.append(log.path.resolve().relative_to(base).as_posix())
            except ValueError:
                pass
        hits = []
        for group in SPLIT_GROUPS:
            matched = [
                p for p in getattr(split, group) if any(fnmatch.fnmatchcase(n, p) for n in names)
            ]
            used.update(matched)
            if matched:
                hits.append(group)
        if len(hits) > 1:
            raise SplitError(
                f"flight {log.flight} is in split groups {' and '.join(hits)}; a flight may be "
                "in one group only"
            )
        log.role = hits[0] if hits else None
    for group in SPLIT_GROUPS:
        for p in getattr(split, group):
            if p not in used:
                warnings.append(f"split.{group} entry {p!r} matched no flight")
    return warnings


def _group_key(info: Mapping[str, Any], multi: bool) -> str:
    return f"{info['vehicle']}-{info['control_kind']}" if multi else str(info["vehicle"])


# -- running --------------------------------------------------------------------------------


class _Job(NamedTuple):
    step: str
    hash: str
    outputs: list[Path]  # the step reruns when one of them is missing
    fn: Callable[..., Any]
    args: tuple[Any, ...]


@dataclass
class _FitGroup:
    """Flights of one vehicle and control kind, and where their models go."""

    name: str
    base: Path
    members: list[_Log]
    families: dict[str, Path] = field(default_factory=dict)  # planned family -> model folder

    def role(self, role: str) -> list[_Log]:
        return [log for log in self.members if log.role == role]


class _Run:
    def __init__(
        self,
        pipeline: Pipeline,
        executor: _LocalExecutor | _DaskExecutor,
        progress: Callable[[ProgressEvent], None] | None,
    ) -> None:
        self.p = pipeline
        self.ex = executor
        self.progress = progress or (lambda _event: None)
        self.out = pipeline.output
        self.cache = _Cache(self.out / CACHE_FILE)
        self.steps: dict[str, StepResult] = {}
        self.warnings: list[str] = []
        self.fits: dict[str, Any] = {}

    def run(self) -> PipelineResult:
        start = time.perf_counter()
        self.out.mkdir(parents=True, exist_ok=True)
        logs = self._ingest()
        groups = self._fit([log for log in logs if log.info is not None])
        validated = self._validate(groups)
        metrics = self._metrics(logs, groups, validated)
        metrics_path = self.out / "metrics.json"
        _write_json(metrics, metrics_path)
        rows = results_rows(metrics)
        results_path = write_results(rows, self.out / "results")
        report_path = self._report(metrics, rows)
        self.cache.save(self.steps)
        return PipelineResult(
            name=self.p.name,
            output=self.out,
            steps=self.steps,
            report_path=report_path,
            metrics_path=metrics_path,
            results_path=results_path,
            warnings=self.warnings,
            seconds=time.perf_counter() - start,
        )

    # -- stages

    def _ingest(self) -> list[_Log]:
        data_dir = self.out / "data"
        data_dir.mkdir(exist_ok=True)  # before the tasks: they write into it concurrently
        logs = [
            _Log(p, g, flight_name(p), _ingest_options(self.p, g))
            for g in self.p.logs
            for p in g.paths
        ]
        jobs = []
        for log in logs:
            log.hash = _ingest_hash(log)
            step = f"ingest:{log.flight}"
            previous = (self.cache.steps.get(step) or {}).get("result") or {}
            outputs = [Path(f) for f in previous.get("files", [])]
            args = (str(log.path), log.options, str(data_dir))
            jobs.append(_Job(step, log.hash, outputs, _ingest_task, args))
        done = self._stage("ingest", jobs)
        for log in logs:
            step = self.steps[f"ingest:{log.flight}"]
            log.info = done.get(step.name)
            log.error = step.error
            log.tags = _tags(log)
        self._prune_data(data_dir, {log.flight for log in logs if log.info is not None})
        return logs

    def _fit(self, logs: list[_Log]) -> dict[str, _FitGroup]:
        from sysid.models import ALL_MODELS

        self.warnings += _assign_roles(self.p.split, logs, self.p.path.resolve().parent)
        pairs = {(log.info["vehicle"], log.info["control_kind"]) for log in logs}
        several_kinds = len(pairs) != len({vehicle for vehicle, _ in pairs})
        for log in logs:
            log.fit_group = _group_key(log.info, several_kinds)
        names = sorted({log.fit_group for log in logs})
        nested = len(names) > 1
        groups = {
            name: _FitGroup(
                name,
                self.out / "models" / name if nested else self.out / "models",
                [log for log in logs if log.fit_group == name],
            )
            for name in names
        }
        jobs = []
        for group in groups.values():
            train, val = group.role("train"), group.role("val")
            kind = group.members[0].info["control_kind"]
            for family in self.p.families:
                step = f"fit:{group.name}/{family}"
                kinds = ALL_MODELS[family].kinds
                if not train:
                    self._skip(step, "fit", f"no flight of group {group.name} is in split.train")
                    continue
                if kind not in kinds:
                    self._skip(
                        step,
                        "fit",
                        f"{family} does not take control kind {kind!r} (takes {', '.join(kinds)})",
                    )
                    continue
                params = dict(self.p.params.get(family, {}))
                if family in NETWORK_FAMILIES:
                    params.setdefault("n_threads", 1)
                digest = _digest(
                    {
                        "step": "fit",
                        "family": family,
                        "params": params,
                        "train": sorted(log.hash for log in train),
                        "val": sorted(log.hash for log in val),
                        "version": __version__,
                    }
                )
                folder = group.families[family] = group.base / family
                args = (
                    family,
                    params,
                    [f for log in train for f in log.info["files"]],
                    [f for log in val for f in log.info["files"]],
                    str(folder),
                )
                jobs.append(_Job(step, digest, [folder / "model.json"], _fit_task, args))
        self.fits = self._stage("fit", jobs)
        self._prune_models(groups.values(), nested)
        return groups

    def _validate(self, groups: Mapping[str, _FitGroup]) -> dict[str, Any]:
        settings = dataclasses.asdict(self.p.validate)
        jobs = []
        for group in groups.values():
            fitted = {
                family: folder
                for family, folder in group.families.items()
                if f"fit:{group.name}/{family}" in self.fits
            }
            for log in group.members:
                step = f"validate:{log.flight}"
                if not fitted:
                    self._skip(step, "validate", f"no model of group {group.name} was fitted")
                    continue
                digest = _digest(
                    {
                        "step": "validate",
                        "log": log.hash,
                        "models": {f: self.steps[f"fit:{group.name}/{f}"].hash for f in fitted},
                        "settings": settings,
                        "version": __version__,
                    }
                )
                args = ([str(d) for d in fitted.values()], log.info["files"], settings)
                jobs.append(_Job(step, digest, [], _validate_task, args))
            if fitted:
                held_out = group.role("val") + group.role("test") or group.role("train")
                digest = _digest(
                    {
                        "step": "compare",
                        "logs": sorted(log.hash for log in held_out),
                        "models": {f: self.steps[f"fit:{group.name}/{f}"].hash for f in fitted},
                        "settings": settings,
                        "version": __version__,
                    }
                )
                files = [f for log in held_out for f in log.info["files"]]
                args = ([str(d) for d in fitted.values()], files, settings)
                jobs.append(_Job(f"compare:{group.name}", digest, [], _compare_task, args))
        return self._stage("validate", jobs)

    def _stage(self, stage: str, jobs: Sequence[_Job]) -> dict[str, Any]:
        """Run `jobs` in parallel, skipping those cached; step name -> result of each success."""
        total, done = len(jobs), 0
        results: dict[str, Any] = {}
        pending: dict[Any, _Job] = {}
        for job in jobs:
            cached = self.cache.hit(job.step, job.hash, job.outputs)
            if cached is not None:
                done += 1
                self.steps[job.step] = StepResult(job.step, stage, "cached", job.hash)
                results[job.step] = cached
                self.progress(ProgressEvent(stage, job.step, "cached", done, total))
                continue
            self.progress(ProgressEvent(stage, job.step, "start", done, total))
            pending[self.ex.submit(job.fn, *job.args)] = job
        for future in self.ex.as_completed(list(pending)):
            job = pending[future]
            outcome = _result_of(future)
            done += 1
            if outcome["ok"]:
                step = StepResult(job.step, stage, "ran", job.hash, None, outcome["seconds"])
                results[job.step] = outcome["value"]
                self.cache.store(job.step, job.hash, outcome["value"])
            else:
                step = StepResult(
                    job.step, stage, "failed", job.hash, outcome["error"], outcome["seconds"]
                )
                self.cache.store(job.step, job.hash, {"error": outcome["error"]}, ok=False)
            self.steps[job.step] = step
            self.progress(ProgressEvent(stage, job.step, step.status, done, total))
        return results

    def _skip(self, step: str, stage: str, reason: str) -> None:
        self.steps[step] = StepResult(step, stage, "skipped", None, reason)

    # -- outputs

    def _prune_data(self, data_dir: Path, keep: set[str]) -> None:
        """Remove datasets of flights no longer in the pipeline (or whose ingest failed)."""
        folders = {partition_path({"flight": f}).parent.parent.name for f in keep}
        for old in data_dir.glob("vehicle=*/flight=*"):
            if old.name not in folders:
                shutil.rmtree(old, ignore_errors=True)
        for vehicle in data_dir.glob("vehicle=*"):
            if vehicle.is_dir() and not any(vehicle.iterdir()):
                vehicle.rmdir()

    def _prune_models(self, groups: Iterable[_FitGroup], nested: bool) -> None:
        """Remove model folders of families or groups no longer in the pipeline."""
        groups = list(groups)
        models = self.out / "models"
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

    def _metrics(
        self, logs: Sequence[_Log], groups: Mapping[str, _FitGroup], validated: Mapping[str, Any]
    ) -> dict[str, Any]:
        out_groups = {}
        for name, group in groups.items():
            fit = {}
            for family in self.p.families:
                step = self.steps.get(f"fit:{name}/{family}")
                fit[family] = self.fits.get(f"fit:{name}/{family}") or {
                    "status": step.status if step else "skipped",
                    "error": step.error if step else None,
                }
            compare = validated.get(f"compare:{name}") or {}
            held_out = group.role("val") + group.role("test")
            out_groups[name] = {
                "models_dir": str(group.base),
                **{role: [log.flight for log in group.role(role)] for role in SPLIT_GROUPS},
                "evaluated_on": "held-out" if held_out else "train",
                "fit": fit,
                "comparison": compare.get("metrics"),
                "comparison_files": compare.get("files", []),
                "comparison_excluded": compare.get("excluded", []),
            }
            if compare.get("excluded"):
                self.warnings.append(
                    f"group {name}: {', '.join(compare['excluded'])} left out of the comparison "
                    "table (another time step); set [ingest] rate_hz to resample every log alike"
                )
        per_log = {}
        for log in logs:
            ingest = self.steps[f"ingest:{log.flight}"]
            step = self.steps.get(f"validate:{log.flight}")
            if ingest.status == "failed":
                status, error = "failed", f"ingest: {ingest.error}"
            elif step is None or step.status == "skipped":
                status, error = "skipped", step.error if step else "not validated"
            elif step.status == "failed":
                status, error = "failed", f"validate: {step.error}"
            else:
                status, error = "ok", None
            info = log.info or {}
            per_log[log.flight] = {
                "path": str(log.path),
                "files": info.get("files", []),
                "group": log.fit_group,
                "role": log.role,
                "tags": log.tags,
                "format": info.get("format"),
                "profile": info.get("profile"),
                "conditions": info.get("conditions", {}),
                "status": status,
                "error": error,
                "metrics": validated.get(f"validate:{log.flight}"),
            }
        return {
            "pipeline": self.p.name,
            "file": str(self.p.path),
            "sysid_version": __version__,
            "validate": dataclasses.asdict(self.p.validate),
            "groups": out_groups,
            "logs": per_log,
            "failures": {k: s.error for k, s in self.steps.items() if s.status == "failed"},
            "warnings": self.warnings,
        }

    def _report(self, metrics: dict[str, Any], rows: list[dict[str, Any]]) -> Path | None:
        name, path = "report", self.p.report_path
        digest = _digest(
            {
                "step": "report",
                "title": self.p.report_title,
                "path": str(path),
                "steps": {
                    k: (s.hash, s.error if s.status in ("failed", "skipped") else None)
                    for k, s in self.steps.items()
                },
                "version": __version__,
            }
        )
        if self.cache.hit(name, digest, [path]) is not None:
            self.steps[name] = StepResult(name, "report", "cached", digest)
            self.progress(ProgressEvent("report", name, "cached", 1, 1))
            return path
        self.progress(ProgressEvent("report", name, "start", 0, 1))
        t0 = time.perf_counter()
        try:
            write_batch_report(self.p, metrics, rows, path)
        except Exception as err:  # noqa: BLE001 - the batch's other outputs stand
            message = f"{err}" if isinstance(err, SysidError) else f"{type(err).__name__}: {err}"
            self.steps[name] = StepResult(name, "report", "failed", digest, message)
            self.progress(ProgressEvent("report", name, "failed", 1, 1))
            return None
        self.steps[name] = StepResult(name, "report", "ran", digest, None, time.perf_counter() - t0)
        self.cache.store(name, digest, {"path": str(path)})
        self.progress(ProgressEvent("report", name, "ran", 1, 1))
        return path


def _write_json(obj: Any, path: Path) -> None:
    atomic_write_text(path, json.dumps(obj, indent=1, default=_json_default))


# -- results table --------------------------------------------------------------------------


def _model_entries(metrics: Mapping[str, Any] | None) -> dict[str, dict[str, Any]]:
    """Model name -> its metrics entry, in the validate metrics dict."""
    if not metrics:
        return {}
    models = metrics.get("models", metrics)
    if isinstance(models, list):
        return {str(m.get("model", m.get("name", i))): m for i, m in enumerate(models)}
    return {k: v for k, v in models.items() if isinstance(v, dict)}


def _at(curve: Mapping[str, Any], group: str, horizon_s: float) -> float | None:
    steps = curve.get("steps") or curve.get("steps_s")
    values = curve.get(group)
    if not steps or not values:
        return None
    for s, v in zip(steps, values, strict=False):
        if abs(float(s) - horizon_s) <= 1e-6 + 1e-3 * horizon_s:
            return float(v)
    # the nearest step within half a step, else out of the horizon
    dt = float(steps[0])
    best = min(range(len(steps)), key=lambda i: abs(float(steps[i]) - horizon_s))
    return float(values[best]) if abs(float(steps[best]) - horizon_s) <= 0.5 * dt else None


def _horizon_label(h: float) -> str:
    return f"{int(round(h * 1000))}ms"


def results_rows(metrics: Mapping[str, Any]) -> list[dict[str, Any]]:
    """One row per (log, model) of a pipeline's metrics (a failed log: one row, model None)."""
    tag_names = sorted({k for log in metrics["logs"].values() for k in log["tags"]})
    cond_names = sorted({k for log in metrics["logs"].values() for k in log["conditions"]})
    rows = []
    for flight, log in metrics["logs"].items():
        base: dict[str, Any] = {
            "flight": flight,
            "log": log["path"],
            "format": log["format"],
            "profile": log["profile"],
            "group": log["group"],
            "role": log["role"],
        }
        base.update({f"tag_{k}": _str_or_none(log["tags"].get(k)) for k in tag_names})
        base.update({k: log["conditions"].get(k) for k in cond_names})
        entries = _model_entries(log["metrics"])
        if not entries:
            rows.append(_row(base, None, {}, log["status"], log["error"]))
            continue
        for model, entry in entries.items():
            rows.append(_row(base, model, entry, log["status"], log["error"]))
    return rows


def _str_or_none(value: Any) -> str | None:
    return None if value is None else str(value)


def _row(
    base: Mapping[str, Any], model: str | None, entry: Mapping[str, Any], status: str, error: Any
) -> dict[str, Any]:
    row = dict(base)
    row["model"] = model
    row["fit_time_s"] = _float(entry.get("fit_time_s"))
    one = entry.get("one_step_rmse") or {}
    row["rmse_accel"] = _float(one.get("accel"))
    row["rmse_angular_accel"] = _float(one.get("angular_accel"))
    curve = entry.get("rollout") or {}
    for group in ROLLOUT_GROUPS:
        for h in ROLLOUT_HORIZONS_S:
            row[f"{group}_{_horizon_label(h)}"] = _at(curve, group, h)
    row["diverged"] = curve.get("diverged")
    row["starts"] = curve.get("starts")
    scp = entry.get("scp") or {}
    row["scp_pos_rmse_m"] = _float(scp.get("pos_rmse_m"))
    row["scp_att_rmse_rad"] = _float(scp.get("att_rmse_rad"))
    row["scp_converged_frac"] = _float(scp.get("converged_frac"))
    row["status"] = status if entry.get("error") is None else "failed"
    row["error"] = error if entry.get("error") is None else str(entry["error"])
    return row


def _float(value: Any) -> float | None:
    return None if value is None else float(value)


def write_results(rows: Sequence[Mapping[str, Any]], folder: Path) -> Path:
    """Write the rows as a Parquet dataset partitioned by flight (``flight=<name>/...``)."""
    import pyarrow as pa
    import pyarrow.dataset as pads

    folder = Path(folder)
    if folder.exists():
        shutil.rmtree(folder)
    if not rows:
        folder.mkdir(parents=True)
        return folder
    names = list(dict.fromkeys(k for r in rows for k in r))
    table = pa.Table.from_pylist([{k: r.get(k) for k in names} for r in rows])
    pads.write_dataset(
        table,
        folder,
        format="parquet",
        partitioning=pads.partitioning(pa.schema([("flight", pa.string())]), flavor="hive"),
        basename_template="part-{i}.parquet",
    )
    return folder


def read_results(folder: str | os.PathLike[str]) -> Any:
    """The results dataset of a pipeline as a pyarrow Table (flight restored as a column)."""
    import pyarrow.dataset as pads

    return pads.dataset(str(folder), format="parquet", partitioning="hive").to_table()


# -- report ---------------------------------------------------------------------------------


def write_batch_report(
    pipeline: Pipeline, metrics: Mapping[str, Any], rows: Sequence[Mapping[str, Any]], path: Path
) -> Path:
    """One comparison report across the logs, conditions and models of a batch.

    The page is `sysid.report.build_report` of the largest fit group (its models on its
    held-out flights, ``metrics["groups"][name]["comparison"]``) with a batch section added:
    failures, every (log, model) row of the results table, and the mean errors of each model
    per value of each tag. Without any compared group it is the batch section alone.
    """
    from sysid.report import build_report

    compared = {name: g for name, g in metrics["groups"].items() if g.get("comparison") is not None}
    batch = batch_tables_html(metrics, rows)
    if compared:
        name = max(compared, key=lambda n: (len(metrics["groups"][n]["comparison_files"]), n))
        group = compared[name]
        model_dirs = [Path(m["path"]) for m in _fitted_models(group)]
        text = build_report(
            model_dirs,
            group["comparison_files"],
            metrics=group["comparison"],
            command=f"sysid batch {pipeline.path}",
            config=pipeline.path.read_text(),
        )
        others = [n for n in metrics["groups"] if n != name]
        intro = (
            f"<p>Models and comparison above: group {html.escape(name)} "
            f"({len(group['comparison_files'])} held-out dataset(s)). "
            + (
                f"Other groups, in the tables below: {html.escape(', '.join(others))}.</p>"
                if others
                else "</p>"
            )
        )
        section = (
            f"<section id=batch><style>{_CSS}</style><h1>{html.escape(pipeline.report_title)}"
            f": every log</h1>{intro}{batch}</section>"
        )
        cut = text.rfind("</body>")
        text = text[:cut] + section + text[cut:] if cut >= 0 else text + section
    else:
        text = batch_html(pipeline.report_title, metrics, rows)
    return atomic_write_text(path, text, mode=0o644)


_CSS = (
    "#batch{font-family:system-ui,sans-serif;margin:2em;color:#222}"
    "#batch table{border-collapse:collapse;margin:1em 0;font-size:13px}"
    "#batch th,#batch td{border:1px solid #ccc;padding:3px 8px;text-align:right}"
    "#batch th{background:#f3f3f3}#batch .l{text-align:left}#batch .failed{color:#b00}"
)


def _fmt(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.4g}"
    return html.escape(str(value))


def batch_tables_html(metrics: Mapping[str, Any], rows: Sequence[Mapping[str, Any]]) -> str:
    """HTML tables of a batch: failures, and per log and model the one-step and rollout errors,
    then the mean of each model per value of each tag (the per-condition comparison)."""
    parts = []
    failures = metrics.get("failures") or {}
    if failures:
        parts.append("<h2>Failures</h2><table><tr><th class=l>step</th><th class=l>error</th></tr>")
        for step, error in failures.items():
            parts.append(
                f"<tr class=failed><td class=l>{html.escape(step)}</td>"
                f"<td class=l>{html.escape(str(error))}</td></tr>"
            )
        parts.append("</table>")
    for warning in metrics.get("warnings") or []:
        parts.append(f"<p>warning: {html.escape(warning)}</p>")
    tag_cols = sorted({k for r in rows for k in r if k.startswith("tag_")})
    value_cols = [
        "rmse_accel",
        "rmse_angular_accel",
        *(f"pos_err_m_{_horizon_label(h)}" for h in ROLLOUT_HORIZONS_S),
        *(f"att_err_rad_{_horizon_label(h)}" for h in ROLLOUT_HORIZONS_S),
        "diverged",
    ]
    head = ["flight", "group", "role", *tag_cols, "model", *value_cols, "status", "error"]
    parts.append("<h2>Per log and model</h2><table><tr>")
    parts += [f"<th class=l>{html.escape(c.removeprefix('tag_'))}</th>" for c in head]
    parts.append("</tr>")
    for r in rows:
        cls = " class=failed" if r.get("status") == "failed" else ""
        parts.append(f"<tr{cls}>")
        for c in head:
            left = "" if c in value_cols else " class=l"
            parts.append(f"<td{left}>{_fmt(r.get(c))}</td>")
        parts.append("</tr>")
    parts.append("</table>")
    models = sorted({r["model"] for r in rows if r.get("model")})
    key = "pos_err_m_" + _horizon_label(ROLLOUT_HORIZONS_S[1])
    for tag in tag_cols:
        values = sorted({r[tag] for r in rows if r.get(tag) is not None})
        if not values:
            continue
        name = html.escape(tag.removeprefix("tag_"))
        parts.append(f"<h2>By {name}: mean {key} (m) and one-step accel RMSE (m/s^2)</h2>")
        parts.append(f"<table><tr><th class=l>{name}</th>")
        parts += [f"<th>{html.escape(m)}</th>" for m in models]
        parts.append("</tr>")
        for v in values:
            parts.append(f"<tr><td class=l>{html.escape(str(v))}</td>")
            for m in models:
                sel = [r for r in rows if r.get(tag) == v and r.get("model") == m]
                pos = [r[key] for r in sel if r.get(key) is not None]
                acc = [r["rmse_accel"] for r in sel if r.get("rmse_accel") is not None]
                cell = (
                    f"{sum(pos) / len(pos):.3g} / {sum(acc) / len(acc):.3g}" if pos and acc else ""
                )
                parts.append(f"<td>{cell}</td>")
            parts.append("</tr>")
        parts.append("</table>")
    return "\n".join(parts)


def batch_html(title: str, metrics: Mapping[str, Any], rows: Sequence[Mapping[str, Any]]) -> str:
    """A self-contained HTML page of `batch_tables_html`."""
    return (
        f"<!doctype html><html><head><meta charset=utf-8><title>{html.escape(title)}</title>"
        f"<style>{_CSS}</style></head><body><h1>{html.escape(title)}</h1>"
        f"<p>pipeline {html.escape(str(metrics.get('file')))}, sysid "
        f"{html.escape(str(metrics.get('sysid_version')))}</p>"
        f"<section id=batch>{batch_tables_html(metrics, rows)}</section></body></html>\n"
    )


def _fitted_models(group: Mapping[str, Any]) -> list[dict[str, Any]]:
    out = []
    for report in group["fit"].values():
        for m in (report or {}).get("models", {}).values():
            out.append(m)
    return out


# -- entry point ----------------------------------------------------------------------------


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)


def run_pipeline(
    path: str | os.PathLike[str],
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: Callable[[ProgressEvent], None] | None = None,
    output: str | os.PathLike[str] | None = None,
) -> PipelineResult:
    """Run a pipeline file: ingest, fit, validate and report (module docstring).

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
    """
    pipeline = load_pipeline(path)
    if output is not None:
        out = Path(output)
        pipeline = dataclasses.replace(pipeline, output=out, report_path=out / "report.html")
    address = scheduler or os.environ.get(SCHEDULER_ENV) or None
    if workers is not None and workers < 1:
        raise PipelineError(f"workers must be at least 1, not {workers}")
    executor: _LocalExecutor | _DaskExecutor = (
        _DaskExecutor(address) if address else _LocalExecutor(workers or default_workers())
    )
    try:
        return _Run(pipeline, executor, progress).run()
    finally:
        executor.close()


__all__ = [
    "CACHE_FILE",
    "LogGroup",
    "Pipeline",
    "PipelineError",
    "PipelineResult",
    "ProgressEvent",
    "SplitSpec",
    "StepResult",
    "ValidateSettings",
    "load_pipeline",
    "read_results",
    "results_rows",
    "run_pipeline",
    "write_results",
]
