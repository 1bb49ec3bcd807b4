"""The report's frequency section (sysid/report/frequency_section.py) and `--frequency`."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sysid.cli import main
from sysid.report.frequency_section import bode_figure, frequency_context
from sysid.report.render import FigureSet
from sysid.validate.frequency import (
    AxisResponse,
    FrequencyResult,
    LowOrderFit,
    ModelResponse,
    write_frequency,
)

FREQ_HZ = np.linspace(0.5, 20.0, 40)


def _result() -> FrequencyResult:
    fit = LowOrderFit(gain=400.0, time_constant_s=0.03, delay_s=0.001, gain_stderr=2.0,
                      time_constant_stderr_s=0.001, delay_stderr_s=0.0001,
                      band_hz=(0.6, 16.0), points=30, cost=1.0)  # fmt: skip
    g = fit.response(FREQ_HZ, integrating=True)
    coherence = np.where(FREQ_HZ > 17.0, 0.2, 0.98)  # the top of the band too noisy to judge
    roll = AxisResponse(
        axis="roll", estimator="reference", freq_hz=FREQ_HZ, mag_db=20 * np.log10(np.abs(g)),
        phase_deg=np.rad2deg(np.unwrap(np.angle(g))), coherence=coherence, fit=fit,
        command="roll moment", response="body rate wx (rad/s)", segments=10, datasets=("f",),
    )  # fmt: skip
    model = ModelResponse(roll.mag_db + 3.0, roll.phase_deg - 5.0)
    return FrequencyResult(axes={"roll": roll}, models={"greybox": {"roll": model}},
                           command_source="vehicle file")  # fmt: skip


def test_bode_plot_draws_measured_fit_models_and_shades_low_coherence() -> None:
    result = _result()
    roll = result.axes["roll"]
    fig = bode_figure(roll, result.models and {"greybox": result.models["greybox"]["roll"]},
                      {"greybox": "#0072B2"}, 0.6)  # fmt: skip
    names = [t.name for t in fig.data]
    assert {"measured", "low-order fit", "greybox", "coherence"} <= set(names)
    model_mag = next(t for t in fig.data if t.name == "greybox")
    np.testing.assert_allclose(model_mag.y, roll.mag_db + 3.0)
    # one shaded span, over the incoherent top of the band, on every row
    shapes = [s for s in fig.layout.shapes if s.type == "rect"]
    assert shapes and all(s.x0 >= 16.0 and s.x1 <= 20.0 + 1e-9 for s in shapes)
    assert fig.layout.xaxis3.type == "log"


def test_context_tables_each_axis_fit() -> None:
    figs = FigureSet()
    context = frequency_context(_result(), figs.add, {})
    (row,) = context["rows"]
    assert row["axis"] == "roll" and row["estimator"] == "injected signal"
    assert row["tau_ms"].startswith("30.0") and row["coherence"] == "0.98"
    assert "5 s" in context["settings"] and "0.6" in context["settings"]
    assert len(figs.items) == 1


@pytest.fixture(scope="module")
def model_and_data(tmp_path_factory):
    root = tmp_path_factory.mktemp("report-frf")
    log = root / "hover.csv"
    assert main(["simulate", "--trajectory", "hover", "--duration", "14", "-o", str(log)]) == 0
    assert main(["ingest", str(log), "-o", str(root / "data"), "--quiet"]) == 0
    assert main(["fit", str(root / "data"), "--model", "linear", "-o", str(root / "models"),
                 "--quiet"]) == 0  # fmt: skip
    return root


def test_report_with_frequency_has_the_section_and_its_sidebar_link(model_and_data) -> None:
    root = model_and_data
    frf = write_frequency(_result(), root / "frf.json")
    page = root / "report.html"
    assert main(["report", str(root / "models"), "--data", str(root / "data"), "--frequency",
                 str(frf), "-o", str(page)]) == 0  # fmt: skip
    html = page.read_text()
    assert '<a href="#frequency">Frequency responses</a>' in html
    assert 'id="frequency"' in html and "roll moment to body rate wx" in html
    assert json.loads(frf.read_text())["axes"]["roll"]["estimator"] == "reference"
