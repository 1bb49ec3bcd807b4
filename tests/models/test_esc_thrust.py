"""Issue 22: a grey-box that holds on a PWM quadrotor whose ESC has ArduPilot's thrust curve.

Simulated CSV logs as another lab would export them: z-up world, FLU body, scalar-last
quaternions, 50 Hz, motors in PWM declared [0, 2000] and flown in a narrower band, with
``--spin-min 0.15`` and a convex (expo 0.65) or concave (expo -0.3) thrust curve. They are
read back through the mapping written beside them and fitted without a vehicle file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from sim_flights import esc_csv_flights

from sysid.models import BansalNN, GreyBox
from sysid.models.base import model_inputs
from sysid.sim.csv_writer import CsvLayout
from sysid.sim.truth import greybox_parameters
from sysid.validate.scoring import one_step_rmse
from sysid.validate.truth import _in_declared_range

TRAJECTORIES = ("figure8", "random_waypoints", "circle")  # two training flights, one held out
LAYOUT = CsvLayout(
    frames="zup-flu", scalar_last=True, pwm_ends_us=(300.0, 1900.0), declared_range=(0.0, 2000.0)
)


def _flights(
    folder: Path, expo: float, layout: CsvLayout = LAYOUT, *, keep_ground: bool = False
) -> list[list]:
    return esc_csv_flights(folder, layout, TRAJECTORIES, expo=expo, keep_ground=keep_ground)


@pytest.fixture(scope="module", params=[0.65, -0.3], ids=["expo0.65", "expo-0.3"])
def esc_fit(request, tmp_path_factory):
    flights = _flights(tmp_path_factory.mktemp(f"esc{request.param}"), request.param)
    train, held = [ds for f in flights[:-1] for ds in f], flights[-1]
    return request.param, train, held, GreyBox().fit(train)


def test_a_pwm_csv_export_reads_back_through_its_mapping_in_ned(tmp_path) -> None:
    (ds,) = _flights(tmp_path, 0.65)[0]
    assert ds.meta.rate_hz == 50.0 and ds.meta.controls.unit == "pwm"
    assert ds.meta.controls.range[0] == [0.0, 2000.0]
    u = ds.controls()
    assert 300.0 < u.min() and u.max() < 1900.0  # flown inside a wider declared range
    assert ds.frame["z"].min() < -0.5  # NED: up is negative z
    assert ds.meta.sim_truth["esc"]["thrust_expo"] == 0.65
    assert 0.0 < ds.meta.sim_truth["hover_command"] < 1.0


def test_the_greybox_without_a_vehicle_file_is_within_1_3x_of_the_network(esc_fit) -> None:
    _, train, held, greybox = esc_fit
    network = BansalNN(hidden=[100], n_threads=1).fit(train)
    ratio = one_step_rmse(greybox, held)["accel"] / one_step_rmse(network, held)["accel"]
    assert ratio <= 1.3, ratio
    assert greybox.identification_["vehicle"] == "unknown"


def test_the_greybox_thrust_over_the_flown_band_is_within_3_percent_of_the_esc_curve(
    esc_fit,
) -> None:
    expo, train, _, greybox = esc_fit
    sidecar = train[0].meta.sim_truth
    truth = greybox_parameters(sidecar)
    true_coef = _in_declared_range(truth, sidecar, train[0])
    u = np.concatenate([model_inputs(greybox, ds)[:, :4] for ds in train])
    c = np.linspace(*np.percentile(u, [5, 95]), 9)
    v_nominal = sidecar["battery"]["v_nominal_v"]
    # the fitted model's voltage scaling, applied at the nominal voltage
    fitted = np.polynomial.polynomial.polyval(c, greybox.thrust_coef_)
    if greybox.vbat_mode_ == "offset":
        fitted = fitted + greybox.vbat_offset_ * (v_nominal - greybox.vbat_ref_v_)
    elif greybox.vbat_mode_ == "power":
        fitted = fitted * (v_nominal / greybox.vbat_ref_v_) ** greybox.vbat_exponent_
    true = np.polynomial.polynomial.polyval(c, true_coef)
    error = np.abs(fitted / true - 1.0).max()
    assert error <= 0.03, (expo, error, greybox.identification_["thrust_structure"]["chosen"])


def test_a_battery_term_the_short_flights_cannot_tell_is_held_to_the_prior_and_said(
    esc_fit,
) -> None:
    # 18 s from a full pack: 0.2 V, mostly sag that follows the commands
    _, _, _, greybox = esc_fit
    record = greybox.identification_["vbat"]
    assert not record["identified"] and record["relative_stderr"] > 0.5
    assert record["excursion_v"] < 0.3
    assert greybox.vbat_mode_ == "power" and greybox.vbat_exponent_ == 2.0
    assert any("not identified" in f and "prior" in f for f in greybox.identification_["findings"])


def test_the_greybox_leaves_out_ground_rows_kept_by_keep_ground(tmp_path) -> None:
    # stopped motors at PWM 670 of a declared [0, 2000]; ingest finds that rest level and
    # trims the ground (tests/prep/test_rest_level.py), --keep-ground keeps it for the fit
    layout = CsvLayout(pwm_ends_us=(670.0, 1900.0), declared_range=(0.0, 2000.0), vbat=False)
    flights = _flights(tmp_path, -0.3, layout, keep_ground=True)
    train = [ds for f in flights[:2] for ds in f]
    kept = GreyBox(thrust_map="polynomial", skip_resting=False).fit(train)
    fixed = GreyBox(thrust_map="polynomial").fit(train)
    findings = " ".join(fixed.identification_["findings"])
    assert "rests on the ground" in findings
    # scored where the vehicle is in the air (a physics model cannot predict the ground)
    airborne = [_airborne(ds) for ds in train]
    assert one_step_rmse(fixed, airborne)["d_vz"] < 0.5 * one_step_rmse(kept, airborne)["d_vz"]


def _airborne(ds):
    from sysid.dataset import FlightDataset

    z = ds.frame["z"].to_numpy()
    up = np.flatnonzero(z < z.max() - 0.1)
    return FlightDataset(ds.frame.iloc[up[0] : up[-1] + 1].reset_index(drop=True), ds.meta)
