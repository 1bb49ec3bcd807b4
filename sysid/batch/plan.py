"""Planning: which steps a pipeline has, their hashes, their inputs, and which are skipped.

Nothing here runs a task. Each ``plan_*`` function turns the pipeline and what the earlier
stages produced into `Job`s (a step to run unless cached) and `Skip`s (a step that cannot run,
and why); `sysid.batch.run` executes them.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from sysid import __version__
from sysid.batch.cache import Cache, digest, file_sha
from sysid.batch.config import (
    SPLIT_GROUPS,
    WIND_SPEED_TAG,
    ConditionSpec,
    LogGroup,
    Pipeline,
    SplitSpec,
)
from sysid.batch.steps import StepId
from sysid.batch.tasks import IngestedLog, compare_task, fit_task, ingest_task, validate_task
from sysid.dataset import flight_name
from sysid.ingest import SIDECAR_SUFFIX

NETWORK_FAMILIES = ("nn-bansal", "nn-deep", "hybrid", "nn-adaptive")
_COMPARISONS = ("<=", ">=", "<", ">", "=")


class Job(NamedTuple):
    """A step to run (unless the cache holds its hash): the task and its plain-data arguments."""

    step: StepId
    hash: str
    outputs: list[Path]  # the step reruns when one of them is missing
    fn: Callable[..., Any]
    args: tuple[Any, ...]


class Skip(NamedTuple):
    """A step that cannot run in `stage`, and why."""

    step: StepId
    stage: str
    reason: str


@dataclass
class PlannedLog:
    """One log through the batch: its ingest settings, hash, result, tags and split role."""

    path: Path
    group: LogGroup
    flight: str
    options: dict[str, Any]
    hash: str = ""
    info: IngestedLog | None = None  # the ingest task's result
    error: str | None = None
    tags: dict[str, Any] = field(default_factory=dict)
    role: str | None = None
    fit_group: str | None = None


@dataclass
class FitGroup:
    """Flights of one vehicle and control kind, and where their models go."""

    name: str
    base: Path
    members: list[PlannedLog]
    families: dict[str, Path] = field(default_factory=dict)  # planned family -> model folder

    def role(self, role: str) -> list[PlannedLog]:
        return [log for log in self.members if log.role == role]

    def held_out(self) -> list[PlannedLog]:
        """The flights a comparison is scored on: val and test, else the training flights."""
        return self.role("val") + self.role("test") or self.role("train")


# -- ingest ---------------------------------------------------------------------------------


def ingest_options(pipeline: Pipeline, group: LogGroup) -> dict[str, Any]:
    """``[ingest]`` with the ``[[logs]]`` table's profile, mapping and vehicle on top."""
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


def ingest_hash(log: PlannedLog) -> str:
    """Hash of the log's bytes, its sidecar, mapping and vehicle files, and its options."""
    sidecar = log.path.with_name(log.path.name + SIDECAR_SUFFIX)
    opts = log.options
    vehicle = opts.get("vehicle")
    return digest(
        {
            "step": "ingest",
            "log": file_sha(log.path),
            "sidecar": file_sha(sidecar) if sidecar.exists() else None,
            "mapping": file_sha(opts.get("mapping")),
            "vehicle_file": file_sha(vehicle) if vehicle and vehicle.endswith(".toml") else None,
            "options": opts,
            "version": __version__,
        }
    )


def plan_ingest(
    pipeline: Pipeline, data_dir: Path, cache: Cache
) -> tuple[list[PlannedLog], list[Job]]:
    """Every log of the pipeline and its ingest job (outputs: the files it wrote last time)."""
    logs = [
        PlannedLog(p, g, flight_name(p), ingest_options(pipeline, g))
        for g in pipeline.logs
        for p in g.paths
    ]
    jobs = []
    for log in logs:
        # The tags known before ingest (fixed, and from the file name) go into the datasets'
        # metadata, as ``sysid ingest --tag`` puts them.
        named = condition_tags(pipeline.conditions, name_tags(log), log.flight)
        if named:
            log.options = {**log.options, "tags": {k: str(v) for k, v in named.items()}}
        log.hash = ingest_hash(log)
        step = StepId.ingest(log.flight)
        outputs = [Path(f) for f in cache.previous(step).get("files", [])]
        args = (str(log.path), log.options, str(data_dir))
        jobs.append(Job(step, log.hash, outputs, ingest_task, args))
    return logs, jobs


def name_tags(log: PlannedLog) -> dict[str, Any]:
    """Fixed tags, then the named groups of ``tag_pattern`` in the file name or flight."""
    tags: dict[str, Any] = dict(log.group.tags)
    if log.group.tag_pattern:
        match = re.search(log.group.tag_pattern, log.path.name) or re.search(
            log.group.tag_pattern, log.flight
        )
        if match:
            tags.update({k: v for k, v in match.groupdict().items() if v is not None})
    return tags


def condition_of(spec: ConditionSpec, tags: Mapping[str, Any], flight: str) -> str:
    """A flight's condition: its tag `spec.tag`, else the flight itself."""
    value = tags.get(spec.tag)
    return flight if value is None else str(value)


