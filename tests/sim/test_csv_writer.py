from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from sysid.sim import NoiseConfig, SimConfig, simulate, write_csv


@pytest.fixture(scope="module")
def flight():
    return simulate(SimConfig(trajectory="figure8", duration_s=3.0, seed=4))


def test_csv_round_trip_with_pandas_reads_back_the_same_numbers(tmp_path, flight):
    path = write_csv(flight.dataset, tmp_path / "flight.csv")
    back = pd.read_csv(path)
    frame = flight.dataset.frame
    assert list(back.columns) == list(frame.columns)
    assert back["saturated"].dtype == bool
    pd.testing.assert_frame_equal(back, frame.reset_index(drop=True), check_exact=True)


def test_csv_header_uses_the_canonical_names_with_time_in_seconds(tmp_path, flight):
    path = write_csv(flight.dataset, tmp_path / "flight.csv")
    header = path.read_text().splitlines()[0].split(",")
    assert header[:20] == ["t", "x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw", "wx",
                           "wy", "wz", "qw", "qx", "qy", "qz", "m1", "m2", "m3"]  # fmt: skip
    t = pd.read_csv(path)["t"].to_numpy()
    np.testing.assert_allclose(np.diff(t), 0.01, rtol=1e-9)


def test_csv_writer_puts_the_params_sidecar_beside_the_file(tmp_path, flight):
    path = write_csv(flight.dataset, tmp_path / "out" / "flight.csv", params=flight.params)
    sidecar = tmp_path / "out" / "flight.csv.sim.json"
    assert json.loads(sidecar.read_text()) == flight.params
    assert path.exists()
    write_csv(flight.dataset, tmp_path / "plain.csv")
    assert not (tmp_path / "plain.csv.sim.json").exists()


def test_csv_writer_replaces_atomically_and_leaves_no_temporary_file_on_failure(
    tmp_path, flight, monkeypatch
):
    path = write_csv(flight.dataset, tmp_path / "flight.csv")
    before = path.read_bytes()

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(pd.DataFrame, "to_csv", broken)
    with pytest.raises(OSError, match="disk full"):
        write_csv(flight.dataset, path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["flight.csv"]


def test_simulated_csv_with_take_off_and_landing_ingests_with_no_mapping_to_the_airborne_part(
    tmp_path,
):
    ingest = pytest.importorskip("sysid.ingest")
    result = simulate(SimConfig(trajectory="hover", duration_s=13.0, takeoff_land=True,
                                noise=NoiseConfig.zero()))  # fmt: skip
    path = write_csv(result.dataset, tmp_path / "flight.csv", params=result.params)
    ingested = ingest.ingest_log(path, ingest.IngestOptions(deriv="central", vehicle="generic_x"))
    assert ingested.summary.profile == "canonical"
    (ds,) = ingested.datasets
    assert ds.control_kind == "motors"
    airborne = result.truth.frame.loc[result.truth.frame["airborne"], "t"]
    assert ds.t_s[0] >= airborne.iloc[0] - 0.05 and ds.t_s[-1] <= airborne.iloc[-1] + 0.05
    assert ds.duration_s > 5.0
