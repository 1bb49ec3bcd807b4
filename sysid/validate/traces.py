"""One-step predictions per flight, and the one-step-only metrics computed from them.

The report draws measured-against-predicted plots and the derivative targets against a forward
difference; it computes none of them: `one_step_results` does, here in validation, with the
scoring of `sysid.validate.scoring` and the baseline of `sysid.validate.rollout` (``naive-cv``:
attitude held, Euler rates 0), so a report without ``--json`` shows the numbers that
``sysid validate`` writes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sysid import __version__
from sysid.dataset import DERIVATIVE_COLUMNS, FlightDataset
from sysid.errors import SysidError
from sysid.prep.derivatives import forward_difference
from sysid.validate.adapt import NaiveCA, adapted_scores, naive_ca
from sysid.validate.metrics import _data_entry, _derivative_method
from sysid.validate.results import Metrics, ModelScores
from sysid.validate.rollout import NaiveCV, naive_cv
from sysid.validate.scoring import one_step_rmse, predict_derivatives, rmse_of_errors

DYNAMIC_TARGETS = ("d_vx", "d_vy", "d_vz", "d_wx", "d_wy", "d_wz")
COMPUTED_BY = "sysid.report (one-step only)"  # the value the report's metrics always carried


@dataclass(frozen=True)
class ModelUnderTest:
    """A model to score: its name in the results, the loaded model (None: it failed to load).

    Attributes
    ----------
    name
        The model's name in the results (its folder's name in the report).
    model
        The loaded model (the `DynamicsModel` interface), or None when it failed to load.
    family, path, fit_time_s
        From its model.json, so that a model that did not load still has a row.
    error
        Why it did not load.
    """

    name: str
    model: Any | None
    family: str
    path: str | None = None
    fit_time_s: float | None = None
    error: str | None = None


@dataclass(frozen=True)
class FlightTraces:
    """Per-sample traces of one held-out flight for the figures.

    Attributes
    ----------
    name
        The dataset's name (``flight#segment``).
    t_s, dt_s
        Time of each sample and the step (s).
    derivative_method
        Method of the dataset's ``d_*`` targets; None when the metadata names none.
    targets
        ``(n, 12)`` the ``d_*`` targets, None for a dataset without them.
    forward_difference
        ``(n, 12)`` ``(s[n+1] - s[n]) / dt`` of the states, NaN on the last row.
    target_minus_fd_rms
        RMS over samples of (target - forward difference) per `DYNAMIC_TARGETS` entry: what
        the dataset's method smooths; empty without targets.
    predictions
        Model name -> ``(n, 12)`` one-step prediction, for the models that predicted it.
    """

    name: str
    t_s: np.ndarray
    dt_s: float
    derivative_method: str | None
    targets: np.ndarray | None
    forward_difference: np.ndarray
    target_minus_fd_rms: dict[str, float]
    predictions: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def n_samples(self) -> int:
        return len(self.t_s)


@dataclass(frozen=True)
class OneStepResults:
    """What `one_step_results` returns: one-step metrics, traces per flight, problems met.

    Attributes
    ----------
    metrics
        One-step RMSEs per model, ``naive-cv`` included; ``rollout`` and ``scp`` are None.
    flights
        Per-sample traces of each held-out flight, in the order given.
    problems
        Messages for the models that did not load or could not predict a flight.
    """

    metrics: Metrics
    flights: list[FlightTraces]
    problems: list[str]


def _target_minus_fd_rms(ds: FlightDataset, fd: np.ndarray) -> dict[str, float]:
    out = {}
    for name in DYNAMIC_TARGETS:
        j = DERIVATIVE_COLUMNS.index(name)
        diff = ds.frame[name].to_numpy()[:-1] - fd[:-1, j]
        out[name] = float(np.sqrt(np.mean(diff**2))) if len(diff) else float("nan")
    return out


def _method(ds: FlightDataset) -> str | None:
    method = ds.meta.derivative_method
    return None if method is None else str(method)


def _flight_traces(ds: FlightDataset) -> FlightTraces:
    fd = forward_difference(ds.states(), ds.dt_s)
    return FlightTraces(
        name=ds.name,
        t_s=ds.t_s,
        dt_s=ds.dt_s,
        derivative_method=_method(ds),
        targets=ds.derivatives() if ds.has_derivatives else None,
        forward_difference=fd,
        target_minus_fd_rms=_target_minus_fd_rms(ds, fd) if ds.has_derivatives else {},
    )


def _predict(
    name: str,
    model: Any,
    datasets: Sequence[FlightDataset],
    flights: Sequence[FlightTraces],
    problems: list[str],
) -> list[np.ndarray]:
    """Store `model`'s predictions in `flights`; return its errors on flights with targets."""
    errors = []
    for ds, traces in zip(datasets, flights, strict=True):
        try:
            pred = predict_derivatives(model, ds)
        except SysidError as err:
            problems.append(f"model {name} cannot predict {ds.name}: {err}")
            continue
        traces.predictions[name] = pred
        if traces.targets is not None:
            errors.append(pred - traces.targets)
    return errors


def one_step_results(
    models: Sequence[ModelUnderTest], datasets: Sequence[FlightDataset]
) -> OneStepResults:
    """Predict every flight with every model; score them one step ahead, ``naive-cv`` too.

    The RMSE of a model pools the flights with derivative targets that it could predict (a
    model that cannot predict a flight, or did not load, is a problem, not an error); that is
    `sysid.validate.scoring.one_step_rmse` when it predicts them all. ``rollout`` and ``scp``
    are None: rollouts and SCP are `sysid.validate.metrics.validate_metrics`'s.

    Parameters
    ----------
    models
        The models to score, in the order of the results.
    datasets
        Held-out flights.
    """
    flights = [_flight_traces(ds) for ds in datasets]
    problems: list[str] = []
    scored = [ds for ds in datasets if ds.has_derivatives]
    scores: dict[str, ModelScores] = {}
    for entry in models:
        errors: list[np.ndarray] = []
        if entry.model is None:
            problems.append(f"model {entry.name} could not be loaded: {entry.error}")
        else:
            errors = _predict(entry.name, entry.model, datasets, flights, problems)
        scores[entry.name] = ModelScores(
            family=entry.family,
            path=entry.path,
            fit_time_s=entry.fit_time_s,
            one_step_rmse=rmse_of_errors(errors) if errors else None,
        )
    if not any(isinstance(e.model, NaiveCV) for e in models):
        scores[NaiveCV.name] = ModelScores(
            family=NaiveCV.name, one_step_rmse=one_step_rmse(naive_cv, scored) if scored else None
        )
    # naive-ca beside naive-cv, scored as validation scores it.
    scores[NaiveCA.name] = ModelScores(
        family=NaiveCA.name,
        one_step_rmse=adapted_scores(naive_ca, scored, adapt_s=None).one_step_rmse
        if scored
        else None,
    )
    metrics = Metrics(
        models=scores,
        data=[_data_entry(ds, ds.meta.path) for ds in datasets],
        sysid_version=__version__,
        derivative_method=_derivative_method(scored),
        dt_s=datasets[0].dt_s if datasets else None,
        extra={"computed_by": COMPUTED_BY},
    )
    return OneStepResults(metrics=metrics, flights=flights, problems=problems)


__all__ = [
    "DYNAMIC_TARGETS",
    "FlightTraces",
    "ModelUnderTest",
    "OneStepResults",
    "one_step_results",
]
