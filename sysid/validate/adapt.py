"""Validation with adaptation (``sysid validate --adapt-s S``) and the ``naive-ca`` baseline.

Each held-out segment is cut at ``t0 + S`` (``t0`` its first sample): every model adapts on the
samples before it (`DynamicsModel.adapt`, a no-op for the families that do not adapt) and is
scored from ``t0 + S + SCORE_DELAY_S`` on, so that a smoothed derivative target cannot carry
the scored part into the adaptation. With ``mode="online"`` a model that has
``predict_online`` (`sysid.models.adaptive`) keeps adapting through the scored part, each
one-step prediction using only samples strictly before it; its rollouts and SCP use the
window-adapted model. The baselines are scored on the same rows.

``naive-ca`` predicts the acceleration of the step before: ``d_v[n] = d_v[n-1]`` and
``d_w[n] = d_w[n-1]`` (the held-out targets), ``p_dot = v``, Euler rates 0 as ``naive-cv``.
It needs the targets' history, not a state and an input, so it has one-step scores only.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from sysid.dataset import FlightDataset
from sysid.models.base import DynamicsModel
from sysid.models.capabilities import OnlinePredictor
from sysid.validate.rollout import RolloutResult, ValidationError, rollout_errors
from sysid.validate.scoring import predict_derivatives, rmse_of_errors

ADAPT_MODES = ("window", "online")
SCORE_DELAY_S = 0.5


class NaiveCA:
    """Constant-acceleration baseline: the previous sample's target accelerations."""

    name: ClassVar[str] = "naive-ca"
    input_columns: tuple[str, ...] = ()
    input_lag_s_ = None
    fit_time_s_ = None

    def predict(self, ds: FlightDataset) -> np.ndarray:
        """``(n, 12)`` predictions on `ds`; row 0 repeats its own target (no step before).

        Parameters
        ----------
        ds
            A flight with ``d_*`` targets.
        """
        s, d = ds.states(), ds.derivatives()
        out = np.zeros_like(d)
        out[:, 0:3] = s[:, 3:6]
        prev = np.vstack([d[:1], d[:-1]])
        out[:, 3:6], out[:, 9:12] = prev[:, 3:6], prev[:, 9:12]
        return out


naive_ca = NaiveCA()


@dataclass(frozen=True)
class AdaptedScores:
    """One model's scores on the scored parts: one-step RMSEs, rollouts, wind estimates."""

    one_step_rmse: dict[str, float]
    rollout: RolloutResult | None
    wind_estimate: list[dict[str, Any]] | None


def check_adapt(adapt_s: float | None, mode: str) -> None:
    """Raise `ValidationError` for a bad ``--adapt-s`` or ``--adapt-mode``."""
    if mode not in ADAPT_MODES:
        raise ValidationError(f"unknown adapt mode {mode!r}; use one of {', '.join(ADAPT_MODES)}")
    if adapt_s is not None and not adapt_s > 0:
        raise ValidationError(f"--adapt-s must be a positive number of seconds, got {adapt_s}")


def scored_part(ds: FlightDataset, adapt_s: float) -> tuple[float, np.ndarray]:
    """``until_s`` (adaptation end, s) and the boolean rows ``(n,)`` scored on `ds`."""
    t = ds.frame["t"].to_numpy()
    until = float(t[0] + adapt_s)
    rows = t >= until + SCORE_DELAY_S
    if rows.sum() < 2:
        raise ValidationError(
            f"{ds.name}: {ds.duration_s:.3g} s long, nothing left to score after --adapt-s "
            f"{adapt_s:g} plus {SCORE_DELAY_S} s; shorten --adapt-s"
        )
    return until, rows


