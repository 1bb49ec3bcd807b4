"""`sysid.prep.derivatives.central` (and savgol, sharing the test): exact on quadratics."""

from __future__ import annotations

import numpy as np
import pytest
from derivative_signals import DT_S

from sysid.prep.derivatives import (
    differentiate,
)


@pytest.mark.parametrize("method", ["central", "savgol"])
def test_second_order_methods_are_exact_on_quadratics_at_every_row(method):
    t_s = np.arange(200)[:, None] * DT_S
    values = np.hstack([3.0 - 2.0 * t_s + 0.7 * t_s**2, -1.5 * t_s**2])
    expected = np.hstack([-2.0 + 1.4 * t_s, -3.0 * t_s])
    result = differentiate(values, DT_S, method)
    np.testing.assert_allclose(result.derivative, expected, rtol=0, atol=1e-9)
