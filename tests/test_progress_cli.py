"""Progress output of the long commands: bars on a terminal, plain lines off it, nothing quiet."""

from __future__ import annotations

import io
import json

import pytest
from rich.console import Console

from sysid.cli import main, progress_view
from sysid.cli.progress_view import ProgressView
from sysid.progress import ProgressEvent
from sysid.sim.fixtures import FIXTURES_DIR


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    root = tmp_path_factory.mktemp("progress")
    train = root / "train"
    log = str(FIXTURES_DIR / "circle.csv")
    args = ["ingest", log, "--rate-hz", "100", "--deriv", "savgol", "-o", str(train), "-q"]
    assert main(args) == 0
    assert main(["fit", str(train), "--model", "linear", "-o", str(root / "linear"), "-q"]) == 0
    return root


def _validate(fitted, monkeypatch, *extra, terminal=True):
    buffer = io.StringIO()
    console = Console(file=buffer, force_terminal=terminal, width=120)
    monkeypatch.setattr(progress_view, "err", console)
    out = fitted / "metrics.json"
    args = ["validate", str(fitted / "linear"), "--data", str(fitted / "train"), "-o", str(out),
            "--horizon", "0.2", "--scp-steps", "10", "--scp-every", "100", *extra]  # fmt: skip
    assert main(args) == 0
    return buffer.getvalue(), json.loads(out.read_text())


def test_validate_shows_progress_bars_per_model_and_window_on_a_terminal(fitted, monkeypatch):
    text, _ = _validate(fitted, monkeypatch, "--max-windows", "2")
    assert "validate" in text and "scp linear" in text
    assert "2/2" in text  # windows of the linear model, counted
    assert "eta" in text


def test_validate_is_silent_with_quiet(fitted, monkeypatch):
    text, _ = _validate(fitted, monkeypatch, "--max-windows", "2", "--quiet")
    assert text == ""


def test_progress_off_a_terminal_is_plain_lines(fitted, monkeypatch):
    text, _ = _validate(fitted, monkeypatch, "--max-windows", "2", terminal=False)
    assert "\x1b[" not in text  # no escape codes in a CI log
    lines = text.splitlines()
    assert "validate naive-cv: 2/2" in lines  # the stage's final line: linear, naive-cv
    assert "scp linear: 2/2" in lines


def test_the_window_budget_is_recorded_in_the_metrics(fitted, monkeypatch):
    _, metrics = _validate(fitted, monkeypatch, "--max-windows", "3", "--quiet")
    scp = metrics["models"]["linear"]["scp"]
    assert scp["max_windows"] == 3
    assert 1 <= scp["windows"] <= 3


def test_plain_lines_are_throttled_per_stage(monkeypatch):
    buffer = io.StringIO()
    monkeypatch.setattr(progress_view, "err", Console(file=buffer, force_terminal=False, width=120))
    view = ProgressView(interval_s=3600.0)
    with view:
        for done in range(1, 101):
            view(ProgressEvent("epoch", "nn-bansal", "ran", done, 100, {"val_loss": 0.5}))
    lines = buffer.getvalue().splitlines()
    assert lines == ["epoch nn-bansal: 1/100 val_loss 0.5", "epoch nn-bansal: 100/100 val_loss 0.5"]


def test_fit_reports_epochs_with_the_validation_loss(fitted, monkeypatch):
    from sysid.dataset import dataset_files, read_datasets
    from sysid.fit import fit_models

    buffer = io.StringIO()
    monkeypatch.setattr(progress_view, "err", Console(file=buffer, force_terminal=True, width=160))
    train = read_datasets(dataset_files(fitted / "train"))
    params = {"nn-bansal": {"max_epochs": 3, "hidden": (8,), "n_threads": 1}}
    with ProgressView() as view:
        fit_models(train, model="nn-bansal", out_dir=fitted / "nn", params=params, events=view)
    text = buffer.getvalue()
    assert "epoch nn-bansal" in text and "3/3" in text and "val_loss" in text
    assert "rollout nn-bansal" in text  # the multi-step stage counts its own epochs
    assert "fit nn-bansal" in text
