"""The typed dataset metadata: a frozen record of the documented keys, unknown keys kept."""

from __future__ import annotations

import dataclasses
import json
import pickle

import numpy as np
import pandas as pd
import pytest

from sysid.dataset import METADATA_KEY, STATE_COLUMNS, FlightDataset
from sysid.dataset_meta import (
    SCHEMA_VERSION,
    ControlsMeta,
    DatasetMeta,
    ExcitationMeta,
    RepairMeta,
    SourceMeta,
)

# The form ingest writes (keys and value forms of a fresh dataset, shortened).
INGESTED = {
    "schema_version": 1,
    "source": {"path": "logs/circle.csv", "sha256": "ab" * 32, "format": "csv"},
    "format": "csv",
    "profile": "csv",
    "vehicle": "generic_x",
    "vehicle_params": {"name": "generic_x", "mass_kg": 1.5},
    "flight": "circle",
    "segment": 0,
    "controls": {
        "kind": "motors",
        "columns": ["m1", "m2"],
        "unit": "normalised",
        "range": [[0.0, 1.0], [0.0, 1.0]],
        "streams": ["csv"],
        "range_in_use": [[0.0, 1.0], [0.0, 1.0]],
        "range_estimated": False,
    },
    "rate_hz": 100.0,
    "streams": [{"stream": "csv", "group": "position", "count": 10, "gaps_s": []}],
    "gaps": [],
    "clock_offsets_s": {},
    "clock_offsets_applied": False,
    "findings": [],
    "derived": ["velocity from central differences of position"],
    "derivative": {"method": "central"},
    "warnings": ["a warning"],
    "repairs": [
        {
            "signal": "attitude",
            "stream": "csv",
            "fields": ["qw", "qx", "qy", "qz"],
            "problem": "quaternion not unit",
            "action": "normalised",
            "samples": 2,
            "of": 100,
            "times_s": [1.0, 1.01],
            "first_s": 1.0,
            "last_s": 1.01,
        }
    ],
    "saturated_samples": 3,
    "tags": {"condition": "windy"},
    "excitation": {
        "method": "eschmann2024-window-regressor",
        "regressor": "thrust and moments",
        "axes": ["thrust"],
        "window_s": 2.0,
        "step_s": 0.5,
        "floor": 0.02,
        "fraction_of_best": 0.25,
        "thresholds": {"thrust": 0.1},
        "t_start_s": [0.0, 0.5],
        "scores": {"thrust": [0.2, None]},
        "singular_values": [[1.0], [0.5]],
        "condition_number": [1.0, None],
        "summary": {"thrust": {"excited_fraction": 0.5}},
    },
    "selection": {"mode": "all", "kept_s": [[0.0, 1.0]], "segment_s": [0.0, 1.0]},
    "flight_index": 0,
    "takeoff_index": None,
    "takeoff_s": None,
    "airborne": {"source": "estimate", "reason": "no landed state"},
}


def _frame(n: int = 5) -> pd.DataFrame:
    frame = pd.DataFrame({"t": np.arange(n) * 0.01})
    for name in STATE_COLUMNS:
        frame[name] = 0.0
    frame["qw"], frame["qx"], frame["qy"], frame["qz"] = 1.0, 0.0, 0.0, 0.0
    return frame


def test_the_record_is_no_dict_and_has_no_dict_access():
    meta = DatasetMeta.from_json(INGESTED)
    assert not isinstance(meta, dict)
    assert not hasattr(meta, "get") and not hasattr(meta, "__getitem__")
    assert dataclasses.is_dataclass(meta)


def test_the_record_is_frozen():
    meta = DatasetMeta.from_json(INGESTED)
    with pytest.raises(dataclasses.FrozenInstanceError):
        meta.flight = "other"  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        meta.controls.kind = "none"  # type: ignore[misc]


def test_fields_give_the_documented_defaults_of_an_empty_record():
    meta = DatasetMeta()
    assert (meta.flight, meta.segment, meta.vehicle, meta.label) == (
        "flight",
        0,
        "unknown",
        "dataset",
    )
    assert meta.controls == ControlsMeta(kind="none", columns=())
    assert meta.derivative_method is None and meta.rate_hz is None
    assert meta.schema_version == SCHEMA_VERSION
    assert meta.source.path is None and meta.findings == () and meta.saturated_samples == 0
    assert meta.selection == {"mode": "all"} and meta.excitation is None
    # what every dataset has always stored, even from an empty record
    assert meta.to_json() == {
        "schema_version": SCHEMA_VERSION,
        "controls": {"kind": "none", "columns": []},
    }


def test_fields_read_the_record_they_were_given_with_typed_sub_records():
    meta = DatasetMeta.from_json(INGESTED)
    assert meta.controls.kind == "motors" and meta.controls.columns == ("m1", "m2")
    assert meta.controls.range == [[0.0, 1.0], [0.0, 1.0]]
    assert meta.source == SourceMeta(path="logs/circle.csv", sha256="ab" * 32, format="csv")
    assert isinstance(meta.repairs[0], RepairMeta) and meta.repairs[0].samples == 2
    assert isinstance(meta.excitation, ExcitationMeta) and meta.excitation.axes == ("thrust",)
    assert meta.derivative_method == "central" and meta.condition == "windy"
    assert meta.label == "circle" and meta.takeoff_index is None and meta.flight_index == 0


