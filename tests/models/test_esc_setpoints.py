"""Issue 22: the inner-loop grey-box on a PWM quadrotor's attitude-setpoint logs.

The vehicle of tests/models/test_esc_thrust.py (z-up/FLU CSV, scalar-last, 50 Hz, PWM declared
[0, 2000] with the motors stopped at 670, concave ESC curve, no battery column), its thrust
setpoint logged as the throttle (the motors' mean command over the declared range, so the
ground sits at 0.335 of it, not at 0) and read with ``--controls attitude_thrust`` through the
mapping written beside the CSV. Fitted without a vehicle file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from sim_flights import esc_csv_flights

from sysid.dataset import FlightDataset
from sysid.ingest import IngestOptions, ingest_log
from sysid.models import BansalNN, GreyBox
from sysid.sim.csv_writer import CsvLayout
from sysid.sim.export import SimulateRequest, simulate_log
from sysid.validate.scoring import one_step_rmse

TRAJECTORIES = ("figure8", "random_waypoints", "circle")  # two training flights, one held out
LAYOUT = CsvLayout(
    frames="zup-flu", scalar_last=True, pwm_ends_us=(670.0, 1900.0),
    declared_range=(0.0, 2000.0), vbat=False, thrust_setpoint="throttle",
)  # fmt: skip
SETPOINT = ["u1", "qsp_w", "qsp_x", "qsp_y", "qsp_z", "wsp_x", "wsp_y", "wsp_z"]


def _setpoint_flights(
    folder: Path, *, keep_ground: bool = False, trajectories: tuple[str, ...] = TRAJECTORIES
) -> list[list[FlightDataset]]:
    return esc_csv_flights(
        folder, LAYOUT, trajectories, expo=-0.3, controls="attitude_thrust",
        keep_ground=keep_ground,
    )  # fmt: skip


@pytest.fixture(scope="module")
def setpoint_flights(tmp_path_factory) -> list[list[FlightDataset]]:
    return _setpoint_flights(tmp_path_factory.mktemp("setpoints"))


def test_the_setpoints_read_back_in_ned_frd_and_the_ground_goes(setpoint_flights, tmp_path):
    (ds,) = setpoint_flights[0]
    assert ds.meta.controls.kind == "attitude_thrust"
    thresholds = ds.meta.airborne["thresholds"]
    assert thresholds["rest_floor_command"] == pytest.approx(670.0 / 2000.0, abs=1e-3)
    assert (0.0 - ds.frame["z"].to_numpy()).min() > 0.04  # no ground row kept
    # the same flight's canonical CSV (NED/FRD, thrust setpoint): the same attitude setpoint
    path = simulate_log(
        SimulateRequest(
            output=tmp_path / "canonical.csv",
            trajectory="figure8",
            duration_s=18.0,
            seed=20,
            rate_hz=50.0,
            spin_min=0.15,
            thrust_expo=-0.3,
        )  # fmt: skip
    )
    (ned,) = ingest_log(path, IngestOptions(controls="attitude_thrust")).datasets
    rows = np.searchsorted(ned.frame["t"].to_numpy(), ds.frame["t"].to_numpy())
    for name in SETPOINT[1:]:
        np.testing.assert_allclose(ds.frame[name], ned.frame[name].to_numpy()[rows], atol=1e-9)


def test_the_inner_loop_greybox_is_within_1_5x_of_the_network(setpoint_flights) -> None:
    train = [ds for f in setpoint_flights[:-1] for ds in f]
    held = setpoint_flights[-1]
    greybox = GreyBox().fit(train)
    network = BansalNN(hidden=[100], n_threads=1).fit(train)
    ratio = one_step_rmse(greybox, held)["accel"] / one_step_rmse(network, held)["accel"]
    assert ratio <= 1.5, ratio


def test_the_inner_loop_greybox_leaves_out_ground_rows_kept_by_keep_ground(tmp_path) -> None:
    flights = _setpoint_flights(tmp_path, keep_ground=True, trajectories=TRAJECTORIES[:1])
    train = [ds for f in flights for ds in f]
    kept = GreyBox(skip_resting=False).fit(train)
    fixed = GreyBox().fit(train)
    assert any("rests on the ground" in f for f in fixed.identification_["findings"])
    airborne = [_airborne(ds) for ds in train]  # a physics model cannot predict the ground
    assert one_step_rmse(fixed, airborne)["d_vz"] < 0.5 * one_step_rmse(kept, airborne)["d_vz"]


def _airborne(ds: FlightDataset) -> FlightDataset:
    z = ds.frame["z"].to_numpy()
    up = np.flatnonzero(z < z.max() - 0.1)
    return FlightDataset(ds.frame.iloc[up[0] : up[-1] + 1].reset_index(drop=True), ds.meta)
