"""Many SCP solves in lock step, their model evaluations batched (ARCHITECTURE.md, "batching").

A solve (`sysid.trajopt.solver.solve_steps`) is a generator: it yields a `Request` each
time it needs the model (a rollout of controls, the defects of a node trajectory, the
Jacobians at the nodes) and is sent the answer. `drive` runs many such solves together: each
round it collects one request from every unfinished solve and answers requests of one kind
together, so that

- the rollouts of all the windows advance as one batch of states: one ``model.derivative``
  call per step for every window, instead of one call per step and window;
- the defects of every window are one ``model.derivative`` call, and the Jacobians one
  ``model.jacobians`` call, over the stacked nodes of all the windows.

With ``batched=False`` each request is answered on its own, the rollouts step by step through
``model.derivative_one``: the unbatched baseline of ``bench/validate.py``. Both give the same
results to rounding; the solves themselves (subproblems, trust regions) are unchanged.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Generator, Sequence
from dataclasses import replace
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from sysid.models.capabilities import SmoothedJacobians
from sysid.trajopt.problem import N_STATES, TrackingProblem
from sysid.trajopt.result import TrackingResult

if TYPE_CHECKING:
    Solve = Generator["Request", Any, Any]
else:
    Solve = Generator


class Request(NamedTuple):
    """One model evaluation a solve needs.

    Attributes
    ----------
    kind
        ``"rollout"`` (arrays: controls ``(N, m_c)``; answer: states ``(N + 1, 12)`` and model
        inputs ``(N, m)``), ``"defects"`` (arrays: nodes ``(N + 1, 12)``, model inputs; answer
        ``(N, 12)``) or ``"jacobians"`` (arrays: states ``(N, 12)``, model inputs; answer
        ``A`` ``(N, 12, 12)``, ``B`` ``(N, 12, m)``).
    problem
        The window the request is for (its model, step and lag filter).
    arrays
        The arguments, as listed for each kind.
    sharpness
        For ``"jacobians"``: those of the model's smoothed network at this sharpness
        (`model_jacobians`); None for the exact ones.
    """

    kind: str
    problem: TrackingProblem
    arrays: tuple[np.ndarray, ...]
    sharpness: float | None = None


def drive(
    solves: Sequence[Solve],
    *,
    batched: bool = True,
    on_done: Callable[[int, TrackingResult], None] | None = None,
) -> list[TrackingResult]:
    """Run solves to their ends, answering their requests (module docstring).

    Parameters
    ----------
    solves
        Generators from `sysid.trajopt.solver.solve_steps`.
    batched
        Answer the requests of a round together (True) or one by one (False).
    on_done
        Called with the index and result of each solve as it finishes (progress).

    Returns
    -------
    The results, in the order of `solves`. Each ``wall_time_s`` is the time of that solve's own
    steps plus its share of the batched evaluations it took part in.
    """
    results: list[TrackingResult | None] = [None] * len(solves)
    spent = np.zeros(len(solves))
    pending: dict[int, Request] = {}
    answers: dict[int, Any] = {}

    def advance(i: int, answer: Any, first: bool) -> None:
        started = time.perf_counter()
        try:
            request = next(solves[i]) if first else solves[i].send(answer)
        except StopIteration as stop:
            spent[i] += time.perf_counter() - started
            results[i] = replace(stop.value, wall_time_s=float(spent[i]))
            if on_done is not None:
                on_done(i, results[i])
            return
        spent[i] += time.perf_counter() - started
        pending[i] = request

    for i in range(len(solves)):
        advance(i, None, True)
    while pending:
        if batched:
            started = time.perf_counter()
            answers = _answer_batched(pending)
            share = (time.perf_counter() - started) / len(pending)
            for i in pending:
                spent[i] += share
        else:
            answers = {}
            for i, request in pending.items():
                started = time.perf_counter()
                answers[i] = _answer_one(request)
                spent[i] += time.perf_counter() - started
        current, pending = pending, {}
        for i in current:
            advance(i, answers[i], False)
    return [r for r in results if r is not None]


def _answer_one(request: Request) -> Any:
    p = request.problem
    if request.kind == "rollout":
        return p.rollout(request.arrays[0])
    if request.kind == "defects":
        return p.defects(*request.arrays)
    return model_jacobians(p.model, *request.arrays, sharpness=request.sharpness)


def model_jacobians(
    model: Any, s: np.ndarray, u: np.ndarray, *, sharpness: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """``model.jacobians(s, u)``, or with `sharpness` those of the model's smoothed network
    (`sysid.models.capabilities.SmoothedJacobians`, the network families) where it has one.

    Parameters
    ----------
    model
        The model.
    s, u
        States ``(n, 12)`` and model inputs ``(n, m)``.
    sharpness
        Softplus sharpness of the smoothed linearisation; None for the exact Jacobians.
    """
    if sharpness is None or not isinstance(model, SmoothedJacobians):
        return model.jacobians(s, u)
    return model.smoothed_jacobians(s, u, sharpness)


def _answer_batched(pending: dict[int, Request]) -> dict[int, Any]:
    """Answers to one request per solve: requests of one kind and one model together."""
    groups: dict[tuple[str, int, int, float | None], list[int]] = {}
    for i, r in pending.items():
        # Rollouts step together only when their windows have the same length.
        length = r.problem.steps if r.kind == "rollout" else 0
        groups.setdefault((r.kind, id(r.problem.model), length, r.sharpness), []).append(i)
    answers: dict[int, Any] = {}
    for (kind, _, _, _), members in groups.items():
        requests = [pending[i] for i in members]
        if len(members) == 1:
            answers[members[0]] = _answer_one(requests[0])
        elif kind == "rollout":
            answers.update(zip(members, batched_rollouts(requests), strict=True))
        else:
            answers.update(zip(members, _stacked(kind, requests), strict=True))
    return answers


def batched_rollouts(requests: Sequence[Request]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Forward-Euler rollouts of windows of one model and one length, all windows advancing
    together: one ``model.derivative`` call per step for the whole batch of states.

    Parameters
    ----------
    requests
        ``"rollout"`` requests whose problems share the model and the number of steps.

    Returns
    -------
    Per request, states ``(N + 1, 12)`` and the model inputs ``(N, m)``, as
    `TrackingProblem.rollout` gives them.
    """
    problems = [r.problem for r in requests]
    model = problems[0].model
    inputs = np.stack([r.problem.model_inputs(r.arrays[0]) for r in requests])
    dt = np.array([p.dt_s for p in problems])[:, None]
    n_h = problems[0].steps
    states = np.empty((len(problems), n_h + 1, N_STATES))
    states[:, 0] = [p.initial_state for p in problems]
    with np.errstate(all="ignore"):
        for n in range(n_h):
            f = model.derivative(states[:, n], inputs[:, n])
            states[:, n + 1] = states[:, n] + dt * f
    return [(states[k], inputs[k]) for k in range(len(problems))]


def _stacked(kind: str, requests: Sequence[Request]) -> list[Any]:
    """Defects or Jacobians of many windows of one model from one call on the stacked rows."""
    model = requests[0].problem.model
    if kind == "defects":
        rows = np.concatenate([r.arrays[0][:-1] for r in requests])
    else:
        rows = np.concatenate([r.arrays[0] for r in requests])
    inputs = np.concatenate([r.arrays[1] for r in requests])
    bounds = np.cumsum([0] + [len(r.arrays[1]) for r in requests])
    if kind == "defects":
        with np.errstate(all="ignore"):
            f = model.derivative(rows, inputs)
        out = []
        for r, lo, hi in zip(requests, bounds[:-1], bounds[1:], strict=True):
            nodes = r.arrays[0]
            out.append(nodes[:-1] + r.problem.dt_s * f[lo:hi] - nodes[1:])
        return out
    a, b = model_jacobians(model, rows, inputs, sharpness=requests[0].sharpness)
    return [(a[lo:hi], b[lo:hi]) for lo, hi in zip(bounds[:-1], bounds[1:], strict=True)]
