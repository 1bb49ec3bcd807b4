"""Fit model families to flights, save the model folders, and score them one step ahead.

`fit_models` is what ``sysid fit`` calls: it fits one family (``model="greybox"``) into
``out_dir`` itself, or every family of `sysid.models.ALL_MODELS` (``model="all"``) into
``out_dir/<family>/``, and returns a `FitReport` with each model's one-step RMSE on the
validation flights (on the training flights when there are none, flagged in the report).

A split file assigns flights to training, validation and test::

    [split]
    train = ["hover-*", "data/day1/**/*.parquet"]
    val = ["hover-07"]
    test = ["figure8-*"]

Each entry is a glob (`fnmatch`) matched against a dataset's flight name (``meta.flight``),
its name with the segment (``flight#segment``), and its file path, both as given and relative to
the split file's folder. A flight matched by no group is left out; one matched by two groups is
an error. `Split.files` expands the path globs, relative to the split file's folder, for a call
that names no data.
"""

from __future__ import annotations

import fnmatch
import glob
import inspect
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sysid.dataset import FlightDataset
from sysid.errors import FitError, SysidError
from sysid.models import ALL_MODELS
from sysid.models.training import training_progress
from sysid.prep.ground import leave_out_near_ground, near_ground_fraction, without_near_ground
from sysid.prep.quality import affects
from sysid.progress import ProgressCallback, emit
from sysid.tomlfile import read_toml
from sysid.validate.rollout import online_force_record
from sysid.validate.scoring import one_step_rmse

SPLIT_GROUPS = ("train", "val", "test")


class SplitError(SysidError, ValueError):
    """A split file is missing, malformed, or assigns a flight to two groups."""


# -- fitting --------------------------------------------------------------------------------


def thread_params(n_threads: int) -> dict[str, dict[str, Any]]:
    """``{family: {"n_threads": n_threads}}`` for each family that trains a network.

    Those are the families whose constructor takes ``n_threads`` (torch's thread count while
    training); ``sysid fit --threads`` sets it for them all.

    Parameters
    ----------
    n_threads
        Torch threads for the networks.
    """
    return {
        name: {"n_threads": n_threads}
        for name, family in ALL_MODELS.items()
        if "n_threads" in inspect.signature(family).parameters
    }


def identification_notes(model: Any) -> tuple[str, ...]:
    """A grey-box's (or a hybrid's physics') identification record as sentences.

    Parameters
    ----------
    model
        A fitted model; families without an ``identification_`` record give none.
    """
    physics = getattr(model, "physics_", model)
    record = getattr(physics, "identification_", None)
    if not isinstance(record, Mapping):
        return ()
    notes = [*record.get("findings", []), *record.get("not_identified", [])]
    notes += [f"on a bound: {b}" for b in record.get("at_bound", [])]
    return tuple(str(n) for n in notes)


def online_force_note(record: Mapping[str, Any]) -> str:
    """The fit summary's sentence on the online force length chosen for a model.

    Parameters
    ----------
    record
        model.json's ``online_force`` (`sysid.validate.rollout.online_force_record`).
    """
    if "not_chosen" in record:
        return f"no online force: {record['not_chosen']}"
    errors = record["pos_err_m"]

    def mm(key: str) -> str:
        return "all diverged" if errors.get(key) is None else f"{1e3 * errors[key]:.0f} mm"

    alone, chosen = mm("0"), mm(f"{record['length_s']:g}")
    horizon = f"{record['horizon_s']:g} s position error on the {record['chosen_on']}, RK4"
    if record["length_s"] == 0:
        return f"online force: none helps ({horizon}: {alone} alone)"
    return (
        f"online force: {record['length_s']:g} s ({horizon}: {chosen}, {alone} alone); "
        "sysid validate applies it unless --online-force-s 0 (the table above is the model "
        "alone)"
    )


@dataclass(frozen=True)
class ModelSummary:
    """One fitted family: where it was saved, how long it took, its one-step RMSE."""

    family: str
    path: Path
    fit_time_s: float | None
    rmse: dict[str, float]
    # what the fit could not identify, a wrong geometry, coefficients on a bound (grey-box)
    notes: tuple[str, ...] = ()
    # the log-quality findings of its flights that concern this family (`quality_notes`)
    quality: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {
            "family": self.family,
            "path": str(self.path),
            "fit_time_s": self.fit_time_s,
            "rmse": self.rmse,
            "notes": list(self.notes),
            "quality": list(self.quality),
        }


def quality_notes(family: str, datasets: Sequence[FlightDataset]) -> tuple[str, ...]:
    """The log-quality findings of `datasets` that concern `family`'s fit, once each.

    Parameters
    ----------
    family
        A model family's name.
    datasets
        The flights it is fitted on (`DatasetMeta.quality`, `sysid.prep.quality.affects`).
    """
    flights: dict[str, list[str]] = {}
    for ds in datasets:
        quality = ds.meta.quality
        for finding in () if quality is None else quality.findings:
            if affects(str(finding.get("problem", "")), family):
                names = flights.setdefault(str(finding.get("message", "")), [])
                if ds.meta.flight not in names:
                    names.append(ds.meta.flight)
    return tuple(f"{', '.join(names)}: {message}" for message, names in flights.items())


