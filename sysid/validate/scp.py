"""Eq. 11 solved on windows placed along held-out flights, and the summary over them.

`scp_across_log` builds a `TrackingProblem` for each window
(`sysid.trajopt.problem`), solves it with `solve_tracking`
(`sysid.trajopt.solver`) and summarises the tracking and control errors of all windows
in one `ScpSummary` (`_WindowStats.summary`), the ``scp`` entry of a model's scores.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sysid.dataset import FlightDataset
from sysid.models.base import DynamicsModel
from sysid.progress import ProgressCallback, emit
from sysid.trajopt.problem import TrackingError, TrackingProblem
from sysid.trajopt.result import TrackingResult
from sysid.trajopt.solver import solve_tracking_many
from sysid.validate.results import ScpSummary
from sysid.validate.settings import DEFAULT_MAX_WINDOWS

__all__ = ["DEFAULT_MAX_WINDOWS", "scp_across_log"]

# Options of `TrackingProblem.from_flight`; the others go to `solve_tracking`.
_PROBLEM_KEYS = frozenset({"bounds", "widen", "state_scale", "rate_weight"})


def scp_across_log(
    model: DynamicsModel,
    datasets: Sequence[FlightDataset],
    *,
    steps: int = 50,
    every: int | None = None,
    max_windows: int | None = DEFAULT_MAX_WINDOWS,
    batched: bool = True,
    progress: ProgressCallback | None = None,
    **options: Any,
) -> ScpSummary:
    """Solve eq. 11 on windows along held-out flights and summarise the results.

    Parameters
    ----------
    model
        Fitted model.
    datasets
        Held-out flights.
    steps
        Window length ``N_H`` (steps).
    every
        Start a window every this many samples; default `steps` (windows side by side).
    max_windows
        Use at most this many windows per flight, spread evenly over its windows (default
        `DEFAULT_MAX_WINDOWS`; None for all of them).
    batched
        Solve the windows in lock step with batched model evaluations (the default), or one by
        one (the baseline of ``bench/validate.py``; the same results).
    progress
        Called with a `sysid.progress.ProgressEvent` of stage ``scp`` as each window is solved.
    **options
        Passed to `TrackingProblem.from_flight` (``widen``, ``state_scale``, ``rate_weight``,
        ``bounds``) and to `solve_tracking` (``max_iter``, ``ftol``, ...).

    Returns
    -------
    ScpSummary
        ``steps``, ``every``, ``max_windows`` (the budget per flight, None for none),
        ``windows`` (count), ``converged_frac``; ``pos_rmse_m`` and ``att_rmse_rad``, the RMS
        over all windows and steps 1..N of the 3-D position and Euler-angle error of the
        optimised trajectory against the log; ``control_rmse``, the RMS of the optimised minus
        logged commands divided by each command's range (``meta.controls.range``, else
        the range seen), over windows, steps and controls; ``median_solve_s`` and
        ``p95_solve_s``; ``median_iterations``. Statistics are None without windows.
    """
    every = steps if every is None else int(every)
    if steps < 1 or every < 1:
        raise TrackingError(f"scp_across_log: steps ({steps}) and every ({every}) must be >= 1")
    problem_opts = {k: v for k, v in options.items() if k in _PROBLEM_KEYS}
    solve_opts = {k: v for k, v in options.items() if k not in _PROBLEM_KEYS}
    if max_windows is not None and max_windows < 1:
        raise TrackingError(f"scp_across_log: max_windows ({max_windows}) must be >= 1")
    problems = [
        TrackingProblem.from_flight(model, ds, int(start), steps, **problem_opts)
        for ds in datasets
        for start in _window_starts(ds.n_samples, steps, every, max_windows)
    ]
    name = str(getattr(model, "name", type(model).__name__))
    finished = [0]

    def done(_index: int, _result: TrackingResult) -> None:
        finished[0] += 1
        emit(progress, "scp", name, "ran", finished[0], len(problems))

    emit(progress, "scp", name, "start", 0, len(problems))
    results = solve_tracking_many(model, problems, batched=batched, on_done=done, **solve_opts)
    stats = _WindowStats()
    for problem, result in zip(problems, results, strict=True):
        stats.add(problem, result)
    return stats.summary(steps, every, max_windows)


def _window_starts(
    n_samples: int, steps: int, every: int, max_windows: int | None = None
) -> np.ndarray:
    """First samples of the windows of `steps` steps, one every `every` samples, in a flight
    of `n_samples`; at most `max_windows` of them, spread evenly."""
    starts = np.arange(0, n_samples - steps, every)
    if max_windows is not None and len(starts) > max_windows:
        pick = np.linspace(0, len(starts) - 1, max_windows).round().astype(int)
        starts = starts[np.unique(pick)]
    return starts


@dataclass
class _WindowStats:
    """Per-window results collected for the summary: solve time, iterations, convergence, and
    the squared errors of each window whose rollout is finite."""

    pos_sq: list[np.ndarray] = field(default_factory=list)
    att_sq: list[np.ndarray] = field(default_factory=list)
    ctrl_sq: list[np.ndarray] = field(default_factory=list)
    times: list[float] = field(default_factory=list)
    iterations: list[int] = field(default_factory=list)
    converged: list[bool] = field(default_factory=list)

    def add(self, problem: TrackingProblem, res: TrackingResult) -> None:
        self.times.append(res.wall_time_s)
        self.iterations.append(res.iterations)
        self.converged.append(res.success)
        err = res.states[1:] - problem.reference[1:]
        if not np.all(np.isfinite(err)):
            return  # counted as a window, left out of the error statistics
        self.pos_sq.append(np.sum(err[:, 0:3] ** 2, axis=1))
        att = err[:, 6:9]
        att = np.arctan2(np.sin(att), np.cos(att))
        self.att_sq.append(np.sum(att**2, axis=1))
        self.ctrl_sq.append(((res.controls - problem.logged_controls) / problem.span) ** 2)

    def summary(self, steps: int, every: int, max_windows: int | None = None) -> ScpSummary:
        """What `scp_across_log` returns (its docstring lists the fields)."""
        n = len(self.times)
        times, iterations = self.times, self.iterations
        return ScpSummary(
            steps=int(steps),
            every=int(every),
            max_windows=None if max_windows is None else int(max_windows),
            windows=n,
            converged_frac=float(np.mean(self.converged)) if n else None,
            pos_rmse_m=_rms(self.pos_sq),
            att_rmse_rad=_rms(self.att_sq),
            control_rmse=_rms(self.ctrl_sq),
            median_solve_s=float(np.median(times)) if n else None,
            p95_solve_s=float(np.percentile(times, 95)) if n else None,
            median_iterations=float(np.median(iterations)) if n else None,
        )


def _rms(parts: list[np.ndarray]) -> float | None:
    """Root mean square of all the values of `parts`; None for none."""
    if not parts:
        return None
    return float(np.sqrt(np.mean(np.concatenate([q.ravel() for q in parts]))))
