"""The pipeline file: its tables, their checks, and the parsed `Pipeline`.

The format is described in the package docstring (`sysid.batch`). Every key is checked: an
unknown one is an error naming it and the allowed ones, and a log glob that matches nothing is
an error naming the glob. Each table has its own parser below; `load_pipeline` calls them in
the order of the file format so that the first error reported is the first in that order.
"""

from __future__ import annotations

import dataclasses
import glob
import inspect
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sysid.dataset import flight_name
from sysid.errors import SysidError
from sysid.ingest import SIDECAR_SUFFIX, IngestOptions
from sysid.tomlfile import read_toml
from sysid.validate.adapt import ADAPT_MODES
from sysid.validate.settings import DEFAULT_SCP_SOLVER, SCP_SOLVERS

SPLIT_GROUPS = ("train", "val", "test")
INTEGRATORS = ("euler", "rk4")

_TABLE_KEYS: dict[str, tuple[str, ...]] = {
    "": ("pipeline", "logs", "ingest", "split", "models", "validate", "report", "conditions"),
    "pipeline": ("name", "output"),
    "logs": ("glob", "profile", "mapping", "vehicle", "tags", "tag_pattern", "tags_from_meta"),
    "ingest": tuple(f.name for f in dataclasses.fields(IngestOptions)),
    "split": ("train", "val", "test", "by", "file"),
    "models": ("families", "params"),
    "validate": (
        "horizon_s",
        "integrator",
        "scp_steps",
        "scp_every",
        "adapt_s",
        "adapt_mode",
        "solver",
        "online_force_s",
    ),
    "report": ("title", "path", "horizon_s"),
    "conditions": ("tag", "wind_speed_m_s"),
}
# The tag a ``[conditions] wind_speed_m_s`` table gives each flight of a listed condition.
WIND_SPEED_TAG = "wind_speed_m_s"
_INGEST_PATH_KEYS = ("mapping", "msg_dir")
_INGEST_NUMBER_KEYS = ("rate_hz", "start_s", "end_s")


class PipelineError(SysidError, ValueError):
    """A pipeline file is malformed, names logs that do not exist, or a scheduler is unreachable."""


class SchedulerLostError(PipelineError):
    """The Dask scheduler went away mid-run (the steps finished before it are cached)."""


class WorkerVersionError(PipelineError):
    """The Dask workers run another sysid version than the client that sends them tasks."""


@dataclass(frozen=True)
class LogGroup:
    """One ``[[logs]]`` table: the files its glob matched and how to ingest and tag them.

    Attributes
    ----------
    glob
        The table's ``glob`` as written, relative to the pipeline file's folder (``**``
        recurses).
    paths
        The log files it matched, resolved and sorted; never empty.
    profile
        Ingest profile name (``profile =``), or None; not given together with `mapping`.
    mapping
        Column-mapping TOML file (``mapping =``), resolved, or None.
    vehicle
        Vehicle name, or a vehicle ``.toml`` file (resolved against the pipeline's folder), or
        None for the ingest default.
    tags
        Fixed tags of these logs (tag name -> string, int, float or bool).
    tag_pattern
        Regular expression searched in each log's file name (then its flight name); its named
        groups become tags. None for none.
    tags_from_meta
        Dataset metadata keys copied into the tags; a dotted key (``"source.format"``) reaches
        into nested metadata.
    """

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
    """``[split]``: globs over flight names (``by=None``) or over the values of tag ``by``.

    Attributes
    ----------
    train, val, test
        Globs over flight names, or over values of tag `by` when it is given; empty for a
        group not named.
    by
        Tag whose values the groups select, or None to select by flight name.
    file
        The split file (`sysid.fit.read_split`) the groups were read from, resolved, or None
        when they were given in the table.
    """

    train: tuple[str, ...] = ()
    val: tuple[str, ...] = ()
    test: tuple[str, ...] = ()
    by: str | None = None
    file: Path | None = None

    @property
    def given(self) -> bool:
        """Some group is named (without ``[split]`` every flight trains)."""
        return bool(self.train or self.val or self.test)


