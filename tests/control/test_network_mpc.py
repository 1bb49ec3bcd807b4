"""Adaptive MPC on the network families (issue 25's check): the real-time iteration on
nn-bansal, nn-deep, hybrid and nn-adaptive (their default sizes), fitted on simulated calm
flights, flies the figure eight in calm air and at 12.1 m/s with the default gusts without
crashing, and tracks at 12.1 m/s to max(2x its calm error, 10 cm). Whether a step fits the
20 ms period of 50 Hz in processor time is a speed target, measured by `bench/mpc_step.py`
(`networks_in_flight`) and not asserted here: a unit test's timing follows the machine's
load (it read 22.7 ms once on a CI machine slower that day).

The training flights are the README's (`sysid control`, "Flying the networks"), 30 s instead
of 40: calm chirps on roll, pitch, yaw and thrust and a figure eight with a yaw sine, written by
the simulator as CSV logs and ingested, as `sysid simulate` and `sysid ingest` do; the flights
here are 10 s of figure eight, `bench/mpc_step.py` flies sysid control's default 20 s. The
networks without a physics part (nn-bansal, nn-deep) estimate the motors' lag from the flights
(`input_lag_s="auto"`; their default is none), as the grey-box inside hybrid and nn-adaptive
fits it: without a lag nn-deep learns the lagged moments as rate and attitude terms the
vehicle does not have, and MPC on it tips over.
"""

from __future__ import annotations

import pytest

from sysid.control import fly
from sysid.ingest import IngestOptions, ingest_log
from sysid.models import ALL_MODELS
from sysid.sim.export import calm_training_requests, simulate_log
from sysid.sim.wind import WindConfig
from sysid.vehicles import load_vehicle

PERIOD_S = 0.02  # 50 Hz
NETWORKS = ("nn-bansal", "nn-deep", "hybrid", "nn-adaptive")
FLY_S = 10.0
GUSTY_M_S = 12.1
MOTOR_LAG_S = 0.03  # generic_x's motor time constant


def calm_flights(folder, duration_s: float = 30.0) -> list:
    """The README's calm training flights, simulated as CSV logs and ingested."""
    requests = calm_training_requests(folder, duration_s)
    return [ds for r in requests for ds in ingest_log(simulate_log(r), IngestOptions()).datasets]


@pytest.fixture(scope="module")
def training(tmp_path_factory):
    return calm_flights(tmp_path_factory.mktemp("calm"))


def fit(family: str, training):
    params = {"max_epochs": 60, "n_threads": 1}
    if family in ("nn-bansal", "nn-deep"):
        params["input_lag_s"] = "auto"
    model = ALL_MODELS[family](**params).fit(training)
    if family in ("nn-bansal", "nn-deep"):
        # The lag seen from the 100 Hz logged commands of the simulator's faster controller
        # comes out short of the motor's 30 ms (24 ms on these flights; test_greybox runs the
        # controller at the log rate to recover it within 3 %): well away from none.
        assert model.lag_choice_.source == "estimated"
        assert 0.6 * MOTOR_LAG_S < model.input_lag_s_[0] < 1.1 * MOTOR_LAG_S
    return model


@pytest.mark.parametrize("family", NETWORKS)
def test_adaptive_mpc_on_a_network_flies_calm_and_gusty_air(training, family):
    model = fit(family, training)
    vehicle = load_vehicle("generic_x")
    calm, _ = fly(model, vehicle, "adaptive-mpc", duration_s=FLY_S)
    gusty, _ = fly(
        model, vehicle, "adaptive-mpc", duration_s=FLY_S, wind=WindConfig.of_speed(GUSTY_M_S)
    )
    for run in (calm, gusty):
        assert not run.crashed, run.crash_reason
        assert run.control_period_s == PERIOD_S  # flown at 50 Hz
    assert gusty.pos_rmse_m <= max(2.0 * calm.pos_rmse_m, 0.10), (calm, gusty)
