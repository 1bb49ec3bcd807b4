"""`sysid.prep.derivatives.fd`: the forward difference."""

from __future__ import annotations

import numpy as np
from derivative_signals import DT_S

from sysid.prep.derivatives import differentiate, forward_difference


def test_fd_is_the_forward_difference_and_leaves_exactly_the_last_row_nan():
    rng = np.random.default_rng(0)
    values = rng.standard_normal((50, 3))
    result = differentiate(values, DT_S, "fd")
    assert result.derivative.shape == (50, 3)
    assert np.isnan(result.derivative[-1]).all()
    assert np.isfinite(result.derivative[:-1]).all()
    np.testing.assert_allclose(result.derivative[:-1], (values[1:] - values[:-1]) / DT_S)
    assert result.settings == {"method": "fd"}


def test_forward_difference_is_what_the_fd_method_returns_for_1d_and_2d_signals():
    rng = np.random.default_rng(1)
    values = rng.standard_normal((40, 2))
    np.testing.assert_array_equal(
        forward_difference(values, DT_S), differentiate(values, DT_S, "fd").derivative
    )
    single = forward_difference(values[:, 0], DT_S)
    assert single.shape == (40,) and np.isnan(single[-1])
    np.testing.assert_array_equal(single[:-1], np.diff(values[:, 0]) / DT_S)
