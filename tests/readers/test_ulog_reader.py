"""The ULog reader on the shared real logs and on broken files made in tmp_path."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest
from conftest import real_log
from pyulog.core import ULog

from sysid.errors import IngestError
from sysid.readers.streams import RawLog
from sysid.readers.ulog import inspect_ulog, read_ulog

PROFILE = Path(__file__).resolve().parents[2] / "sysid" / "readers" / "profiles" / "px4_ulog.toml"
SHARED_ULOGS = (
    "sample.ulg",
    "sample_log_small.ulg",
    "sample_logging_tagged_and_default_params.ulg",
    "sample_px4_events.ulg",
)
ATTITUDE = {"vehicle_attitude": ["q[0]", "q[1]", "q[2]", "q[3]"]}


def _ulog(name: str) -> Path:
    # sample_px4_events.ulg ships in fixtures/real; the other three are in ../shared/data only
    return real_log(f"px4/{name}")


@pytest.fixture
def events_log() -> Path:
    return _ulog("sample_px4_events.ulg")


@pytest.mark.parametrize("name", SHARED_ULOGS)
def test_ulog_reader_reads_wanted_messages_and_only_wanted_fields(name: str) -> None:
    path = _ulog(name)
    wanted = {
        **ATTITUDE,
        "vehicle_local_position": ["x", "y", "z", "vx", "vy", "vz"],
        "sensor_combined": ["accelerometer_m_s2[2]"],
    }
    raw = read_ulog(path, wanted)
    assert isinstance(raw, RawLog)
    assert raw.format == "ulog"
    assert set(raw.streams) == set(wanted)
    for name_, fields in wanted.items():
        stream = raw.streams[name_]
        assert list(stream.fields) == fields
        assert stream.t_ns.dtype == np.int64
        assert all(v.dtype == np.float64 for v in stream.fields.values())
        assert len(stream) > 10
    q = np.column_stack(
        [raw.streams["vehicle_attitude"].fields[f] for f in ATTITUDE["vehicle_attitude"]]
    )
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-3)
    # On the bench or in flight, gravity dominates the z specific force (FRD: about -9.8).
    assert np.median(raw.streams["sensor_combined"].fields["accelerometer_m_s2[2]"]) < -8.0
    assert raw.info["start_time_us"] >= 0
    assert raw.info["software_version"]
    assert raw.info["truncated"] is False


def test_ulog_reader_converts_microseconds_to_nanoseconds(events_log: Path) -> None:
    raw = read_ulog(events_log, {"vehicle_attitude": ["q[0]"]})
    reference = ULog(str(events_log), ["vehicle_attitude"]).get_dataset("vehicle_attitude")
    t_us = reference.data["timestamp"]
    assert raw.streams["vehicle_attitude"].t_ns.dtype == np.int64
    # Exact integer arithmetic: these absolute (epoch-like, ~1.7e15 us) times lose precision
    # through float64 nanoseconds, so a float route would fail this equality.
    assert np.array_equal(raw.streams["vehicle_attitude"].t_ns, t_us.astype(np.int64) * 1000)
    assert raw.info["start_time_ns"] == raw.info["start_time_us"] * 1000


def test_ulog_reader_values_equal_pyulogs_as_float64(events_log: Path) -> None:
    raw = read_ulog(events_log, {"vehicle_thrust_setpoint": ["xyz[2]"]})
    reference = ULog(str(events_log), ["vehicle_thrust_setpoint"])
    expected = reference.get_dataset("vehicle_thrust_setpoint").data["xyz[2]"]
    assert np.array_equal(raw.streams["vehicle_thrust_setpoint"].fields["xyz[2]"], expected)


def test_ulog_reader_takes_every_field_when_none_are_named(events_log: Path) -> None:
    raw = read_ulog(events_log, {"vehicle_angular_velocity": []})
    fields = set(raw.streams["vehicle_angular_velocity"].fields)
    assert {"xyz[0]", "xyz[1]", "xyz[2]", "timestamp_sample"} <= fields
    assert "timestamp" not in fields


def test_ulog_reader_names_later_instances_with_their_multi_id() -> None:
    path = _ulog("sample_log_small.ulg")
    raw = read_ulog(path, {"battery_status": ["voltage_v"], "battery_status:1": ["voltage_v"]})
    # Two batteries on this vehicle: a 6S pack (~23 V) and a 12S pack (~49 V).
    assert np.median(raw.streams["battery_status"].fields["voltage_v"]) == pytest.approx(
        23.4, abs=1
    )
    assert np.median(raw.streams["battery_status:1"].fields["voltage_v"]) == pytest.approx(
        49.7, abs=1
    )


def test_ulog_reader_reports_dropouts_as_warnings_naming_the_file() -> None:
    path = _ulog("sample.ulg")
    raw = read_ulog(path, ATTITUDE)
    assert raw.info["dropouts"] and raw.info["dropout_total_ms"] > 0
    assert any("dropout" in w and str(path) in w for w in raw.warnings)
    assert raw.info["software_version"] == "fd483321a5cf50ead91164356d15aa474643aa73"
    assert raw.info["hardware"] == "AUAV_X21"


def test_ulog_reader_reads_the_whole_log_when_nothing_is_wanted(events_log: Path) -> None:
    raw = read_ulog(events_log)
    assert set(raw.streams) == {info.name for info in inspect_ulog(events_log)}


def test_inspect_ulog_lists_every_message_with_count_rate_and_fields(events_log: Path) -> None:
    infos = {info.name: info for info in inspect_ulog(events_log)}
    sensor = infos["sensor_combined"]
    assert sensor.type == "ulog"
    assert sensor.count == 7783
    assert sensor.rate_hz == pytest.approx(250.0, rel=0.01)
    assert sensor.fields[0] == "timestamp"
    assert "accelerometer_m_s2[2]" in sensor.fields
    assert infos["vehicle_thrust_setpoint"].rate_hz == pytest.approx(50.0, rel=0.02)
    assert "telemetry_status:3" in infos


def test_inspect_ulog_gives_nan_rate_where_the_timestamp_never_changes() -> None:
    # sample.ulg (PX4 2017) logs commander_state 678 times with one frozen timestamp.
    infos = {info.name: info for info in inspect_ulog(_ulog("sample.ulg"))}
    assert infos["commander_state"].count == 678
    assert np.isnan(infos["commander_state"].rate_hz)


# -- errors and recoverable defects ------------------------------------------------------


def test_ulog_reader_rejects_a_missing_file(tmp_path: Path) -> None:
    with pytest.raises(IngestError, match=r"nope\.ulg: no such file"):
        read_ulog(tmp_path / "nope.ulg", ATTITUDE)


def test_ulog_reader_rejects_an_empty_file(tmp_path: Path) -> None:
    path = tmp_path / "empty.ulg"
    path.write_bytes(b"")
    with pytest.raises(IngestError, match=r"empty\.ulg: the file is empty"):
        read_ulog(path, ATTITUDE)


def test_ulog_reader_rejects_random_bytes_as_not_a_ulog(tmp_path: Path) -> None:
    path = tmp_path / "noise.ulg"
    path.write_bytes(np.random.default_rng(7).bytes(4096))
    with pytest.raises(IngestError, match=r"noise\.ulg: not a ULog file .*magic"):
        read_ulog(path, ATTITUDE)
    with pytest.raises(IngestError, match=r"noise\.ulg: not a ULog file"):
        inspect_ulog(path)


def test_ulog_reader_rejects_a_file_cut_inside_its_header(events_log: Path, tmp_path: Path) -> None:
    path = tmp_path / "stub.ulg"
    path.write_bytes(events_log.read_bytes()[:10])
    with pytest.raises(IngestError, match=r"stub\.ulg: the file is cut off inside the ULog header"):
        read_ulog(path, ATTITUDE)


def test_ulog_reader_rejects_a_header_only_file_as_holding_no_data(
    events_log: Path, tmp_path: Path
) -> None:
    path = tmp_path / "header.ulg"
    path.write_bytes(events_log.read_bytes()[:16])
    with pytest.raises(IngestError, match=r"header\.ulg: the log holds no logged data"):
        read_ulog(path, ATTITUDE)


def test_ulog_reader_wraps_pyulog_failures_on_garbage_after_the_header(
    events_log: Path, tmp_path: Path
) -> None:
    path = tmp_path / "garbage.ulg"
    path.write_bytes(events_log.read_bytes()[:16] + np.random.default_rng(3).bytes(64))
    # Whatever pyulog makes of it, only an IngestError naming the file comes out.
    with pytest.raises(IngestError, match=r"garbage\.ulg: "):
        read_ulog(path, ATTITUDE)


def test_ulog_reader_fails_as_on_a_file_when_pyulog_seeks_before_the_start(
    events_log: Path, tmp_path: Path
) -> None:
    path = tmp_path / "cut_in_definitions.ulg"
    # A subscription message claiming 65535 bytes, cut after 5: pyulog seeks back past byte 0.
    path.write_bytes(events_log.read_bytes()[:16] + b"\xff\xffA" + b"x" * 5)
    with pytest.raises(IngestError, match=r"cut_in_definitions\.ulg: .*seek before the start"):
        read_ulog(path, ATTITUDE)


def test_ulog_reader_names_an_absent_message_and_lists_the_others(events_log: Path) -> None:
    with pytest.raises(
        IngestError,
        match=r"no logged message 'actuator_controls_0'; the log has .*vehicle_attitude",
    ):
        read_ulog(events_log, {"actuator_controls_0": ["control[3]"], **ATTITUDE})


def test_ulog_reader_names_an_absent_instance() -> None:
    path = _ulog("sample_log_small.ulg")
    with pytest.raises(
        IngestError, match=r"no logged message 'battery_status:2'.*battery_status:1"
    ):
        read_ulog(path, {"battery_status:2": ["voltage_v"]})


def test_ulog_reader_names_an_absent_field_and_lists_its_fields(events_log: Path) -> None:
    with pytest.raises(
        IngestError,
        match=r"message 'vehicle_attitude' has no field 'rollspeed'; its fields are .*q\[0\]",
    ):
        read_ulog(events_log, {"vehicle_attitude": ["q[0]", "rollspeed"]})


def test_ulog_reader_skips_absent_messages_and_fields_when_asked(events_log: Path) -> None:
    raw = read_ulog(
        events_log,
        {"actuator_controls_0": ["control[3]"], "vehicle_attitude": ["q[0]", "rollspeed"]},
        missing="skip",
    )
    assert set(raw.streams) == {"vehicle_attitude"}
    assert list(raw.streams["vehicle_attitude"].fields) == ["q[0]"]
    assert "actuator_controls_0" in raw.info["skipped"]
    assert raw.info["skipped_fields"] == {"vehicle_attitude": ["rollspeed"]}


def test_ulog_reader_rejects_an_unknown_missing_policy(events_log: Path) -> None:
    with pytest.raises(ValueError, match=r"missing must be 'raise' or 'skip'"):
        read_ulog(events_log, ATTITUDE, missing="ignore")


@pytest.mark.parametrize("fraction", [0.5, 0.77])
def test_ulog_reader_reads_a_truncated_log_up_to_the_cut_with_a_warning(
    events_log: Path, tmp_path: Path, fraction: float
) -> None:
    data = events_log.read_bytes()
    full = read_ulog(events_log, ATTITUDE).streams["vehicle_attitude"]
    path = tmp_path / "cut.ulg"
    path.write_bytes(data[: int(len(data) * fraction)])
    raw = read_ulog(path, ATTITUDE)
    cut = raw.streams["vehicle_attitude"]
    assert 0 < len(cut) < len(full)
    # What was read is exactly the start of the full log: no sample made of partial bytes.
    assert np.array_equal(cut.t_ns, full.t_ns[: len(cut)])
    for name, values in cut.fields.items():
        assert np.array_equal(values, full.fields[name][: len(cut)])
    assert raw.info["truncated"] is True
    assert any("cut.ulg: the file ends in the middle of a message" in w for w in raw.warnings)


def test_ulog_reader_sees_no_truncation_in_a_complete_log(events_log: Path) -> None:
    raw = read_ulog(events_log, ATTITUDE)
    assert raw.info["truncated"] is False
    assert raw.warnings == []
    # The end-of-file sentinel used to detect truncation is not left in the log messages.
    assert len(read_ulog(events_log, ATTITUDE).streams["vehicle_attitude"]) == 622


def _data_message_offsets(data: bytes, message: str) -> list[int]:
    """Byte offsets of the payloads of `message`'s data messages (after the 2-byte msg_id)."""
    offsets, ids, pos = [], set(), 16  # after the file header
    while pos + 3 <= len(data):
        size, kind = int.from_bytes(data[pos : pos + 2], "little"), data[pos + 2]
        body = data[pos + 3 : pos + 3 + size]
        if kind == ord("A") and body[3:].decode() == message:
            ids.add(int.from_bytes(body[1:3], "little"))
        elif kind == ord("D") and int.from_bytes(body[:2], "little") in ids:
            offsets.append(pos + 3 + 2)
        pos += 3 + size
    return offsets


