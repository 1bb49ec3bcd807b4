"""Batch by wind condition: train on some wind speeds, test on unseen ones, one comparison
per condition and the error against wind speed in the report."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from sysid.batch import run_pipeline
from sysid.batch.config import PipelineError, load_pipeline
from sysid.batch.plan import split_match
from sysid.sim import SimConfig, simulate
from sysid.sim.export import write_log
from sysid.sim.wind import WindConfig

SPEEDS = {"calm": 0.0, "w4": 4.0, "w6": 6.0, "w8": 8.0}

PIPELINE = """
[pipeline]
name = "wind"
output = "out"

[[logs]]
glob = "logs/*.csv"
tag_pattern = "(?P<condition>calm|w[0-9]+)"

[ingest]
deriv = "savgol"

[conditions]
wind_speed_m_s = { calm = 0.0, w4 = 4.0, w6 = 6.0, w8 = 8.0 }

[split]
by = "wind_speed_m_s"
train = ["<=4"]
test = [">4"]

[models]
families = ["greybox", "greybox-wind"]

# a short fit: the vehicle's motor lag, few evaluations
[models.params.greybox]
input_lag = "nominal"
max_nfev = 30

[models.params.greybox-wind]
input_lag = "nominal"
max_nfev = 30

[validate]
horizon_s = 0.5
integrator = "euler"
adapt_s = 4.0
"""


def wind_log(folder: Path, name: str, speed_m_s: float, seed: int) -> Path:
    wind = WindConfig()
    if speed_m_s:
        wind = WindConfig.of_speed(speed_m_s, from_heading_rad=math.radians(30.0), gust_fraction=0)
    config = SimConfig(
        trajectory="figure8", duration_s=14.0, rate_hz=100.0, takeoff_land=True, wind=wind,
        airspeed_thrust_gain_s_m=(0.02, 0.03), seed=seed, flight=name,
    )  # fmt: skip
    result = simulate(config)
    return write_log(result.dataset, folder / f"{name}.csv", fmt="csv", params=result.params)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("wind-batch")
    (folder / "logs").mkdir()
    for seed, (name, speed) in enumerate(SPEEDS.items(), start=1):
        wind_log(folder / "logs", name, speed, seed)
    path = folder / "wind.toml"
    path.write_text(PIPELINE)
    return run_pipeline(path, workers=2)


def test_training_takes_some_wind_speeds_and_testing_the_unseen_ones(run) -> None:
    assert run.ok, run.steps
    metrics = json.loads(run.metrics_path.read_text())
    (group,) = metrics["groups"].values()
    assert sorted(group["train"]) == ["calm", "w4"] and sorted(group["test"]) == ["w6", "w8"]
    assert metrics["logs"]["w6"]["tags"]["wind_speed_m_s"] == 6.0
    conditions = group["conditions"]
    assert set(conditions) == {"w6", "w8"}
    for name in ("w6", "w8"):
        entry = conditions[name]
        assert entry["wind_speed_m_s"] == SPEEDS[name] and entry["flights"] == [name]
        assert entry["unseen"] and entry["roles"] == ["test"]
        comparison = entry["comparison"]
        assert comparison["adapt_s"] == 4.0
        models = comparison["models"]
        assert {"greybox", "greybox-wind", "naive-cv", "naive-ca"} <= set(models)
        # adapted on each flight's first seconds, the wind model beats the calm-air grey-box
        wind, calm = (models[m]["one_step_rmse"]["accel"] for m in ("greybox-wind", "greybox"))
        assert wind < 0.5 * calm
        (est,) = models["greybox-wind"]["wind_estimate"]
        assert est["error_m_s"] <= max(0.5, 0.1 * SPEEDS[name])


def test_the_report_has_a_table_per_condition_and_the_error_against_wind_speed(run) -> None:
    html = run.report_path.read_text()
    assert "Condition w6 (wind 6 m/s): group generic_x, unseen in training" in html
    assert "Condition w8 (wind 8 m/s)" in html
    assert "Error against wind speed" in html and 'id="fig-batch-wind"' in html
    assert "Wind estimates" in html


def test_split_entries_compare_numbers_or_match_globs(tmp_path) -> None:
    assert split_match("<=4", ["4.0"]) and split_match(">4", ["4.5"])
    assert not split_match(">4", ["4"]) and not split_match("<3", ["calm"])
    assert split_match("=8", ["8.0"]) and split_match("w*", ["w8"])
    (tmp_path / "logs").mkdir()
    (tmp_path / "logs" / "a.csv").write_text("t\n")
    bad = PIPELINE.replace("calm = 0.0,", "calm = -1.0,")
    (tmp_path / "p.toml").write_text(bad)
    with pytest.raises(PipelineError, match="conditions.wind_speed_m_s.calm must be >= 0"):
        load_pipeline(tmp_path / "p.toml")
    (tmp_path / "p.toml").write_text(PIPELINE.replace('train = ["<=4"]', "train = [0, 4]"))
    assert load_pipeline(tmp_path / "p.toml").split.train == ("=0", "=4")


def test_a_pipelines_condition_tag_reaches_the_models_condition() -> None:
    # nn-adaptive's heads read `condition`: a pipeline naming its condition tag otherwise
    # would train one head per flight while the report compares per condition.
    from sysid.batch.config import ConditionSpec
    from sysid.batch.plan import condition_tags

    spec = ConditionSpec("tunnel", {"w12": 12.1}, True)
    tags = condition_tags(spec, {"tunnel": "w12"}, "flight-3")
    assert tags == {"tunnel": "w12", "condition": "w12", "wind_speed_m_s": 12.1}
    assert condition_tags(ConditionSpec(), {}, "flight-3") == {}
