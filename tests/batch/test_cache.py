"""The step cache: unchanged steps are skipped, changed settings rerun only their dependents."""

from __future__ import annotations

import pytest
from pipeline_helpers import SMALL, copy_fixtures, write_pipeline
from pipeline_helpers import small_run as _small_run

from sysid.batch import run_pipeline


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    return _small_run(tmp_path_factory)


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