def test_ulog_reader_keeps_timestamps_that_go_backwards(events_log: Path, tmp_path: Path) -> None:
    data = bytearray(events_log.read_bytes())
    offsets = _data_message_offsets(bytes(data), "vehicle_attitude")
    # A logger glitch: the 11th sample carries the 6th's timestamp (timestamp is field 0).
    data[offsets[10] : offsets[10] + 8] = data[offsets[5] : offsets[5] + 8]
    path = tmp_path / "backwards.ulg"
    path.write_bytes(bytes(data))
    t_ns = read_ulog(path, ATTITUDE).streams["vehicle_attitude"].t_ns
    assert t_ns[10] == t_ns[5] < t_ns[9]
    assert len(t_ns) == 622


# -- the px4_ulog profile against the real logs --------------------------------------------

# For each shared log: the groups the profile maps (first alternative's streams) and those
# it cannot map. The ingest engine applies the profile; this pins which topics the logs have.
EXPECTED_MAPPING = {
    "sample.ulg": {
        "body_rates": "vehicle_attitude",
        "controls": "actuator_controls_0",
        "extra.vbat": None,  # a 2017 log: no battery_status at all
    },
    "sample_log_small.ulg": {
        "body_rates": "vehicle_angular_velocity",
        "controls": "actuator_controls_0",
        "extra.vbat": "battery_status",
    },
    "sample_logging_tagged_and_default_params.ulg": {
        "body_rates": "vehicle_angular_velocity",
        "controls": "actuator_controls_0",
        "extra.vbat": "battery_status",
    },
    "sample_px4_events.ulg": {
        "body_rates": "vehicle_angular_velocity",
        "controls": "actuator_motors",
        "extra.vbat": "battery_status",
    },
}


def _profile_groups() -> dict[str, list[dict]]:
    raw = tomllib.loads(PROFILE.read_text())
    groups = {
        g: raw[g]
        for g in ("position", "velocity", "attitude", "body_rates", "specific_force", "controls")
    }
    groups.update({f"extra.{k}": v for k, v in raw["extra"].items()})
    return groups


def _first_alternative(alts: list[dict], fields: dict[str, set[str]]) -> str | None:
    for alt in alts:
        parts = alt.get("parts", [alt])
        if all(set(p["fields"]) <= fields.get(p["stream"], set()) for p in parts):
            return "+".join(p["stream"] for p in parts)
    return None


@pytest.mark.parametrize("name", SHARED_ULOGS)
def test_px4_ulog_profile_maps_each_shared_log_or_it_clearly_lacks_the_topic(name: str) -> None:
    fields = {info.name: set(info.fields) for info in inspect_ulog(_ulog(name))}
    found = {g: _first_alternative(alts, fields) for g, alts in _profile_groups().items()}
    expected = {
        "position": "vehicle_local_position",
        "velocity": "vehicle_local_position",
        "attitude": "vehicle_attitude",
        "specific_force": "sensor_combined",
        **EXPECTED_MAPPING[name],
    }
    assert found == expected
