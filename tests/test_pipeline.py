"""Batch pipelines: the file format, a local run end to end, the cache, failures, Dask."""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import pytest

from sysid.errors import SysidError
from sysid.pipeline import (
    CACHE_FILE,
    PipelineError,
    ProgressEvent,
    load_pipeline,
    read_results,
    run_pipeline,
)
from sysid.sim.fixtures import FIXTURES_DIR

SMALL = ("circle.csv", "sine_xy_mavros.bag", "waypoints_mavros.mcap")


def copy_fixtures(folder: Path, names=SMALL) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for name in names:
        for src in (FIXTURES_DIR / name, FIXTURES_DIR / f"{name}.sim.json"):
            shutil.copy(src, folder / src.name)
    return folder


def write_pipeline(folder: Path, body: str | None = None, *, name: str = "small") -> Path:
    path = folder / f"{name}.toml"
    path.write_text(
        body
        or f"""
[pipeline]
name = "{name}"
output = "out"

[[logs]]
glob = "logs/*.csv"
tags = {{ source = "csv" }}

[[logs]]
glob = "logs/*_mavros.*"
tag_pattern = "(?P<trajectory>[a-z]+(?:_[a-z]+)?)_(?P<topics>mavros)"

[ingest]
deriv = "savgol"

[split]
train = ["circle", "sine_xy_mavros"]
val = ["waypoints_mavros"]

[models]
families = ["linear", "greybox"]

[validate]
horizon_s = 1.0
integrator = "euler"

[report]
title = "small batch"
"""
    )
    return path


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("batch")
    copy_fixtures(folder / "logs")
    path = write_pipeline(folder)
    events: list[ProgressEvent] = []
    first = run_pipeline(path, workers=2, progress=events.append)
    second = run_pipeline(path, workers=2)
    return path, first, second, events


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
    assert len(table) == 3 * 3  # three logs x (linear, greybox, naive-cv)
    assert set(table["model"]) == {"linear", "greybox", "naive-cv"}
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

    assert {e.stage for e in events} == {"ingest", "fit", "validate", "report"}
    last = [e for e in events if e.stage == "ingest"][-1]
    assert (last.done, last.total) == (3, 3)


def test_second_run_skips_every_unchanged_step(small_run):
    _, first, second, _ = small_run
    assert set(first.status().values()) == {"ran"}
    assert second.ok
    assert second.status().keys() == first.status().keys()
    assert set(second.status().values()) == {"cached"}


def test_changed_settings_rerun_only_the_steps_that_depend_on_them(tmp_path):
    copy_fixtures(tmp_path / "logs", SMALL[:2])
    text = write_pipeline(tmp_path).read_text()
    text = text.replace('val = ["waypoints_mavros"]\n', "").replace(
        '"linear", "greybox"', '"linear"'
    )
    path = tmp_path / "two.toml"
    path.write_text(text)
    assert run_pipeline(path, workers=1).ok
    path.write_text(text.replace("horizon_s = 1.0", "horizon_s = 0.5"))
    again = run_pipeline(path, workers=1)
    assert again.ok
    assert set(again.status("ingest").values()) == {"cached"}
    assert set(again.status("fit").values()) == {"cached"}
    assert set(again.status("validate").values()) == {"ran"}
    assert again.status("report") == {"report": "ran"}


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


def test_unknown_key_is_an_error_naming_it_and_the_allowed_keys(tmp_path):
    copy_fixtures(tmp_path / "logs")
    path = write_pipeline(tmp_path)
    text = path.read_text()
    path.write_text(text.replace("horizon_s = 1.0", "horizon_s = 1.0\nhorizon = 2"))
    with pytest.raises(SysidError, match=r"unknown key 'horizon' in \[validate\]; allowed .*"):
        load_pipeline(path)
    path.write_text(text.replace('deriv = "savgol"', 'deriv = "savgol"\nrate = 50'))
    with pytest.raises(PipelineError, match=r"'rate' in \[ingest\].*rate_hz"):
        load_pipeline(path)
    path.write_text(
        text.replace('tags = { source = "csv" }', 'tags = { source = "csv" }\npath = "x"')
    )
    with pytest.raises(PipelineError, match=r"'path' in \[\[logs\]\] #1; allowed keys are glob"):
        load_pipeline(path)
    path.write_text(text + "\n[models.params.linear]\ndarg = true\n")
    with pytest.raises(PipelineError, match=r"'darg' in \[models.params.linear\].*drag"):
        load_pipeline(path)
    path.write_text("[pipelines]\nname = 'x'\n" + text)
    with pytest.raises(PipelineError, match=r"'pipelines' in the top level"):
        load_pipeline(path)


def test_glob_matching_nothing_is_an_error_naming_it(tmp_path):
    copy_fixtures(tmp_path / "logs", SMALL[:1])
    path = write_pipeline(tmp_path)
    path.write_text(path.read_text().replace("logs/*_mavros.*", "logs/*.ulg"))
    with pytest.raises(PipelineError, match=r"glob 'logs/\*\.ulg' matches no file"):
        run_pipeline(path)


def test_pipeline_runs_on_a_dask_cluster(tmp_path):
    distributed = pytest.importorskip("distributed")
    copy_fixtures(tmp_path / "logs", SMALL[:2])
    path = write_pipeline(tmp_path)
    text = path.read_text().replace("[ingest]", 'tags_from_meta = ["format"]\n\n[ingest]')
    text = text.replace('glob = "logs/*.csv"', 'glob = "logs/*.csv"\ntags_from_meta = ["format"]')
    text = text.replace(
        'train = ["circle", "sine_xy_mavros"]\nval = ["waypoints_mavros"]',
        'by = "format"\ntrain = ["csv"]\nval = ["bag*"]',
    )
    path.write_text(text)
    assert load_pipeline(path).split.by == "format"
    with distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        processes=False,
        protocol="tcp://",
        host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:
        result = run_pipeline(path, scheduler=cluster.scheduler_address)
    assert result.ok, result.failures
    assert set(result.status().values()) == {"ran"}
    table = read_results(result.results_path).to_pandas()
    roles = dict(zip(table["flight"], table["role"], strict=True))
    assert roles == {"circle": "train", "sine_xy_mavros": "val"}
    assert set(table["tag_format"]) == {"csv", "bag1"}
    assert (tmp_path / "out" / "models" / "greybox" / "model.json").is_file()


def test_unreachable_scheduler_is_a_clear_error_within_seconds(tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    copy_fixtures(tmp_path / "logs")
    path = write_pipeline(tmp_path)
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", "tcp://127.0.0.1:1")
    start = time.perf_counter()
    with pytest.raises(
        PipelineError, match=r"cannot reach the Dask scheduler at tcp://127.0.0.1:1"
    ):
        run_pipeline(path)
    assert time.perf_counter() - start < 10.0
    assert not (tmp_path / "out" / "data").exists()
