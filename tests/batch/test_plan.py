"""Planning a batch: the tags known before ingest reach the datasets' metadata."""

from __future__ import annotations

from pipeline_helpers import copy_fixtures

from sysid.batch import load_pipeline
from sysid.batch.cache import Cache
from sysid.batch.plan import log_tags, plan_ingest


def test_fixed_and_file_name_tags_go_into_the_ingest_options(tmp_path):
    copy_fixtures(tmp_path / "logs", ("circle.csv",))
    (tmp_path / "p.toml").write_text(
        """
[pipeline]
name = "tags"
output = "out"

[[logs]]
glob = "logs/*.csv"
tags = { lab = "sim", wind_m_s = 4.2 }
tag_pattern = "^(?P<trajectory>[a-z]+)"
"""
    )
    pipeline = load_pipeline(tmp_path / "p.toml")
    logs, jobs = plan_ingest(pipeline, tmp_path / "out" / "data", Cache(tmp_path / "cache.json"))
    (log,) = logs
    assert log.options["tags"] == {"lab": "sim", "wind_m_s": "4.2", "trajectory": "circle"}
    assert jobs[0].args[1]["tags"] == log.options["tags"]
    assert log_tags(log) == {"lab": "sim", "wind_m_s": 4.2, "trajectory": "circle"}
