"""`sysid.readers.validity` through ingest: sample-level defects of simulated logs.

The logs come from `sysid.sim.defects` (``sysid simulate --defects ...``): junk at the tail, an
IMU whose linear acceleration is never filled, PWM outside the profile's nominal range.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import real_log

from sysid.errors import IngestError
from sysid.ingest import IngestOptions, ingest_log
from sysid.readers.validity import Repair, screen_samples
from sysid.sim.defects import Defects
from sysid.sim.export import SimulateRequest, simulate_log

FAST = {"deriv": "fd"}


def _simulate(path: Path, defects: Defects, fmt: str = "csv") -> Path:
    return simulate_log(
        SimulateRequest(path, trajectory="circle", duration_s=12.0, fmt=fmt, defects=defects)
    )


@pytest.fixture(scope="module")
def junk_csv(tmp_path_factory) -> Path:
    return _simulate(tmp_path_factory.mktemp("junk") / "junk.csv", Defects(junk_tail=True))


def _repairs(result, problem: str) -> list[Repair]:
    return [r for r in result.summary.repairs if r.problem == problem]


def test_quaternions_slightly_off_unit_at_the_tail_are_normalised_and_reported(junk_csv):
    result = ingest_log(junk_csv, IngestOptions(**FAST))
    (repair,) = [r for r in result.summary.repairs if r.signal == "attitude"
                 and r.problem.startswith("quaternion")]  # fmt: skip
    assert repair.action == "normalised" and repair.samples == 2
    assert repair.times_s == (11.99, 12.0)
    assert any("quaternion norm off" in w and "normalised" in w for w in result.summary.warnings)
    meta = result.datasets[0].meta
    assert [(r.signal, r.samples) for r in meta.repairs if r.action == "normalised"] == [
        ("attitude", 2)
    ]


def test_quaternions_far_from_unit_at_the_tail_become_a_gap_and_are_reported(tmp_path):
    path = _simulate(tmp_path / "half.csv", Defects(junk_tail=True, tail_norm=0.5))
    result = ingest_log(path, IngestOptions(**FAST))
    (repair,) = _repairs(result, "quaternion not unit")
    assert (repair.signal, repair.action, repair.samples) == ("attitude", "dropped", 2)
    assert any("quaternion not unit in 2 of" in w for w in result.summary.warnings)
    # Dropped, not kept: the attitude stream ends before them.
    kept = [s for s in result.summary.streams if s.group == "attitude"][0]
    assert kept.count == 1201 - 2 - 1  # and the repeated stamp


def test_nan_inf_and_a_repeated_stamp_are_dropped_as_gaps_of_their_signal(junk_csv):
    result = ingest_log(junk_csv, IngestOptions(**FAST))
    nan = {r.signal: r for r in _repairs(result, "NaN or inf")}
    assert set(nan) == {"position", "body_rates"}
    assert nan["position"].times_s == (11.91,) and nan["body_rates"].times_s == (11.86,)
    repeats = _repairs(result, "time repeats")
    assert {r.signal for r in repeats} >= {"position", "attitude", "controls"}
    assert all(r.times_s == (11.8,) and r.action == "dropped" for r in repeats)
    # One summary line for the CSV's shared time column, naming every signal it hit.
    (line,) = [w for w in result.summary.warnings if "time repeats" in w]
    assert "position, attitude" in line and "11.800 s" in line


def test_a_defect_outside_the_time_window_is_never_reported(junk_csv):
    result = ingest_log(junk_csv, IngestOptions(end_s=11.0, **FAST))
    assert result.summary.repairs == []
    assert result.datasets[0].meta.repairs == ()
    assert not any("samples at" in w for w in result.summary.warnings)


def test_a_defect_inside_a_start_end_window_is_reported(junk_csv):
    result = ingest_log(junk_csv, IngestOptions(start_s=10.5, end_s=11.95, keep_ground=True,
                                                **FAST))  # fmt: skip
    assert {r.problem for r in result.summary.repairs} == {"NaN or inf", "time repeats"}
    assert all(r.of == 146 for r in result.summary.repairs)  # 10.50-11.95 s at 100 Hz


def test_a_quaternion_wrong_in_most_samples_is_still_a_mapping_error():
    t_ns = np.arange(100, dtype=np.int64) * 10_000_000
    q = np.tile([5.0, 6.0, 7.0, 8.0], (100, 1))  # the shared rosbag2 sample's /pose
    with pytest.raises(IngestError, match=r"quaternion is not unit .*norm 13.19.* in 100 of 100"):
        screen_samples(t_ns, q, where="bag: /pose", signal="attitude", stream="/pose",
                       fields=("w", "x", "y", "z"), quaternion=True, csv_layout=False,
                       origin_ns=0)  # fmt: skip


def test_invalid_samples_up_to_ten_percent_are_repaired_beyond_it_refused():
    t_ns = np.arange(100, dtype=np.int64) * 10_000_000
    values = np.ones((100, 3))
    values[:10, 0] = np.nan
    kept = screen_samples(t_ns, values, where="w", signal="position", stream="s",
                          fields=("x", "y", "z"), quaternion=False, csv_layout=True,
                          origin_ns=0)  # fmt: skip
    assert len(kept.t_ns) == 90 and kept.repairs[0].samples == 10
    values[10, 0] = np.inf
    with pytest.raises(IngestError, match="x empty or NaN at sample 0 .* in 11 of 100"):
        screen_samples(t_ns, values, where="w", signal="position", stream="s",
                       fields=("x", "y", "z"), quaternion=False, csv_layout=True,
                       origin_ns=0)  # fmt: skip


def test_screening_never_modifies_its_input():
    t_ns = np.arange(100, dtype=np.int64) * 10
    t_ns[50] = t_ns[49]
    q = np.tile([1.0, 0.0, 0.0, 0.0], (100, 1))
    q[0, 0], q[99, 0] = 0.985, 0.5
    before = q.copy(), t_ns.copy()
    screen_samples(t_ns, q, where="w", signal="attitude", stream="s", fields=tuple("wxyz"),
                   quaternion=True, csv_layout=False, origin_ns=0,
                   window_ns=(None, None))  # fmt: skip
    np.testing.assert_array_equal(q, before[0])
    np.testing.assert_array_equal(t_ns, before[1])


POSE_MAPPING = """
name = "rosbag2_pose"
formats = ["db3"]
world = "enu"
body = "flu"

