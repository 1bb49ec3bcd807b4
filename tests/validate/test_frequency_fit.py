"""The low-order fit's reported cost is CIFER's: J = 20 / n sum W_gamma (dB^2 + 0.01745 deg^2)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sysid.validate.frequency.fit import fit_low_order
from sysid.validate.frequency.results import low_order_response


def test_the_cost_of_a_fit_one_db_off_everywhere_is_cifers_twenty_w() -> None:
    f = np.linspace(1.0, 20.0, 60)
    exact = low_order_response(f, 400.0, 0.03, 0.002, True)
    # +-1 dB alternating, no phase error: the fit stays on the exact model, each bin 1 dB off
    measured = exact * 10.0 ** (np.where(np.arange(f.size) % 2 == 0, 1.0, -1.0) / 20.0)
    fit = fit_low_order(f, measured, np.ones(f.size), integrating=True)
    w_gamma = (1.58 * (1.0 - math.exp(-1.0))) ** 2  # coherence 1
    assert fit.cost == pytest.approx(20.0 * w_gamma, rel=0.02)
    assert fit.time_constant_s == pytest.approx(0.03, rel=0.02)
