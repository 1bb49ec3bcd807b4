from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import analytic_flight
from hypothesis import given, settings
from hypothesis import strategies as st

from sysid.frames import WORLD_TO_NED
from sysid.prep import consistency
from sysid.prep.align import align, find_gaps
from sysid.readers.mapping import map_log
from sysid.readers.profile import parse_profile
from sysid.readers.streams import RawLog, Stream

PROFILE = {
    "name": "test",
    "formats": ["ulog"],
    "position": [{"stream": "pos", "fields": ["x", "y", "z"]}],
    "velocity": [{"stream": "pos", "fields": ["vx", "vy", "vz"]}],
    "attitude": [{"stream": "att", "fields": ["qw", "qx", "qy", "qz"]}],
    "body_rates": [{"stream": "imu", "fields": ["wx", "wy", "wz"]}],
    "euler_check": [{"stream": "att", "fields": ["roll", "pitch", "yaw"]}],
}


def stream(name, rate_hz, fields, duration_s=30.0, clock_offset_s=0.0, transform=None):
    """Samples of the analytic flight at `rate_hz`, stamped by a clock `clock_offset_s` behind."""
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    truth = analytic_flight(t)
    values = {f: truth[f] for f in fields}
    if transform is not None:
        values = transform(values)
    t_ns = np.round((t - clock_offset_s) * 1e9).astype(np.int64) + 10**9
    return Stream(name, t_ns, values)


def raw_log(*streams):
    return RawLog(Path("synthetic.ulg"), "ulog", {s.name: s for s in streams})


def test_streams_at_10_and_250_hz_align_onto_100_hz_within_interpolation_error():
    raw = raw_log(
        stream("pos", 10.0, ["x", "y", "z", "vx", "vy", "vz"]),
        stream("att", 250.0, ["qw", "qx", "qy", "qz", "roll", "pitch", "yaw"]),
        stream("imu", 250.0, ["wx", "wy", "wz"]),
    )
    alignment = align(map_log(raw, parse_profile(PROFILE)), rate_hz=100.0)
    assert len(alignment.segments) == 1
    assert all(not s.gaps_s for s in alignment.streams)
    seg = alignment.segments[0]
    t = seg["t"]
    np.testing.assert_allclose(np.diff(t), 0.01, atol=1e-12)
    truth = analytic_flight(t)
    # Linear interpolation error is at most h^2/8 max|f''|: 0.1^2/8 * 0.96 m/s^2 for position.
    for name in ("x", "y", "z"):
        assert np.max(np.abs(seg[name] - truth[name])) < 1.3e-3
    for name in ("roll", "pitch", "yaw", "wx", "wy", "wz"):
        assert np.max(np.abs(seg[name] - truth[name])) < 1e-5, name


def test_a_gap_several_times_a_streams_median_interval_splits_the_log():
    pos = stream("pos", 10.0, ["x", "y", "z", "vx", "vy", "vz"])
    keep = (pos.t_ns < 11e9) | (pos.t_ns > 13e9)
    pos = Stream("pos", pos.t_ns[keep], {k: v[keep] for k, v in pos.fields.items()})
    raw = raw_log(pos, stream("att", 250.0, ["qw", "qx", "qy", "qz", "roll", "pitch", "yaw"]),
                  stream("imu", 250.0, ["wx", "wy", "wz"]))  # fmt: skip
    alignment = align(map_log(raw, parse_profile(PROFILE)), rate_hz=100.0)
    assert len(alignment.segments) == 2
    assert alignment.segments[0]["t"][-1] <= 10.0 + 1e-9
    assert alignment.segments[1]["t"][0] >= 12.1 - 1e-9


def test_a_10_hz_stream_has_no_gap_every_tenth_of_a_second():
    t_ns = np.arange(0, 10**10, 10**8)
    assert find_gaps(t_ns) == []
    assert find_gaps(np.r_[t_ns, 10**10 + 10**9]) == [(int(t_ns[-1]), 10**10 + 10**9)]


def findings_for(raw, profile=PROFILE):
    mapped = map_log(raw, parse_profile(profile))
    seg = align(mapped, rate_hz=100.0).segments[0]
    frames = next(s.source_frames for s in mapped.signals if s.group == "euler_check")
    return consistency.check_segment(seg, {s.group for s in mapped.signals}, frames)


def test_a_planted_20_ms_imu_clock_offset_is_found():
    raw = raw_log(
        stream("pos", 100.0, ["x", "y", "z", "vx", "vy", "vz"]),
        stream("att", 100.0, ["qw", "qx", "qy", "qz", "roll", "pitch", "yaw"]),
        stream("imu", 250.0, ["wx", "wy", "wz"], clock_offset_s=0.020),
    )
    findings = findings_for(raw)
    offsets = consistency.clock_offsets(findings)
    assert offsets["body_rates"] == pytest.approx(0.020, abs=0.002)
    assert {f.problem for f in findings if f.signal == "body_rates"} == {"clock_offset"}
    assert "velocity" not in offsets


def test_aligning_clocks_removes_the_planted_offset():
    raw = raw_log(
        stream("pos", 100.0, ["x", "y", "z", "vx", "vy", "vz"]),
        stream("att", 100.0, ["qw", "qx", "qy", "qz", "roll", "pitch", "yaw"]),
        stream("imu", 250.0, ["wx", "wy", "wz"], clock_offset_s=0.020),
    )
    mapped = map_log(raw, parse_profile(PROFILE))
    alignment = align(mapped, rate_hz=100.0, time_offsets_s={"body_rates": 0.020})
    seg = alignment.segments[0]
    truth = analytic_flight(seg["t"] + alignment.origin_ns * 1e-9 - 1.0)
    assert np.max(np.abs(seg["wx"] - truth["wx"])) < 1e-4


