"""The tracking problem of eq. 11 (seed paper) over one window of a held-out log, and its result.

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

The problem is solved by `sysid.trajopt.solver.solve_tracking` (sequential convex
programming); this module holds what the solver works on: `TrackingProblem` (the window, its
bounds and weights, the model's rollout, defects and linearisation about a node trajectory,
the cost); what it returns, `TrackingResult` with its `TrackingStatus`, is in
`sysid.trajopt.result`, after python-control's ``optimal`` Problem/Result split.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.signal import lfilter

from sysid.dataset import STATE_COLUMNS, FlightDataset
from sysid.errors import SysidError
from sysid.input_lag import lag_discretisation
from sysid.models.base import EXOGENOUS_COLUMNS, DynamicsModel, model_inputs
from sysid.models.controlspace import command_scaling

N_STATES = len(STATE_COLUMNS)
YAW_INDEX = STATE_COLUMNS.index("yaw")
# Nominal state scales (m, m/s, rad, rad/s): the floor under the spread of each state in the
# data, so a state that hardly moves in a log (altitude in level flight) is not weighted as if
# its millimetres mattered more than the other states' metres.
NOMINAL_STATE_SCALE = np.array([0.05] * 3 + [0.05] * 3 + [0.01] * 3 + [0.05] * 3)
DEFAULT_RATE_WEIGHT = 1e-4
DEFAULT_WIDEN = 0.1  # bounds: logged min/max widened by this fraction of the command range


class TrackingError(SysidError, ValueError):
    """A tracking problem cannot be built from the data or options given."""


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
            ``(lower, upper)`` per control in the log's command units; default: the min and
            max of each control over the flight, widened by `widen` times the command range on
            each side and clipped to the command range of ``meta.controls.range`` (where
            given).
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
            lower, upper = _default_bounds(dataset, control_cols, raw, span, widen)
        else:
            lower, upper = (np.asarray(b, dtype=float) for b in bounds)
        # The decisions live in the model's control space (commands normalised by the
        # dataset's declared range, ARCHITECTURE.md); bounds and spans are mapped with them.
        if getattr(model, "control_normalisation_", None) is not None:
            offset, scale = command_scaling(dataset, control_cols)
            raw, span = (raw - offset) / scale, span / scale
            lower, upper = (lower - offset) / scale, (upper - offset) / scale
        if state_scale is None:
            state_scale = _default_state_scale(states)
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
        the commands through the lag filter where the model has one.

        Parameters
        ----------
        controls
            Commands ``(N, m_c)`` of `control_columns` in command units, before any lag (or the
            same values flattened).
        """
        u = np.asarray(controls, dtype=float).reshape(self.steps, self.n_controls)
        model_u = self.inputs.copy()
        if not self.lagged.any():
            model_u[:, self.control_index] = u
            return model_u
        # y(n + 1) = a y(n) + (1 - a) u(n) from y(0) = lag_state0, the model seeing y(n): one
        # lfilter call per lagged control instead of a Python loop over the steps.
        for j in np.flatnonzero(self.lagged):
            a, col = self.poles[j], self.control_index[j]
            model_u[:, col], _ = lfilter(
                [0.0, 1.0 - a], [1.0, -a], u[:, j], zi=[self.lag_state0[j]]
            )
        unlagged = self.control_index[~self.lagged]
        model_u[:, unlagged] = u[:, ~self.lagged]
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
        zero for a rollout. All steps in one model call.

        Parameters
        ----------
        nodes
            State trajectory ``(N + 1, 12)`` (world NED, body FRD; m, m/s, rad, rad/s).
        model_u
            Model inputs ``(N, m)`` at each step, as `model_inputs` gives them.
        """
        with np.errstate(all="ignore"):
            f = self.model.derivative(nodes[:-1], model_u)
        return nodes[:-1] + self.dt_s * f - nodes[1:]

    def tracking_cost(self, states: np.ndarray) -> float:
        """``1/N sum_{n>=1} |W (s(n) - s_d(n))|^2`` of states ``(N + 1, 12)``.

        Parameters
        ----------
        states
            State trajectory ``(N + 1, 12)``; ``states[0]`` (the fixed initial state) is not scored.
        """
        e = (states[1:] - self.reference[1:]) / self.state_scale
        value = float(np.einsum("ij,ij->", e, e)) / self.steps
        return value if np.isfinite(value) else float("inf")

    def regulariser(self, controls: np.ndarray) -> float:
        """``rho/N sum |(u(n) - u(n-1)) / span|^2`` of controls ``(N, m_c)``.

        Parameters
        ----------
        controls
            Commands ``(N, m_c)`` of `control_columns` in command units, before any lag (or the
            same values flattened).
        """
        if not self.rate_weight:
            return 0.0
        d = np.diff(np.asarray(controls).reshape(self.steps, -1), axis=0) / self.span
        return self.rate_weight * float(np.einsum("ij,ij->", d, d)) / self.steps

    def cost(self, controls: np.ndarray) -> float:
        """``J`` (this module's docstring) of controls ``(N, m_c)``, by their rollout.

        Parameters
        ----------
        controls
            Commands ``(N, m_c)`` of `control_columns` in command units, before any lag (or the
            same values flattened).
        """
        states, _ = self.rollout(controls)
        return self.tracking_cost(states) + self.regulariser(controls)

    def clip(self, controls: np.ndarray) -> np.ndarray:
        """Controls ``(N, m_c)`` clipped to the bounds.

        Parameters
        ----------
        controls
            Commands ``(N, m_c)`` in command units.
        """
        return np.clip(np.asarray(controls, dtype=float), self.lower, self.upper)

    # -- the convex subproblem ---------------------------------------------------------------
    def linearisation(
        self,
        nodes: np.ndarray,
        model_u: np.ndarray,
        defects: np.ndarray,
        jacobians: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The states 1..N affine in the controls under the dynamics linearised at `nodes`.

        ``s(n) = nodes(n) + h(n) + G(n) du``: ``G = ds/du`` ``(N, 12, N m_c)`` against the
        flattened commands, and ``h`` ``(N, 12)`` the `defects` carried forward (zero about a
        rollout). Forward propagation of the Euler-discretised linearisation, with the lag
        filter states appended to the state where the model has a lag. Also returns the state
        transition matrices ``(N, 12, 12)``, for the multipliers.

        Parameters
        ----------
        nodes
            State trajectory ``(N + 1, 12)`` to linearise about; ``nodes[0]`` is the initial state.
        model_u
            Model inputs ``(N, m)`` at each step (`model_inputs` of the current controls).
        defects
            ``(N, 12)`` `defects` of `nodes` under `model_u`.
        jacobians
            ``model.jacobians(nodes[:-1], model_u)`` where the caller has them (evaluated for
            many windows in one call, `sysid.trajopt.lockstep`); default computed here.
        """
        n_h, m_c, dt = self.steps, self.n_controls, self.dt_s
        if jacobians is None:
            jacobians = self.model.jacobians(nodes[:-1], model_u)
        a_c, b_c = jacobians
        b_c = b_c[:, :, self.control_index]
        if self.lagged.any():
            nz = N_STATES + m_c
            lagged = self.lagged.astype(float)
            phi = np.zeros((n_h, nz, nz))
            phi[:, :N_STATES, :N_STATES] = np.eye(N_STATES) + dt * a_c
            phi[:, :N_STATES, N_STATES:] = dt * b_c * lagged
            phi[:, N_STATES:, N_STATES:] = np.diag(self.poles)
            gamma = np.zeros((n_h, nz, m_c))
            gamma[:, :N_STATES, :] = dt * b_c * (1.0 - lagged)
            gamma[:, N_STATES:, :] = np.diag(1.0 - self.poles)
        else:
            # No lag: the filter states would not reach the states, so they are left out.
            nz = N_STATES
            phi = np.eye(N_STATES) + dt * a_c
            gamma = dt * b_c
        g = np.zeros((n_h + 1, nz, n_h * m_c))
        h = np.zeros((n_h + 1, N_STATES))
        for n in range(n_h):
            cols = (n + 1) * m_c  # later controls do not act yet
            g[n + 1, :, :cols] = phi[n] @ g[n, :, :cols]
            g[n + 1, :, n * m_c : cols] += gamma[n]
            h[n + 1] = phi[n, :N_STATES, :N_STATES] @ h[n] + defects[n]
        return g[1:, :N_STATES, :], h[1:], phi[:, :N_STATES, :N_STATES]


def sensitivity_gram(gs: np.ndarray, steps: int, slabs: int = 4) -> np.ndarray:
    """``gs^T gs`` of sensitivities laid out as `TrackingProblem.linearisation` gives them.

    The rows of step ``n`` are zero after the controls of step ``n`` (later controls do not act
    yet), so the product is summed over slabs of steps, each over the columns it reaches: half
    the multiplications of the dense product, the same result to rounding.

    Parameters
    ----------
    gs
        Sensitivities ``(steps * k, steps * m_c)``: ``k`` rows per step, ``m_c`` columns per
        step's controls, scaled as the caller likes.
    steps
        The number of steps ``N``.
    slabs
        How many slabs of steps to sum over.
    """
    n = gs.shape[1]
    m_c, rows = n // steps, len(gs) // steps
    gram = np.zeros((n, n))
    edges = np.linspace(0, steps, min(slabs, steps) + 1).round().astype(int)
    for start, stop in zip(edges[:-1], edges[1:], strict=True):
        cols = stop * m_c
        block = gs[start * rows : stop * rows, :cols]
        gram[:cols, :cols] += block.T @ block
    return gram


def _default_bounds(
    dataset: FlightDataset,
    columns: Sequence[str],
    raw: np.ndarray,
    span: np.ndarray,
    widen: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The logged range of each control ``raw (n, m_c)`` widened by ``widen * span`` on each
    side, within the command range of the metadata (where given)."""
    lower, upper = raw.min(axis=0) - widen * span, raw.max(axis=0) + widen * span
    rng = command_range(dataset, columns)
    if rng is not None:
        lower, upper = np.maximum(lower, rng[0]), np.minimum(upper, rng[1])
    return lower, upper


def _default_state_scale(states: np.ndarray) -> np.ndarray:
    """Each state's standard deviation over a flight ``(n, 12)``, yaw unwrapped, at least
    `NOMINAL_STATE_SCALE`."""
    spread = np.nanstd(states, axis=0)
    spread[YAW_INDEX] = np.nanstd(np.unwrap(states[:, YAW_INDEX]))
    return np.maximum(spread, NOMINAL_STATE_SCALE)


def command_range(dataset: FlightDataset, columns: Sequence[str]) -> np.ndarray | None:
    """``(2, m_c)`` command range of ``meta.controls.range`` for `columns`, or None.

    Parameters
    ----------
    dataset
        The flight; its ``meta.controls.range`` is a ``(2,)``, ``(m_c, 2)`` or
        ``(2, m_c)`` range of the commands, or None.
    columns
        Control columns, in the order wanted.
    """
    rng = dataset.meta.controls.range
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
    """Command range per control: from the metadata, else the range seen in the flight.

    Parameters
    ----------
    dataset
        The flight; its ``meta.controls.range`` is a ``(2,)``, ``(m_c, 2)`` or
        ``(2, m_c)`` range of the commands, or None.
    columns
        Control columns, in the order wanted.
    raw
        The logged commands ``(n, m_c)`` of `columns`, when the caller has them; default read
        from `dataset`.
    """
    rng = command_range(dataset, columns)
    if rng is not None and np.all(rng[1] > rng[0]):
        return rng[1] - rng[0]
    raw = dataset.columns(columns) if raw is None else raw
    seen = np.ptp(raw, axis=0)
    return np.where(seen > 0, seen, np.maximum(np.abs(raw).max(axis=0), 1.0))
