"""The networks learn the dynamics: one-step RMSE within 10 % of the true model's.

Synthetic flights of the generic quad with noisy targets; the error of the true model on a
held-out flight is the noise floor, and each network must come within 10 % of it on the same
targets. The flights hold a heading (yaw within +-0.3 rad), as most identification flights
do; motor lag is absent since a network has no memory (see ``input_lag_s``).
"""

from __future__ import annotations

import pytest

from sysid.models import ALL_MODELS, GreyBox
from sysid.sim.synthetic import synthetic_flight
from sysid.sim.truth import greybox_parameters
from sysid.validate.scoring import one_step_rmse

DATA = {
    "noise_accel_m_s2": 0.5,
    "noise_angular_rad_s2": 5.0,
    "yaw_span_rad": 0.3,
    "lag_s": 0.0,
}
# One-step training only: these states are drawn independently of the dynamics (not a
# trajectory), so there is nothing for the multi-step stage to follow.
TRAINING = {"n_threads": 1, "max_epochs": 150, "rollout_steps": 0}
SETTINGS = {
    "nn-bansal": {"batch_size": 512, "learning_rate": 3e-3, "patience": 20},
    "nn-deep": {"batch_size": 1024, "learning_rate": 2e-3, "patience": 15, "weight_decay": 1e-3},
    "hybrid": {
        "batch_size": 512,
        "learning_rate": 3e-3,
        "patience": 10,
        "greybox": {"input_lag": "none"},
    },
}


@pytest.fixture(scope="module")
def data() -> dict:
    train = [synthetic_flight(n=3000, seed=s, **DATA)[0] for s in range(10)]
    val = [synthetic_flight(n=2000, seed=100, **DATA)[0]]
    test, params, _ = synthetic_flight(n=3000, seed=101, **DATA)
    floor = one_step_rmse(GreyBox.from_params(**greybox_parameters(params)), [test])
    return {"train": train, "val": val, "test": [test], "floor": floor}


@pytest.mark.parametrize("name", ["nn-bansal", "nn-deep", "hybrid"])
def test_network_one_step_rmse_is_within_10_percent_of_the_true_model(
    name: str, data: dict
) -> None:
    model = ALL_MODELS[name](**TRAINING, **SETTINGS[name]).fit(data["train"], val=data["val"])
    rmse = one_step_rmse(model, data["test"])
    for group in ("accel", "angular_accel"):
        assert rmse[group] < 1.10 * data["floor"][group], (group, rmse[group])
