"""Sequential convex programming for the tracking problem of eq. 11 (`solve_tracking`).

The problem, its cost ``J`` and the model's linearisation are in
`sysid.trajopt.problem`; this module is the iteration that minimises it.

`solve_tracking` runs sequential convex programming. An iterate is the controls and a state
trajectory at the nodes ``n = 0..N`` that need not obey the dynamics yet; its *defects*
``c(n) = s(n) + f(s(n), u(n)) dt - s(n + 1)`` say by how much. The first iterate is the
rollout of the initial controls (no defects). Then:

1. linearise the dynamics at the nodes with ``model.jacobians`` (one call for all steps);
2. eliminate the states: under the linearised dynamics they are affine in the controls,
   ``s = nodes + h + G du``, with ``G`` built by forward propagation and ``h`` the defects
   carried forward, so the subproblem is a quadratic program in the ``N x m`` controls
   alone, with box constraints = trust region (infinity norm, a fraction of each command span)
   intersected with the control bounds. Its solution closes the linearised defects;
3. solve it from the Newton step clipped to the box (when the Newton step is inside the box
   it is the solution): by default (``solver="qp"``) with projected Newton on the box QP
   (`sysid.trajopt.boxqp`: the variables at a bound whose gradient points outward are held,
   the others take the Newton step of their block of ``H``, searched along its projection
   onto the box; a few Cholesky factors of at most ``N m_c`` rows, exact at the end); or
   (``solver="slsqp"``, the seed's reference) with ``scipy.optimize.minimize(method="SLSQP")``
   and exact gradients, after the change of variables ``du = L^-T z`` by the Cholesky factor
   of ``H = L L^T``: SLSQP starts from an identity Hessian, which is then the true one, so it
   takes a few iterations instead of hundreds;
4. move the nodes to the states the linearisation predicts and the controls by the step,
   and accept the step if the ratio of the actual decrease of the merit function
   ``J(nodes) + mu sum |c / state_scale|`` (defects evaluated in one model call) to the
   decrease the subproblem predicted is above `ACCEPT_RATIO`; grow the trust region after a
   good step that reached its edge, shrink it after a rejected one (an accepted step keeps
   it, `POOR_RATIO`: on a ReLU network a step's ratio stays low at every scale). For each trial
   step the penalty weight ``mu`` is twice the largest multiplier of the linearised dynamics
   at that step (one backward pass), which makes the merit function exact there. Where the
   step is not well predicted (ratio below `GOOD_RATIO`), the rollout of the new controls,
   an iterate without defects, is tried as well and the one of lower merit kept: far from
   the solution the penalty on the nodes' defects can condemn a step whose rollout is good.

Linearising at the nodes rather than at a fresh rollout (multiple shooting, condensed) keeps
the nonlinearity of a long rollout out of each step: on the grey-box tracking problem of
``bench/scp.py`` it takes 5 linearisations where linearising each rollout took 9 and 4
rejected steps. The result's states are the model's own rollout, and its cost their ``J``:
the rollout of the last iterate's controls or, where it was better, of an earlier one (the
start, or one tried for a step), as an unconverged solve can leave the nodes off the
dynamics.

Networks of ReLU units (`sysid.models.nn`, `sysid.models.hybrid`) make the dynamics piecewise
linear and the tracking cost piecewise quadratic, with tens of thousands of kinks along a
50-step window. Their exact Jacobians describe one piece only: the ratio test then holds the
trust region at a thousandth of the command span and, at a crease of the cost, shrinks it to
nothing at a point that is not a minimum (on the NanoBench held-out windows such solves ended
a median 3-6 % above the cost reached from the same start, up to 50 %). So the networks are
linearised *smoothed* while every rollout, defect and cost uses the real network: each ReLU is
replaced by ``softplus(beta z) / beta`` in the Jacobians (``model.smoothed_jacobians``),
which averages the slopes over a width ``1 / beta`` of each unit's normalised pre-activation
and so predicts what a step of the trust region's size does. The sharpness is raised in
stages (`DEFAULT_SMOOTHING`, a smoothing continuation): when a stage converges, or its trust
region collapses because its averaged slopes are too coarse there, the next, sharper stage
goes on from its iterate; the last stage's test decides convergence (a point where the
slopes averaged over ``1 / 300`` of a unit's pre-activation predict no further decrease
that the real rollouts give: stationarity at that scale, the notion of stationarity a
nonsmooth cost admits). Models that are no `sysid.models.capabilities.SmoothedJacobians` are
solved in one exact stage.

Converged means within 1 % of a tight reference solve (the same SCP from the same start, two
sharper stages, tolerances 1e4-1e6 times tighter; ARCHITECTURE.md, "SCP convergence"). On the
networks the merit often falls steadily by 0.05-0.1 % a step for a hundred steps before it
levels out, so the stall test (below) is at 1e-4 and a solve may take 400 linearisations; with
a stall test at 1e-3 and a radius halved after each poor accepted step, 21-32 % of the
NanoBench held-out network windows stopped 1-49 % above the reference while "converged"
(tests/trajopt/test_real_convergence.py holds it on real windows).

Stopping criteria (`TrackingStatus`): converged when an accepted step lowers the merit by
less than ``ftol`` relative (default 1e-5) and the subproblem predicted as little (MINPACK's
test; where the trust region stays small, as at the kinks of a ReLU network's dynamics, this
ends the solve), with the defect penalty below ``ftol`` of the merit; when such a step, the
trust region not limiting it, is below ``xtol`` (fraction of the command span); when the
subproblem, its trust region inactive, predicts less than ``ftol`` relative decrease (a
stationary point within the bounds; checked before any rollout); when two accepted steps
running each lower it by less than ``stall_tol`` relative, the defects closed (the slow linear
convergence of piecewise-linear dynamics); when the trust region of a network's last
smoothing stage, which accepted steps, shrinks below ``min_radius`` (`CONVERGED_CREASE`: at a
crease of the cost; on the NanoBench held-out windows all such solves ended within 1 % of the
reference); or when the merit is below ``atol``. Not converged when ``max_iter``
linearisations are used up, when the trust region otherwise shrinks below ``min_radius``
(the model and its linearisation disagree), or when the rollout from the initial guess is not
finite.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import cho_factor, solve_triangular
from scipy.optimize import minimize

from sysid.dataset import FlightDataset
from sysid.models.base import DynamicsModel
from sysid.models.capabilities import SmoothedJacobians
from sysid.trajopt.boxqp import solve_box_qp
from sysid.trajopt.lockstep import Request, Solve, drive
from sysid.trajopt.problem import N_STATES, TrackingError, TrackingProblem, sensitivity_gram
from sysid.trajopt.result import TrackingResult, TrackingStatus

ACCEPT_RATIO = 0.1  # accept a step when actual / predicted decrease exceeds this
GOOD_RATIO = 0.75  # and grow the trust region above this ratio (if the step hit its edge)
# Shrink it below this ratio. On a ReLU network the ratio of a step at the trust region's edge
# stays at 0.2-0.6 from a tenth to a thousandth of the command span (the kinks are dense at
# every scale), so shrinking on an accepted step only slowed the descent: on the NanoBench
# held-out windows a radius halved at ratios 0.1-0.25 left solves creeping at 1e-3 of the span
# for a hundred steps. An accepted step now keeps the radius; a rejected one shrinks it.
POOR_RATIO = ACCEPT_RATIO
SHRINK = 0.5  # a rejected step shrinks the trust region to this fraction of its length
RIDGE = 1e-10  # relative ridge on the subproblem Hessian, for a safe Cholesky factor
# ReLU networks make the tracking cost piecewise quadratic and the Gauss-Newton model poor at
# the trust region's scale: the merit then falls linearly and rarely meets MINPACK's test. On
# the NanoBench held-out windows it often falls steadily by 0.05-0.1 % a step for a hundred
# steps before it levels out: a stall test at 1e-3 stopped 21-32 % of the network windows 1-49 %
# above a tight reference solve; at 1e-4, 0-3 of 34 per family (ARCHITECTURE.md, "SCP
# convergence"; tests/trajopt/test_real_convergence.py holds it on real windows).
DEFAULT_STALL_TOL = 1e-4
# Softplus sharpnesses of the smoothed linearisation of the networks, stage by stage (module
# docstring): each stage starts from where the last converged, the last nearly exact.
DEFAULT_SMOOTHING: tuple[float, ...] = (10.0, 30.0, 100.0, 300.0)
# The networks' smoothing stages converge linearly near the end: on the NanoBench held-out
# windows the median solve takes 50-60 linearisations, but in two windows of nn-adaptive the
# first stage creeps for about 300 (its trust region held at 2e-5 to 4e-4 of the span) before
# it collapses and the sharper stages go on; at a cap of 300 they stopped 2.5 % and 34 % above
# the reference, at 400 (the reference's own cap) within 1 % (ARCHITECTURE.md, "SCP
# convergence"). The cap moves the median solve time little, and a solve it stops says it is
# unconverged.
DEFAULT_MAX_ITER = 400
# How the subproblem is solved: "qp", projected Newton on the condensed box QP
# (`sysid.trajopt.boxqp`), or "slsqp", the seed's reference (module docstring).
SOLVERS: tuple[str, ...] = ("qp", "slsqp")
DEFAULT_SOLVER = "qp"
STAGE_RADIUS = 0.1
STAGE_STALL_FACTOR = 1.0


# -- the solver -------------------------------------------------------------------------------


def solve_tracking(
    model: DynamicsModel,
    window: TrackingProblem | FlightDataset,
    *,
    initial_controls: np.ndarray | None = None,
    max_iter: int = DEFAULT_MAX_ITER,
    ftol: float = 1e-5,
    xtol: float = 1e-7,
    atol: float = 1e-14,
    radius: float = 0.1,
    max_radius: float = 1.0,
    min_radius: float = 1e-8,
    stall_tol: float | None = DEFAULT_STALL_TOL,
    smoothing: float | Sequence[float] | None = DEFAULT_SMOOTHING,
    solver: str = DEFAULT_SOLVER,
    max_trials: int | None = None,
    **problem_options: Any,
) -> TrackingResult:
    """Track a logged window with `model` by sequential convex programming (module docstring).

    Parameters
    ----------
    model
        Fitted model.
    window
        A `TrackingProblem` for `model`, or a `FlightDataset` tracked over its whole length
        (through `TrackingProblem.from_flight` with `problem_options`).
    initial_controls
        Initial guess ``(N, m_c)``; default the logged commands (clipped to the bounds).
    max_iter
        Limit on linearisations, over all the smoothing stages.
    ftol
        Converged when an accepted step lowers the merit function by less than this
        fraction and the subproblem predicted as little (the defects closed to within it),
        or the subproblem, its trust region inactive, predicts less.
    xtol
        Converged when such a step is below this fraction of the command span (infinity
        norm).
    atol
        Converged when the merit function is below this value.
    radius, max_radius, min_radius
        Initial, largest and smallest trust-region radius (fraction of the command span,
        infinity norm); below `min_radius` the solve stops unconverged.
    stall_tol
        Converged (`TrackingStatus.CONVERGED_STALL`) when two accepted steps running lower
        the merit by less than this fraction each, the defects closed; None turns the test
        off (the reference solves of the tests).
    smoothing
        Softplus sharpness ``beta`` of the smoothed linearisation of a network model, or an
        increasing sequence of them solved in turn (module docstring); None for the exact
        Jacobians. Ignored for models without ``smoothed_jacobians``.
    solver
        How each subproblem is solved: ``"qp"`` (projected Newton on the condensed box QP,
        `sysid.trajopt.boxqp`) or ``"slsqp"`` (SLSQP in Cholesky-preconditioned variables,
        the seed's reference).
    max_trials
        Trial steps per linearisation before the solve stops (`TrackingStatus.MAX_ITERATIONS`,
        the best rollout seen returned); None: until one is accepted or the trust region
        collapses. A real-time iteration (`sysid.control.mpc`) bounds its time with it.
    **problem_options
        Keywords of `TrackingProblem.from_flight` (``bounds``, ``widen``, ``state_scale``,
        ``rate_weight``) when `window` is a `FlightDataset`.

    Returns
    -------
    TrackingResult

    Raises
    ------
    TrackingError
        `window` is a problem for another model, or the data do not fit the model.
    """
    problem = _problem_for(model, window, problem_options)
    options = SolveOptions(
        max_iter,
        ftol,
        xtol,
        atol,
        radius,
        max_radius,
        min_radius,
        stall_tol,
        smoothing,
        solver,
        max_trials,
    )
    return drive([solve_steps(problem, options, initial_controls)], batched=False)[0]


def solve_tracking_many(
    model: DynamicsModel,
    problems: Sequence[TrackingProblem],
    *,
    batched: bool = True,
    on_done: Callable[[int, TrackingResult], None] | None = None,
    **options: Any,
) -> list[TrackingResult]:
    """`solve_tracking` of many windows of one model in lock step, the model evaluated for all
    of them at once (`sysid.trajopt.lockstep`).

    Parameters
    ----------
    model
        Fitted model; every problem must be built for it.
    problems
        The windows, each from `TrackingProblem.from_flight(model, ...)`.
    batched
        Batch the model evaluations of the windows (True), or evaluate them window by
        window and the rollouts step by step (False: the same results, the baseline of
        ``bench/validate.py``).
    on_done
        Called with the index and result of each window as its solve finishes.
    **options
        Settings of `solve_tracking` (``max_iter``, ``ftol``, ``stall_tol``, ...).

    Returns
    -------
    One `TrackingResult` per problem, in order.
    """
    settings = SolveOptions(**options)
    for problem in problems:
        _problem_for(model, problem, {})
    solves = [solve_steps(p, settings) for p in problems]
    return drive(solves, batched=batched, on_done=on_done)


@dataclass(frozen=True)
class SolveOptions:
    """The settings of `solve_tracking` (its docstring), for `solve_steps`."""

    max_iter: int = DEFAULT_MAX_ITER
    ftol: float = 1e-5
    xtol: float = 1e-7
    atol: float = 1e-14
    radius: float = 0.1
    max_radius: float = 1.0
    min_radius: float = 1e-8
    stall_tol: float | None = DEFAULT_STALL_TOL
    smoothing: float | Sequence[float] | None = DEFAULT_SMOOTHING
    solver: str = DEFAULT_SOLVER
    max_trials: int | None = None

    def __post_init__(self) -> None:
        if self.max_trials is not None and self.max_trials < 1:
            raise TrackingError(f"solve_tracking: max_trials ({self.max_trials}) must be >= 1")
        if self.solver not in SOLVERS:
            raise TrackingError(
                f"solve_tracking: solver {self.solver!r} is not one of {list(SOLVERS)}"
            )


def solve_steps(
    problem: TrackingProblem,
    options: SolveOptions,
    initial_controls: np.ndarray | None = None,
) -> Solve:
    """The solve of `problem` as a generator of model evaluations (`sysid.trajopt.lockstep`):
    it yields each `Request` it needs and returns the `TrackingResult`.

    Parameters
    ----------
    problem
        The window to track.
    options
        Solver settings.
    initial_controls
        Initial guess ``(N, m_c)``; default the logged commands.
    """
    o = options
    solver = _Solver(
        problem, o.ftol, o.xtol, o.atol, o.radius, o.max_radius, o.min_radius, o.stall_tol
    )
    solver.method, solver.max_trials = o.solver, o.max_trials
    # Only the network families have a smoothed linearisation: the others solve once, exactly.
    smoothable = isinstance(problem.model, SmoothedJacobians)
    solver.stages = _stages(o.smoothing) if smoothable else (None,)
    return solver.run(initial_controls, o.max_iter)


def _stages(smoothing: float | Sequence[float] | None) -> tuple[float | None, ...]:
    """The sharpnesses of the smoothed linearisation, stage by stage (None: exact)."""
    if smoothing is None or isinstance(smoothing, (int, float)):
        return (smoothing,)
    return tuple(smoothing) or (None,)


def _problem_for(
    model: DynamicsModel, window: TrackingProblem | FlightDataset, problem_options: dict[str, Any]
) -> TrackingProblem:
    """The problem `solve_tracking` solves: `window` itself, checked to be for `model`, or the
    whole of a flight."""
    if isinstance(window, FlightDataset):
        return TrackingProblem.from_flight(
            model, window, 0, window.n_samples - 1, **problem_options
        )
    if window.model is not model:
        raise TrackingError(
            "solve_tracking: the TrackingProblem was built for another model; build it "
            "with TrackingProblem.from_flight(model, ...)"
        )
    if problem_options:
        raise TrackingError(
            f"solve_tracking: options {sorted(problem_options)} only apply when window is "
            "a FlightDataset; set them on the TrackingProblem"
        )
    return window


@dataclass
class _Subproblem:
    """The linearisation at an iterate and its quadratic model of ``J`` in scaled controls.

    ``J`` of the linearised states is ``model0 + q(d)``, ``q(d) = g.d + d.H.d / 2``; the
    linearised defects are zero after any step.
    """

    sensitivity: np.ndarray  # G (N, 12, N m_c), per unit of command
    carried: np.ndarray  # h (N, 12), the defects carried forward
    transition: np.ndarray  # (N, 12, 12)
    model0: float  # J of nodes + h, the model at d = 0
    grad: np.ndarray  # g (n,)
    hessian: np.ndarray  # H (n, n)
    chol: np.ndarray  # L in its lower triangle (the upper one unset), H = L L^T
    b: np.ndarray  # L^-1 g
    newton: np.ndarray  # unconstrained minimiser -H^-1 g
    _inv_t: np.ndarray | None = None

    @property
    def inv_t(self) -> np.ndarray:
        """``L^-T`` (n, n), formed only when SLSQP is needed."""
        if self._inv_t is None:
            eye = np.eye(len(self.chol))
            self._inv_t = solve_triangular(
                self.chol, eye, lower=True, trans="T", check_finite=False
            )
        return self._inv_t

    def value(self, d: np.ndarray) -> float:
        return float(self.grad @ d + 0.5 * d @ self.hessian @ d)


@dataclass
class _Iterate:
    """Controls, the state trajectory at the nodes, the model inputs and the defects."""

    controls: np.ndarray  # (N, m_c)
    nodes: np.ndarray  # (N + 1, 12)
    model_u: np.ndarray  # (N, m)
    defects: np.ndarray  # (N, 12)


@dataclass
class _Best:
    """The best rollout seen: its ``J`` and its iterate (no defects)."""

    cost: float
    iterate: _Iterate

    def offer(self, cost: float, iterate: _Iterate) -> None:
        if cost < self.cost:
            self.cost, self.iterate = cost, iterate


@dataclass
class _Progress:
    """A solve between iterations: the iterate, the best rollout, the counters."""

    it: _Iterate
    best: _Best
    history: list[float]  # the merit after each iteration (`TrackingResult.cost_history`)
    radius: float  # trust region, fraction of the command span
    iterations: int = 0
    rejected: int = 0
    stalls: int = 0  # accepted steps running that lowered the merit by less than stall_tol
    stage_steps: int = 0  # steps accepted in the current smoothing stage
    status: TrackingStatus | None = None
    stage: int = 0  # index of the current smoothing sharpness


@dataclass
class _Trial:
    """A trial step ``d`` within the trust region, and how well the subproblem predicted it."""

    d: np.ndarray
    step: float  # infinity norm of d
    inside: bool  # the trust region did not limit the step
    new: _Iterate  # the iterate after the step (or its rollout, where that was better)
    cost: float  # merit of the current iterate at this step's penalty weight
    predicted: float  # decrease the subproblem predicts
    new_cost: float = float("nan")  # merit of `new`
    ratio: float = -np.inf  # actual / predicted decrease


class _Solver:
    """One solve of a `TrackingProblem`: the options, the penalty weight and the SLSQP count."""

    def __init__(
        self,
        problem: TrackingProblem,
        ftol: float,
        xtol: float,
        atol: float,
        radius: float,
        max_radius: float,
        min_radius: float,
        stall_tol: float | None = DEFAULT_STALL_TOL,
    ) -> None:
        self.p = problem
        self.stall_tol = stall_tol
        self.ftol, self.xtol, self.atol = ftol, xtol, atol
        self.radius, self.max_radius, self.min_radius = radius, max_radius, min_radius
        n_h, m_c = problem.steps, problem.n_controls
        # Scaled controls x = u / span; the rate regulariser rho/N |D x|^2 as a matrix: D^T D
        # of the first differences is tridiagonal per control (2 inside, 1 at the ends, -1
        # beside), laid out directly rather than multiplied out.
        n = n_h * m_c
        diag = np.full(n, 2.0)
        diag[:m_c] = diag[n - m_c :] = 1.0 if n_h > 1 else 0.0
        rate = np.diag(diag)
        idx = np.arange(n - m_c)
        rate[idx, idx + m_c] = rate[idx + m_c, idx] = -1.0
        self.rate_hessian = (2.0 * problem.rate_weight / n_h) * rate
        self.weight = 1.0 / problem.state_scale
        self.span_flat = np.tile(problem.span, n_h)
        self.penalty_weight = 0.0
        self.sub_iterations = 0
        self.method = DEFAULT_SOLVER
        self.max_trials: int | None = None
        self.stages: tuple[float | None, ...] = _stages(DEFAULT_SMOOTHING)

    # -- pieces ---------------------------------------------------------------------------
    def penalty(self, it: _Iterate) -> float:
        """The defects' l1 norm, in units of the state scales."""
        return float(np.sum(np.abs(it.defects) * self.weight))

    def merit(self, it: _Iterate) -> float:
        p = self.p
        value = p.tracking_cost(it.nodes) + p.regulariser(it.controls)
        return value + self.penalty_weight * self.penalty(it)

    def subproblem(self, it: _Iterate, sharpness: float | None = None) -> Solve:
        p = self.p
        n_h = p.steps
        jac = yield Request("jacobians", p, (it.nodes[:-1], it.model_u), sharpness)
        g, h, transition = p.linearisation(it.nodes, it.model_u, it.defects, jacobians=jac)
        gs = (g * self.weight[None, :, None] * self.span_flat[None, None, :]).reshape(
            n_h * N_STATES, -1
        )
        r0 = ((it.nodes[1:] + h - p.reference[1:]) * self.weight).ravel()
        x = (it.controls / p.span).ravel()
        hessian = sensitivity_gram(gs, n_h)
        hessian *= 2.0 / n_h
        hessian += self.rate_hessian
        grad = (2.0 / n_h) * (gs.T @ r0) + self.rate_hessian @ x
        ridge = RIDGE * max(float(np.trace(hessian)) / len(hessian), 1e-300)
        hessian[np.diag_indices_from(hessian)] += ridge
        # The upper triangle of `chol` keeps H's entries: the triangular solves read the lower
        # one only, and SLSQP's start `z = L^T d` clears it.
        chol, _ = cho_factor(hessian, lower=True, check_finite=False)
        b = solve_triangular(chol, grad, lower=True, check_finite=False)
        newton = -solve_triangular(chol, b, lower=True, trans="T", check_finite=False)
        model0 = float(r0 @ r0) / n_h + p.regulariser(it.controls)
        return _Subproblem(g, h, transition, model0, grad, hessian, chol, b, newton)

    def solve_subproblem(self, sub: _Subproblem, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Minimise ``q`` over ``lo <= d <= hi``: projected Newton on the box QP (``qp``) or
        SLSQP in ``z = L^T d`` (``slsqp``), both from the Newton step clipped to the box."""
        d0 = np.clip(sub.newton, lo, hi)
        if np.array_equal(d0, sub.newton):
            # The Newton step is inside the box: it is the subproblem's solution.
            return d0
        if self.method == "qp":
            res = solve_box_qp(sub.hessian, sub.grad, lo, hi, x0=d0)
            self.sub_iterations += res.iterations
            return res.x if sub.value(res.x) <= sub.value(d0) else d0
        return self.slsqp(sub, lo, hi, d0)

    def slsqp(self, sub: _Subproblem, lo: np.ndarray, hi: np.ndarray, d0: np.ndarray) -> np.ndarray:
        """SLSQP on the subproblem in ``z = L^T d`` from `d0` (the reference solver)."""
        m_inv = sub.inv_t

        def objective(z: np.ndarray) -> tuple[float, np.ndarray]:
            return float(sub.b @ z + 0.5 * z @ z), sub.b + z

        constraints = {
            "type": "ineq",
            "fun": lambda z: np.concatenate([hi - m_inv @ z, m_inv @ z - lo]),
            "jac": lambda z: np.vstack([-m_inv, m_inv]),
        }
        scale = max(float(sub.b @ sub.b), 1e-300)
        res = minimize(
            objective,
            np.tril(sub.chol).T @ d0,
            jac=True,
            method="SLSQP",
            constraints=[constraints],
            options={"maxiter": 200, "ftol": 1e-9 * scale},
        )
        self.sub_iterations += int(res.nit)
        if np.all(np.isfinite(res.x)):
            d = np.clip(m_inv @ res.x, lo, hi)  # SLSQP may overstep a bound by rounding
            if sub.value(d) < sub.value(d0):
                d0 = d
        return d0

    def step_to(self, it: _Iterate, sub: _Subproblem, d: np.ndarray) -> Solve:
        """The iterate after step `d`: the nodes move to their linearised prediction."""
        p = self.p
        du = d * self.span_flat
        shift = sub.carried + np.einsum("nij,j->ni", sub.sensitivity, du)
        nodes = it.nodes.copy()
        nodes[1:] += shift
        controls = p.clip(it.controls + du.reshape(p.steps, -1))
        model_u = p.model_inputs(controls)
        defects = yield Request("defects", p, (nodes, model_u))
        return _Iterate(controls, nodes, model_u, defects)

    def simulated(self, controls: np.ndarray) -> Solve:
        """The iterate of `controls` with the nodes on their rollout (no defects)."""
        nodes, model_u = yield Request("rollout", self.p, (controls,))
        return _Iterate(controls, nodes, model_u, np.zeros_like(nodes[1:]))

    def penalty_bound(self, sub: _Subproblem, predicted_states: np.ndarray) -> float:
        """Twice the largest multiplier of the linearised dynamics at a step (state-scale
        units, one backward pass): a penalty weight above it makes the merit function exact."""
        p = self.p
        grad_s = (2.0 / p.steps) * (predicted_states - p.reference[1:]) * self.weight**2
        adjoint = np.empty_like(grad_s)
        adjoint[-1] = grad_s[-1]
        for n in range(p.steps - 2, -1, -1):
            adjoint[n] = grad_s[n] + sub.transition[n + 1].T @ adjoint[n + 1]
        return 2.0 * float(np.max(np.abs(adjoint) * p.state_scale))

    # -- the loop -------------------------------------------------------------------------
    def run(self, initial: np.ndarray | None, max_iter: int) -> Solve:
        p = self.p
        prog = yield from self.start(initial)
        n_h = p.steps
        lo_x, hi_x = np.tile(p.lower / p.span, n_h), np.tile(p.upper / p.span, n_h)
        while prog.status is None:
            if prog.iterations >= max_iter:
                prog.status = TrackingStatus.MAX_ITERATIONS
                break
            prog.iterations += 1
            yield from self.iteration(prog, lo_x, hi_x)
            out_of_trials = prog.status is TrackingStatus.MAX_ITERATIONS
            if prog.status is not None and prog.stage + 1 < len(self.stages) and not out_of_trials:
                # Converged (or stuck) at this smoothing: go on at the next, sharper one.
                prog.stage += 1
                prog.status, prog.stalls, prog.stage_steps = None, 0, 0
                prog.radius = max(prog.radius, STAGE_RADIUS * self.radius)
        smoothed = len(self.stages) > 1 and prog.stage_steps > 0
        if prog.status is TrackingStatus.TRUST_REGION_COLLAPSED and smoothed:
            # The last stage's linearisation predicted real decreases, then none at any radius:
            # a crease of the network's cost (module docstring).
            prog.status = TrackingStatus.CONVERGED_CREASE
        return (yield from self.result(prog, max_iter))

    def start(self, initial: np.ndarray | None) -> Solve:
        """The rollout of the initial controls, a feasible start: its merit is ``J``."""
        p = self.p
        n_h, m_c = p.steps, p.n_controls
        u = p.logged_controls if initial is None else np.asarray(initial, dtype=float)
        if u.shape != (n_h, m_c):
            raise TrackingError(
                f"solve_tracking: initial_controls must be ({n_h}, {m_c}) for columns "
                f"{list(p.control_columns)}, got {u.shape}"
            )
        it = yield from self.simulated(p.clip(u))
        cost = self.merit(it)
        prog = _Progress(it, _Best(cost, it), [cost], self.radius)
        if not np.isfinite(cost):
            prog.status = TrackingStatus.NOT_FINITE
        elif cost <= self.atol:
            prog.status = TrackingStatus.CONVERGED_ZERO
        return prog

    def iteration(self, prog: _Progress, lo_x: np.ndarray, hi_x: np.ndarray) -> Solve:
        """One linearisation: trial steps until one passes the ratio test or the solve stops.

        `lo_x`, `hi_x` are the control bounds in scaled controls, flattened.
        """
        sub = yield from self.subproblem(prog.it, self.stages[prog.stage])
        x = (prog.it.controls / self.p.span).ravel()
        box_lo, box_hi = lo_x - x, hi_x - x
        trials = 0
        while True:
            if self.max_trials is not None and trials >= self.max_trials:
                prog.status = TrackingStatus.MAX_ITERATIONS  # out of time: the best so far
                break
            trials += 1
            trial = yield from self.trial(prog.it, sub, box_lo, box_hi, prog.radius)
            if self.stationary(trial):
                prog.status = TrackingStatus.STATIONARY
                break
            yield from self.evaluate(trial, prog.best)
            if self.ratio_test(prog, trial) or prog.status is not None:
                break
        if prog.status is not None:
            prog.history.append(trial.cost)  # this linearisation ended without a step
            return
        decrease = trial.cost - trial.new_cost
        prog.it, cost = trial.new, trial.new_cost
        prog.history.append(cost)
        prog.status = self.convergence(prog.it, cost, decrease, trial)
        tol = self.stall_tol
        if tol is not None and prog.stage + 1 < len(self.stages):
            tol = STAGE_STALL_FACTOR * tol  # an early stage only has to get near
        stalled = tol is not None and decrease <= tol * cost
        prog.stalls = prog.stalls + 1 if stalled else 0
        prog.stage_steps += 1
        closed = self.penalty_weight * self.penalty(prog.it) <= self.ftol * cost
        if prog.status is None and prog.stalls >= 2 and closed:
            prog.status = TrackingStatus.CONVERGED_STALL

    def trial(
        self,
        it: _Iterate,
        sub: _Subproblem,
        box_lo: np.ndarray,
        box_hi: np.ndarray,
        radius: float,
    ) -> Solve:
        """The subproblem's step within the trust region `radius` and the box, and the merit
        of `it` at the penalty weight that makes the merit exact at that step."""
        lo = np.minimum(np.maximum(box_lo, -radius), 0.0)
        hi = np.maximum(np.minimum(box_hi, radius), 0.0)
        d = self.solve_subproblem(sub, lo, hi)
        step = float(np.max(np.abs(d)))
        inside = step < 0.99 * radius or radius >= self.max_radius
        new = yield from self.step_to(it, sub, d)
        self.penalty_weight = self.penalty_bound(sub, new.nodes[1:])
        cost = self.merit(it)
        # The linearised defects are zero after the step: the model predicts J alone.
        predicted = cost - (sub.model0 + sub.value(d))
        return _Trial(d, step, inside, new, cost, predicted)

    def stationary(self, trial: _Trial) -> bool:
        """The trust region is not active, so this is the best step within the bounds alone,
        and it predicts less than ftol: a stationary point of the linearised problem."""
        return trial.predicted <= self.ftol * max(trial.cost, self.atol) and trial.inside

    def evaluate(self, trial: _Trial, best: _Best) -> Solve:
        """The merit after the step and the ratio of actual to predicted decrease."""
        new_cost = self.merit(trial.new)
        if trial.predicted > 0 and not trial.cost - new_cost > GOOD_RATIO * trial.predicted:
            # Far from the dynamics the defects' penalty can condemn a step whose rollout is
            # good: try the rollout too, a feasible iterate.
            resimulated = yield from self.simulated(trial.new.controls)
            resimulated_cost = self.merit(resimulated)
            best.offer(resimulated_cost, resimulated)
            if resimulated_cost < new_cost or not np.isfinite(new_cost):
                trial.new, new_cost = resimulated, resimulated_cost
        trial.new_cost = new_cost
        if trial.predicted > 0 and np.isfinite(new_cost):
            trial.ratio = (trial.cost - new_cost) / trial.predicted
        else:
            trial.ratio = -np.inf

    def ratio_test(self, prog: _Progress, trial: _Trial) -> bool:
        """Accept the step (True) or not, and resize the trust region; a region shrunk below
        `min_radius` stops the solve."""
        radius = prog.radius
        if trial.ratio >= ACCEPT_RATIO:
            if trial.ratio > GOOD_RATIO and trial.step >= 0.9 * radius:
                prog.radius = min(2.0 * radius, self.max_radius)
            elif trial.ratio < POOR_RATIO:
                prog.radius = 0.5 * radius
            return True
        prog.rejected += 1
        prog.radius = SHRINK * trial.step
        if not prog.radius >= self.min_radius:  # NaN too: a subproblem that is not finite
            prog.status = TrackingStatus.TRUST_REGION_COLLAPSED
        return False

    def convergence(
        self, it: _Iterate, cost: float, decrease: float, trial: _Trial
    ) -> TrackingStatus | None:
        """The convergence test after an accepted step to `it` of merit `cost` (module
        docstring); None to go on."""
        closed = self.penalty_weight * self.penalty(it) <= self.ftol * cost
        if cost <= self.atol:  # the merit: J and the defects both negligible
            return TrackingStatus.CONVERGED_ZERO
        if decrease <= self.ftol * cost and trial.predicted <= self.ftol * cost and closed:
            return TrackingStatus.CONVERGED_COST
        if trial.step <= self.xtol and trial.inside and closed:
            return TrackingStatus.CONVERGED_STEP
        return None

    def result(self, prog: _Progress, max_iter: int) -> Solve:
        """Report the model's own rollout, not the nodes: that of the last iterate unless an
        earlier rollout (the start, or a step's) was better, as it can be unconverged."""
        p, it, best, status = self.p, prog.it, prog.best, prog.status
        assert status is not None  # the loop ends with a status
        last = (yield from self.simulated(it.controls)) if self.penalty(it) else it
        best.offer(self.merit(last), last)
        return TrackingResult(
            status=status,
            success=status.converged,
            message=_message(status, prog.iterations, max_iter, best.cost, prog.radius)
            + ("" if best.iterate is last else _EARLIER_ROLLOUT),
            states=best.iterate.nodes,
            controls=best.iterate.controls,
            control_columns=p.control_columns,
            cost=float(best.cost),
            cost_history=np.asarray(prog.history),
            iterations=prog.iterations,
            rejected=prog.rejected,
            subproblem_iterations=self.sub_iterations,
            wall_time_s=0.0,  # set by `drive`, which knows the time of the evaluations
            trust_radius=float(prog.radius),
        )


_EARLIER_ROLLOUT = (
    "; the rollout of the last iterate's controls was worse than an earlier one, which is returned"
)


def _message(
    status: TrackingStatus, iterations: int, max_iter: int, cost: float, radius: float
) -> str:
    texts = {
        TrackingStatus.CONVERGED_COST: "converged (relative cost decrease below ftol)",
        TrackingStatus.CONVERGED_STEP: "converged (step below xtol)",
        TrackingStatus.STATIONARY: "converged (the convex subproblem predicts no further "
        "decrease: a stationary point within the bounds)",
        TrackingStatus.CONVERGED_ZERO: "converged (cost below atol)",
        TrackingStatus.CONVERGED_STALL: "converged (the merit fell by less than stall_tol "
        "in two steps running: the slow linear convergence of piecewise-linear dynamics)",
        TrackingStatus.CONVERGED_CREASE: "converged (in the last smoothing stage, after steps "
        "that lowered the cost, no step of the linearisation did at any trust-region radius: a "
        "crease of the network's cost)",
        TrackingStatus.MAX_ITERATIONS: f"not converged: the iteration limit ({max_iter}) was "
        "reached; raise max_iter, loosen ftol, or start from better controls "
        "(initial_controls)",
        TrackingStatus.TRUST_REGION_COLLAPSED: f"not converged: the trust region shrank to "
        f"{radius:.3g} because the model's linearisation kept predicting decreases the "
        "nonlinear rollout did not give; check that the model's jacobians match its "
        "derivative, shorten the window, or loosen ftol",
        TrackingStatus.NOT_FINITE: "not converged: the rollout from the initial controls is "
        "not finite (the model diverges on this window); start from other controls "
        "(initial_controls), shorten the window or check the model",
    }
    return f"after {iterations} iteration(s), cost {cost:.6g}: {texts[status]}"