@dataclass(frozen=True)
class FitReport:
    """Result of `fit_models`.

    Attributes
    ----------
    models
        Family name -> `ModelSummary`, in fitting order.
    skipped
        Family name -> reason, for families of ``model="all"`` that cannot fit this data
        (a control kind they do not take).
    evaluated_on
        ``"val"`` when the RMSE is on validation flights, ``"train"`` when none were given.
    """

    out_dir: Path
    models: dict[str, ModelSummary]
    skipped: dict[str, str]
    evaluated_on: str
    train_flights: list[str] = field(default_factory=list)
    val_flights: list[str] = field(default_factory=list)
    # (left out, of) near-ground training samples with drop_near_ground; None without.
    near_ground_dropped: tuple[int, int] | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "out_dir": str(self.out_dir),
            "models": {k: v.to_dict() for k, v in self.models.items()},
            "skipped": self.skipped,
            "evaluated_on": self.evaluated_on,
            "train_flights": self.train_flights,
            "val_flights": self.val_flights,
            "near_ground_dropped": self.near_ground_dropped,
        }


def fit_models(
    train: Sequence[FlightDataset],
    val: Sequence[FlightDataset] = (),
    model: str | Sequence[str] = "all",
    out_dir: str | os.PathLike[str] = "models",
    *,
    params: Mapping[str, Mapping[str, Any]] | None = None,
    progress: Callable[[str], None] | None = None,
    events: ProgressCallback | None = None,
    drop_near_ground: bool = False,
) -> FitReport:
    """Fit model families, save each model folder and score it one step ahead.

    Parameters
    ----------
    train
        Training flights (one control kind).
    val
        Validation flights: early stopping of the networks and the reported RMSE.
    model
        A family name of `ALL_MODELS`, several, or ``"all"``. One family is saved into
        `out_dir` itself; several or ``"all"`` into ``out_dir/<family>/``.
    out_dir
        Model folder, or folder of model folders.
    params
        Hyperparameters per family name, passed to the constructor.
    progress
        Called with each family's name before it is fitted.
    events
        Called with `sysid.progress.ProgressEvent` s: stage ``fit`` per family, stage
        ``epoch`` per training epoch of the networks (with the validation loss).
    drop_near_ground
        Leave the samples near the ground (the datasets' ``near_ground`` column) out of
        training and validation (`sysid.prep.ground.leave_out_near_ground`).

    Raises
    ------
    FitError
        No training flight, an unknown family, or a family that cannot fit the data (with
        ``"all"``, families that do not take the data's control kind are skipped instead,
        and reported).
    """
    if not train:
        raise FitError("fit: no training flight; pass at least one dataset")
    names = (
        list(ALL_MODELS) if model == "all" else [model] if isinstance(model, str) else list(model)
    )
    unknown = [n for n in names if n not in ALL_MODELS]
    if unknown or not names:
        raise FitError(
            f"fit: unknown model family {', '.join(unknown) or '(none)'}; use one of "
            f"{', '.join(ALL_MODELS)} or 'all'"
        )
    params = params or {}
    dropped = None
    choose_on = list(val) or list(train)  # the online force's choice: never the scored flights
    if drop_near_ground:
        dropped = near_ground_fraction(train)
        train, val = leave_out_near_ground(train), leave_out_near_ground(val)
        choose_on = without_near_ground(choose_on)[0]  # rollouts read no near-ground mark
    out = Path(out_dir)
    nested = model == "all" or len(names) > 1
    evaluate = list(val) if val else list(train)
    models: dict[str, ModelSummary] = {}
    skipped: dict[str, str] = {}
    for name in names:
        cls = ALL_MODELS[name]
        if model == "all" and train[0].control_kind not in cls.kinds:
            skipped[name] = (
                f"control kind {train[0].control_kind!r} not supported "
                f"(takes {', '.join(cls.kinds)})"
            )
            continue
        if progress is not None:
            progress(name)
        emit(events, "fit", name, "start", len(models), len(names) - len(skipped))
        try:
            estimator = cls(**dict(params.get(name, {})))
        except TypeError as err:  # an unknown hyperparameter
            raise FitError(f"fit: {name}: {err}; see the family's docstring") from err
        with training_progress(events, name):
            fitted = estimator.fit(train, val=val)
        fitted.online_force_ = online_force_record(
            fitted, choose_on, chosen_on="validation flights" if val else "training flights"
        )
        path = out / name if nested else out
        fitted.save(path)
        models[name] = ModelSummary(
            name,
            path,
            getattr(fitted, "fit_time_s_", None),
            one_step_rmse(fitted, evaluate),
            (*identification_notes(fitted), online_force_note(fitted.online_force_)),
            quality_notes(name, [*train, *val]),
        )
        emit(events, "fit", name, "ran", len(models), len(names) - len(skipped))
    return FitReport(
        out_dir=out,
        models=models,
        skipped=skipped,
        evaluated_on="val" if val else "train",
        train_flights=[ds.name for ds in train],
        val_flights=[ds.name for ds in val],
        near_ground_dropped=dropped,
    )


