"""Multi-step (rollout) training of the network families (issue 21).

The windows and the loss are checked on arrays made by the loss's own integrator; the whole
stage on a simulated flight: from the same one-step-trained net, the rollout stage lowers the
0.5 s open-loop error on a flight it never saw, and the saved model gives the same values.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from sim_flights import simulated_flights

from sysid.models import ALL_MODELS
from sysid.models.training import RolloutData, rollout_loss
from sysid.validate.rollout import rollout_errors

DT_S = 0.01


def _euler_flight(n: int, accel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """States integrated by explicit Euler with the derivative ``[v, u, 0, 0]``."""
    s = np.zeros((n, 12))
    s[0, 3] = 1.0
    for k in range(n - 1):
        d = np.zeros(12)
        d[0:3], d[3:6] = s[k, 3:6], accel[k]
        s[k + 1] = s[k] + DT_S * d
    return s, accel


def _derivative(gain: float):
    def f(s: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        zeros = torch.zeros_like(s[:, 6:12])
        return torch.cat([s[:, 3:6], gain * u, zeros], dim=1)

    return f


def test_windows_stay_inside_one_flight_and_its_kept_rows() -> None:
    keep = np.ones(30, dtype=bool)
    keep[12] = False
    flights = [
        (np.zeros((30, 12)), np.zeros((30, 3)), np.zeros((30, 12)), keep),
        (np.zeros((8, 12)), np.zeros((8, 3)), np.zeros((8, 12)), np.ones(8, bool)),
    ]
    data = RolloutData.from_flights(flights, steps=5)
    starts = data.starts.numpy()
    # flight 1: starts 0..6 (rows up to 11) and 13..24; flight 2 (offset 30): 30..32
    assert starts.tolist() == [*range(0, 7), *range(13, 25), 30, 31, 32]


def test_the_loss_is_zero_for_the_derivative_that_made_the_data_and_grows_with_its_error() -> None:
    rng = np.random.default_rng(0)
    s, u = _euler_flight(200, rng.normal(0.0, 2.0, (200, 3)))
    data = RolloutData.from_flights([(s, u, np.zeros((200, 12)), np.ones(200, bool))], steps=20)
    scale = data.error_scale(DT_S)
    args = (data, data.starts, 20, DT_S, scale)
    exact = float(rollout_loss(_derivative(1.0), *args))
    off = float(rollout_loss(_derivative(1.1), *args))
    worse = float(rollout_loss(_derivative(1.3), *args))
    assert exact < 1e-20
    assert 0 < off < worse


@pytest.fixture(scope="module")
def flights(tmp_path_factory: pytest.TempPathFactory) -> dict:
    folder = tmp_path_factory.mktemp("rollout")
    train = simulated_flights(folder, ("csv",), trajectory="figure8", duration_s=30, seed=3)
    test = simulated_flights(folder, ("csv",), trajectory="circle", duration_s=15, seed=4)
    return {"train": train["csv"], "test": test["csv"]}


def test_rollout_training_lowers_the_half_second_error_on_an_unseen_flight(
    flights: dict, tmp_path: Path
) -> None:
    settings = {"hidden": [32], "max_epochs": 25, "n_threads": 1, "seed": 0}
    one_step = ALL_MODELS["nn-bansal"](**settings, rollout_steps=0).fit(flights["train"])
    multi = ALL_MODELS["nn-bansal"](**settings, rollout_steps=25, rollout_epochs=12)
    multi.fit(flights["train"])
    before = rollout_errors(one_step, flights["test"], horizon_s=0.5, integrator="rk4")
    after = rollout_errors(multi, flights["test"], horizon_s=0.5, integrator="rk4")
    assert after.pos_err_m[-1] < 0.9 * before.pos_err_m[-1], (
        after.pos_err_m[-1],
        before.pos_err_m[-1],
    )
    curve = multi.training_curve_["rollout"]
    assert curve["best_epoch"] > 0  # the stage improved on the one-step weights
    assert min(curve["val_loss"]) < curve["val_loss"][0]
    # the saved model is the trained one: same derivative, one row and many
    multi.save(tmp_path / "m")
    loaded = type(multi).load(tmp_path / "m")
    s = flights["test"][0].states()[:50]
    u = np.tile(np.full(len(multi.input_columns), 0.5), (50, 1))
    np.testing.assert_allclose(loaded.derivative(s, u), multi.derivative(s, u), atol=1e-9)
    np.testing.assert_allclose(
        loaded.derivative_one(s[7], u[7]), multi.derivative(s, u)[7], atol=1e-9
    )
