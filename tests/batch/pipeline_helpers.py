"""Shared by the tests of sysid.batch: fixture logs, a small pipeline file, one small run.

Not a conftest.py: the tests import ``conftest`` by name (tests/conftest.py), which a second
conftest would shadow.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

from sysid.batch import ProgressEvent, run_pipeline
from sysid.sim.fixtures import FIXTURES_DIR

SMALL = ("circle.csv", "sine_xy_mavros.bag", "waypoints_mavros.mcap")

_SMALL_RUN: dict[str, Any] = {}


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


def small_run(tmp_path_factory) -> tuple[Path, Any, Any, list[ProgressEvent]]:
    """The small pipeline run twice (the second from its cache), once per test session."""
    if not _SMALL_RUN:
        folder = tmp_path_factory.mktemp("batch")
        copy_fixtures(folder / "logs")
        path = write_pipeline(folder)
        events: list[ProgressEvent] = []
        first = run_pipeline(path, workers=2, progress=events.append)
        second = run_pipeline(path, workers=2)
        _SMALL_RUN["run"] = (path, first, second, events)
    return _SMALL_RUN["run"]