@dataclass(frozen=True)
class ConditionSpec:
    """``[conditions]``: which tag names a flight's condition, and each condition's wind speed.

    Attributes
    ----------
    tag
        The tag whose value is a flight's condition (default ``condition``); a flight without
        it is its own condition.
    wind_speed_m_s
        Condition -> wind speed (m/s), given to the flights of that condition as the tag
        ``wind_speed_m_s`` (before ingest, so that it reaches the datasets' metadata too).
    given
        The pipeline has a ``[conditions]`` table: the report then compares the models per
        condition, and plots their errors against the wind speed.
    """

    tag: str = "condition"
    wind_speed_m_s: dict[str, float] = field(default_factory=dict)
    given: bool = False


@dataclass(frozen=True)
class ValidateSettings:
    """``[validate]``: rollout horizon (s), integrator, SCP window (samples) and spacing.

    Attributes
    ----------
    horizon_s
        Rollout horizon (s), positive.
    integrator
        Rollout integrator: ``"euler"`` or ``"rk4"``.
    scp_steps
        Length of one SCP trajectory-optimisation window (samples); 0 runs no SCP.
    scp_every
        Start an SCP window every this many samples; 0 means every `scp_steps` (windows side by
        side).
    adapt_s, adapt_mode
        ``sysid validate --adapt-s`` and ``--adapt-mode`` (`sysid.validate.adapt`): adapt on
        the first `adapt_s` seconds of each held-out flight, ``"window"`` or ``"online"``;
        None: no adaptation.
    solver
        SCP subproblem solver (``sysid validate --solver``): ``"qp"`` (the default) or
        ``"slsqp"``.
    online_force_s
        ``sysid validate --online-force-s``: one online force length (s) for every fitted
        model, 0 the models alone; None (the default): each model's own, chosen by its fit.
    """

    horizon_s: float = 1.0
    integrator: str = "rk4"
    scp_steps: int = 0
    scp_every: int = 0
    adapt_s: float | None = None
    adapt_mode: str = "window"
    solver: str = DEFAULT_SCP_SOLVER
    online_force_s: float | None = None


@dataclass(frozen=True)
class Pipeline:
    """A parsed pipeline file (`sysid.batch`); paths are resolved against its folder.

    Attributes
    ----------
    path
        The pipeline file, as given to `load_pipeline`.
    name
        ``[pipeline] name``; default the file's stem.
    output
        Folder of every output (``[pipeline] output``); default ``<stem>-output`` beside the
        file.
    logs
        The ``[[logs]]`` tables, in file order.
    ingest
        ``[ingest]``: keyword arguments of `sysid.ingest.IngestOptions`, path values
        resolved.
    split
        ``[split]``, possibly empty (`SplitSpec.given` False: every flight trains).
    families
        Model families to fit (keys of `sysid.models.ALL_MODELS`).
    params
        Constructor arguments per family (family -> argument name -> value).
    validate
        ``[validate]`` settings.
    report_title
        ``[report] title``; default `name`.
    report_path
        The report page (HTML); default ``<output>/report.html``.
    report_horizon_s
        ``[report] horizon_s``: the horizon (s) of the report's primary metric, the rollout
        position error that picks the model to use; default 0.5.
    raw
        The file's TOML as read, for the record.
    conditions
        ``[conditions]`` (`ConditionSpec`; `ConditionSpec.given` False without the table).
    """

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
    conditions: ConditionSpec = field(default_factory=ConditionSpec)
    report_horizon_s: float = 0.5

    def with_output(self, output: str | os.PathLike[str]) -> Pipeline:
        """This pipeline writing under `output` instead, its report as ``<output>/report.html``.

        Parameters
        ----------
        output
            The output folder.
        """
        out = Path(output)
        return dataclasses.replace(self, output=out, report_path=out / "report.html")

    def log_paths(self) -> list[Path]:
        """Every matched log, in the order of the ``[[logs]]`` tables."""
        return [p for group in self.logs for p in group.paths]


# -- checks ---------------------------------------------------------------------------------


def _reject_unknown(
    table: Mapping[str, Any], allowed: Sequence[str], where: str, path: Path
) -> None:
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise PipelineError(
            f"{path}: unknown key{'s' if len(unknown) > 1 else ''} "
            f"{', '.join(repr(k) for k in unknown)} in {where}; allowed keys are "
            f"{', '.join(allowed)}"
        )


