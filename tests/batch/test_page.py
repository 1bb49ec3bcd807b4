"""The batch page: the report's template with the batch section in its extra_sections block."""

from __future__ import annotations

import dataclasses
import json
from html.parser import HTMLParser

import pytest
from pipeline_helpers import small_run as _small_run

from sysid.batch import load_pipeline, results_rows
from sysid.batch.page import render_batch_page

REPORT_SECTIONS = ("verdict", "data", "derivatives", "models", "comparison", "plots", "provenance")


class _Sections(HTMLParser):
    """The ids of <section> elements, in order, and whether each is inside <main>."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.sections: list[tuple[str, bool]] = []
        self._in_main = False

    def handle_starttag(self, tag, attrs):
        if tag == "main":
            self._in_main = True
        if tag == "section":
            self.sections.append((dict(attrs).get("id") or "", self._in_main))

    def handle_endtag(self, tag):
        if tag == "main":
            self._in_main = False


def _sections(text: str) -> list[tuple[str, bool]]:
    parser = _Sections()
    parser.feed(text)
    return parser.sections


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    return _small_run(tmp_path_factory)


def test_batch_page_is_the_report_template_with_the_batch_section_last(small_run):
    path, result, _, _ = small_run
    text = result.report_path.read_text()
    sections = _sections(text)
    assert [s for s, _ in sections] == [*REPORT_SECTIONS, "batch"]
    assert all(in_main for _, in_main in sections)
    assert text.count("</body>") == 1 and text.count("<html") == 1
    assert "small batch: every log" in text
    assert "Models and comparison above: group generic_x (1 held-out dataset(s))." in text
    assert "<h2>Per log and model</h2>" in text and "waypoints_mavros" in text
    assert "By trajectory: mean pos_err_m_500ms (m)" in text


def test_batch_page_without_a_compared_group_is_the_batch_section_alone(small_run):
    path, result, _, _ = small_run
    metrics = json.loads(result.metrics_path.read_text())
    for group in metrics["groups"].values():
        group["comparison"] = None
    pipeline = dataclasses.replace(load_pipeline(path), report_title="only <the> logs")
    text = render_batch_page(pipeline, metrics, results_rows(metrics))
    assert text.startswith("<!doctype html>")
    assert [s for s, _ in _sections(text)] == ["batch"]
    assert "<title>only &lt;the&gt; logs</title>" in text
    assert f"pipeline {path}, sysid " in text
    assert "<h2>Per log and model</h2>" in text and "sine_xy_mavros" in text
