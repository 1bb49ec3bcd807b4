"""The SCP subproblem as a box-constrained convex QP (``solver="qp"``).

The subproblem of `sysid.trajopt.solver` is, after the states are eliminated (condensed),

    minimise    q(d) = g.d + d.H.d / 2
    subject to  lo <= d <= hi

over the ``N x m_c`` scaled controls: a positive definite ``H`` (Gauss-Newton plus the rate
term and a ridge) and only box constraints, the trust region intersected with the control
bounds. `solve_box_qp` solves it in two phases, each on the ``N m_c`` rows of the condensed
Hessian:

1. a primal-dual interior point (Mehrotra's predictor-corrector): with bounds alone its Newton
   system is ``H`` plus a diagonal, one Cholesky factor per iteration (about 15, whatever the
   number of bounds that hold at the solution), to residuals of `IPM_TOL`;
2. a polish by projected Newton (`projected_newton`, after More and Toraldo 1991 with
   Bertsekas's projected Newton step) from the interior point snapped onto the bounds it
   nearly touches: each iteration takes gradient projection steps, which can move many
   variables onto or off their bounds at once, until the set held at a bound stops changing
   (at most `CAUCHY_STEPS`), then the Newton step of the variables off their bounds (their
   block of ``H``), searched along its projection onto the box. With the bounds of the
   solution found by the interior point, one or two iterations land on it, exact to rounding
   (the KKT test: projected gradient zero).

Projected Newton alone, from the Newton step clipped to the box, is as fast where few bounds
change, but on the NanoBench networks' subproblems (condition numbers about 1e7, a hundred and
more bounds changing between the start and the solution: bounded least squares by BVLS takes
a median of 137 exchanges) it took up to its limit of 100 iterations and ended up to 120 %
above the minimum; the interior point takes 14. SLSQP instead rebuilds a dense least-squares
subproblem with all ``2 N m_c`` inequality rows at each of its iterations.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.linalg import LinAlgError, cho_factor, cho_solve
from scipy.linalg.lapack import dpotrf, dpotrs

ARMIJO = 1e-4  # sufficient decrease along the projection arc
IPM_TOL = 1e-8  # the interior point's residuals, relative; the polish makes it exact
SNAP = 1e-6  # a variable this close to a bound (fraction of the box) starts the polish on it
POLISH_ITER = 5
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
    """Minimise ``grad.x + x.hessian.x / 2`` over ``lo <= x <= hi``: interior point, then
    projected Newton from its point snapped to the bounds it nearly touches (module docstring).

    Parameters
    ----------
    hessian
        Symmetric positive definite ``(n, n)``.
    grad
        Linear term ``(n,)``.
    lo, hi
        Bounds ``(n,)``, ``lo <= hi`` (equal bounds fix a variable).
    x0
        A guess ``(n,)`` (the Newton step clipped to the box): the interior point's start,
        pulled into the box's interior.
    max_iter
        Limit on the iterations of each method.
    tol
        Converged when the projected gradient's infinity norm is below this fraction of the
        largest of the gradient's at the start and ``|grad|``.

    Returns
    -------
    BoxQpResult
        The better of the two methods' points; ``iterations`` counts both.
    """
    inner = _interior_point(hessian, grad, lo, hi, x0, max_iter)
    if inner is None:  # not positive definite enough for the barrier's system
        return projected_newton(hessian, grad, lo, hi, x0=x0, max_iter=max_iter, tol=tol)
    x, taken = inner
    width = hi - lo
    snapped = np.where(x - lo <= SNAP * width, lo, np.where(hi - x <= SNAP * width, hi, x))
    polish = projected_newton(hessian, grad, lo, hi, x0=snapped, max_iter=POLISH_ITER, tol=tol)
    iterations = taken + polish.iterations
    if _value(hessian, grad, polish.x) <= _value(hessian, grad, x):
        return BoxQpResult(polish.x, iterations, polish.converged)
    return BoxQpResult(x, iterations, True)


def _value(hessian: np.ndarray, grad: np.ndarray, x: np.ndarray) -> float:
    return float(grad @ x + 0.5 * x @ (hessian @ x))


def _interior_point(
    hessian: np.ndarray,
    grad: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    x0: np.ndarray | None,
    max_iter: int,
) -> tuple[np.ndarray, int] | None:
    """Mehrotra's predictor-corrector primal-dual interior point on the box QP, the fixed
    variables (``lo == hi``) eliminated; its point (within the bounds) and iterations, or None
    where a barrier system has no Cholesky factor."""
    fixed = hi <= lo
    x = np.where(fixed, lo, 0.0)
    free = ~fixed
    if not free.any():
        return x, 0
    h = hessian[np.ix_(free, free)]
    c = grad[free] + hessian[np.ix_(free, fixed)] @ x[fixed]
    lo_f, hi_f = lo[free], hi[free]
    width = hi_f - lo_f
    start = 0.5 * (lo_f + hi_f) if x0 is None else x0[free]
    xf = np.clip(start, lo_f + 0.1 * width, hi_f - 0.1 * width)
    scale = max(float(np.max(np.abs(c))), 1e-300)
    g = h @ xf + c
    # Multipliers from the gradient at the start, kept off zero by a tenth of its scale.
    z_lo, z_hi = np.maximum(g, 0.0) + 0.1 * scale, np.maximum(-g, 0.0) + 0.1 * scale
    s_lo, s_hi = xf - lo_f, hi_f - xf
    n, taken = len(xf), 0
    diagonal = np.diag_indices(n)
    while taken < max_iter:
        r_dual = h @ xf + c - z_lo + z_hi
        mu = float(s_lo @ z_lo + s_hi @ z_hi) / (2 * n)
        if np.max(np.abs(r_dual)) <= IPM_TOL * scale and mu <= IPM_TOL * scale * width.max():
            break
        taken += 1
        system = h.copy()
        system[diagonal] += z_lo / s_lo + z_hi / s_hi
        # LAPACK's potrf directly, as cho_factor calls it, without its per-call wrapping (a
        # subproblem takes about 11 such factors of a few hundred rows, thousands per window set).
        factor, info = dpotrf(system, lower=False, overwrite_a=True, clean=False)
        if info != 0:
            return None
        point = (r_dual, s_lo, s_hi, z_lo, z_hi)
        dx, dz_lo, dz_hi = _direction(factor, point, -s_lo * z_lo, -s_hi * z_hi)
        alpha = _longest_step((s_lo, dx), (s_hi, -dx), (z_lo, dz_lo), (z_hi, dz_hi))
        mu_aff = float(
            (s_lo + alpha * dx) @ (z_lo + alpha * dz_lo)
            + (s_hi - alpha * dx) @ (z_hi + alpha * dz_hi)
        ) / (2 * n)
        target = (mu_aff / mu) ** 3 * mu  # Mehrotra's centring
        dx, dz_lo, dz_hi = _direction(
            factor, point, -s_lo * z_lo + target - dx * dz_lo, -s_hi * z_hi + target + dx * dz_hi
        )
        steps = ((s_lo, dx), (s_hi, -dx), (z_lo, dz_lo), (z_hi, dz_hi))
        alpha = min(1.0, 0.995 * _longest_step(*steps))
        xf, z_lo, z_hi = xf + alpha * dx, z_lo + alpha * dz_lo, z_hi + alpha * dz_hi
        s_lo, s_hi = np.maximum(xf - lo_f, 1e-300), np.maximum(hi_f - xf, 1e-300)
    x[free] = np.clip(xf, lo_f, hi_f)
    return x, taken


def _direction(
    factor: np.ndarray,
    point: tuple[np.ndarray, ...],
    r_lo: np.ndarray,
    r_hi: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The primal-dual Newton direction for complementarity right-hand sides `r_lo`, `r_hi`:
    with those rows eliminated, ``(H + Z_lo / S_lo + Z_hi / S_hi) dx = rhs`` (`factor`, the
    upper Cholesky factor from ``potrf``)."""
    r_dual, s_lo, s_hi, z_lo, z_hi = point
    dx, _ = dpotrs(factor, -r_dual + r_lo / s_lo - r_hi / s_hi, lower=False)
    return dx, (r_lo - z_lo * dx) / s_lo, (r_hi + z_hi * dx) / s_hi


def _longest_step(*pairs: tuple[np.ndarray, np.ndarray]) -> float:
    """The largest step in (0, 1] that keeps every ``value + step * change`` nonnegative."""
    value = np.concatenate([v for v, _ in pairs])
    change = np.concatenate([c for _, c in pairs])
    falling = change < 0
    if not falling.any():
        return 1.0
    return min(1.0, float(np.min(-value[falling] / change[falling])))


def projected_newton(
    hessian: np.ndarray,
    grad: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    *,
    x0: np.ndarray | None = None,
    max_iter: int = DEFAULT_MAX_ITER,
    tol: float = DEFAULT_TOL,
) -> BoxQpResult:
    """Minimise ``grad.x + x.hessian.x / 2`` over ``lo <= x <= hi`` by gradient projection
    and Newton steps on the face (module docstring): exact once the bounds that hold at the
    solution are found, which it does in a few iterations from near them.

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
