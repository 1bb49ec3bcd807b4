"""`sysid validate` and `sysid report` from the command line, on the bundled fixtures."""

from __future__ import annotations

import json
import re
from html.parser import HTMLParser

import pytest

from sysid.cli import main
from sysid.dataset import read_datasets
from sysid.report.render import load_entries, models_under_test, report_context
from sysid.report.sections import TABLE_DIGITS, fmt
from sysid.sim.fixtures import FIXTURES_DIR
from sysid.validate import one_step_results, read_metrics


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    root = tmp_path_factory.mktemp("cli")
    train, val = root / "train", root / "val"
    logs = [str(FIXTURES_DIR / n) for n in ("circle.csv", "figure8.ulg")]
    assert main(["ingest", *logs, "--rate-hz", "100", "--deriv", "savgol", "-o", str(train)]) == 0
    held = str(FIXTURES_DIR / "sine_xy_mavros.bag")
    assert main(["ingest", held, "--rate-hz", "100", "--deriv", "savgol", "-o", str(val)]) == 0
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
    assert set(metrics["models"]) == {"linear", "greybox", "naive-cv", "naive-ca"}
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


class TableCells(HTMLParser):
    """Model name -> the texts of its row of the comparison table."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.rows: dict[str, list[str]] = {}
        self._table = False
        self._row: list[str] | None = None
        self._name: list[str] | None = None
        self._cell: list[str] | None = None
        self._current = ""

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "table" and "comparison" in (a.get("class") or ""):
            self._table = True
        elif self._table and tag == "tr":
            self._row = []
        elif self._row is not None and tag == "th" and a.get("scope") == "row":
            self._name = []
        elif self._row is not None and tag == "td":
            self._cell = []

    def handle_endtag(self, tag):
        if tag == "table":
            self._table = False
        elif tag == "th" and self._name is not None:
            self._current = "".join(self._name).split("(baseline)")[0].strip()
            self._name = None
        elif tag == "td" and self._cell is not None:
            self._row.append("".join(self._cell).replace("★", "").replace("(best)", "").strip())
            self._cell = None
        elif tag == "tr" and self._row is not None:
            if self._current:
                self.rows[self._current] = self._row
            self._row, self._current = None, ""

    def handle_data(self, data):
        for part in (self._name, self._cell):
            if part is not None:
                part.append(data)


# columns of a report without --json: one-step RMSE (accel, angular, 6 axes), fit time
ONE_STEP_COLUMNS = ("accel", "angular_accel", "d_vx", "d_vy", "d_vz", "d_wx", "d_wy", "d_wz")


def test_validate_and_report_without_json_agree_on_every_number(fitted, tmp_path):
    metrics_path = tmp_path / "metrics.json"
    # the report's one-step errors are the models alone
    assert main(["validate", str(fitted / "models"), "--data", str(fitted / "val"), "-o",
                 str(metrics_path), "--scp-steps", "0", "--online-force-s", "0"]) == 0  # fmt: skip
    validated = read_metrics(metrics_path)
    page = tmp_path / "report.html"
    assert main(["report", str(fitted / "models"), "--data", str(fitted / "val"),
                 "-o", str(page)]) == 0  # fmt: skip

    # The report's own one-step results, at full precision: the numbers of `sysid validate`,
    # the baselines included (naive-cv: attitude held, Euler rates 0; naive-ca: the step before).
    entries = load_entries([fitted / "models"])
    datasets = read_datasets(fitted / "val")
    results = one_step_results(models_under_test(entries), datasets)
    names = {"linear", "greybox", "naive-cv", "naive-ca"}
    assert set(results.metrics.models) == set(validated.models) == names
    for name, scores in results.metrics.models.items():
        assert scores.one_step_rmse == validated.models[name].one_step_rmse, name
        assert scores.fit_time_s == validated.models[name].fit_time_s, name

    # And every number of the page's table and of the context it was rendered from.
    parser = TableCells()
    parser.feed(page.read_text())
    context = report_context(entries, datasets, results, None)
    assert set(parser.rows) == set(validated.models)
    for name, cells in parser.rows.items():
        want = validated.models[name]
        expected = [fmt(want.one_step_rmse[c], TABLE_DIGITS) for c in ONE_STEP_COLUMNS]
        expected.append(fmt(want.fit_time_s, TABLE_DIGITS))
        assert cells == expected, name
        row = next(r for r in context["comparison"]["rows"] if r["name"] == name)
        assert [c["text"] for c in row["cells"]] == expected, name


def test_validate_scores_each_model_with_the_online_force_its_fit_chose(fitted, tmp_path, capsys):
    import shutil

    models = tmp_path / "models"
    shutil.copytree(fitted / "models", models)
    manifest = models / "greybox" / "model.json"
    record = json.loads(manifest.read_text())
    assert record["online_force"]["chosen_on"] == "validation flights"  # fit was given --val
    record["online_force"]["length_s"] = 0.1  # as if the fit had chosen 0.1 s
    manifest.write_text(json.dumps(record))
    runs = {}
    for extra in ([], ["--online-force-s", "0"]):
        out = tmp_path / f"m{len(runs)}.json"
        argv = ["validate", str(models), "--data", str(fitted / "val"), "-o", str(out)]
        assert main([*argv, "--horizon", "0.3", "--scp-steps", "0", *extra]) == 0
        runs[bool(extra)] = (json.loads(out.read_text()), capsys.readouterr().out)
    (own, printed), (alone, _) = runs[False], runs[True]
    assert own["models"]["greybox"]["online_force_s"] == 0.1 and "online_force_s" not in own
    assert own["models"]["linear"]["online_force_s"] == record_length(models / "linear")
    assert "greybox 0.1 s" in " ".join(printed.split())
    assert alone["online_force_s"] == 0 and alone["models"]["greybox"]["online_force_s"] == 0
    assert "online_force_s" not in own["models"]["naive-cv"]
    assert own["models"]["naive-cv"] == alone["models"]["naive-cv"]
    assert own["models"]["greybox"]["rollout"] != alone["models"]["greybox"]["rollout"]


def record_length(folder):
    return json.loads((folder / "model.json").read_text())["online_force"]["length_s"]


def test_validate_drop_near_ground_scores_only_away_from_the_ground(fitted, tmp_path, capsys):
    out = tmp_path / "away.json"
    code = main(["validate", str(fitted / "models" / "linear"), "--data", str(fitted / "val"),
                 "-o", str(out), "--horizon", "0.2", "--scp-steps", "0",
                 "--drop-near-ground"])  # fmt: skip
    assert code == 0
    metrics = json.loads(out.read_text())
    near = metrics["near_ground"]
    assert 0 < near["dropped_samples"] < near["of"]
    assert sum(d["samples"] for d in metrics["data"]) == near["of"] - near["dropped_samples"]
    assert "near-ground samples" in capsys.readouterr().out


def test_the_report_shows_each_flights_share_near_the_ground(fitted, tmp_path):
    report = tmp_path / "r.html"
    code = main(["report", str(fitted / "models" / "linear"), "--data", str(fitted / "val"),
                 "-o", str(report)])  # fmt: skip
    assert code == 0
    text = report.read_text()
    assert "near ground" in text and re.search(r"\d+\.\d %", text)