def _check_keys(table: Mapping[str, Any], kind: str, where: str, path: Path) -> None:
    _reject_unknown(table, _TABLE_KEYS[kind], where, path)


def _table(raw: Mapping[str, Any], key: str, path: Path) -> dict[str, Any]:
    value = raw.get(key, {})
    if not isinstance(value, dict):
        raise PipelineError(f"{path}: [{key}] must be a table, not {type(value).__name__}")
    _check_keys(value, key, f"[{key}]", path)
    return value


def _expect(value: Any, types: type | tuple[type, ...], where: str, what: str, path: Path) -> Any:
    # bool is an int to isinstance; a true/false where a number is wanted is still an error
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


# -- one parser per table -------------------------------------------------------------------


def _parse_head(raw: Mapping[str, Any], path: Path, base: Path) -> tuple[str, Path]:
    """``[pipeline]``: the name (default the file's stem) and the output folder."""
    head = _table(raw, "pipeline", path)
    name = _expect(head.get("name", path.stem), str, "pipeline.name", "a string", path)
    output = _expect(
        head.get("output", f"{path.stem}-output"), str, "pipeline.output", "a folder", path
    )
    return name, _resolve(base, output)


def _parse_ingest(raw: Mapping[str, Any], path: Path, base: Path) -> dict[str, Any]:
    """``[ingest]``: fields of `IngestOptions`, typed as their defaults, paths resolved."""
    ingest = dict(_table(raw, "ingest", path))
    defaults = IngestOptions()
    for key, value in ingest.items():
        default = getattr(defaults, key)
        if key in ("deriv_options",):
            _expect(value, dict, f"ingest.{key}", "a table", path)
        elif isinstance(default, bool):
            _expect(value, bool, f"ingest.{key}", "true or false", path)
        elif key in _INGEST_NUMBER_KEYS:
            ingest[key] = float(_expect(value, (int, float), f"ingest.{key}", "a number", path))
        else:
            _expect(value, str, f"ingest.{key}", "a string", path)
        if key in _INGEST_PATH_KEYS:
            ingest[key] = str(_resolve(base, value))
        if key == "vehicle" and value.endswith(".toml"):
            ingest[key] = str(_resolve(base, value))
    return ingest


def _check_tag_pattern(tag_pattern: Any, where: str, path: Path) -> None:
    _expect(tag_pattern, str, f"{where}.tag_pattern", "a regular expression", path)
    try:
        compiled = re.compile(tag_pattern)
    except re.error as err:
        raise PipelineError(f"{path}: {where}.tag_pattern: {err}") from err
    if not compiled.groupindex:
        raise PipelineError(
            f"{path}: {where}.tag_pattern has no named group; write (?P<tag>...) for each tag"
        )


def _parse_log_entry(entry: Any, where: str, path: Path, base: Path) -> LogGroup:
    """One ``[[logs]]`` table (`where` names it in errors, ``[[logs]] #<n>``)."""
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
        _check_tag_pattern(tag_pattern, where, path)
    from_meta = _strings(entry.get("tags_from_meta", []), f"{where}.tags_from_meta", path)
    return LogGroup(
        pattern, tuple(paths), profile, mapping, vehicle, dict(tags), tag_pattern, from_meta
    )


def _check_unique_flights(logs: Sequence[LogGroup], path: Path) -> None:
    # flights are keyed by name everywhere (cache steps, data partitions, results rows)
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


def _parse_logs(raw: Mapping[str, Any], path: Path, base: Path) -> tuple[LogGroup, ...]:
    """Every ``[[logs]]`` table; at least one, and no two logs of the same flight name."""
    entries = raw.get("logs")
    if not isinstance(entries, list) or not entries:
        raise PipelineError(
            f'{path}: no [[logs]] table; add one or more, each with glob = "path/*.ulg"'
        )
    logs = tuple(
        _parse_log_entry(entry, f"[[logs]] #{i + 1}", path, base) for i, entry in enumerate(entries)
    )
    _check_unique_flights(logs, path)
    return logs


