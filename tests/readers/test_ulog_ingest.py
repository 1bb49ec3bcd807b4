"""Ingest of the shared PX4 ULogs (../shared/data/px4) and of simulated ULogs."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import real_log

from sysid.errors import IngestError
from sysid.ingest import IngestOptions, ingest_log

GROUND_ONLY = ["sample.ulg", "sample_log_small.ulg", "sample_logging_tagged_and_default_params.ulg"]


@pytest.mark.parametrize("name", GROUND_ONLY)
def test_px4_logs_that_never_fly_say_so_and_ingest_with_keep_ground(name):
    path = real_log(f"px4/{name}")
    with pytest.raises(IngestError, match="never leaves the ground.*--keep-ground"):
        ingest_log(path, IngestOptions(deriv="central"))
    result = ingest_log(path, IngestOptions(deriv="central", keep_ground=True))
    assert result.summary.profile == "px4_ulog"
    assert result.datasets
    for ds in result.datasets:
        assert ds.has_derivatives
        assert np.isfinite(ds.states()).all()


def test_sample_ulg_gaps_split_it_into_segments_and_its_dropouts_are_warnings():
    result = ingest_log(real_log("px4/sample.ulg"), IngestOptions(deriv="central",
                        keep_ground=True))  # fmt: skip
    assert len(result.datasets) > 1
    assert any("dropout" in w for w in result.summary.warnings)
    assert any(s.gaps_s for s in result.summary.streams)


def test_px4_sitl_flight_ingests_its_airborne_part_with_motor_commands():
    log = real_log("px4/sample_px4_events.ulg")
    result = ingest_log(log)
    ds = result.datasets[0]
    assert ds.control_kind == "motors"
    assert ds.meta.controls.streams == ("actuator_motors",)
    assert np.min(ds.frame["z"]) < -1.5  # climbs to about 2 m
    wrench = ingest_log(log, IngestOptions(controls="wrench_normalised"))  # fmt: skip
    u1 = wrench.datasets[0].frame["u1"]
    assert 0.2 < np.median(u1) < 0.9  # hover thrust, the negated thrust setpoint z


def test_asking_for_controls_a_ulog_lacks_lists_what_it_has():
    with pytest.raises(IngestError, match="no 'attitude_thrust' controls.*motors"):
        ingest_log(real_log("px4/sample_px4_events.ulg"),
                   IngestOptions(controls="attitude_thrust"))  # fmt: skip


def test_a_missing_group_lists_the_messages_the_ulog_holds(tmp_path):
    # A mapping with a misspelt position topic: the error names the log's own messages, with
    # their fields, and the close ones (fixtures/real ships sample_px4_events.ulg).
    mapping = tmp_path / "typo.toml"
    mapping.write_text(
        'name = "typo"\nformats = ["ulog"]\n'
        '[[position]]\nstream = "vehicle_local_positon"\nfields = ["x", "y", "z"]\n'
        '[[attitude]]\nstream = "vehicle_attitude"\nfields = ["q[0]", "q[1]", "q[2]", "q[3]"]\n'
    )
    with pytest.raises(IngestError) as err:
        ingest_log(real_log("px4/sample_px4_events.ulg"), IngestOptions(mapping=mapping))
    message = str(err.value)
    assert (
        "no position for profile 'typo': missing topic(s)/field(s) vehicle_local_positon" in message
    )
    assert "vehicle_local_positon -> vehicle_local_position" in message
    assert "vehicle_local_position has x, y, z (as vehicle_local_positon)" in message
    assert "actuator_motors (timestamp, timestamp_sample, control[0]" in message
    assert "vehicle_attitude (timestamp" in message  # every message, not only the profile's
