"""A pipeline on a Dask cluster of separate processes, started with ``dask scheduler`` and
``dask worker`` as users start one: a worker killed mid-write, a lost scheduler, workers of
another sysid version.

The worker is killed by the ingest task's test hook (``SYSID_TEST_KILL_MARKER``, in
`sysid.batch.tasks`): the first task to have its datasets staged creates the marker and ends
its process, so exactly one task is lost, at a known point, with no sleep.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip(
    "distributed", reason="the cluster tests need dask.distributed: pip install -e '.[dev]'"
)

from cluster_helpers import CliCluster, cli_cluster  # noqa: E402
from pipeline_helpers import copy_fixtures, small_run, write_pipeline  # noqa: E402

import sysid  # noqa: E402
from sysid.batch import (  # noqa: E402
    CACHE_FILE,
    ProgressEvent,
    SchedulerLostError,
    WorkerVersionError,
    run_pipeline,
)
from sysid.batch.tasks import KILL_MARKER_ENV  # noqa: E402
from sysid.cli import main  # noqa: E402
from sysid.dataset import read_datasets  # noqa: E402

TIMINGS = {"fit_time_s"}  # the only figures of metrics.json that differ from run to run


@pytest.fixture(scope="module")
def cluster(tmp_path_factory) -> Any:
    """Two workers under nannies; the first ingest task to stage its datasets kills its own."""
    folder = tmp_path_factory.mktemp("cluster")
    marker = folder / "killed.marker"
    with cli_cluster(folder, workers=2, worker_env={KILL_MARKER_ENV: str(marker)}) as running:
        yield running, marker


def flatten(obj: Any, prefix: str = "") -> dict[str, Any]:
    """``a.b[0].c`` -> value, leaving out the timings: a failure names the keys that differ."""
    if isinstance(obj, dict):
        items = [(f"{prefix}.{k}", v) for k, v in obj.items() if k not in TIMINGS]
    elif isinstance(obj, list):
        items = [(f"{prefix}[{i}]", v) for i, v in enumerate(obj)]
    else:
        return {prefix: obj}
    return {key: value for k, v in items for key, value in flatten(v, k).items()}


def leftovers(out: Path) -> list[Path]:
    return [p for p in out.rglob("*") if p.name.endswith((".tmp", ".old"))]


def test_pipeline_on_a_cli_cluster_survives_a_killed_worker_with_the_local_metrics(
    cluster, tmp_path, tmp_path_factory
):
    running, marker = cluster
    local_path, local, _, _ = small_run(tmp_path_factory)
    copy_fixtures(tmp_path / "logs")
    path = write_pipeline(tmp_path)
    events: list[ProgressEvent] = []

    result = run_pipeline(path, scheduler=running.address, progress=events.append)

    point = marker.read_text().split()[0]  # the hook fired: one ingest task died mid-write
    assert point.startswith("ingest:")
    lost = point.removeprefix("ingest:")
    assert result.ok, result.failures
    assert set(result.status().values()) == {"ran"}
    assert events[0] == ("workers", running.address, "info", 2, 2, {"workers": 2, "threads": 2})

    out = tmp_path / "out"
    assert leftovers(out) == []
    metrics = json.loads((out / "metrics.json").read_text())
    files = metrics["logs"][lost]["files"]
    folder = out / "data" / "vehicle=generic_x" / f"flight={lost}"
    assert sorted(str(p) for p in folder.rglob("*") if p.is_file()) == sorted(files)
    assert len(read_datasets(files)) == len(files)

    # The local run of the same pipeline, with its folder's paths read as this one's.
    text = local.metrics_path.read_text().replace(str(local_path.parent), str(tmp_path))
    assert flatten(metrics) == flatten(json.loads(text))


def test_workers_of_another_sysid_version_are_a_clear_error_at_connect(
    cluster, tmp_path, monkeypatch, capsys
):
    running, _ = cluster
    copy_fixtures(tmp_path / "logs")
    path = write_pipeline(tmp_path)
    monkeypatch.setattr(sysid, "__version__", "0.0.0+other")
    address = re.escape(running.address)
    with pytest.raises(
        WorkerVersionError,
        match=rf"2 of the 2 Dask workers at {address} run another sysid than this client's "
        r"0\.0\.0\+other .*install sysid 0\.0\.0\+other in the workers' environment",
    ):
        run_pipeline(path, scheduler=running.address)
    assert not (tmp_path / "out").exists()

    assert main(["batch", str(path), "--scheduler", running.address, "--quiet"]) == 1
    assert "run another sysid than this client's" in capsys.readouterr().err


def test_a_scheduler_lost_mid_run_is_a_clear_error_and_the_finished_steps_stay_cached(
    tmp_path,
):
    copy_fixtures(tmp_path / "logs")
    path = write_pipeline(tmp_path)
    finished: list[str] = []

    def stop_at_first_ingest(event: ProgressEvent) -> None:
        if event.stage == "ingest" and event.status == "ran" and not finished:
            finished.append(event.item)
            running.stop_scheduler()  # mid-run: the other logs' ingest tasks are pending

    with cli_cluster(tmp_path / "cluster", workers=1) as running:
        assert isinstance(running, CliCluster)
        with pytest.raises(
            SchedulerLostError,
            match=rf"lost the Dask scheduler at {re.escape(running.address)} mid-run.*"
            r"restart the scheduler and its workers and run the same command again",
        ):
            run_pipeline(path, scheduler=running.address, progress=stop_at_first_ingest)

    cache = json.loads((tmp_path / "out" / CACHE_FILE).read_text())["steps"]
    assert finished and cache[finished[0]]["status"] == "ok"
