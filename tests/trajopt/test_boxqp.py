"""The box-constrained QP of the SCP subproblem (`sysid.trajopt.boxqp`) against a reference."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from sysid.trajopt.boxqp import solve_box_qp


def _random_qp(rng: np.random.Generator, n: int) -> tuple[np.ndarray, ...]:
    """An ill-conditioned positive definite QP with a box around zero."""
    a = rng.normal(size=(3 * n, n)) @ np.diag(rng.uniform(0.01, 10.0, n))
    hessian = a.T @ a / n + 1e-6 * np.eye(n)
    grad = 10.0 * rng.normal(size=n)
    return hessian, grad, -rng.uniform(0.0, 0.5, n), rng.uniform(0.0, 0.5, n)


@pytest.mark.parametrize("seed", range(5))
def test_projected_newton_reaches_the_bounded_least_squares_minimum(seed):
    rng = np.random.default_rng(seed)
    hessian, grad, lo, hi = _random_qp(rng, 120)
    res = solve_box_qp(hessian, grad, lo, hi)
    assert res.converged and 0 < res.iterations < 30
    assert np.all(res.x >= lo) and np.all(res.x <= hi)
    # The same QP as bounded least squares, |L^T x + L^-1 g|^2 / 2, by BVLS.
    chol = np.linalg.cholesky(hessian)
    ref = lsq_linear(chol.T, -np.linalg.solve(chol, grad), bounds=(lo, hi), method="bvls")

    def value(x: np.ndarray) -> float:
        return float(grad @ x + 0.5 * x @ hessian @ x)

    assert value(res.x) <= value(ref.x) + 1e-9 * abs(value(ref.x))


def test_an_interior_minimum_is_the_newton_step_and_equal_bounds_fix_a_variable():
    rng = np.random.default_rng(7)
    hessian, grad, _, _ = _random_qp(rng, 20)
    newton = -np.linalg.solve(hessian, grad)
    wide = np.abs(newton).max() + 1.0
    res = solve_box_qp(hessian, grad, np.full(20, -wide), np.full(20, wide))
    np.testing.assert_allclose(res.x, newton, rtol=1e-8, atol=1e-10)
    lo, hi = np.full(20, -wide), np.full(20, wide)
    lo[3] = hi[3] = 0.25
    fixed = solve_box_qp(hessian, grad, lo, hi)
    assert fixed.converged and fixed.x[3] == 0.25
