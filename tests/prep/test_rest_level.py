"""Rest and flight from the commands' own rest level, not the declared range's bottom (issue 22).

Simulated logs, ingested as a user would: a PWM vehicle declared [0, 2000] whose motors stop at
670 (ground time must go), the same vehicle started in the air and never landing (its still
hovers must stay), and a normalised Crazyflie-like vehicle (its stopped level is the range's
bottom: nothing changes).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sysid.ingest import IngestOptions, ingest_log
from sysid.sim.csv_writer import CsvLayout, mapping_path
from sysid.sim.export import SimulateRequest, simulate_log

STOPPED_US = 670.0


def _pwm_layout(declared: tuple[float, float]) -> CsvLayout:
    return CsvLayout(
        frames="zup-flu", scalar_last=True, pwm_ends_us=(STOPPED_US, 1900.0),
        declared_range=declared, vbat=False,
    )  # fmt: skip


def _ingest(folder: Path, name: str, **request) -> list:
    request.setdefault("duration_s", 14.0)
    path = simulate_log(SimulateRequest(output=folder / f"{name}.csv", seed=4, **request))
    mapping = mapping_path(path)
    options = IngestOptions(mapping=mapping) if mapping.exists() else IngestOptions()
    return ingest_log(path, options).datasets


def _pwm(folder: Path, declared: tuple[float, float], **request) -> list:
    return _ingest(
        folder, f"pwm{declared[0]:g}", trajectory="figure8", rate_hz=50.0,
        csv_layout=_pwm_layout(declared), spin_min=0.15, thrust_expo=-0.3, **request,
    )  # fmt: skip


def test_pwm_ground_time_goes_whatever_the_declared_range_and_the_rest_level_is_recorded(
    tmp_path,
) -> None:
    (wide,) = _pwm(tmp_path, (0.0, 2000.0))
    (tight,) = _pwm(tmp_path, (STOPPED_US, 1900.0))
    # the same rows as with a declared range whose bottom is the stopped level
    assert len(wide.frame) == len(tight.frame)
    assert wide.frame["t"].iloc[0] == tight.frame["t"].iloc[0]
    u = wide.controls()
    assert not (u <= STOPPED_US + 1.0).all(axis=1).any()  # no stopped-motor row kept
    z = wide.frame["z"].to_numpy()
    assert (0.0 - z).min() > 0.04  # every kept row is off the ground (NED, ground at 0)
    thresholds = _thresholds(wide)
    assert thresholds["rest_floor_raw"] == pytest.approx(STOPPED_US, abs=1.0)
    assert thresholds["rest_floor_command"] == pytest.approx(STOPPED_US / 2000.0, abs=1e-3)
    assert "rest level found in the data (0.335, raw 670)" in _decision(wide)["reason"]


def test_each_landing_of_a_pwm_log_splits_it(tmp_path) -> None:
    flights = _pwm(tmp_path, (0.0, 2000.0), duration_s=26.0, trajectory_params={"flights": 2})
    assert len(flights) == 2
    for ds in flights:
        assert (0.0 - ds.frame["z"].to_numpy()).min() > 0.04


@pytest.mark.parametrize("trajectory", ["hover", "sine_xz"])
def test_a_pwm_flight_that_starts_in_the_air_keeps_its_still_hovers(tmp_path, trajectory) -> None:
    request = dict(duration_s=12.0, trajectory=trajectory, takeoff_land=False, rate_hz=50.0)
    (ds,) = _ingest(
        tmp_path, "air", csv_layout=_pwm_layout((0.0, 2000.0)), spin_min=0.15,
        thrust_expo=-0.3, **request,
    )  # fmt: skip
    t = ds.frame["t"].to_numpy()
    assert t[0] == 0.0 and t[-1] == pytest.approx(12.0)  # nothing cut
    assert "rest_floor_command" not in _thresholds(ds)
    assert "no rest phase" in _decision(ds)["reason"]


def test_normalised_crazyflie_flights_rest_at_the_range_bottom(tmp_path) -> None:
    (landed,) = _ingest(tmp_path, "cf", trajectory="figure8", vehicle="crazyflie21")
    thresholds = _thresholds(landed)
    assert thresholds["rest_floor_command"] == pytest.approx(0.0, abs=1e-6)
    # the rest threshold is the one the range's bottom gave: half the hover command
    assert thresholds["rest_command"] == pytest.approx(0.5 * thresholds["hover_command"])
    assert (0.0 - landed.frame["z"].to_numpy()).min() > 0.04
    (air,) = _ingest(
        tmp_path, "cfair", trajectory="sine_xz", vehicle="crazyflie21", takeoff_land=False
    )
    assert air.frame["t"].iloc[0] == 0.0 and "rest_floor_command" not in _thresholds(air)
    assert np.isclose(air.frame["t"].iloc[-1], 14.0)


def _decision(ds) -> dict:
    """How ingest decided where the vehicle flies (the dataset's ``airborne`` record)."""
    return ds.meta.airborne


def _thresholds(ds) -> dict:
    return _decision(ds)["thresholds"]
