from __future__ import annotations

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from conftest import flight_dataset

from sysid.dataset import FlightDataset, read_datasets, write_datasets
from sysid.errors import SchemaError


def test_parquet_round_trip_is_exact_with_metadata(tmp_path):
    ds = flight_dataset(findings=[{"check": "x", "factor": 1.5}], source={"sha256": "ab"})
    ds.frame["saturated"] = np.arange(len(ds.frame)) % 7 == 0
    path = ds.write_parquet(tmp_path / "flight.parquet")
    back = FlightDataset.read_parquet(path)
    pd.testing.assert_frame_equal(back.frame, ds.frame, check_exact=True)
    assert back.meta == ds.meta


def test_folder_of_segments_round_trips_each_segment_on_its_own(tmp_path):
    a = flight_dataset(segment=0)
    b = flight_dataset(duration_s=4.0, segment=1)
    written = write_datasets([a, b], tmp_path / "out")
    assert [p.relative_to(tmp_path / "out").as_posix() for p in written] == [
        "vehicle=generic_x/flight=analytic/segment=0/part-0.parquet",
        "vehicle=generic_x/flight=analytic/segment=1/part-0.parquet",
    ]
    alone = FlightDataset.read_parquet(written[1])
    pd.testing.assert_frame_equal(alone.frame, b.frame, check_exact=True)
    assert alone.meta == b.meta
    both = read_datasets(tmp_path / "out")
    assert [d.n_samples for d in both] == [a.n_samples, b.n_samples]


def test_single_file_output_refuses_several_segments(tmp_path):
    a, b = flight_dataset(segment=0), flight_dataset(segment=1)
    with pytest.raises(SchemaError, match="give a folder"):
        write_datasets([a, b], tmp_path / "one.parquet")
    assert not list(tmp_path.iterdir())


def test_writing_into_an_existing_folder_adds_partitions(tmp_path):
    write_datasets([flight_dataset(flight="a")], tmp_path / "out")
    write_datasets([flight_dataset(flight="b")], tmp_path / "out")
    assert len(read_datasets(tmp_path / "out")) == 2
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


@pytest.mark.parametrize(
    ("mangle", "message"),
    [
        (lambda f: f.drop(columns=["vx"]), "missing column.*vx"),
        (lambda f: f.drop(columns=["m3"]), "missing column.*m3"),
        (lambda f: f.assign(t=f["t"] ** 1.01), "not uniform"),
        (lambda f: f.assign(t=f["t"][::-1].to_numpy()), "backwards or repeats"),
        (
            lambda f: f.assign(x=np.where(f.index == 5, np.nan, f["x"])),
            "'x' is not finite at row 5",
        ),
        (lambda f: f.assign(qw=f["qw"] * 1.1), "not unit"),
        (lambda f: f.iloc[:1], "at least 2"),
    ],
)
@pytest.mark.parametrize("build", [FlightDataset, lambda f, m: FlightDataset.from_columns(
    {c: f[c].to_numpy() for c in f.columns}, m)], ids=["frame", "columns"])  # fmt: skip
def test_dataset_validation_names_the_column_and_the_fix(mangle, message, build):
    good = flight_dataset()
    with pytest.raises(SchemaError, match=message):
        build(mangle(good.frame), good.meta)


def test_a_dataset_from_numpy_columns_equals_one_from_their_dataframe():
    good = flight_dataset()
    frame = good.frame.assign(saturated=np.arange(len(good.frame)) % 5 == 0)
    columns = {c: frame[c].to_numpy() for c in frame.columns}
    built = FlightDataset.from_columns(columns, {"controls": good.meta.controls})
    expected = FlightDataset(frame, {"controls": good.meta.controls})
    pd.testing.assert_frame_equal(built.frame, expected.frame, check_exact=True)
    assert built.meta == expected.meta


def test_motor_columns_must_follow_the_m1_to_mn_convention():
    good = flight_dataset()
    meta = good.meta.replace(controls={"kind": "motors", "columns": ["m2", "m1"]})
    with pytest.raises(SchemaError, match="m1 .. mN"):
        FlightDataset(good.frame, meta)


def test_reading_a_parquet_file_not_written_by_sysid_says_so(tmp_path):
    pq.write_table(pa.table({"a": [1.0]}), tmp_path / "other.parquet")
    with pytest.raises(SchemaError, match="no sysid metadata"):
        FlightDataset.read_parquet(tmp_path / "other.parquet")
    (tmp_path / "junk.parquet").write_bytes(b"not parquet")
    with pytest.raises(SchemaError, match="not a readable Parquet"):
        FlightDataset.read_parquet(tmp_path / "junk.parquet")


def test_dataset_views_have_documented_shapes():
    ds = flight_dataset(duration_s=2.0)
    assert ds.states().shape == (201, 12)
    assert ds.controls().shape == (201, 4)
    assert ds.dt_s == pytest.approx(0.01)
    with pytest.raises(SchemaError, match="no derivative targets"):
        ds.derivatives()
