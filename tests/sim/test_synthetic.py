"""`sysid.sim.synthetic`: synthetic flights whose parameters reproduce their derivatives."""

from __future__ import annotations

import numpy as np

from sysid.models import GreyBox, model_inputs
from sysid.sim.synthetic import synthetic_flight
from sysid.sim.truth import greybox_parameters


def test_from_params_reproduces_the_exact_derivatives() -> None:
    for vehicle, kind in (
        ("generic_x", "motors"),
        ("crazyflie21", "motors"),
        ("generic_x", "wrench_si"),
    ):
        ds, params, truth = synthetic_flight(vehicle, n=500, seed=3, kind=kind)
        model = GreyBox.from_params(**greybox_parameters(params))
        exact = model.derivative(ds.states(), model_inputs(model, ds))
        np.testing.assert_allclose(exact, truth, rtol=1e-10, atol=1e-9)
