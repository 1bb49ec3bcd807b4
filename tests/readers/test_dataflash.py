"""The DataFlash reader on logs written by the simulator's writer and on broken files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sysid.errors import IngestError
from sysid.ingest import IngestOptions, ingest_log
from sysid.readers.dataflash import inspect_dataflash, read_dataflash
from sysid.readers.dispatch import detect_format, inspect_log, read_log
from sysid.sim import NoiseConfig, simulate
from sysid.sim.dataflash_writer import ARDUPILOT_DEFAULT_RATES_HZ, encode_dataflash
from sysid.sim.export import write_log


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory):
    """A 14 s simulated flight at 250 Hz, written at ArduPilot's tuning rates."""
    sim = simulate(trajectory="circle", duration_s=14.0, noise=NoiseConfig.zero(), rate_hz=250.0,
                   seed=3)  # fmt: skip
    path = write_log(sim.dataset, tmp_path_factory.mktemp("df") / "flight.bin", fmt="dataflash",
                     realistic_rates=True)  # fmt: skip
    return sim, path


def _log(path: Path, layouts, messages) -> Path:
    path.write_bytes(encode_dataflash(layouts, messages))
    return path


def test_dataflash_reader_converts_time_us_to_nanoseconds_exactly(flight) -> None:
    sim, path = flight
    raw = read_dataflash(path, {"ATT": ["Roll", "Pitch", "Yaw"]})
    t_ns = raw.streams["ATT"].t_ns
    assert t_ns.dtype == np.int64
    assert (t_ns % 1000 == 0).all()
    assert t_ns[0] == 0 and t_ns[1] == 20_000_000  # 50 Hz
    fields = raw.streams["ATT"].fields
    assert all(v.dtype == np.float64 for v in fields.values())
    assert set(fields) == {"Roll", "Pitch", "Yaw"}


def test_dataflash_reader_keeps_the_written_rates(flight) -> None:
    _, path = flight
    raw = read_dataflash(path)
    for name, rate_hz in ARDUPILOT_DEFAULT_RATES_HZ.items():
        assert raw.streams[name].rate_hz() == pytest.approx(rate_hz, rel=1e-6), name


def test_dataflash_ingest_matches_the_truth(flight) -> None:
    sim, path = flight
    result = ingest_log(path, IngestOptions(deriv="central", keep_ground=True, rate_hz=50.0))
    assert result.summary.profile == "ardupilot"
    ds = result.datasets[0]
    assert ds.control_kind == "motors"
    truth = sim.truth.frame
    for column in ("x", "y", "z", "vx", "vy", "vz", "wx", "wy", "wz"):
        expected = np.interp(ds.frame["t"], truth["t"], truth[column])
        np.testing.assert_allclose(ds.frame[column], expected, atol=3e-3, err_msg=column)
    # RCOU PWM 1000 + 1000 c back as the command in the profile's [1000, 2000] range.
    commands = (ds.frame["m1"].to_numpy() - 1000.0) / 1000.0
    expected = np.interp(ds.frame["t"], truth["t"], truth["m1"])
    assert np.max(np.abs(commands - expected)) < 0.05


def test_dataflash_reader_follows_the_fmt_layout_not_a_fixed_one(tmp_path: Path) -> None:
    # ATT with centidegree int16 fields (ArduPilot < 4.5), reordered, and an extra field.
    layouts = {"ATT": (1, "QhcBcC", "TimeUS,Extra,Roll,AEKF,Pitch,Yaw", None)}
    t_us = np.arange(0, 100_000, 10_000, dtype=np.uint64)
    roll_deg = np.linspace(-10.0, 10.0, len(t_us))
    values = {"Roll": roll_deg, "Pitch": -roll_deg, "Yaw": np.full(len(t_us), 359.5),
              "Extra": np.arange(len(t_us)) * 1.0, "AEKF": np.full(len(t_us), 3.0)}  # fmt: skip
    path = _log(tmp_path / "old.bin", layouts, {"ATT": (t_us, values)})
    att = read_dataflash(path, {"ATT": []}).streams["ATT"]
    # pymavlink's scale of 'c'/'C' fields (x 0.01) is applied: degrees, not centidegrees.
    np.testing.assert_allclose(att.fields["Roll"], roll_deg, atol=0.005)
    np.testing.assert_allclose(att.fields["Pitch"], -roll_deg, atol=0.005)
    np.testing.assert_allclose(att.fields["Yaw"], 359.5)
    assert np.array_equal(att.fields["Extra"], np.arange(len(t_us)))
    assert np.array_equal(att.t_ns, t_us.astype(np.int64) * 1000)


