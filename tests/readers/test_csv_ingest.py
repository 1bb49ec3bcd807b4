from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from conftest import analytic_flight
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from sysid.cli import main
from sysid.dataset import read_datasets
from sysid.errors import IngestError, ProfileError, SysidError
from sysid.frames import BODY_TO_FRD, WORLD_TO_NED
from sysid.ingest import IngestOptions, ingest_log
from sysid.readers.csv import read_csv_log

CANONICAL = ["t", "x", "y", "z", "vx", "vy", "vz", "qw", "qx", "qy", "qz", "wx", "wy", "wz",
             "m1", "m2", "m3", "m4", "vbat"]  # fmt: skip


def canonical_csv(path, duration_s=6.0, rate_hz=100.0, mangle=None):
    t = np.arange(int(duration_s * rate_hz) + 1) / rate_hz
    frame = pd.DataFrame(analytic_flight(t))[CANONICAL]
    if mangle is not None:
        frame = mangle(frame)
    frame.to_csv(path, index=False)
    return frame


def test_canonical_csv_needs_no_profile_and_round_trips_states(tmp_path):
    truth = canonical_csv(tmp_path / "flight.csv")
    result = ingest_log(tmp_path / "flight.csv", IngestOptions(deriv="central", keep_ground=True))
    assert result.summary.profile == "canonical"
    ds = result.datasets[0]
    assert ds.control_kind == "motors"
    assert ds.n_samples == len(truth)
    for column in ("x", "vy", "qz", "wx", "m3", "vbat"):
        np.testing.assert_allclose(ds.frame[column], truth[column], atol=1e-9)
    assert ds.meta.source.sha256
    assert ds.meta.derivative_method == "central"


LAB_MAPPING = """
name = "other_lab"
formats = ["csv"]
world = "enu"
body = "flu"

[time]
column = "stamp_ms"
unit = "ms"

[[position]]
fields = ["pos_e", "pos_n", "pos_u"]
unit = "mm"

[[attitude]]
euler = true
fields = ["roll_deg", "pitch_deg", "yaw_deg"]
unit = "deg"

[[body_rates]]
fields = ["gyro_x", "gyro_y", "gyro_z"]
unit = "deg/s"

[[controls]]
kind = "motors"
fields = ["esc1", "esc2", "esc3", "esc4"]
range = [1000, 2000]
unit = "pwm"

[[extra.vbat]]
fields = ["battery_mv"]
unit = "mV"
"""


def other_lab_csv(path, t):
    """A flight from another lab: ENU world, FLU body, mm, degrees, ms stamps, own names."""
    truth = analytic_flight(t)
    c, d = WORLD_TO_NED["enu"], BODY_TO_FRD["flu"]
    pos = np.column_stack([truth["x"], truth["y"], truth["z"]]) @ c  # NED -> ENU (c is symmetric)
    q = np.column_stack([truth[k] for k in ("qw", "qx", "qy", "qz")])
    r = (
        Rotation.from_matrix(c).inv()
        * Rotation.from_quat(q, scalar_first=True)
        * (Rotation.from_matrix(d))
    )
    ypr = r.as_euler("ZYX", degrees=True)
    rates = np.column_stack([truth["wx"], truth["wy"], truth["wz"]]) @ d
    frame = pd.DataFrame(
        {
            "stamp_ms": 1000.0 * t + 5.0e5,
            "pos_e": 1000 * pos[:, 0], "pos_n": 1000 * pos[:, 1], "pos_u": 1000 * pos[:, 2],
            "roll_deg": ypr[:, 2], "pitch_deg": ypr[:, 1], "yaw_deg": ypr[:, 0],
            "gyro_x": np.degrees(rates[:, 0]), "gyro_y": np.degrees(rates[:, 1]),
            "gyro_z": np.degrees(rates[:, 2]),
            "battery_mv": 1000 * truth["vbat"],
            **{f"esc{k}": 1000 + 1000 * truth[f"m{k}"] for k in range(1, 5)},
        }
    )  # fmt: skip
    frame.to_csv(path, index=False)
    return truth


def test_a_gzip_compressed_csv_ingests_like_the_plain_file_under_the_same_flight_name(tmp_path):
    truth = canonical_csv(tmp_path / "flight.csv")
    truth.to_csv(tmp_path / "packed.csv.gz", index=False)
    options = IngestOptions(deriv="central", keep_ground=True)
    plain = ingest_log(tmp_path / "flight.csv", options).datasets[0]
    packed = ingest_log(tmp_path / "packed.csv.gz", options).datasets[0]
    assert packed.meta.flight == "packed"  # both suffixes dropped
    assert packed.meta.format == "csv"
    np.testing.assert_array_equal(packed.frame.to_numpy(), plain.frame.to_numpy())


