"""The report's wind table: estimates with their standard errors beside the truth."""

from __future__ import annotations

from sysid.report.wind import wind_context
from sysid.validate.results import Metrics, ModelScores


def test_wind_rows_show_estimate_uncertainty_truth_and_error() -> None:
    entry = {
        "flight": "w8",
        "segment": 0,
        "wind_m_s": [-6.9, -4.0, 0.1],
        "stderr_m_s": [0.2, 0.3, 0.05],
        "until_s": 4.0,
        "n_samples": 400,
        "method": "window least squares",
        "truth_m_s": [-6.93, -4.0, 0.0],
        "error_m_s": 0.104,
    }
    metrics = Metrics(
        models={
            "greybox-wind": ModelScores(family="greybox-wind", wind_estimate=[entry]),
            "greybox": ModelScores(family="greybox"),
        }
    )
    (row,) = wind_context(Metrics.from_json(metrics.to_json()))
    assert row["model"] == "greybox-wind" and row["flight"] == "w8#0"
    assert row["wind"] == "(-6.90 ± 0.20, -4.00 ± 0.30, 0.10 ± 0.05)"
    assert row["speed"] == "7.98 ± 0.23"
    assert row["truth_speed"] == "8.00" and row["error"] == "0.10"
    assert wind_context(None) == []


def test_a_flight_without_truth_shows_a_dash() -> None:
    entry = {"flight": "real", "wind_m_s": [1.0, 0.0, 0.0], "stderr_m_s": [0.1, 0.1, 0.1]}
    metrics = Metrics(models={"greybox-wind": ModelScores("greybox-wind", wind_estimate=[entry])})
    (row,) = wind_context(metrics)
    assert row["truth"] == "—" and row["error"] == "—"