def test_the_constructor_takes_json_values_for_sub_records():
    meta = DatasetMeta(
        flight="B2_circle",
        segment=2,
        rate_hz=100,
        controls={"kind": "motors", "columns": ["m1", "m2"], "unit": "pwm", "range": [0, 1]},
        derivative={"method": "savgol", "window_s": 0.11},
        source={"path": "a.csv", "sha256": "ab", "format": "csv"},
    )
    assert meta.controls.kind == "motors" and meta.controls.columns == ("m1", "m2")
    assert meta.derivative_method == "savgol" and meta.rate_hz == 100.0
    assert meta.source.format == "csv" and meta.segment == 2


def test_to_json_gives_back_exactly_the_stored_record_and_from_json_round_trips():
    meta = DatasetMeta.from_json(INGESTED)
    assert meta.to_json() == INGESTED
    assert DatasetMeta.from_json(meta.to_json()) == meta
    assert json.dumps(meta.to_json(), sort_keys=True) == json.dumps(INGESTED, sort_keys=True)
    assert pickle.loads(pickle.dumps(meta)) == meta


def test_to_json_is_a_copy_that_does_not_reach_into_the_record():
    meta = DatasetMeta.from_json(INGESTED)
    record = meta.to_json()
    record["controls"]["kind"] = "none"
    record["streams"][0]["stream"] = "changed"
    assert meta.controls.kind == "motors" and meta.streams[0]["stream"] == "csv"


def test_an_old_record_missing_optional_keys_loads_with_the_defaults_and_keeps_its_form():
    old = {"flight": "f", "segment": 1, "controls": {"kind": "none", "columns": []}}
    meta = DatasetMeta.from_json(old)
    assert meta.excitation is None and meta.selection == {"mode": "all"}
    assert meta.repairs == () and meta.tags == {} and meta.condition == "f"
    assert meta.takeoff_s is None and meta.airborne == {} and meta.vehicle == "unknown"
    # the missing keys stay missing (the schema version is added, as it always was)
    assert meta.to_json() == {**old, "schema_version": SCHEMA_VERSION}


def test_unknown_keys_are_kept_in_extra_and_written_back():
    meta = DatasetMeta.from_json({**INGESTED, "made_by_a_later_sysid": {"x": 1}})
    assert meta.extra == {"made_by_a_later_sysid": {"x": 1}}
    assert meta.to_json()["made_by_a_later_sysid"] == {"x": 1}
    controls = ControlsMeta.from_json({"kind": "motors", "columns": ["m1"], "deadband": 0.1})
    assert controls.extra == {"deadband": 0.1} and controls.to_json()["deadband"] == 0.1


def test_unknown_keys_survive_a_round_trip_through_parquet(tmp_path):
    record = {"flight": "f", "made_by_a_later_sysid": {"x": 1}}
    ds = FlightDataset(_frame(), record)
    assert isinstance(ds.meta, DatasetMeta) and ds.meta.extra == {"made_by_a_later_sysid": {"x": 1}}
    back = FlightDataset.read_parquet(ds.write_parquet(tmp_path / "f.parquet"))
    assert isinstance(back.meta, DatasetMeta)
    assert back.meta == ds.meta and back.meta.extra["made_by_a_later_sysid"] == {"x": 1}


def test_parquet_holds_the_json_of_the_record(tmp_path):
    no_controls = {"kind": "none", "columns": []}
    ds = FlightDataset(_frame(), DatasetMeta.from_json({**INGESTED, "controls": no_controls}))
    table = ds.to_table()
    stored = json.loads(table.schema.metadata[METADATA_KEY])
    assert stored == ds.meta.to_json()
    assert FlightDataset.from_table(table).meta == ds.meta


def test_replace_makes_a_changed_copy_that_holds_the_changed_keys():
    meta = DatasetMeta(flight="f")
    copy = meta.replace(defects={"gaps": 1}, sim_truth=None)
    assert meta.defects is None and copy.defects == {"gaps": 1}
    assert copy.to_json() == {**meta.to_json(), "defects": {"gaps": 1}, "sim_truth": None}
    changed = dataclasses.replace(meta, segment=3)
    assert changed.segment == 3 and changed.to_json()["segment"] == 3
    with pytest.raises(TypeError, match="no field nonsense.*extra"):
        meta.replace(nonsense=1)


def test_a_simulated_source_named_by_a_string_is_stored_as_the_string():
    meta = DatasetMeta.from_json({"source": "sysid.sim", "flight": "sim"})
    assert isinstance(meta.source, SourceMeta) and meta.source.path == "sysid.sim"
    assert meta.source.sha256 is None
    assert meta.to_json()["source"] == "sysid.sim"
    assert meta.replace(segment=1).to_json()["source"] == "sysid.sim"
