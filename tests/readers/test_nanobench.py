"""The shared NanoBench flights (../shared/data/nanobench): real Crazyflie logs under Vicon."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import real_log

from sysid.frames import quat_to_euler
from sysid.ingest import IngestOptions, ingest_log

FLIGHT = "nanobench/B2_circle_medium_rep2.csv"


@pytest.fixture(scope="module")
def circle():
    path = real_log(FLIGHT)
    rts = ingest_log(path, IngestOptions(deriv="rts"))
    fd = ingest_log(path, IngestOptions(deriv="fd"))
    return path, rts, fd


def test_nanobench_profile_is_detected_and_keeps_motors_and_battery(circle):
    _, rts, _ = circle
    ds = rts.datasets[0]
    assert rts.summary.profile == "nanobench"
    assert ds.control_kind == "motors"
    assert ds.control_columns == ("m1", "m2", "m3", "m4")
    assert {"vbat", "acc_x", "acc_y", "acc_z"} <= set(ds.frame.columns)
    assert ds.meta.controls.range == [[0.0, 65535.0]] * 4


def test_nanobench_flight_starts_at_lift_off_and_ends_at_touch_down(circle):
    import pandas as pd

    path, rts, _ = circle
    raw = pd.read_csv(path)  # the shipped copy is trimmed to the flight and a little ground
    t = raw["t"].to_numpy() - raw["t"].iloc[0]
    height = raw["pz"].to_numpy() - np.median(raw["pz"][t < 0.5])
    running = (raw[[f"motor_motor_m{i}" for i in range(1, 5)]] > 0.05 * 65535).any(axis=1)
    up = (height > 0.05) & running.to_numpy()
    lift_off = int(np.argmax(up))
    touch_down = lift_off + int(np.argmax(~up[lift_off:]))
    motors_on = t[np.argmax(running.to_numpy())]
    ds = rts.datasets[0]
    assert len(rts.datasets) == 1
    # The motors run on the ground first: lift-off comes later than spin-up.
    assert ds.frame["t"].iloc[0] > motors_on + 0.5
    assert ds.frame["t"].iloc[0] == pytest.approx(t[lift_off], abs=0.011)
    # It ends 0.1 s before the first touch-down, ahead of the landing impact.
    assert ds.frame["t"].iloc[-1] == pytest.approx(t[touch_down] - 0.1, abs=0.025)
    assert ds.frame["m1"].iloc[0] > 0


def test_nanobench_flight_is_at_one_metre_in_ned_with_attitude_in_radians(circle):
    ds = circle[1].datasets[0]
    assert np.median(ds.frame["z"]) == pytest.approx(-1.0, abs=0.1)
    euler = ds.frame[["roll", "pitch"]].to_numpy()
    assert np.max(np.abs(euler)) < 0.6  # radians: a few tens of degrees at most
    q = ds.frame[["qw", "qx", "qy", "qz"]].to_numpy()
    np.testing.assert_allclose(quat_to_euler(q)[:, :2], euler, atol=1e-9)
    # The Vicon Euler columns are radians, as the quaternion says: no unit finding.
    assert not [f for f in ds.meta.findings if f["signal"] == "euler"]


def test_nanobench_gyro_to_vicon_offset_is_estimated_with_its_uncertainty(circle):
    # The gyro leads the Vicon-derived rates by 10-25 ms over the whole flight, but the estimate
    # wanders by tens of ms from one part of the flight to the next: it is reported with its
    # spread and not flagged as a clock error.
    rates = [f for f in circle[1].summary.findings if f.signal == "body_rates"]
    assert len(rates) == 3
    for finding in rates:
        assert 0.005 < finding.offset_s < 0.03
        assert finding.offset_std_s > 0.005
        assert "+-" in finding.message


def test_rts_derivative_of_vx_is_five_times_smoother_than_fd(circle):
    _, rts, fd = circle

    def roughness(ds):
        return np.sqrt(np.mean(np.diff(ds.frame["d_vx"].to_numpy()) ** 2))

    assert roughness(fd.datasets[0]) > 5 * roughness(rts.datasets[0])
    assert rts.datasets[0].meta.derivative_method == "rts"


@pytest.mark.parametrize(
    ("flight", "low", "high"),
    [("B6_linear_ramp_rep1", 0.9, 1.0), ("B6_linear_ramp_rep2", 0.25, 0.35)],
)
def test_nanobench_motor_4_plateau_at_65535_is_flagged_saturated(flight, low, high):
    result = ingest_log(real_log(f"nanobench/{flight}.csv"), IngestOptions(deriv="fd"))
    ds = result.datasets[0]
    assert not ds.meta.controls.range_estimated  # inside the declared 0-65535
    assert low <= ds.frame["saturated"].mean() <= high