def condition_tags(spec: ConditionSpec, tags: Mapping[str, Any], flight: str) -> dict[str, Any]:
    """`tags` with the wind speed of the flight's condition (``[conditions]``) added."""
    out = dict(tags)
    if spec.tag != "condition" and spec.tag in tags:
        # the models (nn-adaptive's heads) read a flight's condition from the `condition` tag
        out.setdefault("condition", tags[spec.tag])
    speed = spec.wind_speed_m_s.get(condition_of(spec, tags, flight))
    if speed is not None:
        out.setdefault(WIND_SPEED_TAG, speed)
    return out


def log_tags(log: PlannedLog, conditions: ConditionSpec | None = None) -> dict[str, Any]:
    """Fixed tags, then named groups of ``tag_pattern``, then ``tags_from_meta`` values, then
    the condition's wind speed (`condition_tags`) when `conditions` are given."""
    tags = name_tags(log)
    meta = log.info.meta if log.info is not None else {}
    for key in log.group.tags_from_meta:
        value: Any = meta
        for part in key.split("."):  # "source.format" reaches into nested metadata
            value = value.get(part) if isinstance(value, dict) else None
        if value is not None and not isinstance(value, (dict, list)):
            tags[key] = value
    return tags if conditions is None else condition_tags(conditions, tags, log.flight)


# -- fit ------------------------------------------------------------------------------------


def _split_names(split: SplitSpec, log: PlannedLog, base: Path) -> list[str] | None:
    """The names a split pattern may match for `log` (None: no value of tag ``by``)."""
    if split.by is not None:
        value = log.tags.get(split.by)
        return None if value is None else [str(value)]
    names = [log.flight, *(f"{log.flight}#{k}" for k in range(8)), str(log.path)]
    try:
        names.append(log.path.resolve().relative_to(base).as_posix())
    except ValueError:
        pass
    return names


def split_match(pattern: str, names: Sequence[str]) -> bool:
    """Whether a split entry matches one of `names`: ``<``, ``<=``, ``>``, ``>=`` or ``=``
    followed by a number compares a numeric tag value (a wind speed), else a glob.

    Parameters
    ----------
    pattern
        A ``[split]`` entry: a glob, or a comparison such as ``"<=4.2"``.
    names
        The flight's names, or the value of tag ``by`` (one string).
    """
    for op in _COMPARISONS:
        if pattern.startswith(op):
            try:
                bound = float(pattern[len(op) :])
            except ValueError:
                break
            for name in names:
                try:
                    value = float(name)
                except ValueError:
                    continue
                if {
                    "<=": value <= bound,
                    ">=": value >= bound,
                    "<": value < bound,
                    ">": value > bound,
                    "=": abs(value - bound) <= 1e-9 * max(1.0, abs(bound)),
                }[op]:
                    return True
            return False
    return any(fnmatch.fnmatchcase(n, pattern) for n in names)


def assign_roles(split: SplitSpec, logs: Sequence[PlannedLog], base: Path) -> list[str]:
    """Set each ingested log's split role; return warnings (patterns or flights left out).

    Raises
    ------
    sysid.fit.SplitError
        A flight matches patterns of two split groups.
    """
    from sysid.fit import SplitError

    warnings = []
    used: set[str] = set()
    for log in logs:
        if not split.given:
            log.role = "train"
            continue
        names = _split_names(split, log, base)
        if names is None:
            warnings.append(
                f"{log.flight}: no tag {split.by!r} for [split] by; the flight is left out"
            )
            continue
        hits = []
        for group in SPLIT_GROUPS:
            matched = [p for p in getattr(split, group) if split_match(p, names)]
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


def _info(log: PlannedLog) -> IngestedLog:
    """An ingested log's record: only logs whose ingest succeeded reach the fit groups."""
    if log.info is None:
        raise ValueError(f"{log.flight}: planned for fitting but not ingested")
    return log.info


def group_key(info: IngestedLog, multi: bool) -> str:
    """A fit group's name: the vehicle, or ``<vehicle>-<control kind>`` when kinds differ."""
    return f"{info.vehicle}-{info.control_kind}" if multi else info.vehicle


def fit_groups(logs: Sequence[PlannedLog], models_dir: Path) -> dict[str, FitGroup]:
    """Group ingested logs by vehicle (and control kind where one vehicle has several).

    One group's models go to `models_dir`; several groups' to ``models_dir/<group>``.
    """
    pairs = {(_info(log).vehicle, _info(log).control_kind) for log in logs}
    several_kinds = len(pairs) != len({vehicle for vehicle, _ in pairs})
    for log in logs:
        log.fit_group = group_key(_info(log), several_kinds)
    names = sorted({log.fit_group for log in logs})
    nested = len(names) > 1
    return {
        name: FitGroup(
            name,
            models_dir / name if nested else models_dir,
            [log for log in logs if log.fit_group == name],
        )
        for name in names
    }


