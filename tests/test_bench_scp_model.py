"""`bench/scp.py`'s CasADi grey-box is the grey-box: IPOPT must optimise the model qp does."""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

ca = pytest.importorskip("casadi", reason="casadi is in the bench extra")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

import scp  # noqa: E402


def test_the_casadi_greybox_equals_the_models_derivative_with_the_output_error_terms():
    model, _ = scp.make_problem()
    model.params_ = replace(
        model.params_,
        moment_offset=np.array([0.5, -0.4, 0.1]),
        rate_damping_per_s=np.array([17.0, 18.0, 0.0]),
    )
    f = scp.casadi_dynamics(ca, model)
    rng = np.random.default_rng(0)
    s = np.zeros(12)
    s[3:6], s[6:9], s[9:12] = rng.normal(0, 1, 3), rng.normal(0, 0.2, 3), rng.normal(0, 2, 3)
    u = model.hover_input() * (1.0 + 0.05 * rng.normal(size=len(model.input_columns)))
    expected = model.derivative(s[None], u[None])[0]
    np.testing.assert_allclose(np.asarray(f(s, u)).ravel(), expected, rtol=1e-9, atol=1e-9)
