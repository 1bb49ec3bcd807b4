"""`sysid.rigid_body`: its vectorised, row and partials forms are one model."""

from __future__ import annotations

import numpy as np

from sysid.rigid_body import rigid_body_derivative, rigid_body_partials, rigid_body_row


def test_vectorised_row_and_partials_forms_agree() -> None:
    rng = np.random.default_rng(0)
    n = 40
    s = rng.normal(size=(n, 12))
    s[:, 6:8] = rng.uniform(-1.2, 1.2, size=(n, 2))  # away from the pitch singularity
    thrust = rng.uniform(5.0, 15.0, n)
    alpha = rng.normal(size=(n, 3))
    coefficients = {
        "inertia_kg_m2": np.array([0.03, 0.032, 0.055]),
        "drag_per_s": np.array([0.3, 0.35, 0.15]),
        "drag_quadratic_per_m": np.array([0.02, 0.03, 0.05]),
        "accel_ext_m_s2": np.array([0.1, -0.2, 0.05]),
        "thrust_axis": np.array([0.02, -0.01, 1.0]),
        "wind_m_s": np.array([1.5, -0.5, 0.2]),
    }
    f = rigid_body_derivative(s, thrust, alpha, **coefficients)

    rows = np.array(
        [
            rigid_body_row(
                s[i].tolist(),
                float(thrust[i]),
                alpha[i].tolist(),
                **{k: v.tolist() for k, v in coefficients.items()},
            )
            for i in range(n)
        ]
    )
    np.testing.assert_allclose(rows, f, rtol=1e-12, atol=1e-12)

    terms = rigid_body_partials(s, thrust, alpha, **coefficients)
    np.testing.assert_allclose(terms.f, f, rtol=1e-12, atol=1e-12)
    eps = 1e-6
    for j in range(12):
        step = np.zeros(12)
        step[j] = eps
        fd = (
            rigid_body_derivative(s + step, thrust, alpha, **coefficients)
            - rigid_body_derivative(s - step, thrust, alpha, **coefficients)
        ) / (2 * eps)
        np.testing.assert_allclose(terms.df_ds[:, :, j], fd, rtol=1e-6, atol=1e-6)
    fd_thrust = (
        rigid_body_derivative(s, thrust + eps, alpha, **coefficients)
        - rigid_body_derivative(s, thrust - eps, alpha, **coefficients)
    ) / (2 * eps)
    np.testing.assert_allclose(terms.df_dA, fd_thrust, rtol=1e-6, atol=1e-6)
    for j in range(3):
        step = np.zeros(3)
        step[j] = eps
        fd_alpha = (
            rigid_body_derivative(s, thrust, alpha + step, **coefficients)
            - rigid_body_derivative(s, thrust, alpha - step, **coefficients)
        ) / (2 * eps)
        np.testing.assert_allclose(terms.df_dalpha[:, :, j], fd_alpha, rtol=1e-6, atol=1e-6)