def test_dataflash_reader_splits_instances_marked_by_fmtu(tmp_path: Path) -> None:
    layouts = {"IMU": (3, "QBf", "TimeUS,I,GyrX", "s#E")}
    t_us = np.repeat(np.arange(5, dtype=np.uint64) * 1000, 2)
    values = {"I": np.tile([0.0, 1.0], 5), "GyrX": np.tile([0.5, -0.5], 5)}
    raw = read_dataflash(_log(tmp_path / "imu.bin", layouts, {"IMU": (t_us, values)}))
    assert set(raw.streams) == {"IMU", "IMU:1"}
    assert (raw.streams["IMU"].fields["GyrX"] == 0.5).all()
    assert (raw.streams["IMU:1"].fields["GyrX"] == -0.5).all()
    assert len(raw.streams["IMU:1"]) == 5


def test_dataflash_reader_warns_on_a_truncated_tail_and_keeps_the_rest(
    flight, tmp_path: Path
) -> None:
    _, path = flight
    data = path.read_bytes()
    cut = tmp_path / "cut.bin"
    cut.write_bytes(data[:-10])
    full = read_dataflash(path, {"ATT": ["Roll"], "CTUN": ["ThO"]}, missing="skip")
    raw = read_dataflash(cut, {"ATT": ["Roll"], "CTUN": ["ThO"]}, missing="skip")
    assert raw.info["truncated"] and not full.info["truncated"]
    assert any("ends in the middle of a" in w and str(cut) in w for w in raw.warnings)
    total = sum(len(s) for s in raw.streams.values())
    assert total == sum(len(s) for s in full.streams.values()) - 1


def test_dataflash_reader_warns_about_bytes_in_no_record(flight, tmp_path: Path) -> None:
    _, path = flight
    data = path.read_bytes()
    middle = len(data) // 2
    # Zeros where a record begins: a corrupt stretch the indexer steps over.
    raw_ok = read_dataflash(path, {"ATT": ["Roll"]})
    start = data.index(b"\xa3\x95", middle)
    bad = tmp_path / "bad.bin"
    bad.write_bytes(data[:start] + b"\x00" * 7 + data[start:])
    raw = read_dataflash(bad, {"ATT": ["Roll"]})
    assert raw.info["skipped_bytes"] == 7
    assert any("7 byte(s) belong to no record" in w for w in raw.warnings)
    assert len(raw.streams["ATT"]) == len(raw_ok.streams["ATT"])


def test_dataflash_reader_rejects_an_empty_file(tmp_path: Path) -> None:
    path = tmp_path / "empty.bin"
    path.write_bytes(b"")
    with pytest.raises(IngestError, match=r"empty\.bin: the file is empty"):
        read_dataflash(path)


def test_dataflash_reader_rejects_a_file_that_is_not_dataflash(tmp_path: Path) -> None:
    path = tmp_path / "notes.bin"
    path.write_bytes(b"ULog\x01\x12\x35 this is something else" * 10)
    with pytest.raises(IngestError, match=r"notes\.bin: not an ArduPilot DataFlash log"):
        read_dataflash(path)
    with pytest.raises(IngestError, match="not an ArduPilot DataFlash log"):
        inspect_log(path)


def test_dataflash_reader_rejects_a_log_with_no_message_formats(tmp_path: Path) -> None:
    path = _log(tmp_path / "fmt.bin", {}, {})
    with pytest.raises(IngestError, match=r"fmt\.bin: a DataFlash header but no message formats"):
        read_dataflash(path)


def test_dataflash_reader_names_what_the_log_has_when_a_message_is_missing(flight) -> None:
    _, path = flight
    with pytest.raises(IngestError, match=r"no message 'NKF1'.*the log has ATT"):
        read_dataflash(path, {"NKF1": ["PN"]})
    with pytest.raises(IngestError, match=r"'ATT' has no numeric field 'Rol'"):
        read_dataflash(path, {"ATT": ["Rol"]})
    raw = read_dataflash(path, {"NKF1": ["PN"], "ATT": ["Roll", "Rol"]}, missing="skip")
    assert raw.info["skipped"] == {"NKF1": "no message NKF1 in the log"}
    assert raw.info["skipped_fields"] == {"ATT": ["Rol"]}


def test_dataflash_is_detected_by_suffix_and_by_magic(flight, tmp_path: Path) -> None:
    _, path = flight
    assert detect_format(path) == "dataflash"
    renamed = tmp_path / "flight.log"
    renamed.write_bytes(path.read_bytes())
    assert detect_format(renamed) == "dataflash"
    assert read_log(renamed, wanted={"ATT": ["Roll"]}).format == "dataflash"


def test_inspect_lists_message_types_with_counts_rates_and_fields(flight) -> None:
    _, path = flight
    infos = {info.name: info for info in inspect_dataflash(path)}
    assert {"ATT", "RATE", "IMU", "XKF1", "BAT", "RCOU", "CTUN", "FMT"} <= set(infos)
    assert infos["ATT"].type == "dataflash"
    assert infos["ATT"].rate_hz == pytest.approx(50.0)
    assert infos["BAT"].rate_hz == pytest.approx(10.0)
    assert infos["XKF1"].fields[:3] == ("TimeUS", "C", "Roll")
    assert np.isnan(infos["FMT"].rate_hz)
    assert [i.name for i in inspect_log(path)] == sorted(infos)
