"""A SystemID flight's settings and injected signal at ingest (sysid/ingest/system_id.py)."""

from __future__ import annotations

import numpy as np
import pytest

from sysid.ingest.system_id import system_id_meta
from sysid.readers.dataflash import read_dataflash
from sysid.sim import SimConfig, simulate
from sysid.sim.chirp import Chirp
from sysid.sim.dataflash_writer import write_dataflash


def test_sids_settings_become_the_metadata_of_the_dataset_they_start_in() -> None:
    settings = [
        {"t_ns": 5e9, "Ax": 13.0, "Mag": 0.05, "FSt": 0.5, "FSp": 40.0, "TFin": 15.0,
         "TC": 4.0, "TR": 70.0, "TFout": 2.0},
        {"t_ns": 90e9, "Ax": 9.0, "Mag": 10.0, "FSt": 1.0, "FSp": 20.0, "TFin": 5.0,
         "TC": 2.0, "TR": 30.0, "TFout": 1.0},
    ]  # fmt: skip
    first = system_id_meta(settings, origin_ns=1_000_000_000, span_s=(0.0, 80.0))
    assert (first["axis"], first["injection"], first["unit"]) == (
        "thrust",
        "mixer_thrust",
        "throttle",
    )
    assert first["start_s"] == pytest.approx(4.0) and first["band_hz"] == [0.5, 40.0]
    second = system_id_meta(settings, origin_ns=1_000_000_000, span_s=(85.0, 130.0))
    assert (second["axis"], second["injection"], second["ardupilot_axis"]) == ("yaw", "rate", 9)
    assert system_id_meta(None, 0, (0.0, 1.0)) is None
    other = system_id_meta([{**settings[0], "Ax": 42.0}], 0, (0.0, 100.0))
    assert other["axis"] == "other"


def test_dataflash_sidd_and_sids_hold_ardupilots_fields(tmp_path) -> None:
    params = {"axis": "thrust", "band_hz": (1.0, 10.0)}
    run = simulate(SimConfig(trajectory="chirp", duration_s=12.0, rate_hz=100.0,
                             trajectory_params=params))  # fmt: skip
    path = write_dataflash(run.dataset, tmp_path / "thrust.bin")
    raw = read_dataflash(path, {"SIDD": (), "SIDS": ()})
    (sids,) = raw.info["system_id"]
    assert sids["Ax"] == 13 and sids["FSt"] == 1.0 and sids["FSp"] == 10.0
    assert sids["TC"] == pytest.approx(2.0) and sids["TR"] == pytest.approx(10.0)
    sidd = raw.streams["SIDD"].fields
    t_s = raw.streams["SIDD"].t_ns * 1e-9
    sweep = Chirp(axis="thrust", start_hz=1.0, stop_hz=10.0, magnitude=sids["Mag"],
                  record_s=sids["TR"], fade_in_s=sids["TFin"],
                  fade_out_s=sids["TFout"])  # fmt: skip
    np.testing.assert_allclose(sidd["Time"], t_s, atol=1e-5)  # the mode starts at t = 0
    targ, freq_hz = sweep.waveform(t_s)  # Time is a float32: the sample at the exact time
    np.testing.assert_allclose(sidd["Targ"], targ, atol=float(np.spacing(np.float32(0.05))))
    np.testing.assert_allclose(sidd["F"], freq_hz, rtol=1e-5)
    gyro = np.rad2deg(run.dataset.frame["wx"].to_numpy()[: len(t_s)])
    np.testing.assert_allclose(sidd["Gx"], gyro, rtol=1e-5, atol=1e-4)
    assert t_s[-1] == pytest.approx(sweep.end_s, abs=0.011)  # logged while the mode runs
