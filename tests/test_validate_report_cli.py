"""`sysid validate` and `sysid report` from the command line, on the bundled fixtures."""

from __future__ import annotations

import json
import re

import pytest

from sysid.cli import main
from sysid.sim.fixtures import FIXTURES_DIR


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    root = tmp_path_factory.mktemp("cli")
    train, val = root / "train", root / "val"
    logs = [str(FIXTURES_DIR / n) for n in ("circle.csv", "figure8.ulg")]
    assert main(["ingest", *logs, "--rate", "100", "--deriv", "savgol", "-o", str(train)]) == 0
    held = str(FIXTURES_DIR / "sine_xy_mavros.bag")
    assert main(["ingest", held, "--rate", "100", "--deriv", "savgol", "-o", str(val)]) == 0
    for family in ("linear", "greybox"):
        code = main(["fit", str(train), "--val", str(val), "--model", family,
                     "-o", str(root / "models" / family)])  # fmt: skip
        assert code == 0
    return root


def test_every_documented_command_is_on_the_command_line(capsys):
    assert main(["--help"]) == 0
    text = capsys.readouterr().out
    for command in ("inspect", "ingest", "simulate", "fit", "validate", "report", "batch",
                    "demo"):  # fmt: skip
        assert re.search(rf"\b{command}\b", text), command


def test_validate_writes_the_metrics_file_with_rollouts_and_scp(fitted, capsys):
    out = fitted / "metrics.json"
    code = main(["validate", str(fitted / "models"), "--data", str(fitted / "val"), "-o",
                 str(out), "--horizon", "0.5", "--scp-steps", "20",
                 "--scp-every", "300"])  # fmt: skip
    assert code == 0
    metrics = json.loads(out.read_text())
    assert set(metrics["models"]) == {"linear", "greybox", "naive-cv"}
    greybox = metrics["models"]["greybox"]
    assert len(greybox["rollout"]["pos_err_m"]) == 50
    assert greybox["scp"]["windows"] >= 1
    assert metrics["models"]["naive-cv"]["scp"] is None
    assert "validation on the held-out flights" in capsys.readouterr().out


def test_report_is_one_offline_file(fitted):
    metrics = fitted / "metrics.json"
    if not metrics.exists():
        assert main(["validate", str(fitted / "models"), "--data", str(fitted / "val"), "-o",
                     str(metrics), "--scp-steps", "0"]) == 0  # fmt: skip
    out = fitted / "report.html"
    code = main(["report", str(fitted / "models"), "--data", str(fitted / "val"),
                 "--json", str(metrics), "-o", str(out)])  # fmt: skip
    assert code == 0
    html = out.read_text()
    assert not re.search(r"<script[^>]+src=", html)
    assert "greybox" in html and "naive-cv" in html


def test_report_with_an_unreadable_metrics_file_is_a_clear_error(fitted, tmp_path, capsys):
    bad = tmp_path / "metrics.json"
    bad.write_text("{not json")
    code = main(["report", str(fitted / "models"), "--data", str(fitted / "val"),
                 "--json", str(bad), "-o", str(tmp_path / "r.html")])  # fmt: skip
    assert code == 1
    assert "not a readable metrics file" in capsys.readouterr().err
    assert not (tmp_path / "r.html").exists()