def adapted_scores(
    model: Any,
    flights: Sequence[FlightDataset],
    *,
    adapt_s: float | None,
    mode: str = "window",
    rollout_options: dict[str, Any] | None = None,
) -> AdaptedScores:
    """Adapt `model` per flight (if `adapt_s`), then score it on each flight's scored part.

    Parameters
    ----------
    model
        A model (the `DynamicsModel` interface), `naive_ca` or ``naive_cv``.
    flights
        Held-out flights with ``d_*`` targets.
    adapt_s
        Seconds of each flight to adapt on; None scores every row (no adaptation; then
        only `naive_ca` is handled here).
    mode
        ``"window"`` or ``"online"`` (module docstring).
    rollout_options
        Keywords of `sysid.validate.rollout.rollout_errors` (horizon_s, integrator, ...).
    """
    errors, rollouts, winds = [], [], []
    for ds in flights:
        if adapt_s is None:
            until, rows = float("inf"), np.ones(ds.n_samples, dtype=bool)
            rows[0] = False  # naive-ca has no step before the first
        else:
            until, rows = scored_part(ds, adapt_s)
        if isinstance(model, NaiveCA):
            errors.append((model.predict(ds) - ds.derivatives())[rows])
            continue
        m = copy.deepcopy(model)
        if isinstance(m, DynamicsModel):  # the naive predictors do not adapt
            m = m.adapt(ds, until_s=until)
        if mode == "online" and isinstance(m, OnlinePredictor):
            pred = m.predict_online(ds, from_s=until).derivatives
        else:
            pred = predict_derivatives(m, ds)
        errors.append((pred - ds.derivatives())[rows])
        est = getattr(m, "wind_estimate_", None)
        if est is not None:
            winds.append(_wind_entry(ds, est))
        part = FlightDataset(ds.frame.loc[rows].reset_index(drop=True), ds.meta)
        rollouts.append(rollout_errors(m, [part], **(rollout_options or {})))
    return AdaptedScores(
        one_step_rmse=rmse_of_errors(errors),
        rollout=merge_rollouts(rollouts) if rollouts else None,
        wind_estimate=winds or None,
    )


def merge_rollouts(results: Sequence[RolloutResult]) -> RolloutResult:
    """One `RolloutResult` of several (the per-step means weighted by windows alive)."""
    first = results[0]
    alive = np.sum([r.alive for r in results], axis=0)
    groups = {}
    for key in ("pos_err_m", "vel_err_m_s", "att_err_rad", "rate_err_rad_s"):
        total = np.sum([getattr(r, key) * r.alive for r in results], axis=0)
        fallback = getattr(first, key)
        groups[key] = np.where(alive > 0, total / np.maximum(alive, 1), fallback)
    return RolloutResult(
        model=first.model,
        integrator=first.integrator,
        dt_s=first.dt_s,
        steps_s=first.steps_s,
        alive=alive,
        starts=int(sum(r.starts for r in results)),
        diverged=int(sum(r.diverged for r in results)),
        **groups,
    )


def _wind_entry(ds: FlightDataset, est: Any) -> dict[str, Any]:
    """The metrics entry of one flight's wind estimate, with the simulator's truth if found."""
    truth = wind_truth(ds, est.until_s)
    return {
        "flight": str(ds.meta.flight),
        "segment": int(ds.meta.segment),
        "wind_m_s": [float(v) for v in est.wind_m_s],
        "stderr_m_s": [float(v) for v in est.stderr_m_s],
        "until_s": float(est.until_s),
        "n_samples": int(est.n_samples),
        "method": str(est.method),
        "truth_m_s": truth,
        "error_m_s": None
        if truth is None
        else float(np.linalg.norm(np.asarray(est.wind_m_s) - np.asarray(truth))),
    }


def wind_truth(ds: FlightDataset, until_s: float) -> list[float] | None:
    """The simulator's mean wind (m/s, NED) of a simulated flight, from the ground truth its
    metadata carries (``sim_truth``, `sysid.dataset_meta.DatasetMeta.sim_truth`, as the
    grey-box truth comparison reads it); None where there is none.

    Validation compares with it; no model reads it (ARCHITECTURE.md, "sim").

    Parameters
    ----------
    ds
        A held-out flight.
    until_s
        End of the adaptation window (s); the steady part of the wind does not depend on it.
    """
    truth = ds.meta.sim_truth
    wind = truth.get("wind") if isinstance(truth, dict) else None
    if not isinstance(wind, dict) or "steady_m_s" not in wind:
        return None
    # The steady part: the profile's mean (gusts, sinusoid and turbulence average out).
    return [float(v) for v in wind["steady_m_s"]]


__all__ = [
    "ADAPT_MODES",
    "SCORE_DELAY_S",
    "AdaptedScores",
    "NaiveCA",
    "adapted_scores",
    "check_adapt",
    "merge_rollouts",
    "naive_ca",
    "wind_truth",
]