def test_a_corrupt_gzip_csv_is_a_clear_error(tmp_path):
    (tmp_path / "bad.csv.gz").write_bytes(b"not gzip at all")
    with pytest.raises(IngestError, match="bad.csv.gz: not a readable CSV file"):
        ingest_log(tmp_path / "bad.csv.gz")


def test_a_csv_from_another_lab_ingests_with_a_readme_style_mapping(tmp_path):
    t = np.arange(0, 8.0, 0.01)
    truth = other_lab_csv(tmp_path / "lab.csv", t)
    (tmp_path / "lab.toml").write_text(LAB_MAPPING)
    mapping, out = str(tmp_path / "lab.toml"), str(tmp_path / "lab.parquet")
    code = main(["ingest", str(tmp_path / "lab.csv"), "--mapping", mapping, "--keep-ground",
                 "--deriv", "fd", "-o", out])  # fmt: skip
    assert code == 0
    ds = read_datasets(tmp_path / "lab.parquet")[0]
    n = ds.n_samples
    for column in ("x", "y", "z", "roll", "pitch", "yaw", "wx", "wy", "wz", "vbat"):
        np.testing.assert_allclose(ds.frame[column], truth[column][:n], atol=1e-6, err_msg=column)
    # Velocity was not logged: it comes from differences of position, and the summary says so.
    np.testing.assert_allclose(ds.frame["vx"][5:-5], truth["vx"][5 : n - 5], atol=2e-3)
    assert any("velocity from central differences" in d for d in ds.meta.derived)
    assert ds.meta.controls.range == [[1000.0, 2000.0]] * 4


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("", "empty file"),
        ("t,x,y\n", "no samples|no position|no built-in"),
        ("t,x,y,z,qw,qx,qy,qz\n0,1,2,3,1,0,0,0\n0.01,1,2", "position|sample"),
    ],
)
def test_empty_or_truncated_csv_is_a_clear_error(tmp_path, content, message):
    path = tmp_path / "bad.csv"
    path.write_text(content)
    with pytest.raises(IngestError, match=message):
        ingest_log(path)


def test_missing_required_column_names_the_column_and_what_the_log_has(tmp_path):
    canonical_csv(tmp_path / "f.csv", mangle=lambda f: f.drop(columns=["qx"]))
    with pytest.raises(
        IngestError,
        match=r"no attitude .*missing column\(s\) qx or roll, pitch, yaw\. The log has: t, x, y",
    ):
        ingest_log(tmp_path / "f.csv", IngestOptions(profile="canonical"))


def test_unknown_profile_lists_the_built_in_ones(tmp_path):
    canonical_csv(tmp_path / "f.csv")
    with pytest.raises(ProfileError, match="unknown profile 'px5'.*nanobench"):
        ingest_log(tmp_path / "f.csv", IngestOptions(profile="px5"))


def test_time_going_backwards_in_most_samples_is_refused_with_the_sample(tmp_path):
    def rewind(frame):
        t = frame["t"].to_numpy().copy()
        t[100:] -= 5.0  # a clock reset: most of the last 501 samples go back
        return frame.assign(t=t)

    canonical_csv(tmp_path / "f.csv", mangle=rewind)
    with pytest.raises(IngestError, match=r"time goes backwards at sample 100 .* in 4\d\d of 601"):
        ingest_log(tmp_path / "f.csv")


