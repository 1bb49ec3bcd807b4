"""One-step scoring: predicted against target derivatives, RMSE per target (seed eq. 7).

Validation and the report score with these functions; they depend on the models only, not on
fitting (layers in ARCHITECTURE.md: fit < validate < report).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from sysid.dataset import DERIVATIVE_COLUMNS, FlightDataset
from sysid.models import model_inputs
from sysid.models.base import ACCEL_INDEX, ANGULAR_ACCEL_INDEX
from sysid.validate.rollout import ValidationError, online_force_at


def predict_derivatives(model: Any, ds: FlightDataset) -> np.ndarray:
    """``(n, 12)`` one-step prediction of `model` on `ds`, inputs through its input lag.

    Parameters
    ----------
    model
        A fitted model (the `DynamicsModel` interface).
    ds
        A flight holding the states and the model's input columns.
    """
    return np.asarray(model.derivative(ds.states(), model_inputs(model, ds)), dtype=float)


def one_step_rmse(
    model: Any, datasets: Sequence[FlightDataset], *, online_force_s: float = 0.0
) -> dict[str, float]:
    """One-step RMSE of every ``d_*`` target over all samples of `datasets` (seed eq. 7).

    Inputs pass through the model's input lag flight by flight. Besides one entry per target
    (unit of the target per second), ``accel`` = sqrt(mean_n |e_n|^2) over the three linear
    accelerations (m/s^2) and ``angular_accel`` likewise (rad/s^2).

    Parameters
    ----------
    model
        A fitted model (the `DynamicsModel` interface).
    datasets
        Flights with derivative targets and the model's input columns; at least one.
    online_force_s
        Add to the linear accelerations the online force estimate of this length from the
        samples before each row (`sysid.validate.rollout.online_force_at`); 0: the model alone.

    Raises
    ------
    ValidationError
        No dataset, or a dataset without derivative targets.
    """
    if not datasets:
        raise ValidationError("one-step RMSE needs at least one dataset")
    errors = []
    for ds in datasets:
        if not ds.has_derivatives:
            raise ValidationError(
                f"{ds.name} has no derivative targets; ingest it with --deriv METHOD"
            )
        predicted = predict_derivatives(model, ds)
        e = predicted - ds.derivatives()
        if online_force_s > 0:
            rows = np.arange(ds.n_samples)
            e[:, 3:6] += online_force_at(model, ds, rows, online_force_s, predicted[:, 3:6])
        errors.append(e)
    return rmse_of_errors(errors)


def rmse_of_errors(errors: Sequence[np.ndarray]) -> dict[str, float]:
    """RMSE per ``d_*`` target and the ``accel`` / ``angular_accel`` aggregates of ``(n, 12)``
    derivative errors, pooled over flights.

    Parameters
    ----------
    errors
        One ``(n, 12)`` array per flight: predicted minus target derivatives, in the order of
        `sysid.dataset.DERIVATIVE_COLUMNS`.
    """
    e = np.concatenate(errors)
    out = {name: float(np.sqrt(np.mean(e[:, j] ** 2))) for j, name in enumerate(DERIVATIVE_COLUMNS)}
    out["accel"] = float(np.sqrt(np.mean(np.sum(e[:, list(ACCEL_INDEX)] ** 2, axis=1))))
    out["angular_accel"] = float(
        np.sqrt(np.mean(np.sum(e[:, list(ANGULAR_ACCEL_INDEX)] ** 2, axis=1)))
    )
    return out


__all__ = ["one_step_rmse", "predict_derivatives", "rmse_of_errors"]
