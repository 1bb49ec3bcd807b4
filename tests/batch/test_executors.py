"""Executors: a run on a Dask cluster, and an unreachable scheduler as a quick clear error."""

from __future__ import annotations

import pytest
from pipeline_helpers import SMALL, copy_fixtures, write_pipeline

from sysid.batch import PipelineError, load_pipeline, read_results, run_pipeline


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


def test_unreachable_scheduler_is_a_clear_error(tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    copy_fixtures(tmp_path / "logs")
    path = write_pipeline(tmp_path)
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", "tcp://127.0.0.1:1")
    with pytest.raises(
        PipelineError, match=r"cannot reach the Dask scheduler at tcp://127.0.0.1:1"
    ):
        run_pipeline(path)
    assert not (tmp_path / "out" / "data").exists()
