"""ArduCopter 3.2-era DataFlash logs: written by the simulator, read by the built-in profile."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sysid.errors import IngestError
from sysid.ingest import IngestOptions, ingest_log
from sysid.readers.dataflash import read_dataflash
from sysid.sim.dataflash_copter32 import LAYOUTS_COPTER_3_2
from sysid.sim.dataflash_writer import encode_dataflash
from sysid.sim.export import SimulateRequest, simulate_log


@pytest.fixture(scope="module")
def log32(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 22 s simulated flight (take-off and landing, 250 Hz) written as a 3.2-era log."""
    out = tmp_path_factory.mktemp("copter32") / "copter32.bin"
    request = SimulateRequest(
        output=out, fmt="dataflash", dataflash_layout="copter-3.2", duration_s=22.0,
        seed=2,
    )  # fmt: skip
    return simulate_log(request)


def test_copter32_log_has_the_3_2_messages_and_rates(log32: Path) -> None:
    raw = read_dataflash(log32, {"RCOU": ["Ch1"], "ATT": ["Roll"], "EV": ["Id"], "CURR": []})
    assert set(raw.info["contents"]) == {"ATT", "CTUN", "CURR", "EKF1", "EV", "GPS", "IMU", "RCOU"}
    assert raw.info["contents"]["RCOU"][:3] == ["TimeMS", "Ch1", "Ch2"]
    assert raw.info["contents"]["EV"] == ["Id"]  # no time field
    assert 9.5 <= raw.streams["RCOU"].rate_hz() <= 10.0
    assert 24.0 <= raw.streams["ATT"].rate_hz() <= 25.0
    # CURR Volt is stored as int16 centivolts: read raw, ~1600 for a 4S battery
    assert 1400 < np.median(raw.streams["CURR"].fields["Volt"]) < 1700


def test_untimed_ev_takes_the_time_of_the_record_before_it(tmp_path: Path) -> None:
    layouts = {k: LAYOUTS_COPTER_3_2[k] for k in ("ATT", "EV")}
    att_us = np.array([0, 40_000, 80_000, 120_000], dtype=np.uint64)
    ev_us = np.array([40_000, 100_000], dtype=np.uint64)  # ordering only: not stored
    messages = {
        "ATT": (att_us, {"TimeMS": att_us / 1000.0}),
        "EV": (ev_us, {"Id": np.array([28.0, 18.0])}),
    }
    path = tmp_path / "ev.bin"
    path.write_bytes(encode_dataflash(layouts, messages))
    ev = read_dataflash(path, {"EV": ["Id"]}).streams["EV"]
    assert ev.t_ns.tolist() == [40_000_000, 80_000_000]
    assert ev.time_source == "previous"
    assert ev.fields["Id"].tolist() == [28.0, 18.0]


def test_copter32_log_ingests_with_the_built_in_profile_and_keeps_its_flight(log32: Path) -> None:
    result = ingest_log(log32, IngestOptions(deriv="fd"))
    s = result.summary
    assert s.profile == "ardupilot"
    streams = {st.group: st.stream for st in s.streams}
    assert streams | {
        "position": "EKF1", "velocity": "EKF1", "attitude": "ATT", "body_rates": "IMU",
        "controls": "RCOU", "extra.vbat": "CURR",
    } == streams  # fmt: skip
    assert s.airborne[0].source == "landed_state"  # EV Id, untimed
    kept_s = sum(seg.end_s - seg.start_s for seg in s.segments)
    assert kept_s >= 15.0
    ds = result.datasets[0]
    assert ds.control_kind == "motors"
    assert 14.0 < ds.frame["vbat"].median() < 17.0  # centivolts scaled to volts
    assert 1000.0 < ds.frame["m1"].median() < 2000.0
    problems = [f.problem for f in s.findings if f.check == "quality"]
    assert "motor lag not identifiable" in problems
    lag = next(f for f in ds.meta.quality.findings if f["signal"] == "controls")
    assert "motor outputs at 9." in lag["message"]


