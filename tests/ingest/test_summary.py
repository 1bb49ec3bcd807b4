"""`sysid.ingest.summary`: the summary of an ingest is typed, and its JSON round-trips."""

from __future__ import annotations

import json

import pytest

from sysid.ingest import (
    AirborneDecision,
    FindingReport,
    IngestOptions,
    IngestSummary,
    SegmentReport,
    excitation_table,
    ingest_log,
)
from sysid.sim.fixtures import FIXTURES_DIR


@pytest.fixture(scope="module")
def circle():
    return ingest_log(FIXTURES_DIR / "circle.csv", IngestOptions(deriv="fd", rate_hz=100.0))


def test_the_summary_holds_typed_records_that_match_the_datasets(circle):
    summary = circle.summary
    assert all(isinstance(s, SegmentReport) for s in summary.segments)
    assert all(isinstance(f, FindingReport) for f in summary.findings)
    assert all(isinstance(a, AirborneDecision) for a in summary.airborne)
    for seg, ds in zip(summary.segments, circle.datasets, strict=True):
        assert seg.segment == ds.meta.segment and seg.samples == len(ds.frame)
        assert seg.flight_index == ds.meta.flight_index
    assert summary.controls.kind == circle.datasets[0].control_kind
    assert summary.derivative_method == "fd"
    # the log-quality gate: one record, in the summary and in every dataset's metadata
    assert summary.quality is not None and summary.quality == circle.datasets[0].meta.quality
    assert {g.group for g in summary.quality.groups} >= {"position", "attitude", "controls"}


def test_the_summary_json_round_trips(circle):
    record = circle.summary.to_json()
    assert json.loads(json.dumps(record)) == record
    again = IngestSummary.from_json(record)
    assert again == circle.summary
    assert again.to_json() == record
    # The streams are what the metadata records of them.
    assert tuple(record["streams"]) == circle.datasets[0].meta.streams


def test_the_excitation_table_scores_each_kept_segment(circle):
    table = excitation_table(FIXTURES_DIR / "circle.csv", IngestOptions(rate_hz=100.0))
    assert table.whole_log_because is None
    assert [s.segment for s in table.segments] == [s.segment for s in circle.summary.segments]
    assert all(s.excitation is not None for s in table.segments)
    assert table.quality == circle.summary.quality  # what `sysid inspect` prints
