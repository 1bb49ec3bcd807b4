"""Simulated logs that start in the air, hold several flights or pass low: ingest keeps them."""

from __future__ import annotations

import numpy as np
import pytest

from sysid.ingest import IngestOptions, ingest_log
from sysid.sim import simulate
from sysid.sim.export import write_log
from sysid.sim.trajectories import Hops, TrajectoryError, make_trajectory

SUFFIX = {"csv": ".csv", "ulog": ".ulg", "bag": ".bag", "db3": ".db3", "mcap": ".mcap",
          "dataflash": ".bin"}  # fmt: skip
# Every format the simulator writes, and both bag topic sets.
FORMATS = [("csv", "mavros"), ("ulog", "mavros"), ("dataflash", "mavros"), ("bag", "mavros"),
           ("mcap", "mavros"), ("db3", "px4_ros2"), ("mcap", "px4_ros2")]  # fmt: skip
OPTIONS = IngestOptions(deriv="central", rate_hz=100.0)


def _write(result, folder, fmt, topics, *, landed=True):
    path = folder / f"{fmt}-{topics}{SUFFIX[fmt]}"
    contact = ~result.truth.frame["airborne"].to_numpy(dtype=bool)
    return write_log(result.dataset, path, fmt=fmt, topics=topics, params=result.params,
                     landed=contact if landed else None)  # fmt: skip


@pytest.fixture(scope="module")
def airborne():
    # Logging starts hovering at 2 m and stops before any landing.
    return simulate(trajectory="circle", trajectory_params={"altitude_m": 2.0}, duration_s=12.0,
                    rate_hz=100.0, seed=7)  # fmt: skip


@pytest.fixture(scope="module")
def three_flights():
    return simulate(trajectory="hover", trajectory_params={"flights": 3}, takeoff_land=True,
                    duration_s=39.0, rate_hz=100.0, seed=8)  # fmt: skip


@pytest.mark.parametrize(("fmt", "topics"), FORMATS)
def test_a_log_starting_in_the_air_keeps_the_flight_in_every_format(
    airborne, tmp_path, fmt, topics
):
    result = ingest_log(_write(airborne, tmp_path, fmt, topics), OPTIONS)
    kept = sum(s.samples for s in result.summary.segments)
    assert kept >= 0.9 * airborne.dataset.n_samples
    assert len(result.datasets) == 1
    meta = result.datasets[0].meta
    expected = "estimate" if fmt == "csv" else "landed_state"
    assert meta.airborne["source"] == expected
    assert [a.source for a in result.summary.airborne] == [expected]
    assert "no rest phase" in meta.airborne["reason"]
    assert meta.flight_index == 0 and meta.takeoff_index is None and meta.takeoff_s is None


def test_the_simulator_flies_several_flights_with_motors_off_between_them(three_flights):
    truth = three_flights.truth.frame
    airborne = truth["airborne"].to_numpy()
    assert np.count_nonzero(np.diff(airborne.astype(int))) == 6  # 3 lift-offs, 3 touch-downs
    motors = truth[["m1", "m2", "m3", "m4"]].to_numpy()
    between = (truth["t"].to_numpy() > 13.0) & (truth["t"].to_numpy() < 13.5)
    assert not airborne[between].any() and (motors[between] == motors.min()).all()


SEVERAL = [("csv", "mavros"), ("ulog", "mavros"), ("mcap", "px4_ros2"), ("dataflash", "mavros")]
WITH_FLAG = [("ulog", "mavros"), ("mcap", "mavros"), ("db3", "px4_ros2"), ("dataflash", "mavros")]


@pytest.mark.parametrize(("fmt", "topics"), SEVERAL)
def test_three_flights_give_three_segments_numbered_in_order(three_flights, tmp_path, fmt, topics):
    result = ingest_log(_write(three_flights, tmp_path, fmt, topics), OPTIONS)
    metas = [ds.meta for ds in result.datasets]
    assert [m.segment for m in metas] == [0, 1, 2]
    assert [m.flight_index for m in metas] == [0, 1, 2]
    takeoffs = [m.takeoff_index for m in metas]
    assert None not in takeoffs and takeoffs == sorted(takeoffs)
    for m, ds in zip(metas, result.datasets, strict=True):
        assert m.takeoff_s == pytest.approx(ds.t_s[0])
        assert m.takeoff_index == round(100 * m.takeoff_s)
    truth = three_flights.truth.frame
    lift_offs = truth["t"].to_numpy()[np.flatnonzero(np.diff(truth["airborne"].astype(int)) > 0)]
    np.testing.assert_allclose([m.takeoff_s for m in metas], lift_offs, atol=0.6)


@pytest.mark.parametrize(("fmt", "topics"), WITH_FLAG)
def test_without_the_landed_stream_the_estimate_gives_the_same_segments(
    three_flights, tmp_path, fmt, topics
):
    with_flag = ingest_log(_write(three_flights, tmp_path, fmt, topics), OPTIONS)
    (tmp_path / "bare").mkdir()
    bare = _write(three_flights, tmp_path / "bare", fmt, topics, landed=False)
    without = ingest_log(bare, OPTIONS)
    assert [a.source for a in with_flag.summary.airborne] == ["landed_state"]
    assert [a.source for a in without.summary.airborne] == ["estimate"]
    a, b = with_flag.summary.segments, without.summary.segments
    assert len(a) == len(b) == 3
    for x, y in zip(a, b, strict=True):
        assert abs(x.start_s - y.start_s) <= 0.03 and abs(x.end_s - y.end_s) <= 0.03


