"""Running a pipeline: every stage end to end, its outputs, failures, the CLI's exit code."""

from __future__ import annotations

import json

import pytest
from pipeline_helpers import SMALL, copy_fixtures, write_pipeline
from pipeline_helpers import small_run as _small_run

from sysid.batch import CACHE_FILE, read_results, run_pipeline
from sysid.sim.fixtures import FIXTURES_DIR


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    return _small_run(tmp_path_factory)


def test_pipeline_runs_every_stage_and_writes_every_output(small_run):
    path, result, _, events = small_run
    assert result.ok, result.failures
    out = path.parent / "out"
    assert result.output == out
    assert sorted(p.name for p in (out / "data" / "vehicle=generic_x").iterdir()) == [
        "flight=circle",
        "flight=sine_xy_mavros",
        "flight=waypoints_mavros",
    ]
    for family in ("linear", "greybox"):
        assert (out / "models" / family / "model.json").is_file()
    assert result.report_path == out / "report.html"
    assert "small batch" in result.report_path.read_text()
    assert (out / CACHE_FILE).is_file()

    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["groups"]["generic_x"]["train"] == ["circle", "sine_xy_mavros"]
    assert metrics["groups"]["generic_x"]["val"] == ["waypoints_mavros"]
    assert set(metrics["logs"]) == {"circle", "sine_xy_mavros", "waypoints_mavros"}

    table = read_results(out / "results").to_pandas()
    assert len(table) == 3 * 4  # three logs x (linear, greybox, naive-cv, naive-ca)
    assert set(table["model"]) == {"linear", "greybox", "naive-cv", "naive-ca"}
    assert (table["status"] == "ok").all()
    row = table[(table.flight == "waypoints_mavros") & (table.model == "greybox")].iloc[0]
    assert row["role"] == "val"
    assert row["tag_trajectory"] == "waypoints"
    assert row["tag_topics"] == "mavros"
    assert row["rmse_accel"] > 0
    assert 0 < row["pos_err_m_100ms"] <= row["pos_err_m_1000ms"]
    assert row["duration_s"] > 1
    circle = table[table.flight == "circle"].iloc[0]
    assert circle["tag_source"] == "csv"

    assert {e.stage for e in events} == {"workers", "ingest", "fit", "validate", "report"}
    assert events[0] == ("workers", "local processes", "info", 2, 2, {"workers": 2})
    last = [e for e in events if e.stage == "ingest"][-1]
    assert (last.done, last.total) == (3, 3)


def test_failing_log_is_reported_and_the_batch_finishes_the_others(tmp_path):
    logs = copy_fixtures(tmp_path / "logs", SMALL[:2])
    data = (FIXTURES_DIR / "waypoints_mavros.mcap").read_bytes()
    (logs / "broken_mavros.mcap").write_bytes(data[: len(data) // 3] + b"\x00garbage" * 64)
    path = write_pipeline(tmp_path)
    path.write_text(path.read_text().replace("waypoints_mavros", "broken_mavros"))
    result = run_pipeline(path, workers=2)

    assert not result.ok
    assert list(result.failures) == ["ingest:broken_mavros"]
    assert result.status("fit") == {
        "fit:generic_x/linear": "ran",
        "fit:generic_x/greybox": "ran",
    }
    assert result.status("validate") == {
        "validate:circle": "ran",
        "validate:sine_xy_mavros": "ran",
        "compare:generic_x": "ran",
    }
    table = read_results(result.results_path).to_pandas()
    broken = table[table.flight == "broken_mavros"]
    assert len(broken) == 1
    assert broken.iloc[0]["status"] == "failed"
    assert broken.iloc[0]["error"].startswith("ingest: ")
    assert (table[table.flight != "broken_mavros"]["status"] == "ok").all()
    report = result.report_path.read_text()
    assert "broken_mavros" in report and "ingest:broken_mavros" in report


def test_batch_command_exits_1_when_a_log_fails(tmp_path, capsys):
    from sysid.cli import main

    logs = copy_fixtures(tmp_path / "logs", SMALL[:2])
    (logs / "broken_mavros.mcap").write_bytes(b"\x89MCAP0\r\n" + b"garbage" * 64)
    path = write_pipeline(tmp_path)
    path.write_text(path.read_text().replace("waypoints_mavros", "broken_mavros"))
    assert main(["batch", str(path), "--workers", "1"]) == 1
    assert "broken_mavros" in capsys.readouterr().err
