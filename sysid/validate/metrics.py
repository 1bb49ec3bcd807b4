"""Validation of models on held-out flights, and the metrics file (JSON) that records it.

`validate_metrics` scores each model one step ahead (`sysid.validate.scoring.one_step_rmse`,
seed eq. 7) and by open-loop rollouts (`sysid.validate.rollout.rollout_errors`), always beside
the constant-velocity predictor ``naive-cv`` on the same windows, and returns a
`sysid.validate.results.Metrics`; `validate` returns the same as its JSON dict. The file has
these keys (stable; a reader may rely on each of them)::

    {
      "format_version": 1,                        # layout of the file (absent: 1)
      "sysid_version": "0.1.0",
      "data": [                                   # one entry per held-out flight segment
        {"flight": str, "segment": int, "path": str | null, "sha256": str,
         "hash_of": "source" | "data", "samples": int, "duration_s": float}, ...
      ],
      "derivative_method": str | null,            # of the held-out d_* targets (metadata);
                                                  # several methods: sorted, joined by ", "
      "horizon_s": float,                         # as asked
      "integrator": "euler" | "rk4",
      "dt_s": float,                              # step of the data and of the rollouts
      "models": {
        NAME: {                                   # family name; the folder name when several
                                                  # folders share a family; "naive-cv"
          "family": str,
          "path": str | null,                     # model folder, null for objects
          "fit_time_s": float | null,             # null for naive-cv
          "one_step_rmse": {"d_x": float, ..., "d_wz": float,
                            "accel": float, "angular_accel": float},
          "rollout": {
            "horizon_s": float,                   # steps[-1]: H dt with H = round(horizon/dt)
            "steps": [float, ...],                # horizon of each entry, h dt, h = 1 .. H (s)
            "pos_err_m": [float, ...],            # mean 3-D position error norm per step
            "vel_err_m_s": [float, ...],          # mean 3-D velocity error norm
            "att_err_rad": [float, ...],          # mean rotation angle pred -> log
            "rate_err_rad_s": [float, ...],       # mean 3-D body-rate error norm
            "alive": [int, ...],                  # windows in each mean (not yet diverged)
            "diverged": int,                      # windows that diverged within the horizon
            "starts": int                         # windows (start points), all flights
          },
          "scp": dict | null,                     # from the scp callable; null for naive-cv
          "online_force_s": float                 # fitted models only: the online force
                                                  # length (s) one_step_rmse and rollout were
                                                  # scored with, 0 the model alone; absent
                                                  # for baselines and adapted models
        }, ...
      },
      "online_force_s": float,                    # only when given (--online-force-s): one
                                                  # length for every fitted model; absent:
                                                  # each model its own, chosen by its fit
      "truth_comparison": [                       # simulated held-out flights only, else []
        {"model": str, "flights": str, "quantity": str, "unit": str, "fitted": float,
         "truth": float, "rel_err": float | null, "identified": bool}, ...
      ]                                           # see sysid.validate.truth
    }

``sha256`` is the source log's SHA-256 where the metadata records it (``hash_of: "source"``),
else a hash of the dataset's values (``"data"``), as in model.json's ``training_data``. The
rollout definitions (windows, input lag, integrators, divergence) are those of
`sysid.validate.rollout`. Every number is finite: the file is written with
``allow_nan=False``.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from sysid import __version__
from sysid.atomic import atomic_write_text
from sysid.dataset import FlightDataset, dataset_files
from sysid.models import load_model
from sysid.models.base import EXOGENOUS_COLUMNS, MODEL_FILE, dataset_hash
from sysid.prep.ground import near_ground_fraction, without_near_ground
from sysid.progress import ProgressCallback
from sysid.validate.adapt import NaiveCA, adapted_scores, check_adapt, naive_ca
from sysid.validate.results import Metrics, ModelScores, ScpSummary
from sysid.validate.rollout import (
    INTEGRATORS,
    NaiveCV,
    ValidationError,
    common_dt,
    naive_cv,
)
from sysid.validate.truth import truth_comparison
from sysid.validate.workers import Settings, score_models

METRICS_KEYS = (
    "format_version",
    "sysid_version",
    "data",
    "derivative_method",
    "horizon_s",
    "integrator",
    "dt_s",
    "models",
    "truth_comparison",
)
MODEL_KEYS = ("family", "path", "fit_time_s", "one_step_rmse", "rollout", "scp")
ROLLOUT_KEYS = (
    "horizon_s",
    "steps",
    "pos_err_m",
    "vel_err_m_s",
    "att_err_rad",
    "rate_err_rad_s",
    "alive",
    "diverged",
    "starts",
)
# What a file must have to be read: files written before format_version have all but it.
# truth_comparison came later still: a file without it has none.
REQUIRED_KEYS = tuple(k for k in METRICS_KEYS if k not in ("format_version", "truth_comparison"))
DATA_KEYS = ("flight", "segment", "path", "sha256", "hash_of", "samples", "duration_s")

ScpFunction = Callable[[Any, Sequence[FlightDataset]], ScpSummary]
ModelSpec = str | os.PathLike[str] | Any
DataSpec = FlightDataset | str | os.PathLike[str]


def validate(
    model_dirs_or_models: ModelSpec | Iterable[ModelSpec],
    datasets: DataSpec | Iterable[DataSpec],
    *,
    horizon_s: float = 1.0,
    integrator: str = "euler",
    scp: ScpFunction | None = None,
    stride: int | None = None,
    max_starts: int | None = None,
    workers: int = 1,
    progress: ProgressCallback | None = None,
    adapt_s: float | None = None,
    adapt_mode: str = "window",
    online_force_s: float | None = None,
) -> dict[str, Any]:
    """`validate_metrics` as its JSON dict (the metrics file's content).

    Kept for the callers of the plain dict (the batch pipeline adds keys to it); new code
    takes the typed `validate_metrics`.

    Parameters
    ----------
    model_dirs_or_models, datasets, horizon_s, integrator, scp, stride, max_starts, workers
    progress
        As for `validate_metrics`.
    adapt_s, adapt_mode, online_force_s
        As for `validate_metrics`.
    """
    return validate_metrics(
        model_dirs_or_models,
        datasets,
        horizon_s=horizon_s,
        integrator=integrator,
        scp=scp,
        stride=stride,
        max_starts=max_starts,
        workers=workers,
        progress=progress,
        adapt_s=adapt_s,
        adapt_mode=adapt_mode,
        online_force_s=online_force_s,
    ).to_json()


def validate_metrics(
    model_dirs_or_models: ModelSpec | Iterable[ModelSpec],
    datasets: DataSpec | Iterable[DataSpec],
    *,
    horizon_s: float = 1.0,
    integrator: str = "euler",
    scp: ScpFunction | None = None,
    stride: int | None = None,
    max_starts: int | None = None,
    workers: int = 1,
    progress: ProgressCallback | None = None,
    adapt_s: float | None = None,
    adapt_mode: str = "window",
    drop_near_ground: bool = False,
    online_force_s: float | None = None,
) -> Metrics:
    """Score models on held-out flights: one-step RMSE, rollout curves, optional SCP.

    Parameters
    ----------
    model_dirs_or_models
        Model folders (loaded with `sysid.models.load_model`), folders holding one model folder
        per family (as ``sysid fit --model all`` writes), or model objects (anything with the
        `DynamicsModel` interface, e.g.
        ``GreyBox.from_params(**sysid.sim.truth.greybox_parameters(sidecar))``). ``naive-cv``
        is added; one given here is not added twice.
    datasets
        Held-out flights: `FlightDataset` objects, Parquet files or folders of them. They need
        controls (kind other than ``none``), ``d_*`` targets and one common time step.
    horizon_s, integrator, stride, max_starts
        Rollout settings, see `sysid.validate.rollout.rollout_errors`.
    scp
        ``scp(model, datasets) -> ScpSummary`` run for each model but ``naive-cv``; its
        summary goes under the model's ``scp`` key. None leaves every ``scp`` null. One that
        takes a ``progress`` keyword (`sysid.validate.scp.scp_across_log`) is given it.
    workers
        Score this many models at once in worker processes (one torch thread each); 1 scores
        them here, one after the other.
    progress
        Called with `sysid.progress.ProgressEvent` s: stage ``validate`` per model, and the
        events of `scp` (stage ``scp``, per window).
    adapt_s, adapt_mode
        Adapt on the first `adapt_s` seconds of each flight and score the rest, in
        ``"window"`` or ``"online"`` mode (`sysid.validate.adapt`); None: no adaptation.
    online_force_s
        Score every fitted model with the online force estimate of this length (s), one step
        ahead and in its rollouts (`sysid.validate.rollout`, "Online force"); 0: the models
        alone; None: each model with the length its fit chose (model.json's
        ``online_force``, `sysid.validate.rollout.model_online_force_s`; 0 without one).
        The baselines stay as defined. A length other than 0 is not taken with `adapt_s`, and
        adapted models are scored without it.
    drop_near_ground
        Score only the stretches away from the ground (the flights' ``near_ground``
        column), each as a flight of its own (`sysid.prep.ground.without_near_ground`); the
        metrics record ``near_ground`` (samples left out, of how many).

    Returns
    -------
    Metrics
        What the module docstring documents, typed.

    Raises
    ------
    SysidError
        A dataset without controls or without derivative targets, a model whose control kind
        or input columns the data does not have, flights with different time steps, no model
        folder at a path, or no window as long as the horizon.
    """
    if integrator not in INTEGRATORS:
        raise ValidationError(
            f"unknown integrator {integrator!r}; use one of {', '.join(INTEGRATORS)}"
        )
    check_adapt(adapt_s, adapt_mode)
    if online_force_s is not None and not (online_force_s >= 0 and math.isfinite(online_force_s)):
        raise ValidationError(
            f"online force length must be 0 or a positive number of seconds, got {online_force_s}"
        )
    if online_force_s and adapt_s is not None:
        raise ValidationError(
            "--online-force-s and --adapt-s are two ways to adapt a model; give one of them"
        )
    flights, paths = _resolve_datasets(datasets)
    _check_datasets(flights)
    extra = {}
    if drop_near_ground:
        left_out, of = near_ground_fraction(flights)
        extra["near_ground"] = {"dropped_samples": left_out, "of": of}
        flights, source = without_near_ground(flights)
        paths = [paths[k] for k in source]
    dt = common_dt(flights)
    models = _resolve_models(model_dirs_or_models)
    if not any(isinstance(m, NaiveCV) for _, m, _ in models):
        models.append((NaiveCV.name, naive_cv, None))
    models.append((NaiveCA.name, naive_ca, None))  # beside naive-cv (sysid.validate.adapt)
    for name, model, _ in models:
        _check_model_data(name, model, flights)

    force_s = None if online_force_s is None else float(online_force_s)
    settings = Settings(horizon_s, integrator, scp, stride, max_starts, force_s)
    # Adapted models and naive-ca are scored on each flight's rest (sysid.validate.adapt); the
    # others by the workers, as without adaptation.
    adapted = {n for n, m, _ in models if adapt_s is not None or isinstance(m, NaiveCA)}
    plain = [entry for entry in models if entry[0] not in adapted]
    scored = score_models(plain, flights, settings, workers=workers, progress=progress)
    rollout_options = {"horizon_s": horizon_s, "integrator": integrator, "stride": stride}
    rollout_options["max_starts"] = max_starts
    for name, model, path in models:
        if name in adapted:
            scored[name] = _adapted_entry(
                model, path, flights, adapt_s, adapt_mode, rollout_options, scp
            )
    out_models = {name: scored[name] for name, _, _ in models}
    return Metrics(
        models=out_models,
        data=[_data_entry(ds, p) for ds, p in zip(flights, paths, strict=True)],
        sysid_version=__version__,
        derivative_method=_derivative_method(flights),
        horizon_s=float(horizon_s),
        integrator=integrator,
        dt_s=dt,
        adapt_s=None if adapt_s is None else float(adapt_s),
        adapt_mode=None if adapt_s is None else adapt_mode,
        online_force_s=force_s,
        truth_comparison=truth_comparison([(n, m) for n, m, _ in models], flights),
        extra=extra,
    )


def _adapted_entry(
    model: Any,
    path: Path | None,
    flights: Sequence[FlightDataset],
    adapt_s: float | None,
    adapt_mode: str,
    rollout_options: dict[str, Any],
    scp: ScpFunction | None,
) -> ModelScores:
    """A model's scores with adaptation, or naive-ca's (`sysid.validate.adapt`)."""
    scores = adapted_scores(
        model, flights, adapt_s=adapt_s, mode=adapt_mode, rollout_options=rollout_options
    )
    is_naive = isinstance(model, (NaiveCV, NaiveCA))
    fit_time = None if is_naive else getattr(model, "fit_time_s_", None)
    scp_result = None if (scp is None or is_naive) else scp(model, flights)
    return ModelScores(
        family=str(getattr(model, "name", type(model).__name__)),
        path=None if path is None else str(path),
        fit_time_s=None if fit_time is None else float(fit_time),
        one_step_rmse=scores.one_step_rmse,
        rollout=None if scores.rollout is None else scores.rollout.curve(),
        scp=scp_result,
        wind_estimate=scores.wind_estimate,
    )


def write_metrics(metrics: Metrics | Mapping[str, Any], path: str | os.PathLike[str]) -> Path:
    """Write `metrics` as JSON (indented, sorted keys) atomically: temporary file, then rename.

    A plain dict (what `validate` returns) is read through `Metrics.from_json` first, so the
    file always has the typed layout and its ``format_version``.

    Parameters
    ----------
    metrics
        `validate_metrics`'s result, or its JSON dict (what `validate` returns).
    path
        The JSON file to write; replaced if it exists.

    Raises
    ------
    ValueError
        A value is not JSON-serialisable or not finite (NaN or infinity).
    """
    if not isinstance(metrics, Metrics):
        metrics = Metrics.from_json(metrics)
    text = json.dumps(metrics.to_json(), indent=2, sort_keys=True, allow_nan=False)
    return atomic_write_text(path, text + "\n")


def read_metrics(path: str | os.PathLike[str], *, strict: bool = True) -> Metrics:
    """Read a metrics file written by `write_metrics` (any ``format_version``).

    Parameters
    ----------
    path
        A ``metrics.json`` file.
    strict
        Insist on every top-level key (`REQUIRED_KEYS`). False reads any JSON object that
        `Metrics.from_json` takes (older files, a hand-made or batch comparison file), for
        ``sysid report --json``.

    Raises
    ------
    ValidationError
        No such file, not JSON, or a JSON value without the top-level keys (strict); a file
        that cannot be read or is no metrics record (not strict).
    """
    path = Path(path)
    if not strict:
        try:
            return Metrics.from_json(json.loads(path.read_text()))
        except (OSError, ValueError, AttributeError, TypeError) as err:
            raise ValidationError(
                f"{path}: not a readable metrics file ({err}); write one with `sysid validate`"
            ) from err
    try:
        record = json.loads(path.read_text())
    except FileNotFoundError as err:
        raise ValidationError(
            f"{path}: no such metrics file; write it with sysid validate"
        ) from err
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValidationError(f"{path}: not a JSON metrics file ({err})") from err
    missing = [k for k in REQUIRED_KEYS if not isinstance(record, dict) or k not in record]
    if missing:
        raise ValidationError(
            f"{path}: not a sysid metrics file (missing {', '.join(missing)}); "
            "write it with sysid validate"
        )
    return Metrics.from_json(record)


# -- inputs ----------------------------------------------------------------------------------


def _resolve_datasets(
    datasets: DataSpec | Iterable[DataSpec],
) -> tuple[list[FlightDataset], list[str | None]]:
    if isinstance(datasets, (FlightDataset, str, os.PathLike)):
        datasets = [datasets]
    flights: list[FlightDataset] = []
    paths: list[str | None] = []
    for item in datasets:
        if isinstance(item, FlightDataset):
            flights.append(item)
            paths.append(item.meta.path)
        else:
            for file in dataset_files(item):
                flights.append(FlightDataset.read_parquet(file))
                paths.append(str(file))
    if not flights:
        raise ValidationError("no held-out dataset given; pass --data with a Parquet file")
    return flights, paths


def _check_datasets(flights: Sequence[FlightDataset]) -> None:
    for ds in flights:
        if ds.control_kind == "none":
            raise ValidationError(
                f"{ds.name}: control kind 'none' (no controls logged); rollouts need the "
                "logged inputs: re-ingest with --controls motors|wrench_si|..."
            )
        if not ds.has_derivatives:
            raise ValidationError(
                f"{ds.name}: no derivative targets d_*; one-step validation needs them: "
                "ingest it with --deriv METHOD"
            )


def _resolve_models(specs: ModelSpec | Iterable[ModelSpec]) -> list[tuple[str, Any, Path | None]]:
    """``(name, model, folder)`` per model, named by family or, where shared, by folder."""
    if isinstance(specs, (str, os.PathLike)) or hasattr(specs, "derivative"):
        specs = [specs]
    loaded: list[tuple[Any, Path | None]] = []
    for spec in specs:
        if isinstance(spec, (str, os.PathLike)):
            for folder in _model_folders(Path(spec)):
                loaded.append((load_model(folder), folder))
        elif hasattr(spec, "derivative"):
            loaded.append((spec, None))
        else:
            raise ValidationError(
                f"{spec!r} is neither a model folder nor a model (no derivative method)"
            )
    families = [str(getattr(m, "name", type(m).__name__)) for m, _ in loaded]
    names: list[str] = []
    for (_, folder), family in zip(loaded, families, strict=True):
        name = family
        if families.count(family) > 1:
            name = folder.name if folder is not None else family
        names.append(name)
    # Still shared (the same folder name under two parents, or two objects): the path as
    # given, or a counter.
    out = []
    for i, ((model, folder), name) in enumerate(zip(loaded, names, strict=True)):
        if names.count(name) > 1:
            name = str(folder) if folder is not None else f"{name}-{names[:i].count(name) + 1}"
        out.append((name, model, folder))
    final = [n for n, _, _ in out]
    if len(set(final)) != len(final):
        raise ValidationError(f"two models would share a name in the metrics: {final}")
    return out


def _model_folders(path: Path) -> list[Path]:
    if (path / MODEL_FILE).is_file():
        return [path]
    if path.is_dir():
        subs = sorted(p for p in path.iterdir() if (p / MODEL_FILE).is_file())
        if subs:
            return subs
    raise ValidationError(
        f"{path}: no {MODEL_FILE} in it or in its sub-folders: not a model folder written by "
        "`sysid fit`"
    )


def _check_model_data(name: str, model: Any, flights: Sequence[FlightDataset]) -> None:
    kind = getattr(model, "control_kind_", None)
    columns = tuple(getattr(model, "input_columns", ()))
    for ds in flights:
        if kind is not None and ds.control_kind != kind:
            raise ValidationError(
                f"model {name!r} takes control kind {kind!r} but flight {ds.name} has "
                f"{ds.control_kind!r}; validate it on flights of its kind (or re-ingest with "
                f"--controls {kind})"
            )
        missing = [c for c in columns if c not in ds.frame.columns]
        if missing:
            raise ValidationError(
                f"model {name!r} needs input column(s) {', '.join(missing)} that flight "
                f"{ds.name} does not have (it has controls {list(ds.control_columns)})"
            )
        controls = tuple(c for c in columns if c not in EXOGENOUS_COLUMNS)
        if kind == "motors" and controls != ds.control_columns:
            raise ValidationError(
                f"model {name!r} takes motors {list(controls)} but flight {ds.name} has "
                f"{list(ds.control_columns)}; validate on flights of the same vehicle"
            )


# -- outputs ---------------------------------------------------------------------------------


def _data_entry(ds: FlightDataset, path: str | None) -> dict[str, Any]:
    ident = dataset_hash(ds)
    return {
        "flight": str(ds.meta.flight),
        "segment": int(ds.meta.segment),
        "path": path,
        "sha256": ident["sha256"],
        "hash_of": ident["hash_of"],
        "samples": int(ds.n_samples),
        "duration_s": float(ds.duration_s),
    }


def _derivative_method(flights: Sequence[FlightDataset]) -> str | None:
    methods = set()
    for ds in flights:
        method = ds.meta.derivative_method
        if method is not None:
            methods.add(str(method))
    return ", ".join(sorted(methods)) if methods else None
