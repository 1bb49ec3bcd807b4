"""The batch's typed records: task outcomes cross processes, metrics.json round-trips."""

from __future__ import annotations

import pickle

from sysid.batch import BatchMetrics, IngestedLog, TaskOutcome
from sysid.batch.executors import guarded


def _fails() -> None:
    raise ValueError("no such log")


def test_a_task_outcome_pickles_and_round_trips_through_json():
    ok = guarded(sorted, [3, 1, 2])
    assert ok.ok and ok.value == [1, 2, 3] and ok.seconds >= 0
    failed = guarded(_fails)
    assert not failed.ok and failed.error == "ValueError: no such log" and failed.traceback
    for outcome in (ok, failed):
        assert pickle.loads(pickle.dumps(outcome)) == outcome
        assert TaskOutcome.from_json(outcome.to_json()) == outcome
    assert set(ok.to_json()) == {"ok", "value", "seconds"}
    assert set(failed.to_json()) == {"ok", "error", "traceback", "seconds"}


def test_the_ingest_task_result_round_trips():
    record = {
        "files": ["data/a.parquet"], "flight": "a", "vehicle": "generic_x",
        "control_kind": "motors", "format": "csv", "profile": "canonical",
        "warnings": [], "meta": {"flight": "a"}, "conditions": {"segments": 1},
    }  # fmt: skip
    info = IngestedLog.from_json(record)
    assert info.vehicle == "generic_x" and info.files == ["data/a.parquet"]
    assert info.to_json() == record


def test_batch_metrics_write_the_file_layout_key_for_key_and_in_order():
    record = {
        "pipeline": "p",
        "file": "p.toml",
        "sysid_version": "0.1.0",
        "validate": {"horizon_s": 1.0},
        "groups": {
            "g": {
                "models_dir": "models",
                "train": ["a"],
                "val": ["b"],
                "test": [],
                "evaluated_on": "held-out",
                "fit": {"linear": {"status": "failed", "error": "boom"}},
                "comparison": None,
                "comparison_files": [],
                "comparison_excluded": [],
                "conditions": {
                    "calm": {
                        "wind_speed_m_s": 0.0,
                        "flights": ["b"],
                        "roles": ["val"],
                        "unseen": False,
                        "comparison": {"models": {}},
                    }
                },
            }
        },
        "logs": {
            "a": {
                "path": "a.csv",
                "files": [],
                "group": "g",
                "role": "train",
                "tags": {},
                "format": "csv",
                "profile": "canonical",
                "conditions": {},
                "status": "skipped",
                "error": "not validated",
                "metrics": None,
            }
        },
        "failures": {"fit:g/linear": "boom"},
        "warnings": ["w"],
    }
    again = BatchMetrics.from_json(record).to_json()
    assert again == record
    assert list(again) == list(record)
    assert list(again["groups"]["g"]) == list(record["groups"]["g"])
