"""The bundled fixtures ingest to their golden summaries (python -m sysid.sim.fixtures)."""

from __future__ import annotations

import json

import pytest

from sysid.sim.fixtures import FIXTURES, FIXTURES_DIR, golden_path, golden_summary, ingest_fixture


@pytest.mark.parametrize("name", sorted(FIXTURES))
def test_fixture_ingests_to_its_golden_summary(name):
    path = FIXTURES_DIR / name
    expected = json.loads(golden_path(path).read_text())
    actual = golden_summary(ingest_fixture(path))
    for got, want in zip(actual["segments"], expected["segments"], strict=True):
        assert got["columns"] == want["columns"]
        assert got["samples"] == want["samples"]
        assert got["t_first_s"] == pytest.approx(want["t_first_s"], abs=1e-3)
        assert got["t_last_s"] == pytest.approx(want["t_last_s"], abs=1e-3)
        assert (got["control_kind"], got["profile"]) == (want["control_kind"], want["profile"])
        for column, (mean, std) in want["mean_std"].items():
            assert got["mean_std"][column] == pytest.approx([mean, std], abs=2e-3), column


def test_every_input_format_has_a_fixture():
    from sysid.readers.dispatch import ALL_READERS, detect_format

    assert {detect_format(FIXTURES_DIR / name) for name in FIXTURES} == set(ALL_READERS)
