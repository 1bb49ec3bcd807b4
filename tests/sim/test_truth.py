"""`sysid.sim.truth`: the simulator's sidecar as the grey-box model's parameters."""

from __future__ import annotations

import numpy as np

from sysid.models import GreyBox, model_inputs
from sysid.sim import SimConfig, simulate
from sysid.sim.truth import greybox_parameters


def test_from_params_of_the_simulator_sidecar_reproduces_its_derivatives() -> None:
    result = simulate(
        SimConfig(trajectory="random_waypoints", duration_s=10.0, seed=3, motor_lag=False)
    )
    model = GreyBox.from_params(**greybox_parameters(result.params))
    assert model.input_columns == ("m1", "m2", "m3", "m4", "vbat")
    ds = result.truth
    airborne = ds.frame["airborne"].to_numpy()
    pred = model.derivative(ds.states(), model_inputs(model, ds))
    np.testing.assert_allclose(pred[airborne], ds.derivatives()[airborne], atol=1e-9)