[[position]]
stream = "/pose"
fields = ["pose.position.x", "pose.position.y", "pose.position.z"]
unit = "m"

[[attitude]]
stream = "/pose"
fields = ["pose.orientation.w", "pose.orientation.x", "pose.orientation.y",
          "pose.orientation.z"]
"""


def test_the_shared_rosbag2_bag_with_norm_13_quaternions_is_still_refused(tmp_path):
    mapping = tmp_path / "pose.toml"
    mapping.write_text(POSE_MAPPING)
    with pytest.raises(IngestError, match=r"/pose .*quaternion is not unit.*norm 13.19"):
        ingest_log(real_log("ros2/rosbag2_test"), IngestOptions(mapping=mapping))


@pytest.fixture(scope="module")
def pwm_bag(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("pwm") / "pwm.bag"
    return _simulate(path, Defects(pwm_range_us=(780.0, 1390.0), zero_imu_acc=True), fmt="bag")


def test_pwm_outside_the_nominal_range_is_estimated_warned_and_barely_saturated(pwm_bag):
    result = ingest_log(pwm_bag, IngestOptions(**FAST))
    ds = result.datasets[0]
    controls = ds.meta.controls
    assert controls.range == [[1000.0, 2000.0]] * 4  # models keep the declared range
    assert controls.range_estimated and controls.range_in_use == [[780.0, 1390.0]] * 4
    assert any("span 780-1390" in w and "range in use" in w for w in result.summary.warnings)
    assert ds.meta.saturated_samples <= 0.05 * ds.n_samples  # all of them before


def test_an_all_zero_imu_specific_force_is_left_out_with_a_finding(pwm_bag):
    result = ingest_log(pwm_bag, IngestOptions(**FAST))
    ds = result.datasets[0]
    assert not {"acc_x", "acc_y", "acc_z"} & set(ds.frame.columns)
    (finding,) = [f for f in ds.meta.findings if f["problem"] == "constant"]
    assert finding["signal"] == "specific_force" and "/mavros/imu/data" in finding["message"]
    assert any("never changes; left out" in w for w in result.summary.warnings)


def test_a_constant_scalar_or_a_moving_vector_is_kept(tmp_path):
    path = _simulate(tmp_path / "plain.csv", Defects())
    ds = ingest_log(path, IngestOptions(**FAST)).datasets[0]
    assert {"acc_x", "acc_y", "acc_z"} <= set(ds.frame.columns)
    assert not [f for f in ds.meta.findings if f["problem"] == "constant"]
