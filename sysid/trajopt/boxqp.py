"""The SCP subproblem as a box-constrained convex QP, solved by projected Newton (``qp``).

The subproblem of `sysid.trajopt.solver` is, after the states are eliminated (condensed),

    minimise    q(d) = g.d + d.H.d / 2
    subject to  lo <= d <= hi

over the ``N x m_c`` scaled controls: a positive definite ``H`` (Gauss-Newton plus the rate
term and a ridge) and only box constraints, the trust region intersected with the control
bounds. With bounds alone the problem splits at any point into the variables held at a bound
and the free ones. Each iteration here (after More and Toraldo 1991, "On the solution of large
quadratic programming problems with bound constraints", with Bertsekas's projected Newton
step) does two things:

1. gradient projection: steps along ``-grad`` projected onto the box (from the exact
   minimiser along the free part of the gradient, Armijo backtracking), which can move
   many variables onto or off their bounds at once, until the set of bounds stops changing
   (at most `CAUCHY_STEPS`). On the SCP's subproblems, where the trust region holds nearly
   every control at an edge (a bang-bang step), this finds the bounds of the solution in a
   few steps where Newton steps alone change a few per iteration;
2. Newton on the face: the variables off their bounds, and those on one whose gradient points
   into the box, take the Newton step of their block of ``H`` (one Cholesky factor), searched
   along its projection onto the box.

Once the bounds of the solution are found the Newton step lands on it, and the KKT test
(projected gradient zero) ends the solve to rounding. SLSQP instead rebuilds a dense
least-squares subproblem with all ``2 N m_c`` inequality rows at each of its iterations.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.linalg import LinAlgError, cho_factor, cho_solve

ARMIJO = 1e-4  # sufficient decrease along the projection arc
CAUCHY_STEPS = 10  # gradient projection steps per iteration, while the bounds held change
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
        Iterations taken (each at most one Cholesky factor).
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
    """Minimise ``grad.x + x.hessian.x / 2`` over ``lo <= x <= hi`` (module docstring).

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
    fixed = lo == hi
    for iteration in range(max_iter):
        gap = float(np.max(np.abs(x - np.clip(x - g, lo, hi)), initial=0.0))
        if gap <= threshold:
            return BoxQpResult(x, iteration, True)
        x, g, value = _gradient_projection(hessian, grad, x, g, lo, hi, value)
        # Newton on the face: off the bounds, or on one with the gradient pointing inward.
        at_lo, at_hi = x <= lo, x >= hi
        free = ~(at_lo | at_hi) | (at_lo & (g < 0)) | (at_hi & (g > 0))
        free &= ~fixed
        if not free.any():
            continue
        step = np.zeros_like(x)
        block = hessian[np.ix_(free, free)]
        try:
            step[free] = -cho_solve(cho_factor(block, check_finite=False), g[free])
        except (LinAlgError, ValueError):
            step[free] = -g[free] / np.maximum(np.diag(block), 1e-300)
        x_new, value_new = _arc_search(hessian, grad, x, g, step, lo, hi, value)
        if x_new is not None:
            x, value = x_new, value_new
            g = hessian @ x + grad
    gap = float(np.max(np.abs(x - np.clip(x - g, lo, hi)), initial=0.0))
    return BoxQpResult(x, max_iter, gap <= threshold)


def _gradient_projection(
    hessian: np.ndarray,
    grad: np.ndarray,
    x: np.ndarray,
    g: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    value: float,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Projected steepest-descent steps from `x` until the set of variables at a bound stops
    changing (at most `CAUCHY_STEPS`); the new point, its gradient and value."""
    for _ in range(CAUCHY_STEPS):
        direction = -g
        direction = np.where(((x <= lo) & (g > 0)) | ((x >= hi) & (g < 0)), 0.0, direction)
        curvature = float(direction @ (hessian @ direction))
        if curvature <= 0.0 or not direction.any():
            break
        first = float(direction @ direction) / curvature  # exact along the free part
        x_new, value_new = _arc_search(hessian, grad, x, g, -g, lo, hi, value, first)
        if x_new is None:
            break
        changed = np.any(((x_new <= lo) | (x_new >= hi)) != ((x <= lo) | (x >= hi)))
        x, value = x_new, value_new
        g = hessian @ x + grad
        if not changed:
            break
    return x, g, value


def _arc_search(
    hessian: np.ndarray,
    grad: np.ndarray,
    x: np.ndarray,
    g: np.ndarray,
    step: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    value: float,
    alpha: float = 1.0,
) -> tuple[np.ndarray | None, float]:
    """Armijo backtracking along ``clip(x + a step)`` from ``a = alpha``; None where no
    decrease is found (the start is optimal to rounding)."""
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
