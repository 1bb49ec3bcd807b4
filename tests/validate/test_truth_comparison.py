"""`sysid.validate.truth`: the fitted grey-box beside the simulator's sidecar truth (named apart
from tests/sim/test_truth.py: test modules share one namespace)."""

from __future__ import annotations

import pytest
from conftest import FIXTURES

from sysid.ingest import IngestOptions, ingest_log
from sysid.models import BansalNN, GreyBox
from sysid.validate.results import Metrics
from sysid.validate.truth import truth_comparison


@pytest.fixture(scope="module")
def figure8():
    return ingest_log(FIXTURES / "figure8.ulg", IngestOptions(rate_hz=100.0)).datasets


def test_ingest_carries_the_sidecar_truth_into_the_metadata(figure8) -> None:
    truth = figure8[0].meta.sim_truth
    assert truth is not None and truth["vehicle"]["name"] == "generic_x"


def test_truth_comparison_puts_the_fitted_thrust_map_and_gains_beside_the_truth(figure8) -> None:
    model = GreyBox().fit(figure8)
    rows = truth_comparison([("greybox", model), ("nn", BansalNN())], figure8)
    assert {r.model for r in rows} == {"greybox"}  # networks have no physics to compare
    thrust = [r for r in rows if r.quantity.startswith("thrust at")]
    assert len(thrust) == 3 and all(abs(r.rel_err) < 0.03 for r in thrust)
    gains = {r.quantity: r for r in rows if r.quantity.startswith("moment gain")}
    assert set(gains) == {"moment gain roll", "moment gain pitch", "moment gain yaw"}
    assert not gains["moment gain yaw"].identified  # a figure-eight at constant yaw


def test_truth_comparison_shows_the_slope_and_the_moment_per_unit_command(figure8) -> None:
    """The angular data fix the gain times the thrust map's slope; the rows show both."""
    rows = truth_comparison([("greybox", GreyBox().fit(figure8))], figure8)
    by_name = {r.quantity.split(" (")[0]: r for r in rows}
    slope = next(r for q, r in by_name.items() if q.startswith("thrust slope"))
    for axis in ("roll", "pitch"):
        product = by_name[f"moment per unit command {axis}"]
        gain = by_name[f"moment gain {axis}"]
        assert product.fitted == pytest.approx(gain.fitted * slope.fitted)
        assert product.truth == pytest.approx(gain.truth * slope.truth)
        assert abs(product.rel_err) < 0.05


def test_truth_comparison_survives_the_metrics_json_round_trip(figure8) -> None:
    rows = truth_comparison([("greybox", GreyBox().fit(figure8))], figure8)
    metrics = Metrics(models={}, truth_comparison=rows)
    again = Metrics.from_json(metrics.to_json())
    assert again.truth_comparison == rows
    assert again.to_json()["truth_comparison"][0]["rel_err"] == rows[0].rel_err


def test_flights_without_a_sidecar_give_no_rows(figure8) -> None:
    meta = figure8[0].meta.replace(sim_truth=None)
    from sysid.dataset import FlightDataset

    plain = FlightDataset(figure8[0].frame, meta)
    assert truth_comparison([("greybox", GreyBox().fit(figure8))], [plain]) == []
