"""The SystemID chirp (sysid/sim/chirp.py) and the simulator's chirp flights."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sysid.sim import SimConfig, simulate
from sysid.sim.chirp import Chirp, ChirpError, chirp_for_flight


def test_waveform_follows_ardupilot() -> None:
    sweep = Chirp(axis="roll", start_hz=0.5, stop_hz=40.0, magnitude=15.0, record_s=70.0)
    t = np.linspace(0.0, 75.0, 75001)
    out, freq = sweep.waveform(t)
    # nothing before the mode's 1 s delay and after the record
    assert np.all(out[t <= 1.0] == 0.0) and np.all(out[t > 71.0] == 0.0)
    # the dwell: two cycles at the start frequency, then the sweep from 0.5 to 40 Hz
    assert sweep.const_freq_s == pytest.approx(4.0)
    assert freq[(t > 1.0) & (t < 5.0)] == pytest.approx(0.5)
    assert freq[np.searchsorted(t, 71.0)] == pytest.approx(40.0, rel=1e-3)
    # ArduCopter's formula at one point inside the full-amplitude span
    tw = 40.0  # waveform time
    b = math.log(80.0)
    wmin = 2 * math.pi * 0.5
    expected = 15.0 * math.sin((wmin * 66.0 / b) * (math.exp(b * (tw - 4.0) / 66.0) - 1.0))
    assert sweep.waveform(np.array([tw + 1.0]))[0][0] == pytest.approx(expected, abs=1e-9)
    # the fade-in: half amplitude at half the fade-in time (raised cosine)
    assert np.max(np.abs(out[(t > 1.0) & (t < 16.0)])) <= 15.0
    k = np.searchsorted(t, 1.0 + 7.5)
    window = 0.5 - 0.5 * math.cos(math.pi * 7.5 / 15.0)
    assert abs(out[k]) <= 15.0 * window + 1e-9


def test_chirp_settings_checked() -> None:
    with pytest.raises(ChirpError, match="axis"):
        Chirp(axis="sideways")
    with pytest.raises(ChirpError, match="record"):
        chirp_for_flight("roll", 5.0)
    with pytest.raises(ChirpError, match="band"):
        chirp_for_flight("roll", 30.0, band_hz=(5.0, 1.0))


@pytest.fixture(scope="module")
def roll_chirp():
    return simulate(
        SimConfig(
            trajectory="chirp",
            trajectory_params={"axis": "roll", "band_hz": (0.5, 20.0)},
            duration_s=30.0,
            takeoff_land=True,
            rate_hz=200.0,
            controller_rate_hz=200.0,
        )
    )


def test_chirp_flight_injects_the_rate_setpoint(roll_chirp) -> None:
    frame = roll_chirp.truth.frame
    system_id = roll_chirp.dataset.meta.system_id
    assert system_id.axis == "roll" and system_id.injection == "rate"
    assert system_id.start_s == pytest.approx(4.5)  # off, spin-up and climb
    assert roll_chirp.params["system_id"]["band_hz"] == [0.5, 20.0]
    sid = frame["sid_input"].to_numpy()
    t = frame["t"].to_numpy()
    # the chirp is what the sidecar's settings give, at the controller's steps
    sweep = Chirp(
        axis="roll",
        start_hz=0.5,
        stop_hz=20.0,
        magnitude=system_id.magnitude,
        record_s=system_id.record_s,
        fade_in_s=system_id.fade_in_s,
        fade_out_s=system_id.fade_out_s,
    )
    np.testing.assert_allclose(sid, sweep.waveform(t - system_id.start_s)[0], atol=1e-9)
    assert np.max(np.abs(sid)) > 0.9 * system_id.magnitude
    # the logged rate setpoint carries it, and the vehicle rolls: pitch and yaw stay quiet
    assert np.corrcoef(np.rad2deg(frame["wsp_x"]), sid)[0, 1] > 0.5
    rates = frame[["wx", "wy", "wz"]].to_numpy().std(axis=0)
    assert rates[0] > 5 * max(rates[1], rates[2])
    assert np.array_equal(roll_chirp.dataset.frame["sid_input"].to_numpy(), sid)  # no noise
    # a hover perturbed, not lost: within 0.3 m of the point, never saturated
    airborne = frame["airborne"].to_numpy(dtype=bool)
    offset_m = frame.loc[airborne, ["x", "y"]].abs().to_numpy().max()
    assert offset_m < 0.3
    assert not frame.loc[airborne, "saturated"].any()


@pytest.mark.parametrize("fmt", ["csv", "ulog", "bag", "mcap", "dataflash"])
def test_every_format_is_written_with_the_chirp_in_its_sidecar(tmp_path, fmt) -> None:
    import json

    from sysid.cli import main

    out = tmp_path / f"chirp.{'bin' if fmt == 'dataflash' else fmt}"
    args = ["simulate", "--trajectory", "chirp", "--axis", "pitch", "--chirp-band", "1,10",
            "--duration", "8", "--start-airborne", "--format", fmt, "-o", str(out)]  # fmt: skip
    assert main(args) == 0
    sidecar = json.loads((tmp_path / f"{out.name}.sim.json").read_text())
    assert sidecar["system_id"]["axis"] == "pitch" and sidecar["system_id"]["band_hz"] == [1, 10]
    assert sidecar["trajectory"]["chirp"]["ardupilot_axis"] == 8


def test_chirp_options_need_the_chirp_trajectory(tmp_path) -> None:
    from sysid.cli import main

    args = ["simulate", "--trajectory", "circle", "--axis", "roll", "-o", str(tmp_path / "x.csv")]
    assert main(args) == 2
    assert not (tmp_path / "x.csv").exists()
