"""The pipeline file: unknown keys and globs that match nothing are errors naming them."""

from __future__ import annotations

import pytest
from pipeline_helpers import SMALL, copy_fixtures, write_pipeline

from sysid.batch import PipelineError, load_pipeline, run_pipeline
from sysid.errors import SysidError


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


def test_families_may_be_one_comma_list_as_on_the_command_line(tmp_path):
    copy_fixtures(tmp_path / "logs")
    path = write_pipeline(tmp_path)
    path.write_text(
        path.read_text().replace('families = ["linear", "greybox"]', 'families = "linear, greybox"')
    )
    assert load_pipeline(path).families == ("linear", "greybox")


def test_validate_online_force_s_is_read_checked_and_given_to_validation(tmp_path, monkeypatch):
    import sysid.batch.tasks as tasks

    copy_fixtures(tmp_path / "logs")
    path = write_pipeline(tmp_path)
    text = path.read_text()
    assert load_pipeline(path).validate.online_force_s is None  # each model's own
    path.write_text(text.replace("horizon_s = 1.0", "horizon_s = 1.0\nonline_force_s = 0"))
    assert load_pipeline(path).validate.online_force_s == 0.0
    path.write_text(text.replace("horizon_s = 1.0", "horizon_s = 1.0\nonline_force_s = -1"))
    with pytest.raises(PipelineError, match=r"validate.online_force_s must be 0 or a positive"):
        load_pipeline(path)
    both = "horizon_s = 1.0\nonline_force_s = 0.2\nadapt_s = 2.0"
    path.write_text(text.replace("horizon_s = 1.0", both))
    with pytest.raises(PipelineError, match=r"online_force_s and validate.adapt_s"):
        load_pipeline(path)
    # the task passes it on as validate --online-force-s
    seen = {}

    class Stop(Exception):
        pass

    def fake(*args, **kwargs):
        seen.update(kwargs)
        raise Stop

    monkeypatch.setattr("sysid.validate.metrics.validate_metrics", fake)
    monkeypatch.setattr("sysid.dataset.read_datasets", lambda files: [_Flight()])
    settings = {"horizon_s": 0.1, "integrator": "rk4", "scp_steps": 0, "online_force_s": 0.0}
    with pytest.raises(Stop):
        tasks.validate_task(["m"], ["f.parquet"], settings)
    assert seen["online_force_s"] == 0.0


class _Flight:
    duration_s, dt_s = 10.0, 0.01
