"""A saved greybox-wind reads back the control normalisation of its inner grey-box."""

from __future__ import annotations

import numpy as np

from sysid.models import GreyBoxWind, load_model, model_inputs
from sysid.sim.synthetic import synthetic_flight


def test_a_loaded_greybox_wind_on_raw_commands_predicts_as_the_fitted_one(tmp_path) -> None:
    # The Crazyflie's commands span 0-65535: a model that lost its normalisation on load
    # divides the normalised commands by that span again and barely answers them.
    flights = [synthetic_flight("crazyflie21", n=1500, seed=seed)[0] for seed in (1, 2)]
    model = GreyBoxWind().fit(flights)
    model.save(tmp_path / "gbw")
    loaded = load_model(tmp_path / "gbw")
    ds = flights[0]
    s, u = ds.states()[::50], model_inputs(model, ds)[::50]
    np.testing.assert_allclose(
        loaded.derivative(s, u), model.derivative(s, u), rtol=1e-9, atol=1e-9
    )
    np.testing.assert_allclose(
        loaded.jacobians(s[:3], u[:3])[1], model.jacobians(s[:3], u[:3])[1], rtol=1e-9, atol=1e-9
    )