def _split_entries(value: Any, where: str, path: Path) -> tuple[str, ...]:
    """Globs, or tag values compared as numbers: a number ``4.2`` (equal), or a string
    ``"<5"``, ``"<=4.2"``, ``">8"``, ``">=8"`` (see `sysid.batch.plan.split_match`)."""
    items = value if isinstance(value, list) else [value]
    out = []
    for item in items:
        if isinstance(item, (int, float)) and not isinstance(item, bool):
            out.append(f"={float(item):g}")
        elif isinstance(item, str):
            out.append(item)
        else:
            raise PipelineError(
                f"{path}: {where} must be a string, a number or a list of them, not {item!r}"
            )
    return tuple(out)


def _parse_split(raw: Mapping[str, Any], path: Path, base: Path) -> SplitSpec:
    """``[split]``: groups of flight globs, of tag values (``by``), or a split file."""
    split_raw = _table(raw, "split", path)
    groups = {g: _split_entries(split_raw.get(g, []), f"split.{g}", path) for g in SPLIT_GROUPS}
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
        return SplitSpec(read.train, read.val, read.test, None, file_path)
    if by is not None and not groups["train"]:
        raise PipelineError(f"{path}: [split] by = {by!r} needs train = [tag values]")
    if split_raw and not groups["train"]:
        raise PipelineError(f"{path}: [split] needs train = [...] (flight names or globs)")
    return SplitSpec(groups["train"], groups["val"], groups["test"], by)


def _parse_params(
    params_raw: Mapping[str, Any], families: Mapping[str, Any], path: Path
) -> dict[str, dict[str, Any]]:
    """``[models.params.<family>]``: constructor arguments, checked against the signature."""
    params: dict[str, dict[str, Any]] = {}
    for family, table in params_raw.items():
        if family not in families:
            raise PipelineError(
                f"{path}: unknown key {family!r} in [models.params]; allowed keys are "
                f"{', '.join(families)}"
            )
        _expect(table, dict, f"models.params.{family}", "a table", path)
        signature = inspect.signature(families[family].__init__)
        allowed = [p for p in signature.parameters if p != "self"]
        _reject_unknown(table, allowed, f"[models.params.{family}]", path)
        params[family] = dict(table)
    return params


def _parse_models(
    raw: Mapping[str, Any], path: Path
) -> tuple[tuple[str, ...], dict[str, dict[str, Any]]]:
    """``[models]``: the families to fit (``"all"`` or names) and their parameters."""
    from sysid.models import ALL_MODELS

    models_raw = _table(raw, "models", path)
    families_raw = models_raw.get("families", "all")
    if families_raw == "all":
        families = tuple(ALL_MODELS)
    else:  # a list, or one string of names separated by commas (as `sysid fit --model`)
        written = _strings(families_raw, "models.families", path)
        families = tuple(f.strip() for names in written for f in names.split(","))
    unknown = [f for f in families if f not in ALL_MODELS]
    if unknown or not families:
        raise PipelineError(
            f"{path}: models.families: unknown family {', '.join(unknown) or '(none)'}; use "
            f'"all" or some of {", ".join(ALL_MODELS)}'
        )
    params_raw = _expect(models_raw.get("params", {}), dict, "models.params", "a table", path)
    return families, _parse_params(params_raw, ALL_MODELS, path)