def test_checks_of_a_segment_and_of_its_dataframe_agree():
    raw = raw_log(
        stream("pos", 100.0, ["x", "y", "z", "vx", "vy", "vz"]),
        stream("att", 100.0, ["qw", "qx", "qy", "qz", "roll", "pitch", "yaw"]),
        stream("imu", 250.0, ["wx", "wy", "wz"], clock_offset_s=0.020),
    )
    mapped = map_log(raw, parse_profile(PROFILE))
    seg = align(mapped, rate_hz=100.0).segments[0]
    measured = {s.group for s in mapped.signals}
    from_frame = consistency.check_segment(pd.DataFrame(seg), measured)
    assert [f.to_dict() for f in from_frame] == [
        f.to_dict() for f in consistency.check_segment(seg, measured)
    ]


def test_a_planted_degrees_for_radians_column_is_found():
    def degrees(values):
        return {k: np.degrees(v) if k in ("roll", "pitch", "yaw") else v for k, v in values.items()}

    raw = raw_log(
        stream("pos", 100.0, ["x", "y", "z", "vx", "vy", "vz"]),
        stream("att", 100.0, ["qw", "qx", "qy", "qz", "roll", "pitch", "yaw"], transform=degrees),
        stream("imu", 100.0, ["wx", "wy", "wz"]),
    )
    euler = [f for f in findings_for(raw) if f.signal == "euler"]
    assert [f.problem for f in euler] == ["unit"] * 3
    assert all("degrees read as radians" in f.message for f in euler)
    assert euler[0].factor == pytest.approx(np.degrees(1.0), rel=0.01)


def test_body_rates_logged_in_degrees_per_second_are_found():
    def degrees(values):
        return {k: np.degrees(v) for k, v in values.items()}

    raw = raw_log(
        stream("pos", 100.0, ["x", "y", "z", "vx", "vy", "vz"]),
        stream("att", 100.0, ["qw", "qx", "qy", "qz", "roll", "pitch", "yaw"]),
        stream("imu", 100.0, ["wx", "wy", "wz"], transform=degrees),
    )
    rates = [f for f in findings_for(raw) if f.signal == "body_rates"]
    assert [f.problem for f in rates] == ["unit"] * 3


def test_velocity_in_enu_beside_ned_position_is_found_as_a_frame_error():
    def enu(values):
        v = np.column_stack([values["vx"], values["vy"], values["vz"]]) @ WORLD_TO_NED["enu"]
        return {**values, "vx": v[:, 0], "vy": v[:, 1], "vz": v[:, 2]}

    raw = raw_log(
        stream("pos", 100.0, ["x", "y", "z"]),
        stream("vel", 100.0, ["vx", "vy", "vz"], transform=enu),
        stream("att", 100.0, ["qw", "qx", "qy", "qz", "roll", "pitch", "yaw"]),
        stream("imu", 100.0, ["wx", "wy", "wz"]),
    )
    profile = dict(PROFILE, velocity=[{"stream": "vel", "fields": ["vx", "vy", "vz"]}])
    frame = [f for f in findings_for(raw, profile) if f.problem == "frame"]
    assert len(frame) == 1 and "ENU read as NED" in frame[0].message


def test_consistent_signals_raise_no_problem():
    raw = raw_log(
        stream("pos", 100.0, ["x", "y", "z", "vx", "vy", "vz"]),
        stream("att", 100.0, ["qw", "qx", "qy", "qz", "roll", "pitch", "yaw"]),
        stream("imu", 100.0, ["wx", "wy", "wz"]),
    )
    assert consistency.problems(findings_for(raw)) == []


@settings(max_examples=40, deadline=None)
@given(
    pos_rate=st.floats(5.0, 300.0),
    att_rate=st.floats(5.0, 300.0),
    grid_rate=st.floats(10.0, 400.0),
    jitter=st.floats(0.0, 0.3),
    seed=st.integers(0, 1000),
)
def test_resampling_keeps_time_uniform_and_monotonic(pos_rate, att_rate, grid_rate, jitter, seed):
    rng = np.random.default_rng(seed)

    def jittered(name, rate, fields):
        s = stream(name, rate, fields, duration_s=4.0)
        step = 1e9 / rate
        t = s.t_ns + np.round(rng.uniform(-jitter, jitter, len(s.t_ns)) * 0.5 * step)
        return Stream(name, np.sort(t.astype(np.int64)), s.fields)

    raw = raw_log(
        jittered("pos", pos_rate, ["x", "y", "z", "vx", "vy", "vz"]),
        jittered("att", att_rate, ["qw", "qx", "qy", "qz", "roll", "pitch", "yaw"]),
        jittered("imu", att_rate, ["wx", "wy", "wz"]),
    )
    alignment = align(map_log(raw, parse_profile(PROFILE)), rate_hz=grid_rate, min_segment_s=0.0)
    for seg in alignment.segments:
        t = seg["t"]
        assert np.all(np.diff(t) > 0)
        np.testing.assert_allclose(np.diff(t), round(1e9 / grid_rate) * 1e-9, rtol=1e-9)
        q = np.column_stack([seg[c] for c in ("qw", "qx", "qy", "qz")])
        np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
