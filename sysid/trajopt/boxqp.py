"""The SCP subproblem as a box-constrained convex QP, solved by projected Newton (``qp``).

The subproblem of `sysid.trajopt.solver` is, after the states are eliminated (condensed),

    minimise    q(d) = g.d + d.H.d / 2
    subject to  lo <= d <= hi

over the ``N x m_c`` scaled controls: a positive definite ``H`` (Gauss-Newton plus the rate
term and a ridge) and only box constraints, the trust region intersected with the control
bounds. Its only constraints being bounds, the problem splits at any point into the variables
held at a bound and the free ones, and Bertsekas's projected Newton method (Bertsekas 1982,
"Projected Newton methods for optimization problems with simple constraints") uses exactly
that: each iteration fixes the variables at a bound whose gradient points out of the box,
takes the Newton step of the others (one Cholesky factor of ``H`` restricted to them), and
searches along the projection of that step onto the box (Armijo backtracking). Once the set
of bounds that hold at the solution is found, which takes a few iterations, the full step
lands on the solution, and the test of the KKT conditions (projected gradient zero) ends
the solve to rounding. SLSQP instead rebuilds a dense least-squares subproblem with all
``2 N m_c`` inequality rows at each of its iterations.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.linalg import LinAlgError, cho_factor, cho_solve

ARMIJO = 1e-4  # sufficient decrease along the projection arc
MAX_BACKTRACKS = 30
DEFAULT_MAX_ITER = 100
DEFAULT_TOL = 1e-10  # projected gradient, relative to the gradient at the start


class BoxQpResult(NamedTuple):
    """The solution of `solve_box_qp`.

    Attributes
    ----------
    x
        The minimiser ``(n,)`` within the box.
    iterations
        Projected Newton iterations taken (Cholesky factors formed).
    converged
        The projected gradient met the tolerance (else the iteration limit ended it).
    """

    x: np.ndarray
    iterations: int
    converged: bool


def solve_box_qp(
    hessian: np.ndarray,
    grad: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    *,
    x0: np.ndarray | None = None,
    max_iter: int = DEFAULT_MAX_ITER,
    tol: float = DEFAULT_TOL,
) -> BoxQpResult:
    """Minimise ``grad.x + x.hessian.x / 2`` over ``lo <= x <= hi`` by projected Newton.

    Parameters
    ----------
    hessian
        Symmetric positive definite ``(n, n)``.
    grad
        Linear term ``(n,)``.
    lo, hi
        Bounds ``(n,)``, ``lo <= hi`` (equal bounds fix a variable).
    x0
        Start ``(n,)``, projected onto the box; default the box's point nearest zero.
    max_iter
        Limit on iterations (each one Cholesky factor of the free variables' block).
    tol
        Converged when the projected gradient's infinity norm is below this fraction of the
        gradient's at the start (or of ``|grad|``, whichever is larger).

    Returns
    -------
    BoxQpResult
    """
    x = np.clip(np.zeros_like(grad) if x0 is None else x0, lo, hi)
    g = hessian @ x + grad
    scale = max(float(np.max(np.abs(g), initial=0.0)), float(np.max(np.abs(grad), initial=0.0)))
    threshold = tol * max(scale, 1e-300)
    value = float(grad @ x + 0.5 * x @ (g - grad))
    for iteration in range(max_iter):
        projected = x - np.clip(x - g, lo, hi)
        gap = float(np.max(np.abs(projected), initial=0.0))
        if gap <= threshold:
            return BoxQpResult(x, iteration, True)
        # Bertsekas's epsilon-active set: bounds within the projected gradient's size whose
        # gradient points outward are held; the rest take the Newton step of their block.
        eps = min(gap, 1e-3)
        held = ((x <= lo + eps) & (g > 0)) | ((x >= hi - eps) & (g < 0)) | (lo == hi)
        free = ~held
        step = np.zeros_like(x)
        if free.any():
            block = hessian[np.ix_(free, free)]
            try:
                step[free] = -cho_solve(cho_factor(block, check_finite=False), g[free])
            except (LinAlgError, ValueError):
                step[free] = -g[free] / np.maximum(np.diag(block), 1e-300)
        # The held variables move along the scaled gradient (here: onto their bounds).
        step[held] = -g[held] / np.maximum(np.diag(hessian)[held], 1e-300)
        x_new, value_new = _arc_search(hessian, grad, x, g, step, lo, hi, value)
        if x_new is None:
            return BoxQpResult(x, iteration + 1, False)
        x, value = x_new, value_new
        g = hessian @ x + grad
    gap = float(np.max(np.abs(x - np.clip(x - g, lo, hi)), initial=0.0))
    return BoxQpResult(x, max_iter, gap <= threshold)


def _arc_search(
    hessian: np.ndarray,
    grad: np.ndarray,
    x: np.ndarray,
    g: np.ndarray,
    step: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    value: float,
) -> tuple[np.ndarray | None, float]:
    """Armijo backtracking along ``clip(x + a step)``; None where no decrease is found (the
    start is optimal to rounding)."""
    alpha = 1.0
    for _ in range(MAX_BACKTRACKS):
        trial = np.clip(x + alpha * step, lo, hi)
        moved = trial - x
        trial_value = float(grad @ trial + 0.5 * trial @ (hessian @ trial))
        if trial_value <= value + ARMIJO * float(g @ moved) and trial_value <= value:
            if not np.any(moved):
                return None, value
            return trial, trial_value
        alpha *= 0.5
    return None, value