def _parse_validate(raw: Mapping[str, Any], path: Path) -> ValidateSettings:
    """``[validate]``: a positive horizon (s), a known integrator, SCP sizes >= 0."""
    val_raw = _table(raw, "validate", path)

    def value(key: str, default: Any, types: Any, what: str) -> Any:
        return _expect(val_raw.get(key, default), types, f"validate.{key}", what, path)

    adapt = value("adapt_s", None, (int, float, type(None)), "a number of seconds")
    force = value("online_force_s", None, (int, float, type(None)), "a number of seconds")
    settings = ValidateSettings(
        horizon_s=float(value("horizon_s", 1.0, (int, float), "a number")),
        integrator=value("integrator", "rk4", str, "a string"),
        scp_steps=value("scp_steps", 0, int, "an integer"),
        scp_every=value("scp_every", 0, int, "an integer"),
        adapt_s=None if adapt is None else float(adapt),
        adapt_mode=value("adapt_mode", "window", str, "a string"),
        solver=value("solver", DEFAULT_SCP_SOLVER, str, "a string"),
        online_force_s=None if force is None else float(force),
    )
    if settings.online_force_s is not None and not (
        math.isfinite(settings.online_force_s) and settings.online_force_s >= 0
    ):
        raise PipelineError(
            f"{path}: validate.online_force_s must be 0 or a positive number of seconds"
        )
    if settings.online_force_s and settings.adapt_s is not None:
        raise PipelineError(
            f"{path}: validate.online_force_s and validate.adapt_s are two ways to adapt a "
            "model; give one of them"
        )
    if settings.solver not in SCP_SOLVERS:
        raise PipelineError(
            f"{path}: validate.solver {settings.solver!r}; use one of {', '.join(SCP_SOLVERS)}"
        )
    if settings.adapt_s is not None and settings.adapt_s <= 0:
        raise PipelineError(f"{path}: validate.adapt_s must be a positive number of seconds")
    if settings.adapt_mode not in ADAPT_MODES:
        raise PipelineError(
            f"{path}: validate.adapt_mode {settings.adapt_mode!r}; use one of "
            f"{', '.join(ADAPT_MODES)}"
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
    return settings


def _parse_report(
    raw: Mapping[str, Any], path: Path, base: Path, name: str, output: Path
) -> tuple[str, Path]:
    """``[report]``: the title (default the pipeline's name) and the page's path."""
    report_raw = _table(raw, "report", path)
    title = _expect(report_raw.get("title", name), str, "report.title", "a string", path)
    if "path" not in report_raw:
        return title, output / "report.html"
    return title, _resolve(base, _expect(report_raw["path"], str, "report.path", "a file", path))


def load_pipeline(path: str | os.PathLike[str]) -> Pipeline:
    """Read and check a pipeline file (`sysid.batch`).

    Parameters
    ----------
    path
        The pipeline file (TOML); its relative paths are relative to its folder.

    Returns
    -------
    Pipeline
        The parsed file, every path resolved.

    Raises
    ------
    PipelineError
        The file is missing or not TOML, a key is unknown (the message names it and the allowed
        ones), a value has the wrong type, a glob matches no file, two logs share a flight name,
        or a family or hyperparameter is unknown.
    """
    path = Path(path)
    raw = read_toml(path, PipelineError, "pipeline file")
    base = path.resolve().parent
    _check_keys(raw, "", "the top level", path)
    name, output = _parse_head(raw, path, base)
    ingest = _parse_ingest(raw, path, base)
    logs = _parse_logs(raw, path, base)
    split = _parse_split(raw, path, base)
    families, params = _parse_models(raw, path)
    settings = _parse_validate(raw, path)
    title, report_path = _parse_report(raw, path, base, name, output)
    return Pipeline(
        path=path,
        name=name,
        output=output,
        logs=logs,
        ingest=ingest,
        split=split,
        families=families,
        params=params,
        validate=settings,
        report_title=title,
        report_path=report_path,
        raw=raw,
        conditions=_parse_conditions(raw, path),
        report_horizon_s=_parse_report_horizon(raw, path),
    )


def _parse_report_horizon(raw: Mapping[str, Any], path: Path) -> float:
    """``[report] horizon_s``: the primary metric's horizon (s), positive; default 0.5."""
    value = _table(raw, "report", path).get("horizon_s", 0.5)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
        raise PipelineError(f"{path}: report.horizon_s must be a positive number of seconds")
    return float(value)


def _parse_conditions(raw: Mapping[str, Any], path: Path) -> ConditionSpec:
    """``[conditions]``: a tag name and a table of wind speeds (m/s, >= 0) per condition."""
    if "conditions" not in raw:
        return ConditionSpec()
    table = _table(raw, "conditions", path)
    tag = _expect(table.get("tag", "condition"), str, "conditions.tag", "a tag name", path)
    speeds_raw = _expect(
        table.get("wind_speed_m_s", {}), dict, "conditions.wind_speed_m_s", "a table", path
    )
    speeds = {}
    for key, value in speeds_raw.items():
        where = f"conditions.wind_speed_m_s.{key}"
        speeds[str(key)] = float(_expect(value, (int, float), where, "a speed in m/s", path))
        if speeds[str(key)] < 0:
            raise PipelineError(f"{path}: {where} must be >= 0 m/s, not {value!r}")
    return ConditionSpec(tag, speeds, True)
