"""`sysid.ingest`, the orchestrator: one flight written in every format ingests to the
same dataset; profiles are ranked per log; the readers below it know nothing of it or of prep."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from conftest import real_log

from sysid.ingest import IngestOptions, ingest_log, profile_matches, sidecar_vehicle
from sysid.sim import NoiseConfig, simulate
from sysid.sim.export import write_log

FORMATS = {
    "csv": ("flight.csv", "mavros"),
    "ulog": ("flight.ulg", "mavros"),
    "bag": ("flight.bag", "mavros"),
    "db3": ("flight.db3", "px4_ros2"),
    "mcap": ("flight.mcap", "mavros"),
    "dataflash": ("flight.bin", "mavros"),
}
STATES = ["x", "y", "z", "vx", "vy", "vz", "qw", "qx", "qy", "qz", "wx", "wy", "wz"]


@pytest.fixture(scope="module")
def same_samples(tmp_path_factory):
    """Each format written with the same 100 Hz samples, ingested with the same settings."""
    folder = tmp_path_factory.mktemp("formats")
    sim = simulate(trajectory="figure8", duration_s=8.0, noise=NoiseConfig(), seed=7)
    frames = {}
    for fmt, (name, topics) in FORMATS.items():
        path = write_log(sim.dataset, folder / name, fmt=fmt, topics=topics)
        result = ingest_log(path, IngestOptions(deriv="central", keep_ground=True, rate_hz=100.0))
        frames[fmt] = result.datasets[0].frame
    return frames


@pytest.mark.parametrize(("a", "b"), list(itertools.combinations(FORMATS, 2)))
def test_formats_with_the_same_samples_agree_within_float32_precision(same_samples, a, b):
    fa, fb = same_samples[a], same_samples[b]
    t0 = max(fa["t"].iloc[0], fb["t"].iloc[0])
    t1 = min(fa["t"].iloc[-1], fb["t"].iloc[-1])
    ra = fa[(fa["t"] >= t0 - 1e-9) & (fa["t"] <= t1 + 1e-9)].reset_index(drop=True)
    rb = fb[(fb["t"] >= t0 - 1e-9) & (fb["t"] <= t1 + 1e-9)].reset_index(drop=True)
    assert len(ra) == len(rb) > 700
    np.testing.assert_allclose(ra["t"], rb["t"], atol=1e-6)
    for column in STATES:
        scale = max(1.0, float(np.max(np.abs(ra[column]))))
        np.testing.assert_allclose(ra[column], rb[column], atol=2e-6 * scale, err_msg=column)


@pytest.fixture(scope="module")
def own_rates(tmp_path_factory):
    """Each format at its own realistic stream rates (pose 100 Hz, imu 250 Hz, ...)."""
    folder = tmp_path_factory.mktemp("rates")
    sim = simulate(trajectory="circle", duration_s=8.0, noise=NoiseConfig.zero(), rate_hz=250.0,
                   seed=8)  # fmt: skip
    frames = {}
    for fmt, (name, topics) in FORMATS.items():
        dataset = sim.dataset
        path = write_log(dataset, folder / name, fmt=fmt, topics=topics, realistic_rates=True)
        result = ingest_log(path, IngestOptions(deriv="central", keep_ground=True, rate_hz=100.0))
        frames[fmt] = result.datasets[0].frame
    return sim, frames


@pytest.mark.parametrize("fmt", list(FORMATS))
def test_formats_at_their_own_rates_match_the_truth_within_interpolation_error(own_rates, fmt):
    sim, frames = own_rates
    frame = frames[fmt]
    truth = sim.truth.frame
    for column in ("x", "y", "z", "vx", "vy", "vz", "wx", "wy", "wz"):
        expected = np.interp(frame["t"], truth["t"], truth[column])
        # 100 Hz pose of a 1 m/s^2 flight: linear interpolation is good to about 1e-4 m.
        tolerance = 2e-3 if column.startswith("w") else 1e-3
        np.testing.assert_allclose(frame[column], expected, atol=tolerance, err_msg=column)


@pytest.mark.parametrize(("fmt", "name"), [("bag", "flight.bag"), ("mcap", "flight.mcap")])
def test_a_real_flight_converted_to_a_bag_ingests_like_its_csv(tmp_path, fmt, name):
    csv = real_log("nanobench/B3_figure8_fast_rep1.csv")
    options = IngestOptions(deriv="central", keep_ground=True)
    from_csv = ingest_log(csv, options).datasets[0]
    bag = write_log(from_csv, tmp_path / name, fmt=fmt, topics="mavros")
    from_bag = ingest_log(bag, IngestOptions(deriv="central", keep_ground=True,
                                             vehicle="crazyflie21")).datasets[0]  # fmt: skip
    a, b = from_csv.frame, from_bag.frame
    n = min(len(a), len(b))
    assert abs(len(a) - len(b)) <= 2
    np.testing.assert_allclose(a["t"][:n] - a["t"].iloc[0], b["t"][:n] - b["t"].iloc[0], atol=1e-6)
    for column in STATES:
        scale = max(1.0, float(np.max(np.abs(a[column]))))
        np.testing.assert_allclose(a[column][:n], b[column][:n], atol=2e-6 * scale, err_msg=column)


REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize(
    ("name", "best"),
    [
        ("sine_xy_mavros.bag", "mavros"),
        ("sine_yz_px4.db3", "px4_ros2"),
        ("circle.csv", "canonical"),
    ],
)
def test_profile_matches_puts_the_profile_that_finds_most_first(name, best):
    matches = profile_matches(REPO / "fixtures" / name)
    assert matches[0][0] == best
    assert matches[0][1] is not None and matches[0][2] == ["motors"]
    assert all(score is None for _, score, _ in matches[1:])


def test_a_simulated_log_names_its_vehicle_in_its_sidecar(tmp_path):
    assert sidecar_vehicle(REPO / "fixtures" / "circle.csv") == "generic_x"
    assert sidecar_vehicle(tmp_path / "no_sidecar.csv") is None
