"""The typed dataset metadata: documented keys as properties, unknown keys kept."""

from __future__ import annotations

import copy
import json

import numpy as np
import pandas as pd

from sysid.dataset import STATE_COLUMNS, FlightDataset
from sysid.dataset_meta import SCHEMA_VERSION, ControlsMeta, DatasetMeta


def _frame(n: int = 5) -> pd.DataFrame:
    frame = pd.DataFrame({"t": np.arange(n) * 0.01})
    for name in STATE_COLUMNS:
        frame[name] = 0.0
    frame["qw"], frame["qx"], frame["qy"], frame["qz"] = 1.0, 0.0, 0.0, 0.0
    return frame


def test_properties_give_the_documented_defaults_of_an_empty_record():
    meta = DatasetMeta()
    assert (meta.flight, meta.segment, meta.vehicle, meta.label) == (
        "flight",
        0,
        "unknown",
        "dataset",
    )
    assert meta.controls == ControlsMeta()
    assert meta.derivative_method is None and meta.rate_hz is None
    assert meta.schema_version == SCHEMA_VERSION
    assert meta.source.path is None and meta.findings == [] and meta.saturated_samples == 0


def test_properties_read_the_record_it_holds():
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


def test_a_dataset_built_from_a_plain_dict_gets_the_typed_record_and_keeps_unknown_keys(tmp_path):
    record = {"flight": "f", "made_by_a_later_sysid": {"x": 1}}
    ds = FlightDataset(_frame(), record)
    assert isinstance(ds.meta, DatasetMeta)
    assert ds.meta["made_by_a_later_sysid"] == {"x": 1}
    back = FlightDataset.read_parquet(ds.write_parquet(tmp_path / "f.parquet"))
    assert isinstance(back.meta, DatasetMeta)
    assert dict(back.meta) == json.loads(json.dumps(dict(ds.meta)))


def test_the_record_deep_copies_as_a_typed_record():
    meta = DatasetMeta(controls={"kind": "none", "columns": []})
    clone = copy.deepcopy(meta)
    clone["controls"]["kind"] = "motors"
    assert isinstance(clone, DatasetMeta) and meta.controls.kind == "none"
