"""The report's log-quality rows come from the metadata as recorded."""

from __future__ import annotations

from conftest import flight_dataset

from sysid.report.quality_section import quality_rows
from sysid.report.sections import data_context


def test_quality_rows_format_each_group_once_per_source_log() -> None:
    quality = {
        "groups": [
            {"group": "controls", "stream": "RCOU", "rate_hz": 9.615, "dropped_fraction": 0.01,
             "jitter_ms": 1.86, "saturated_fraction": 0.0},
            {"group": "attitude", "stream": "ATT", "rate_hz": 25.0, "dropped_fraction": 0.0,
             "jitter_ms": 0.0, "saturated_fraction": None},
        ],
    }  # fmt: skip
    ds = flight_dataset(quality=quality, source={"path": "old.bin", "sha256": "ab"})
    rows = quality_rows(ds, "old.bin")
    assert rows[0] == {
        "source": "old.bin", "group": "controls", "stream": "RCOU", "rate_hz": "9.6",
        "dropped": "1.0 %", "jitter_ms": "1.86", "saturated": "0.0 %",
    }  # fmt: skip
    assert rows[1]["saturated"] == "—"
    two_segments = [ds, flight_dataset(quality=quality, segment=1, source=ds.meta.source)]
    assert len(data_context(two_segments)["quality"]) == 2  # once per log, not per segment
    assert quality_rows(flight_dataset(), "x") == []