def test_time_repeating_in_most_samples_is_refused(tmp_path):
    canonical_csv(tmp_path / "f.csv", mangle=lambda f: f.assign(t=(f["t"] // 0.02) * 0.02))
    with pytest.raises(IngestError, match="time repeats"):
        ingest_log(tmp_path / "f.csv")


def test_a_nan_run_inside_one_column_of_a_signal_is_refused(tmp_path):
    canonical_csv(tmp_path / "f.csv", mangle=lambda f: f.assign(y=f["y"].where(f.index < 200)))
    with pytest.raises(IngestError, match=r"column\(s\) x, y, z: y empty or NaN at sample 200"):
        ingest_log(tmp_path / "f.csv")


def test_a_sensor_that_stops_reporting_splits_the_log_into_segments(tmp_path):
    def drop(frame):
        cols = ["x", "y", "z", "vx", "vy", "vz"]
        frame.loc[(frame.t > 2.0) & (frame.t < 3.0), cols] = np.nan
        return frame

    canonical_csv(tmp_path / "f.csv", mangle=drop)
    result = ingest_log(tmp_path / "f.csv", IngestOptions(deriv="central", keep_ground=True))
    assert [d.meta.segment for d in result.datasets] == [0, 1]
    assert result.datasets[0].frame["t"].iloc[-1] <= 2.0 + 1e-9
    assert result.datasets[1].frame["t"].iloc[0] >= 3.0 - 1e-9
    assert any(s.gaps_s for s in result.summary.streams)


def test_non_unit_quaternion_in_the_log_is_refused(tmp_path):
    canonical_csv(tmp_path / "f.csv", mangle=lambda f: f.assign(qw=f["qw"] * 3))
    with pytest.raises(IngestError, match="quaternion is not unit"):
        ingest_log(tmp_path / "f.csv")


def test_failed_ingest_writes_nothing_and_leaves_the_input_alone(tmp_path):
    canonical_csv(tmp_path / "good.csv")
    canonical_csv(tmp_path / "bad.csv", mangle=lambda f: f.assign(qw=f["qw"] * 3))
    before = (tmp_path / "bad.csv").read_bytes()
    code = main(["ingest", str(tmp_path / "good.csv"), str(tmp_path / "bad.csv"),
                 "--keep-ground", "-o", str(tmp_path / "out")])  # fmt: skip
    assert code == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.csv", "good.csv"]
    assert (tmp_path / "bad.csv").read_bytes() == before


def test_cli_exit_codes_are_0_1_2(tmp_path, capsys):
    canonical_csv(tmp_path / "f.csv")
    assert main(["ingest", str(tmp_path / "f.csv"), "--keep-ground", "-o",
                 str(tmp_path / "f.parquet")]) == 0  # fmt: skip
    assert main(["ingest", str(tmp_path / "nope.csv"), "-o", str(tmp_path / "x.parquet")]) == 1
    assert "nope.csv: no such file" in capsys.readouterr().err
    assert main(["ingest", "--no-such-option"]) == 2
    assert main(["inspect", str(tmp_path / "f.csv")]) == 0
    assert "--profile auto would use canonical" in capsys.readouterr().out


def test_reader_parses_only_the_columns_asked_for(tmp_path):
    canonical_csv(tmp_path / "f.csv")
    raw = read_csv_log(tmp_path / "f.csv", columns=["x", "y"])
    assert sorted(raw.streams["csv"].fields) == ["x", "y"]
    assert raw.streams["csv"].t_ns[1] == 10_000_000


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_mangled_csv_files_raise_only_sysid_errors(tmp_path, data):
    lines = ["t,x,y,z,vx,vy,vz,qw,qx,qy,qz,wx,wy,wz,m1,m2,m3,m4"]
    rng = np.random.default_rng(data.draw(st.integers(0, 2**16)))
    for i in range(data.draw(st.integers(0, 40))):
        row = [f"{i * 0.01:.2f}"] + [f"{v:.3f}" for v in rng.normal(size=17)]
        lines.append(",".join(row))
    text = "\n".join(lines)
    mangle = data.draw(st.sampled_from(["truncate", "garbage", "bytes", "dropcols", "none"]))
    if mangle == "truncate":
        text = text[: data.draw(st.integers(0, len(text)))]
    elif mangle == "garbage":
        pos = data.draw(st.integers(0, len(text)))
        text = text[:pos] + data.draw(st.text(max_size=30)) + text[pos:]
    elif mangle == "dropcols":
        text = "\n".join(",".join(line.split(",")[:-5]) for line in text.split("\n"))
    path = tmp_path / "fuzz.csv"
    if mangle == "bytes":
        path.write_bytes(data.draw(st.binary(max_size=200)))
    else:
        path.write_text(text)
    try:
        ingest_log(path, IngestOptions(deriv="central", keep_ground=True))
    except SysidError:
        pass


@pytest.mark.parametrize("suffix", [".csv", ".csv.gz"])
def test_a_csv_cut_mid_row_loses_that_row_with_a_warning_naming_the_file_and_line(tmp_path, suffix):
    import gzip

    whole = tmp_path / "whole.csv"
    canonical_csv(whole)
    text = whole.read_text()
    last = text.rstrip("\n").rpartition("\n")[2]
    cut = text.rstrip("\n")[: -len(last) // 2]  # the last row up to its 9th field or so
    path = tmp_path / f"cut{suffix}"
    if suffix.endswith(".gz"):
        path.write_bytes(gzip.compress(cut.encode()))
    else:
        path.write_text(cut)
    lines = text.count("\n")  # the cut row is the file's last line
    raw = read_csv_log(path)
    assert len(raw.streams["csv"].t_ns) == lines - 2  # header and the cut row left out
    (warning,) = raw.warnings
    assert f"{path}: line {lines} has " in warning
    assert "cut short mid-row); dropped that row" in warning
    result = ingest_log(path, IngestOptions(deriv="central", keep_ground=True))
    assert warning in result.datasets[0].meta.warnings
    assert not any("quaternion" in w for w in result.datasets[0].meta.warnings)


def test_a_whole_csv_gets_no_cut_row_warning_even_without_a_final_newline(tmp_path):
    path = tmp_path / "flight.csv"
    frame = canonical_csv(path)
    path.write_text(path.read_text().rstrip("\n"))
    raw = read_csv_log(path)
    assert raw.warnings == [] and len(raw.streams["csv"].t_ns) == len(frame)