def test_a_low_pass_near_the_ground_stays_one_flight(tmp_path):
    # Down to 15 cm above the ground for about a second, twice, with the motors at hover.
    result = simulate(trajectory="sine_xz", takeoff_land=True, duration_s=34.0, rate_hz=100.0,
                      trajectory_params={"altitude_m": 0.5, "amplitude_m": (0.5, 0.35),
                                         "frequency_hz": (0.2, 0.1)}, seed=9)  # fmt: skip
    truth = result.truth.frame
    low = (truth["airborne"] & (truth["z"] > -0.2)).to_numpy()
    flying = truth["t"].to_numpy()[(truth["z"] < -0.4).to_numpy()]
    low_s = truth["t"].to_numpy()[low & (truth["t"] > flying[0]).to_numpy()
                                  & (truth["t"] < flying[-1]).to_numpy()]  # fmt: skip
    assert len(low_s) > 150  # the low passes happen, in the middle of the flight
    segments = ingest_log(_write(result, tmp_path, "csv", "mavros"), OPTIONS).summary.segments
    assert len(segments) == 1
    assert segments[0].start_s < low_s[0] and segments[0].end_s > low_s[-1]


def test_several_flights_need_take_off_and_landing():
    assert isinstance(make_trajectory("hover", 40.0, takeoff_land=True, flights=2), Hops)
    with pytest.raises(TrajectoryError, match="several flights need takeoff_land"):
        make_trajectory("hover", 40.0, flights=2)
    with pytest.raises(TrajectoryError, match="per flight"):
        make_trajectory("hover", 20.0, takeoff_land=True, flights=3)


@pytest.fixture(scope="module")
def strike():
    # A figure-eight that ends in a dive into the ground at flight thrust and a bounce.
    return simulate(trajectory="figure8", takeoff_land=True, ground_strike=True, duration_s=30.0,
                    rate_hz=100.0, seed=3)  # fmt: skip


def _strike_time_s(result) -> float:
    truth = result.truth.frame
    t, z, vz = (truth[c].to_numpy() for c in ("t", "z", "vz"))
    # The ground reverses a fast descent within one sample, near z = 0.
    hit = np.flatnonzero((vz[:-1] > 0.5) & (vz[1:] < 0.0) & (z[1:] > -0.2))
    return float(t[hit[0] + 1])


STRIKE_FORMATS = [("csv", "mavros"), ("ulog", "mavros"), ("dataflash", "mavros"),
                  ("db3", "px4_ros2")]  # fmt: skip


@pytest.mark.parametrize(("fmt", "topics"), STRIKE_FORMATS)
def test_a_ground_strike_ends_the_flight_before_it_in_every_format(strike, tmp_path, fmt, topics):
    strike_s = _strike_time_s(strike)
    path = _write(strike, tmp_path, fmt, topics)
    result = ingest_log(path, IngestOptions(deriv="savgol", rate_hz=100.0))
    (ds,) = result.datasets
    assert np.abs(ds.frame["d_vz"]).max() < 6.0  # the strike's impulse is out
    assert strike_s - 1.4 < ds.frame["t"].iloc[-1] < strike_s
    (finding,) = [f for f in result.summary.findings if f.check == "ground_contact"]
    assert "the flight ends before it" in finding.message
    (contact,) = [c for a in result.summary.airborne for c in a.contacts]
    assert abs(contact["t_s"] - strike_s) < 0.3 and contact["height_m"] < 0.1
    assert contact["peak_accel_m_s2"] < -2 * 9.80665  # upwards, far beyond flight
    assert any(f["check"] == "ground_contact" for f in ds.meta.findings)


def test_without_the_strike_the_same_flight_lands_unannounced(strike, tmp_path):
    calm = simulate(trajectory="figure8", takeoff_land=True, duration_s=30.0, rate_hz=100.0,
                    seed=3)  # fmt: skip
    result = ingest_log(_write(calm, tmp_path, "csv", "mavros"), OPTIONS)
    assert not [f for f in result.summary.findings if f.check == "ground_contact"]
    assert all(not a.contacts for a in result.summary.airborne)


def test_near_ground_marks_the_samples_below_the_threshold(three_flights, tmp_path):
    result = ingest_log(_write(three_flights, tmp_path, "csv", "mavros"), OPTIONS)
    for ds, seg in zip(result.datasets, result.summary.segments, strict=True):
        frame = ds.frame
        height = -frame["z"].to_numpy()  # the simulator's ground is at z = 0
        near = frame["near_ground"].to_numpy(dtype=bool)
        clear = np.abs(height - 0.15) > 0.02  # away from the threshold, where noise decides
        assert (near[clear] == (height[clear] < 0.15)).all()
        assert seg.near_ground_fraction == pytest.approx(near.mean(), abs=1e-4)
    options = IngestOptions(deriv="central", rate_hz=100.0, near_ground_m=0.5)
    higher = ingest_log(_write(three_flights, tmp_path, "csv", "mavros"), options)
    assert [s.near_ground_fraction for s in higher.summary.segments] > [
        s.near_ground_fraction for s in result.summary.segments
    ]


def test_a_flight_with_no_rest_level_has_no_near_ground_column_and_says_why(airborne, tmp_path):
    result = ingest_log(_write(airborne, tmp_path, "csv", "mavros"), OPTIONS)
    (ds,) = result.datasets
    assert "near_ground" not in ds.frame.columns
    assert result.summary.segments[0].near_ground_fraction is None
    (finding,) = [f for f in ds.meta.findings if f["check"] == "near_ground"]
    assert "no rest level" in finding["message"]
    assert any(f.check == "near_ground" for f in result.summary.findings)
