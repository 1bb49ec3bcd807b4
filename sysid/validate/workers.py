"""Scoring each model of a validation: here, or in worker processes (``--workers N``).

`score_model` is one model's entry of the metrics file; `score_models` runs it for every
model, in this process or in a pool of forked worker processes with one torch thread each,
whose progress events come back through a queue.
"""

from __future__ import annotations

import inspect
import multiprocessing
import queue
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sysid.dataset import FlightDataset
from sysid.progress import ProgressCallback, ProgressEvent, emit
from sysid.validate.results import ModelScores, ScpSummary
from sysid.validate.rollout import NaiveCV, model_online_force_s, rollout_errors
from sysid.validate.scoring import one_step_rmse

ScpFunction = Callable[..., ScpSummary]


@dataclass(frozen=True)
class Settings:
    """What every model is scored with (the arguments of
    `sysid.validate.metrics.validate_metrics`)."""

    horizon_s: float
    integrator: str
    scp: ScpFunction | None
    stride: int | None
    max_starts: int | None
    # fitted models only, the baselines stay as defined; None: each model's own length
    online_force_s: float | None = None


def score_model(
    model: Any,
    path: Path | None,
    flights: Sequence[FlightDataset],
    settings: Settings,
    progress: ProgressCallback | None = None,
) -> ModelScores:
    """One model's entry: one-step RMSE, rollout curve and (but for ``naive-cv``) SCP.

    Parameters
    ----------
    model, path
        The model and its folder (None for an object).
    flights
        Held-out flights.
    settings
        Rollout and SCP settings.
    progress
        Passed to the SCP function.
    """
    s = settings
    is_naive = isinstance(model, NaiveCV)
    if is_naive:
        force_s = 0.0
    else:
        force_s = model_online_force_s(model) if s.online_force_s is None else s.online_force_s
    rollout = rollout_errors(
        model,
        flights,
        horizon_s=s.horizon_s,
        integrator=s.integrator,
        stride=s.stride,
        max_starts=s.max_starts,
        online_force_s=force_s,
    )
    fit_time = None if is_naive else getattr(model, "fit_time_s_", None)
    scp_result = None
    if s.scp is not None and not is_naive:
        if _takes_progress(s.scp):
            scp_result = s.scp(model, flights, progress=progress)
        else:
            scp_result = s.scp(model, flights)
    return ModelScores(
        family=str(getattr(model, "name", type(model).__name__)),
        path=None if path is None else str(path),
        fit_time_s=None if fit_time is None else float(fit_time),
        one_step_rmse=one_step_rmse(model, flights, online_force_s=force_s),
        rollout=rollout.curve(),
        scp=scp_result,
        online_force_s=None if is_naive else force_s,
    )


def _takes_progress(function: Callable[..., Any]) -> bool:
    try:
        return "progress" in inspect.signature(function).parameters
    except (TypeError, ValueError):
        return False


def score_models(
    models: Sequence[tuple[str, Any, Path | None]],
    flights: Sequence[FlightDataset],
    settings: Settings,
    *,
    workers: int = 1,
    progress: ProgressCallback | None = None,
) -> dict[str, ModelScores]:
    """`score_model` of each ``(name, model, folder)``, in order of `models`.

    Parameters
    ----------
    models
        Names, models and folders.
    flights
        Held-out flights.
    settings
        Rollout and SCP settings.
    workers
        Worker processes (1: in this process).
    progress
        Called with stage ``validate`` events per model and the SCP's events.
    """
    total = len(models)
    emit(progress, "validate", "", "start", 0, total)
    out: dict[str, ModelScores] = {}
    if workers <= 1 or total <= 1:
        for done, (name, model, path) in enumerate(models, start=1):
            emit(progress, "validate", name, "start", done - 1, total)
            out[name] = score_model(model, path, flights, settings, progress)
            emit(progress, "validate", name, "ran", done, total)
        return out
    events: multiprocessing.Queue[ProgressEvent | None] = _CONTEXT.Queue()
    drain = threading.Thread(target=_forward, args=(events, progress), daemon=True)
    drain.start()
    try:
        with ProcessPoolExecutor(
            max_workers=min(workers, total),
            mp_context=_CONTEXT,
            initializer=_init_worker,
            initargs=(events,),
        ) as pool:
            futures = {
                name: pool.submit(_score_in_worker, model, path, flights, settings)
                for name, model, path in models
            }
            for done, (name, future) in enumerate(futures.items(), start=1):
                out[name] = future.result()
                emit(progress, "validate", name, "ran", done, total)
    finally:
        events.put(None)
        drain.join(timeout=5.0)
    return out


# Forked workers start at once and inherit the loaded models and flights' modules; validation
# holds no threads of its own when it forks (the drain thread only reads the queue).
_CONTEXT = multiprocessing.get_context("fork")
_WORKER_EVENTS: Any = None


def _init_worker(events: Any) -> None:
    global _WORKER_EVENTS
    import torch

    torch.set_num_threads(1)  # the workers share the cores between them
    _WORKER_EVENTS = events


def _score_in_worker(
    model: Any, path: Path | None, flights: Sequence[FlightDataset], settings: Settings
) -> ModelScores:
    return score_model(model, path, flights, settings, _WORKER_EVENTS.put)


def _forward(events: Any, progress: ProgressCallback | None) -> None:
    while True:
        try:
            event = events.get(timeout=1.0)
        except queue.Empty:
            continue
        if event is None:
            return
        if progress is not None:
            progress(event)