def _fit_params(pipeline: Pipeline, family: str) -> dict[str, Any]:
    params = dict(pipeline.params.get(family, {}))
    if family in NETWORK_FAMILIES:  # the workers are the parallelism (executors.py)
        params.setdefault("n_threads", 1)
    return params


def _fit_job(pipeline: Pipeline, group: FitGroup, family: str) -> Job:
    train, val = group.role("train"), group.role("val")
    params = _fit_params(pipeline, family)
    hashed = digest(
        {
            "step": "fit",
            "family": family,
            "params": params,
            "train": sorted(log.hash for log in train),
            "val": sorted(log.hash for log in val),
            "version": __version__,
            "record": 2,  # 2: model.json holds the online force length (fit_models)
        }
    )
    folder = group.families[family] = group.base / family
    args = (
        family,
        params,
        [f for log in train for f in _info(log).files],
        [f for log in val for f in _info(log).files],
        str(folder),
    )
    return Job(StepId.fit(group.name, family), hashed, [folder / "model.json"], fit_task, args)


def plan_fits(pipeline: Pipeline, groups: Mapping[str, FitGroup]) -> tuple[list[Job], list[Skip]]:
    """One fit job per (group, family); a group without training flights, or a family that
    does not take the group's control kind, is a skip. Records each planned model folder."""
    from sysid.models import ALL_MODELS

    jobs, skips = [], []
    for group in groups.values():
        kind = _info(group.members[0]).control_kind
        for family in pipeline.families:
            step = StepId.fit(group.name, family)
            kinds = ALL_MODELS[family].kinds
            if not group.role("train"):
                reason = f"no flight of group {group.name} is in split.train"
                skips.append(Skip(step, "fit", reason))
            elif kind not in kinds:
                reason = f"{family} does not take control kind {kind!r} (takes {', '.join(kinds)})"
                skips.append(Skip(step, "fit", reason))
            else:
                jobs.append(_fit_job(pipeline, group, family))
    return jobs, skips


# -- validate -------------------------------------------------------------------------------


def plan_validation(
    pipeline: Pipeline,
    groups: Mapping[str, FitGroup],
    fit_hashes: Mapping[StepId, str | None],
) -> tuple[list[Job], list[Skip]]:
    """Per log, its group's fitted models on it; per group, a comparison on its held-out logs.

    `fit_hashes` holds the hash of every fit step that succeeded (ran or cached).
    """
    settings = dataclasses.asdict(pipeline.validate)
    jobs, skips = [], []
    for group in groups.values():
        fitted = {
            family: folder
            for family, folder in group.families.items()
            if StepId.fit(group.name, family) in fit_hashes
        }
        models = {f: fit_hashes[StepId.fit(group.name, f)] for f in fitted}
        dirs = [str(d) for d in fitted.values()]
        for log in group.members:
            step = StepId.validate(log.flight)
            if not fitted:
                skips.append(Skip(step, "validate", f"no model of group {group.name} was fitted"))
                continue
            hashed = digest(
                {
                    "step": "validate",
                    "log": log.hash,
                    "models": models,
                    "settings": settings,
                    "version": __version__,
                }
            )
            jobs.append(Job(step, hashed, [], validate_task, (dirs, _info(log).files, settings)))
        if fitted:
            held_out = group.held_out()
            hashed = digest(
                {
                    "step": "compare",
                    "logs": sorted(log.hash for log in held_out),
                    "models": models,
                    "settings": settings,
                    "version": __version__,
                }
            )
            files = [f for log in held_out for f in _info(log).files]
            step = StepId.compare(group.name)
            jobs.append(Job(step, hashed, [], compare_task, (dirs, files, settings)))
            if pipeline.conditions.given:
                jobs += _condition_jobs(pipeline, group, models, dirs, settings)
    return jobs, skips


def condition_step(group: str, condition: str) -> StepId:
    """The comparison step of one condition's held-out flights in a fit group."""
    return StepId.compare(f"{group}/condition={condition}")


def held_out_conditions(pipeline: Pipeline, group: FitGroup) -> dict[str, list[PlannedLog]]:
    """The group's held-out flights by condition (`condition_of`), in flight order."""
    out: dict[str, list[PlannedLog]] = {}
    for log in group.held_out():
        out.setdefault(condition_of(pipeline.conditions, log.tags, log.flight), []).append(log)
    return out


def _condition_jobs(
    pipeline: Pipeline,
    group: FitGroup,
    models: Mapping[str, str | None],
    dirs: list[str],
    settings: dict[str, Any],
) -> list[Job]:
    """One comparison per condition of the group's held-out flights (``[conditions]``)."""
    jobs = []
    for condition, logs in held_out_conditions(pipeline, group).items():
        hashed = digest(
            {
                "step": "compare",
                "condition": condition,
                "logs": sorted(log.hash for log in logs),
                "models": models,
                "settings": settings,
                "version": __version__,
            }
        )
        files = [f for log in logs for f in _info(log).files]
        step = condition_step(group.name, condition)
        jobs.append(Job(step, hashed, [], compare_task, (dirs, files, settings)))
    return jobs