def test_a_log_older_than_the_ekf_is_out_of_scope_and_says_so(tmp_path: Path) -> None:
    t_us = np.arange(0, 5_000_000, 100_000).astype(np.uint64)
    layouts = {k: LAYOUTS_COPTER_3_2[k] for k in ("ATT", "GPS", "IMU")}
    messages = {k: (t_us, {"TimeMS": t_us / 1000.0, "T": t_us / 1000.0}) for k in layouts}
    path = tmp_path / "old.bin"
    path.write_bytes(encode_dataflash(layouts, messages))
    with pytest.raises(IngestError) as err:
        ingest_log(path)
    message = str(err.value)
    assert "missing topic(s)/field(s) XKF1 or NKF1 or EKF1" in message
    assert "position only as latitude/longitude (GPS)" in message
    assert "out of scope" in message


def test_a_missing_group_lists_the_messages_the_dataflash_log_holds(tmp_path: Path) -> None:
    t_us = np.arange(0, 2_000_000, 100_000).astype(np.uint64)
    layouts = {k: LAYOUTS_COPTER_3_2[k] for k in ("EKF1", "IMU")}  # no ATT: no attitude
    messages = {k: (t_us, {"TimeMS": t_us / 1000.0}) for k in layouts}
    path = tmp_path / "noatt.bin"
    path.write_bytes(encode_dataflash(layouts, messages))
    with pytest.raises(IngestError) as err:
        ingest_log(path)
    message = str(err.value)
    assert "no attitude for profile 'ardupilot'" in message
    assert "The log has 2 stream(s): EKF1 (TimeMS, Roll, Pitch, Yaw, VN" in message
    assert "IMU (TimeMS, GyrX, GyrY, GyrZ" in message
    assert "EKF1 has Roll, Pitch, Yaw (as ATT)" in message  # the fields under another name


@pytest.mark.parametrize(
    "layout, stored_volt",
    [
        ((11, "IhIhhhf", "TimeMS,ThrOut,ThrInt,Volt,Curr,Vcc,CurrTot", None), 1600.0),  # 3.2
        ((11, "Qfffff", "TimeUS,Volt,VoltR,Curr,CurrTot,EnrgTot", None), 16.0),  # 3.3 to 3.5
    ],
)
def test_both_curr_layouts_read_as_volts(tmp_path: Path, layout, stored_volt: float) -> None:
    t_us = np.arange(0, 4_000_000, 20_000).astype(np.uint64)
    layouts = {k: LAYOUTS_COPTER_3_2[k] for k in ("ATT", "EKF1")} | {"CURR": layout}
    times = {"TimeMS": t_us / 1000.0, "TimeUS": t_us.astype(float)}
    messages = {k: (t_us, dict(times)) for k in ("ATT", "EKF1")}
    messages["CURR"] = (t_us, times | {"Volt": np.full(len(t_us), stored_volt)})
    path = tmp_path / "curr.bin"
    path.write_bytes(encode_dataflash(layouts, messages))
    ds = ingest_log(path, IngestOptions(keep_ground=True, deriv="fd")).datasets[0]
    assert ds.frame["vbat"].to_numpy() == pytest.approx(16.0)


def test_the_copter32_layout_is_for_dataflash_only(tmp_path: Path) -> None:
    from sysid.errors import SysidError

    with pytest.raises(SysidError, match="DataFlash layout applies to --format dataflash only"):
        simulate_log(SimulateRequest(output=tmp_path / "f.csv", dataflash_layout="copter-3.2",
                                     duration_s=2.0))  # fmt: skip
    with pytest.raises(SysidError, match="unknown DataFlash layout 'copter-2.9'"):
        simulate_log(SimulateRequest(output=tmp_path / "f.bin", fmt="dataflash",
                                     dataflash_layout="copter-2.9", duration_s=2.0))  # fmt: skip
