"""Trajectory optimisation over windows of a held-out log (seed paper eq. 11), by SCP with SLSQP.

Given a model ``s_dot = f(s, u)`` and a window of ``N`` steps of a logged flight, find the
controls that make the model follow the logged states::

    minimise    J(u) = 1/N sum_{n=1..N} |W (s(n) - s_d(n))|^2
                       + rho/N sum_{n=1..N-1} |(u(n) - u(n-1)) / span|^2
    subject to  s(n+1) = s(n) + f(s(n), u(n)) dt,   s(0) = s_d(0)      (forward Euler, eq. 11)
                lower <= u(n) <= upper

Eq. 11 is written with the 2-norm of the tracking error, which is not differentiable where the
error is zero; `J` uses the *squared* 2-norm per step (a least-squares problem with the same
minimiser when the model can track exactly). ``W = diag(1 / state_scale)`` makes metres, m/s,
radians and rad/s comparable; ``span`` is the command range of each control; the rate term
(weight ``rho``, `TrackingProblem.rate_weight`) is a small smoothness regulariser. Yaw is
compared unwrapped along the window. Only the control columns of ``model.input_columns`` are
decision variables; exogenous inputs (``vbat``) stay at their logged values.

Models with a first-order input lag (``input_lag_s_``) get the lag filter states ``y`` as
extra states, ``y(n+1) = a y(n) + (1 - a) u(n)`` (`sysid.models.base.lag_discretisation`),
and ``f`` sees ``y`` in place of the command; the filter is linear, so the subproblems stay
affine in the controls. ``y(0)`` is the logged command filtered from the start of the flight.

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
3. solve it with ``scipy.optimize.minimize(method="SLSQP")`` and exact gradients, after the
   change of variables ``du = L^-T z`` by the Cholesky factor of the subproblem's Hessian
   ``H = L L^T``: SLSQP starts from an identity Hessian, which is then the true one, so it
   takes a few iterations instead of hundreds. SLSQP starts from the Newton step clipped to
   the box; when the Newton step is inside the box it is the solution and SLSQP is skipped;
4. move the nodes to the states the linearisation predicts and the controls by the step,
   and accept the step if the ratio of the actual decrease of the merit function
   ``J(nodes) + mu sum |c / state_scale|`` (defects evaluated in one model call) to the
   decrease the subproblem predicted is above `ACCEPT_RATIO`; grow the trust region after a
   good step that reached its edge, shrink it after a poor or rejected one. For each trial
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

Stopping criteria (`TrackingStatus`): converged when an accepted step lowers the merit by
less than ``ftol`` relative (default 1e-5) and the subproblem predicted as little (MINPACK's
test; where the trust region stays small, as at the kinks of a ReLU network's dynamics, this
ends the solve), with the defect penalty below ``ftol`` of the merit; when such a step, the
trust region not limiting it, is below ``xtol`` (fraction of the command span); when the
subproblem, its trust region inactive, predicts less than ``ftol`` relative decrease (a
stationary point within the bounds; checked before any rollout); or when the merit is below
``atol``. Not converged when ``max_iter`` linearisations are used up, when the trust region
shrinks below ``min_radius`` (the model and its linearisation disagree), or when the rollout
from the initial guess is not finite.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import numpy as np
from scipy.linalg import cho_factor, solve_triangular
from scipy.optimize import minimize

from sysid.dataset import STATE_COLUMNS, FlightDataset
from sysid.errors import SysidError
from sysid.models.base import EXOGENOUS_COLUMNS, DynamicsModel, lag_discretisation, model_inputs

N_STATES = len(STATE_COLUMNS)
YAW_INDEX = STATE_COLUMNS.index("yaw")
# Nominal state scales (m, m/s, rad, rad/s): the floor under the spread of each state in the
# data, so a state that hardly moves in a log (altitude in level flight) is not weighted as if
# its millimetres mattered more than the other states' metres.
NOMINAL_STATE_SCALE = np.array([0.05] * 3 + [0.05] * 3 + [0.01] * 3 + [0.05] * 3)
DEFAULT_RATE_WEIGHT = 1e-4
DEFAULT_WIDEN = 0.1  # bounds: logged min/max widened by this fraction of the command range
ACCEPT_RATIO = 0.1  # accept a step when actual / predicted decrease exceeds this
GOOD_RATIO = 0.75  # and grow the trust region above this ratio (if the step hit its edge)
POOR_RATIO = 0.25  # shrink it below this ratio
SHRINK = 0.5  # a rejected step shrinks the trust region to this fraction of its length
RIDGE = 1e-10  # relative ridge on the subproblem Hessian, for a safe Cholesky factor


class TrackingError(SysidError, ValueError):
    """A tracking problem cannot be built from the data or options given."""


class TrackingStatus(IntEnum):
    """Why `solve_tracking` stopped; the first four are convergence."""

    CONVERGED_COST = 0  # relative decrease of the merit function below ftol
    CONVERGED_STEP = 1  # step below xtol
    STATIONARY = 2  # the subproblem predicts less than ftol relative decrease
    CONVERGED_ZERO = 3  # J below atol
    MAX_ITERATIONS = 4
    TRUST_REGION_COLLAPSED = 5
    NOT_FINITE = 6

    @property
    def converged(self) -> bool:
        return self <= TrackingStatus.CONVERGED_ZERO


# -- the problem ------------------------------------------------------------------------------


@dataclass
class TrackingProblem:
    """One window of eq. 11: reference, fixed inputs, bounds and weights.

    Parameters
    ----------
    model
        A fitted `DynamicsModel`.
    reference
        Logged states ``(N + 1, 12)`` to track (world NED, body FRD); ``reference[0]`` is the
        initial state. Yaw should be continuous along the window (see `from_flight`).
    inputs
        Model inputs over the window ``(N, m)`` in ``model.input_columns`` order, as the model
        sees them (through its input lag); the exogenous columns are used as given, the
        control columns only as the initial guess's reference (`logged_controls` holds the
        commands before the lag).
    logged_controls
        Logged commands ``(N, m_c)`` of the decision columns, before any lag: the default
        initial guess and what `control_rmse` compares with.
    dt_s
        Step (s).
    lower, upper
        Bounds ``(m_c,)`` on each control (command units).
    span
        Command range ``(m_c,)`` per control: the unit of the trust region and of the rate
        regulariser.
    state_scale
        ``(12,)`` scale of each state (m, m/s, rad, rad/s); the weight is ``1 / state_scale``.
    rate_weight
        Weight ``rho`` of the control-rate regulariser (0 for none).
    lag_state0
        Lag filter states ``(m_c,)`` at the start of the window (the filtered commands);
        None for a model without input lag.
    """

    model: DynamicsModel
    reference: np.ndarray
    inputs: np.ndarray
    logged_controls: np.ndarray
    dt_s: float
    lower: np.ndarray
    upper: np.ndarray
    span: np.ndarray
    state_scale: np.ndarray
    rate_weight: float = DEFAULT_RATE_WEIGHT
    lag_state0: np.ndarray | None = None
    control_index: np.ndarray = field(init=False)
    poles: np.ndarray = field(init=False)
    lagged: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        columns = self.model.input_columns
        self.control_index = np.array(
            [i for i, c in enumerate(columns) if c not in EXOGENOUS_COLUMNS], dtype=int
        )
        m_c = len(self.control_index)
        n = len(self.reference) - 1
        self.reference = np.asarray(self.reference, dtype=float)
        self.inputs = np.asarray(self.inputs, dtype=float)
        self.logged_controls = np.asarray(self.logged_controls, dtype=float)
        for label, arr, shape in (
            ("reference", self.reference, (n + 1, N_STATES)),
            ("inputs", self.inputs, (n, len(columns))),
            ("logged_controls", self.logged_controls, (n, m_c)),
        ):
            if arr.shape != shape:
                raise TrackingError(f"tracking problem: {label} must be {shape}, got {arr.shape}")
        if n < 1:
            raise TrackingError("tracking problem: a window needs at least 2 samples")
        self.lower, self.upper, self.span, self.state_scale = (
            np.asarray(v, dtype=float).reshape(-1)
            for v in (self.lower, self.upper, self.span, self.state_scale)
        )
        if np.any(self.upper < self.lower) or np.any(self.span <= 0):
            raise TrackingError(
                f"tracking problem: bounds {self.lower} .. {self.upper} (span {self.span}) are "
                "empty; give lower <= upper and a positive command range"
            )
        if np.any(self.state_scale <= 0):
            raise TrackingError("tracking problem: state_scale must be positive")
        lag = getattr(self.model, "input_lag_s_", None)
        tau = np.zeros(m_c) if lag is None else np.asarray(lag, dtype=float)[self.control_index]
        self.poles = lag_discretisation(self.dt_s, tau)
        self.lagged = tau > 0
        if self.lag_state0 is None:
            self.lag_state0 = self.logged_controls[0].copy()
        self.lag_state0 = np.asarray(self.lag_state0, dtype=float).reshape(m_c)

    # -- construction ---------------------------------------------------------------------
    @classmethod
    def from_flight(
        cls,
        model: DynamicsModel,
        dataset: FlightDataset,
        start: int,
        steps: int,
        *,
        bounds: tuple[np.ndarray, np.ndarray] | None = None,
        widen: float = DEFAULT_WIDEN,
        state_scale: np.ndarray | None = None,
        rate_weight: float = DEFAULT_RATE_WEIGHT,
    ) -> TrackingProblem:
        """The window ``start .. start + steps`` of a held-out flight.

        Parameters
        ----------
        model
            Fitted model.
        dataset
            The held-out flight; its whole length sets the bounds and the state scales.
        start, steps
            First sample and number of steps ``N`` (the window has ``N + 1`` samples).
        bounds
            ``(lower, upper)`` per control; default: the min and max of each control over the
            flight, widened by `widen` times the command range on each side and clipped to
            the command range of ``meta["controls"]["range"]`` (where given).
        widen
            Fraction of the command range added on each side of the logged range.
        state_scale
            ``(12,)`` scales; default: each state's standard deviation over the flight, at
            least `NOMINAL_STATE_SCALE`.
        rate_weight
            Weight of the control-rate regulariser.

        Raises
        ------
        TrackingError
            The window does not fit in the flight, or a column the model needs is missing.
        """
        if steps < 1 or start < 0 or start + steps >= dataset.n_samples:
            raise TrackingError(
                f"{dataset.name}: window of {steps} steps from sample {start} does not fit in "
                f"{dataset.n_samples} samples; use fewer steps or an earlier start"
            )
        columns = model.input_columns
        control_cols = [c for c in columns if c not in EXOGENOUS_COLUMNS]
        try:
            raw = dataset.columns(control_cols)
            lagged_inputs = model_inputs(model, dataset)
        except SysidError as err:
            raise TrackingError(f"{dataset.name}: {err}; the model needs {list(columns)}") from err
        states = dataset.states()
        span = command_span(dataset, control_cols, raw)
        if bounds is None:
            lower, upper = raw.min(axis=0) - widen * span, raw.max(axis=0) + widen * span
            rng = command_range(dataset, control_cols)
            if rng is not None:
                lower, upper = np.maximum(lower, rng[0]), np.minimum(upper, rng[1])
        else:
            lower, upper = (np.asarray(b, dtype=float) for b in bounds)
        if state_scale is None:
            spread = np.nanstd(states, axis=0)
            spread[YAW_INDEX] = np.nanstd(np.unwrap(states[:, YAW_INDEX]))
            state_scale = np.maximum(spread, NOMINAL_STATE_SCALE)
        window = slice(start, start + steps + 1)
        reference = states[window].copy()
        reference[:, YAW_INDEX] = np.unwrap(reference[:, YAW_INDEX])
        ci = [columns.index(c) for c in control_cols]
        has_lag = getattr(model, "input_lag_s_", None) is not None
        return cls(
            model=model,
            reference=reference,
            inputs=lagged_inputs[start : start + steps],
            logged_controls=raw[start : start + steps],
            dt_s=dataset.dt_s,
            lower=lower,
            upper=upper,
            span=span,
            state_scale=np.asarray(state_scale, dtype=float),
            rate_weight=rate_weight,
            lag_state0=lagged_inputs[start, ci] if has_lag else None,
        )

    # -- sizes ------------------------------------------------------------------------------
    @property
    def steps(self) -> int:
        return len(self.reference) - 1

    @property
    def n_controls(self) -> int:
        return len(self.control_index)

    @property
    def control_columns(self) -> tuple[str, ...]:
        return tuple(self.model.input_columns[i] for i in self.control_index)

    @property
    def initial_state(self) -> np.ndarray:
        return self.reference[0]

    # -- the nonlinear model ------------------------------------------------------------------
    def model_inputs(self, controls: np.ndarray) -> np.ndarray:
        """Model inputs ``(N, m)`` for commands ``(N, m_c)``: the exogenous columns as logged,
        the commands through the lag filter where the model has one."""
        u = np.asarray(controls, dtype=float).reshape(self.steps, self.n_controls)
        model_u = self.inputs.copy()
        if not self.lagged.any():
            model_u[:, self.control_index] = u
            return model_u
        y = self.lag_state0.copy()
        a, ci, lagged = self.poles, self.control_index, self.lagged
        for n in range(self.steps):
            model_u[n, ci] = np.where(lagged, y, u[n])
            y = a * y + (1.0 - a) * u[n]
        return model_u

    def rollout(self, controls: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Forward-Euler rollout of the model from the initial state.

        Parameters
        ----------
        controls
            Commands ``(N, m_c)`` of the decision columns (before any lag).

        Returns
        -------
        states ``(N + 1, 12)`` and the model inputs seen at each step ``(N, m)``.
        """
        model_u = self.model_inputs(controls)
        states = np.empty((self.steps + 1, N_STATES))
        states[0] = self.initial_state
        with np.errstate(all="ignore"):
            for n in range(self.steps):
                f = self.model.derivative_one(states[n], model_u[n])
                states[n + 1] = states[n] + self.dt_s * f
        return states, model_u

    def defects(self, nodes: np.ndarray, model_u: np.ndarray) -> np.ndarray:
        """``s(n) + f(s(n), u(n)) dt - s(n + 1)`` ``(N, 12)`` of a state trajectory ``(N + 1, 12)``:
        zero for a rollout. All steps in one model call."""
        with np.errstate(all="ignore"):
            f = self.model.derivative(nodes[:-1], model_u)
        return nodes[:-1] + self.dt_s * f - nodes[1:]

    def tracking_cost(self, states: np.ndarray) -> float:
        """``1/N sum_{n>=1} |W (s(n) - s_d(n))|^2`` of states ``(N + 1, 12)``."""
        e = (states[1:] - self.reference[1:]) / self.state_scale
        value = float(np.einsum("ij,ij->", e, e)) / self.steps
        return value if np.isfinite(value) else float("inf")

    def regulariser(self, controls: np.ndarray) -> float:
        """``rho/N sum |(u(n) - u(n-1)) / span|^2`` of controls ``(N, m_c)``."""
        if not self.rate_weight:
            return 0.0
        d = np.diff(np.asarray(controls).reshape(self.steps, -1), axis=0) / self.span
        return self.rate_weight * float(np.einsum("ij,ij->", d, d)) / self.steps

    def cost(self, controls: np.ndarray) -> float:
        """``J`` (module docstring) of controls ``(N, m_c)``, by their rollout."""
        states, _ = self.rollout(controls)
        return self.tracking_cost(states) + self.regulariser(controls)

    def clip(self, controls: np.ndarray) -> np.ndarray:
        """Controls ``(N, m_c)`` clipped to the bounds."""
        return np.clip(np.asarray(controls, dtype=float), self.lower, self.upper)

    # -- the convex subproblem ---------------------------------------------------------------
    def linearisation(
        self, nodes: np.ndarray, model_u: np.ndarray, defects: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The states 1..N affine in the controls under the dynamics linearised at `nodes`.

        ``s(n) = nodes(n) + h(n) + G(n) du``: ``G = ds/du`` ``(N, 12, N m_c)`` against the
        flattened commands, and ``h`` ``(N, 12)`` the `defects` carried forward (zero about a
        rollout). Forward propagation of the Euler-discretised linearisation, with the lag
        filter states appended to the state where the model has a lag. Also returns the state
        transition matrices ``(N, 12, 12)``, for the multipliers.
        """
        n_h, m_c, dt = self.steps, self.n_controls, self.dt_s
        a_c, b_c = self.model.jacobians(nodes[:-1], model_u)
        b_c = b_c[:, :, self.control_index]
        nz = N_STATES + m_c
        lagged = self.lagged.astype(float)
        phi = np.zeros((n_h, nz, nz))
        phi[:, :N_STATES, :N_STATES] = np.eye(N_STATES) + dt * a_c
        phi[:, :N_STATES, N_STATES:] = dt * b_c * lagged
        phi[:, N_STATES:, N_STATES:] = np.diag(self.poles)
        gamma = np.zeros((n_h, nz, m_c))
        gamma[:, :N_STATES, :] = dt * b_c * (1.0 - lagged)
        gamma[:, N_STATES:, :] = np.diag(1.0 - self.poles)
        g = np.zeros((n_h + 1, nz, n_h * m_c))
        h = np.zeros((n_h + 1, N_STATES))
        for n in range(n_h):
            cols = (n + 1) * m_c  # later controls do not act yet
            g[n + 1, :, :cols] = phi[n] @ g[n, :, :cols]
            g[n + 1, :, n * m_c : cols] += gamma[n]
            h[n + 1] = phi[n, :N_STATES, :N_STATES] @ h[n] + defects[n]
        return g[1:, :N_STATES, :], h[1:], phi[:, :N_STATES, :N_STATES]


def command_range(dataset: FlightDataset, columns: Sequence[str]) -> np.ndarray | None:
    """``(2, m_c)`` command range of ``meta["controls"]["range"]`` for `columns`, or None."""
    controls = dataset.meta.get("controls", {})
    rng = controls.get("range") if isinstance(controls, dict) else None
    if rng is None:
        return None
    rng = np.asarray(rng, dtype=float)
    if rng.shape == (2,):
        return np.repeat(rng[:, None], len(columns), axis=1)
    if rng.shape == (len(columns), 2):
        return rng.T
    if rng.shape == (2, len(columns)):
        return rng
    return None


def command_span(
    dataset: FlightDataset, columns: Sequence[str], raw: np.ndarray | None = None
) -> np.ndarray:
    """Command range per control: from the metadata, else the range seen in the flight."""
    rng = command_range(dataset, columns)
    if rng is not None and np.all(rng[1] > rng[0]):
        return rng[1] - rng[0]
    raw = dataset.columns(columns) if raw is None else raw
    seen = np.ptp(raw, axis=0)
    return np.where(seen > 0, seen, np.maximum(np.abs(raw).max(axis=0), 1.0))


# -- the result -------------------------------------------------------------------------------


@dataclass
class TrackingResult:
    """Outcome of `solve_tracking` (fields as `scipy.optimize.OptimizeResult`, plus history).

    Attributes
    ----------
    status
        Why the solver stopped (`TrackingStatus`).
    success
        True for the converged statuses.
    message
        What happened and, if not converged, what to try.
    states
        Nonlinear rollout ``(N + 1, 12)`` from the optimised controls.
    controls
        Optimised commands ``(N, m_c)`` of `control_columns`, within the bounds.
    control_columns
        Names of the decision columns.
    cost
        ``J`` of `states` (the rollout of `controls`).
    cost_history
        The merit function (module docstring): ``J`` of the initial guess, whose rollout
        has no defects, then after each iteration ``(iterations + 1,)``, each at the
        penalty weight of its own iteration (so it may rise where the weight grows); an
        iteration that ends without a step (stationary, or the trust region collapsed)
        records the merit of the iterate it kept.
    iterations
        Linearisations (SCP iterations) used.
    rejected
        Steps rejected by the ratio test.
    subproblem_iterations
        SLSQP iterations summed over all subproblems (0 for a subproblem whose unconstrained
        minimiser lies inside its box: that is its solution and SLSQP is not called).
    wall_time_s
        Time of the solve (s).
    trust_radius
        Final trust-region radius (fraction of the command span).
    """

    status: TrackingStatus
    success: bool
    message: str
    states: np.ndarray
    controls: np.ndarray
    control_columns: tuple[str, ...]
    cost: float
    cost_history: np.ndarray
    iterations: int
    rejected: int
    subproblem_iterations: int
    wall_time_s: float
    trust_radius: float

    @property
    def x(self) -> np.ndarray:
        """The controls, as `scipy.optimize.OptimizeResult.x`."""
        return self.controls

    @property
    def fun(self) -> float:
        return self.cost

    @property
    def nit(self) -> int:
        return self.iterations


# -- the solver -------------------------------------------------------------------------------


def solve_tracking(
    model: DynamicsModel,
    window: TrackingProblem | FlightDataset,
    *,
    initial_controls: np.ndarray | None = None,
    max_iter: int = 30,
    ftol: float = 1e-5,
    xtol: float = 1e-7,
    atol: float = 1e-14,
    radius: float = 0.1,
    max_radius: float = 1.0,
    min_radius: float = 1e-8,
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
        Limit on linearisations.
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

    Returns
    -------
    TrackingResult

    Raises
    ------
    TrackingError
        `window` is a problem for another model, or the data do not fit the model.
    """
    started = time.perf_counter()
    if isinstance(window, FlightDataset):
        problem = TrackingProblem.from_flight(
            model, window, 0, window.n_samples - 1, **problem_options
        )
    else:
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
        problem = window
    return _Solver(problem, ftol, xtol, atol, radius, max_radius, min_radius).run(
        initial_controls, max_iter, started
    )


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
    chol: np.ndarray  # L, lower, H = L L^T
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


class _Solver:
    def __init__(
        self,
        problem: TrackingProblem,
        ftol: float,
        xtol: float,
        atol: float,
        radius: float,
        max_radius: float,
        min_radius: float,
    ) -> None:
        self.p = problem
        self.ftol, self.xtol, self.atol = ftol, xtol, atol
        self.radius, self.max_radius, self.min_radius = radius, max_radius, min_radius
        n_h, m_c = problem.steps, problem.n_controls
        # Scaled controls x = u / span; the rate regulariser rho/N |D x|^2 as a matrix.
        diff = np.zeros(((n_h - 1) * m_c, n_h * m_c))
        idx = np.arange((n_h - 1) * m_c)
        diff[idx, idx] = -1.0
        diff[idx, idx + m_c] = 1.0
        self.rate_hessian = (2.0 * problem.rate_weight / n_h) * (diff.T @ diff)
        self.weight = 1.0 / problem.state_scale
        self.span_flat = np.tile(problem.span, n_h)
        self.penalty_weight = 0.0
        self.sub_iterations = 0

    # -- pieces ---------------------------------------------------------------------------
    def penalty(self, it: _Iterate) -> float:
        """The defects' l1 norm, in units of the state scales."""
        return float(np.sum(np.abs(it.defects) * self.weight))

    def merit(self, it: _Iterate) -> float:
        p = self.p
        value = p.tracking_cost(it.nodes) + p.regulariser(it.controls)
        return value + self.penalty_weight * self.penalty(it)

    def subproblem(self, it: _Iterate) -> _Subproblem:
        p = self.p
        n_h = p.steps
        g, h, transition = p.linearisation(it.nodes, it.model_u, it.defects)
        gs = (g * self.weight[None, :, None] * self.span_flat[None, None, :]).reshape(
            n_h * N_STATES, -1
        )
        r0 = ((it.nodes[1:] + h - p.reference[1:]) * self.weight).ravel()
        x = (it.controls / p.span).ravel()
        hessian = (2.0 / n_h) * (gs.T @ gs) + self.rate_hessian
        grad = (2.0 / n_h) * (gs.T @ r0) + self.rate_hessian @ x
        ridge = RIDGE * max(float(np.trace(hessian)) / len(hessian), 1e-300)
        hessian[np.diag_indices_from(hessian)] += ridge
        chol, _ = cho_factor(hessian, lower=True, check_finite=False)
        chol = np.tril(chol)
        b = solve_triangular(chol, grad, lower=True, check_finite=False)
        newton = -solve_triangular(chol, b, lower=True, trans="T", check_finite=False)
        model0 = float(r0 @ r0) / n_h + p.regulariser(it.controls)
        return _Subproblem(g, h, transition, model0, grad, hessian, chol, b, newton)

    def solve_subproblem(self, sub: _Subproblem, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Minimise ``q`` over ``lo <= d <= hi`` by SLSQP in ``z = L^T d``."""
        d0 = np.clip(sub.newton, lo, hi)
        if np.array_equal(d0, sub.newton):
            # The Newton step is inside the box: it is the subproblem's solution (SLSQP,
            # started there, would stop at once), so SLSQP is not called.
            return d0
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
            sub.chol.T @ d0,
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

    def step_to(self, it: _Iterate, sub: _Subproblem, d: np.ndarray) -> _Iterate:
        """The iterate after step `d`: the nodes move to their linearised prediction."""
        p = self.p
        du = d * self.span_flat
        shift = sub.carried + np.einsum("nij,j->ni", sub.sensitivity, du)
        nodes = it.nodes.copy()
        nodes[1:] += shift
        controls = p.clip(it.controls + du.reshape(p.steps, -1))
        model_u = p.model_inputs(controls)
        return _Iterate(controls, nodes, model_u, p.defects(nodes, model_u))

    def simulated(self, controls: np.ndarray) -> _Iterate:
        """The iterate of `controls` with the nodes on their rollout (no defects)."""
        nodes, model_u = self.p.rollout(controls)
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
    def run(self, initial: np.ndarray | None, max_iter: int, started: float) -> TrackingResult:
        p = self.p
        n_h, m_c = p.steps, p.n_controls
        u = p.logged_controls if initial is None else np.asarray(initial, dtype=float)
        if u.shape != (n_h, m_c):
            raise TrackingError(
                f"solve_tracking: initial_controls must be ({n_h}, {m_c}) for columns "
                f"{list(p.control_columns)}, got {u.shape}"
            )
        it = self.simulated(p.clip(u))  # a feasible start: its merit is J
        cost = self.merit(it)
        best = _Best(cost, it)
        history = [cost]
        rejected, iterations, radius = 0, 0, self.radius
        status: TrackingStatus | None = None
        if not np.isfinite(cost):
            status = TrackingStatus.NOT_FINITE
        elif cost <= self.atol:
            status = TrackingStatus.CONVERGED_ZERO
        lo_x, hi_x = np.tile(p.lower / p.span, n_h), np.tile(p.upper / p.span, n_h)
        while status is None:
            if iterations >= max_iter:
                status = TrackingStatus.MAX_ITERATIONS
                break
            iterations += 1
            sub = self.subproblem(it)
            x = (it.controls / p.span).ravel()
            box_lo, box_hi = lo_x - x, hi_x - x
            while True:
                lo = np.minimum(np.maximum(box_lo, -radius), 0.0)
                hi = np.maximum(np.minimum(box_hi, radius), 0.0)
                d = self.solve_subproblem(sub, lo, hi)
                step = float(np.max(np.abs(d)))
                inside = step < 0.99 * radius or radius >= self.max_radius
                new = self.step_to(it, sub, d)
                self.penalty_weight = self.penalty_bound(sub, new.nodes[1:])
                cost = self.merit(it)
                # The linearised defects are zero after the step: the model predicts J alone.
                predicted = cost - (sub.model0 + sub.value(d))
                if predicted <= self.ftol * max(cost, self.atol) and inside:
                    # The trust region is not active, so this is the best step within the
                    # bounds alone: a stationary point of the linearised problem.
                    status = TrackingStatus.STATIONARY
                    break
                new_cost = self.merit(new)
                if predicted > 0 and not cost - new_cost > GOOD_RATIO * predicted:
                    # Far from the dynamics the defects' penalty can condemn a step whose
                    # rollout is good: try the rollout too, a feasible iterate.
                    resimulated = self.simulated(new.controls)
                    resimulated_cost = self.merit(resimulated)
                    best.offer(resimulated_cost, resimulated)
                    if resimulated_cost < new_cost or not np.isfinite(new_cost):
                        new, new_cost = resimulated, resimulated_cost
                if predicted > 0 and np.isfinite(new_cost):
                    ratio = (cost - new_cost) / predicted
                else:
                    ratio = -np.inf
                if ratio >= ACCEPT_RATIO:
                    if ratio > GOOD_RATIO and step >= 0.9 * radius:
                        radius = min(2.0 * radius, self.max_radius)
                    elif ratio < POOR_RATIO:
                        radius = 0.5 * radius
                    break
                rejected += 1
                radius = SHRINK * step
                if not radius >= self.min_radius:  # NaN too: a subproblem that is not finite
                    status = TrackingStatus.TRUST_REGION_COLLAPSED
                    break
            if status is not None:
                history.append(cost)  # this linearisation ended without a step
                break
            decrease = cost - new_cost
            it, cost = new, new_cost
            history.append(cost)
            closed = self.penalty_weight * self.penalty(it) <= self.ftol * cost
            if cost <= self.atol:  # the merit: J and the defects both negligible
                status = TrackingStatus.CONVERGED_ZERO
            elif decrease <= self.ftol * cost and predicted <= self.ftol * cost and closed:
                status = TrackingStatus.CONVERGED_COST
            elif step <= self.xtol and inside and closed:
                status = TrackingStatus.CONVERGED_STEP
        # Report the model's own rollout, not the nodes: that of the last iterate unless an
        # earlier rollout (the start, or a step's) was better, as it can be unconverged.
        last = self.simulated(it.controls) if self.penalty(it) else it
        best.offer(self.merit(last), last)
        return TrackingResult(
            status=status,
            success=status.converged,
            message=_message(status, iterations, max_iter, best.cost, radius)
            + ("" if best.iterate is last else _EARLIER_ROLLOUT),
            states=best.iterate.nodes,
            controls=best.iterate.controls,
            control_columns=p.control_columns,
            cost=float(best.cost),
            cost_history=np.asarray(history),
            iterations=iterations,
            rejected=rejected,
            subproblem_iterations=self.sub_iterations,
            wall_time_s=time.perf_counter() - started,
            trust_radius=float(radius),
        )


_EARLIER_ROLLOUT = (
    "; the rollout of the last iterate's controls was worse than an earlier one, which is returned"
)


@dataclass
class _Best:
    """The best rollout seen: its ``J`` and its iterate (no defects)."""

    cost: float
    iterate: _Iterate

    def offer(self, cost: float, iterate: _Iterate) -> None:
        if cost < self.cost:
            self.cost, self.iterate = cost, iterate


def _message(
    status: TrackingStatus, iterations: int, max_iter: int, cost: float, radius: float
) -> str:
    texts = {
        TrackingStatus.CONVERGED_COST: "converged (relative cost decrease below ftol)",
        TrackingStatus.CONVERGED_STEP: "converged (step below xtol)",
        TrackingStatus.STATIONARY: "converged (the convex subproblem predicts no further "
        "decrease: a stationary point within the bounds)",
        TrackingStatus.CONVERGED_ZERO: "converged (cost below atol)",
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


# -- across a log ------------------------------------------------------------------------------


def scp_across_log(
    model: DynamicsModel,
    datasets: Sequence[FlightDataset],
    *,
    steps: int = 50,
    every: int | None = None,
    max_windows: int | None = None,
    **options: Any,
) -> dict[str, Any]:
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
        Use at most this many windows per flight, spread evenly over its windows.
    **options
        Passed to `TrackingProblem.from_flight` (``widen``, ``state_scale``, ``rate_weight``,
        ``bounds``) and to `solve_tracking` (``max_iter``, ``ftol``, ...).

    Returns
    -------
    JSON-serialisable dict: ``steps``, ``every``, ``windows`` (count), ``converged_frac``;
    ``pos_rmse_m`` and ``att_rmse_rad``, the RMS over all windows and steps 1..N of the 3-D
    position and Euler-angle error of the optimised trajectory against the log;
    ``control_rmse``, the RMS of the optimised minus logged commands divided by each
    command's range (``meta["controls"]["range"]``, else the range seen), over windows, steps
    and controls; ``median_solve_s`` and ``p95_solve_s``; ``median_iterations``. Statistics
    are None without windows.
    """
    every = steps if every is None else int(every)
    if steps < 1 or every < 1:
        raise TrackingError(f"scp_across_log: steps ({steps}) and every ({every}) must be >= 1")
    problem_keys = {"bounds", "widen", "state_scale", "rate_weight"}
    problem_opts = {k: v for k, v in options.items() if k in problem_keys}
    solve_opts = {k: v for k, v in options.items() if k not in problem_keys}
    pos_sq, att_sq, ctrl_sq = [], [], []
    times, iterations, converged = [], [], []
    for ds in datasets:
        starts = np.arange(0, ds.n_samples - steps, every)
        if max_windows is not None and len(starts) > max_windows:
            pick = np.linspace(0, len(starts) - 1, max_windows).round().astype(int)
            starts = starts[np.unique(pick)]
        for start in starts:
            problem = TrackingProblem.from_flight(model, ds, int(start), steps, **problem_opts)
            res = solve_tracking(model, problem, **solve_opts)
            times.append(res.wall_time_s)
            iterations.append(res.iterations)
            converged.append(res.success)
            err = res.states[1:] - problem.reference[1:]
            if not np.all(np.isfinite(err)):
                continue
            pos_sq.append(np.sum(err[:, 0:3] ** 2, axis=1))
            att = err[:, 6:9]
            att = np.arctan2(np.sin(att), np.cos(att))
            att_sq.append(np.sum(att**2, axis=1))
            ctrl_sq.append(((res.controls - problem.logged_controls) / problem.span) ** 2)
    n = len(times)

    def rms(parts: list[np.ndarray]) -> float | None:
        if not parts:
            return None
        return float(np.sqrt(np.mean(np.concatenate([q.ravel() for q in parts]))))

    return {
        "steps": int(steps),
        "every": int(every),
        "windows": n,
        "converged_frac": float(np.mean(converged)) if n else None,
        "pos_rmse_m": rms(pos_sq),
        "att_rmse_rad": rms(att_sq),
        "control_rmse": rms(ctrl_sq),
        "median_solve_s": float(np.median(times)) if n else None,
        "p95_solve_s": float(np.percentile(times, 95)) if n else None,
        "median_iterations": float(np.median(iterations)) if n else None,
    }