# -- splits ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class SplitDatasets:
    """Datasets of each group of a split, and the entries that matched nothing."""

    train: list[FlightDataset]
    val: list[FlightDataset]
    test: list[FlightDataset]
    unmatched: list[str]


@dataclass(frozen=True)
class Split:
    """Patterns of a split file per group (module docstring), and the file's folder."""

    train: tuple[str, ...]
    val: tuple[str, ...] = ()
    test: tuple[str, ...] = ()
    base_dir: Path = Path(".")

    def patterns(self, group: str) -> tuple[str, ...]:
        return getattr(self, group)

    def files(self) -> list[Path]:
        """Parquet files named by the path globs of every group, relative to `base_dir`."""
        found: list[Path] = []
        for group in SPLIT_GROUPS:
            for pattern in self.patterns(group):
                full = pattern if os.path.isabs(pattern) else str(self.base_dir / pattern)
                for hit in sorted(glob.glob(full, recursive=True)):
                    p = Path(hit)
                    if p.is_file() and p not in found:
                        found.append(p)
        return found

    def select(
        self,
        datasets: Sequence[FlightDataset],
        paths: Sequence[str | os.PathLike[str] | None] | None = None,
    ) -> SplitDatasets:
        """Assign `datasets` (read from `paths`, where known) to the groups.

        Raises
        ------
        SplitError
            A dataset matched by two groups, or no training dataset.
        """
        paths = list(paths) if paths is not None else [None] * len(datasets)
        if len(paths) != len(datasets):
            raise SplitError(f"{len(paths)} paths for {len(datasets)} datasets")
        groups: dict[str, list[FlightDataset]] = {g: [] for g in SPLIT_GROUPS}
        used: set[str] = set()
        for ds, path in zip(datasets, paths, strict=True):
            hits = []
            for group in SPLIT_GROUPS:
                matched = [p for p in self.patterns(group) if self._matches(p, ds, path)]
                used.update(matched)
                if matched:
                    hits.append(group)
            if len(hits) > 1:
                raise SplitError(
                    f"flight {ds.name} ({path or 'no file'}) is in split groups "
                    f"{' and '.join(hits)}; a flight may be in one group only"
                )
            if hits:
                groups[hits[0]].append(ds)
        if not groups["train"]:
            raise SplitError(
                f"the split's train patterns {list(self.train)} match none of the "
                f"{len(datasets)} dataset(s) given"
            )
        unmatched = [p for g in SPLIT_GROUPS for p in self.patterns(g) if p not in used]
        return SplitDatasets(groups["train"], groups["val"], groups["test"], unmatched)

    def _matches(
        self, pattern: str, ds: FlightDataset, path: str | os.PathLike[str] | None
    ) -> bool:
        names = [ds.meta.flight, ds.name]
        if path is not None:
            p = Path(path)
            names.append(str(path))
            names.append(p.as_posix())
            try:
                names.append(p.resolve().relative_to(self.base_dir.resolve()).as_posix())
            except ValueError:
                pass
        return any(fnmatch.fnmatchcase(n, pattern) for n in names)


def read_split(path: str | os.PathLike[str]) -> Split:
    """Read a split file (TOML, module docstring).

    Raises
    ------
    SplitError
        The file is missing or not TOML, has no ``[split]`` table, an unknown group, an entry
        that is not a list of strings, or no ``train`` entry.
    """
    path = Path(path)
    raw = read_toml(path, SplitError, "split file")
    table = raw.get("split")
    if not isinstance(table, dict):
        raise SplitError(
            f"{path}: no [split] table; write [split] with train = [...], val = [...], test = [...]"
        )
    extra = sorted(set(table) - set(SPLIT_GROUPS))
    if extra:
        raise SplitError(f"{path}: unknown split group(s) {', '.join(extra)}; use train, val, test")
    groups: dict[str, tuple[str, ...]] = {}
    for group in SPLIT_GROUPS:
        value = table.get(group, [])
        if isinstance(value, str):
            value = [value]
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise SplitError(f"{path}: split.{group} must be a list of names or globs")
        groups[group] = tuple(value)
    if not groups["train"]:
        raise SplitError(f"{path}: split.train is empty; name the training flights")
    return Split(groups["train"], groups["val"], groups["test"], base_dir=path.parent)
