"""What `solve_tracking` returns: `TrackingStatus`, why it stopped, and `TrackingResult`.

Beside each other and importing nothing of `sysid.trajopt`, so that the problem, the solver
and the lock-step driver all import them without importing each other back.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np


class TrackingStatus(IntEnum):
    """Why `solve_tracking` stopped; the first four, `CONVERGED_STALL` and `CONVERGED_CREASE`
    are convergence."""

    CONVERGED_COST = 0  # relative decrease of the merit function below ftol
    CONVERGED_STEP = 1  # step below xtol
    STATIONARY = 2  # the subproblem predicts less than ftol relative decrease
    CONVERGED_ZERO = 3  # J below atol
    MAX_ITERATIONS = 4
    TRUST_REGION_COLLAPSED = 5
    NOT_FINITE = 6
    CONVERGED_STALL = 7  # the merit stalled: below stall_tol relative decrease, twice running
    # a network's last smoothing stage took steps, then its trust region collapsed at a crease
    CONVERGED_CREASE = 8

    @property
    def converged(self) -> bool:
        return self <= TrackingStatus.CONVERGED_ZERO or self in (
            TrackingStatus.CONVERGED_STALL,
            TrackingStatus.CONVERGED_CREASE,
        )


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
        The merit function (`sysid.trajopt.solver`): ``J`` of the initial guess, whose
        rollout has no defects, then after each iteration ``(iterations + 1,)``, each at the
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
