"""A quadrotor from another lab, fitted without any vehicle file (issue 11's held-out check).

The vehicle is known only to the simulator: lighter than generic_x, shorter arms, a slower
motor lag and a thrust map with an idle offset. Its logs are mavros bags (PWM, and the attitude
setpoints beside them). Ingest takes the vehicle from the simulator's sidecar; the flights are
then marked ``vehicle unknown``, as a log from elsewhere would be, and the grey-box is scored
against the 1x100 network of Bansal et al. fed the same inputs on a held-out flight.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from sim_flights import unknown_vehicle

from sysid.ingest import IngestOptions, ingest_log
from sysid.models import BansalNN, GreyBox
from sysid.sim.export import SimulateRequest, simulate_log
from sysid.validate.scoring import one_step_rmse

OTHER_LAB = """
name = "other_lab"
description = "a 0.9 kg quad X from another lab"
mass_kg = 0.9
inertia_kg_m2 = [0.0062, 0.0068, 0.0115]

[command]
unit = "normalised"
min = 0.0
max = 1.0

[[motors]]
position_m = [0.113, 0.113, 0.0]
spin = "ccw"
[[motors]]
position_m = [-0.113, -0.113, 0.0]
spin = "ccw"
[[motors]]
position_m = [0.113, -0.113, 0.0]
spin = "cw"
[[motors]]
position_m = [-0.113, 0.113, 0.0]
spin = "cw"

[thrust_map]
coefficients = [-0.4, 2.0, 6.5]
yaw_torque_per_thrust_m = 0.012
motor_time_constant_s = 0.045
"""
TRAJECTORIES = ("circle", "figure8", "sine_xy", "random_waypoints")


@pytest.fixture(scope="module")
def other_lab_logs(tmp_path_factory) -> list[Path]:
    folder = tmp_path_factory.mktemp("other_lab")
    vehicle = folder / "other_lab.toml"
    vehicle.write_text(OTHER_LAB)
    return [
        simulate_log(
            SimulateRequest(
                output=folder / f"{name}.bag",
                trajectory=name,
                duration_s=20.0,
                vehicle=str(vehicle),
                fmt="bag",
                topics="mavros",
                seed=10 + k,
            )
        )
        for k, name in enumerate(TRAJECTORIES)
    ]


def test_a_log_simulated_with_a_vehicle_file_ingests_with_that_vehicle(other_lab_logs) -> None:
    (ds,) = ingest_log(other_lab_logs[0], IngestOptions(rate_hz=100.0)).datasets
    assert ds.meta.vehicle == "other_lab"
    assert ds.meta.vehicle_params["mass_kg"] == 0.9


@pytest.mark.parametrize("controls", [None, "attitude_thrust"])
def test_the_greybox_without_a_vehicle_file_is_within_1_5x_of_the_network(
    other_lab_logs, controls
) -> None:
    flights = [
        [
            unknown_vehicle(ds)
            for ds in ingest_log(p, IngestOptions(rate_hz=100.0, controls=controls)).datasets
        ]
        for p in other_lab_logs
    ]
    train, held = [ds for f in flights[:-1] for ds in f], flights[-1]
    greybox = GreyBox().fit(train)
    network = BansalNN(hidden=[100], n_threads=1).fit(train)
    ratio = one_step_rmse(greybox, held)["accel"] / one_step_rmse(network, held)["accel"]
    assert ratio <= 1.5, ratio
    assert greybox.identification_["vehicle"] == "unknown"
