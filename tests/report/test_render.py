"""The HTML report: sections, self-containment, escaping, the comparison table, atomic writes."""

from __future__ import annotations

import json
import re
from html.parser import HTMLParser
from pathlib import Path

import pytest

from sysid.dataset import DERIVATIVE_COLUMNS, FlightDataset
from sysid.fit import fit_models
from sysid.ingest import ingest_log
from sysid.models import load_model
from sysid.prep.derivatives import differentiate
from sysid.report import NOT_COMPUTED, build_report, write_report
from sysid.report.render import TABLE_DIGITS, fmt
from sysid.sim import simulate
from sysid.validate.scoring import one_step_rmse

FIXTURES = Path(__file__).resolve().parents[2] / "fixtures"
SECTIONS = ("data", "derivatives", "models", "comparison", "plots", "provenance")
PAYLOAD = "<script>alert(1)</script>"
ESCAPED = "&lt;script&gt;alert(1)&lt;/script&gt;"
MODELS = ("linear", "linear-nodrag", "nn-bansal")


# -- parsing helpers ------------------------------------------------------------------------


class PageParser(HTMLParser):
    """Script elements (attributes and text), element ids, and the comparison table's cells."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.scripts: list[tuple[dict[str, str | None], str]] = []
        self.ids: set[str] = set()
        self.figures: list[str] = []
        self.rows: dict[str, list[tuple[str, str]]] = {}
        self._script: dict[str, str | None] | None = None
        self._text: list[str] = []
        self._in_table = self._in_body = False
        self._row: list[tuple[str, str]] | None = None
        self._row_name: str | None = None
        self._cell: tuple[str, list[str]] | None = None
        self._header: list[str] | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        if a.get("id"):
            self.ids.add(str(a["id"]))
        if "data-figure" in a:
            self.figures.append(str(a["data-figure"]))
        if tag == "script":
            self._script, self._text = a, []
        elif tag == "table" and "comparison" in (a.get("class") or ""):
            self._in_table = True
        elif self._in_table and tag == "tbody":
            self._in_body = True
        elif self._in_body and tag == "tr":
            self._row, self._row_name = [], None
        elif self._row is not None and tag == "th":
            self._header = []
        elif self._row is not None and tag == "td":
            self._cell = (a.get("class") or "", [])

    def handle_endtag(self, tag: str) -> None:
        if tag == "script" and self._script is not None:
            self.scripts.append((self._script, "".join(self._text)))
            self._script = None
        elif tag == "table":
            self._in_table = self._in_body = False
        elif tag == "th" and self._header is not None:
            self._row_name = "".join(self._header).split("(baseline)")[0].strip()
            self._header = None
        elif tag == "td" and self._cell is not None and self._row is not None:
            self._row.append((self._cell[0], "".join(self._cell[1]).strip()))
            self._cell = None
        elif tag == "tr" and self._row is not None:
            if self._row_name:
                self.rows[self._row_name] = self._row
            self._row = None

    def handle_data(self, data: str) -> None:
        if self._script is not None:
            self._text.append(data)
        if self._header is not None:
            self._header.append(data)
        if self._cell is not None:
            self._cell[1].append(data)


def parse(page: str) -> PageParser:
    parser = PageParser()
    parser.feed(page)
    parser.close()
    return parser


# -- fixtures -------------------------------------------------------------------------------


def held_out_flight() -> FlightDataset:
    """A simulated figure 8 with central-difference targets and ingest-like metadata."""
    sim = simulate(trajectory="figure8", duration_s=6.0, seed=5).dataset
    result = differentiate(sim.states(), sim.dt_s, "central")
    frame = sim.frame.copy()
    for j, name in enumerate(DERIVATIVE_COLUMNS):
        frame[name] = result.derivative[:, j]
    streams = [
        {
            "stream": "csv",
            "group": g,
            "count": len(frame),
            "rate_hz": 100.0,
            "time_source": "column",
            "gaps_s": [],
        }
        for g in ("position", "attitude", "velocity", "body_rates", "controls")
    ]
    meta = sim.meta.replace(
        source={"path": "sim/figure8-5.csv", "sha256": "cd" * 32, "format": "csv"},
        streams=streams,
        gaps=[],
        findings=[],
        derivative=dict(result.settings),
    )
    return FlightDataset(frame, meta)


@pytest.fixture(scope="module")
def flights() -> tuple[list[FlightDataset], list[FlightDataset]]:
    """Training flights (the generic_x fixtures, rts targets) and a held-out simulated flight."""
    train = ingest_log(FIXTURES / "circle.csv").datasets
    train += ingest_log(FIXTURES / "figure8.ulg").datasets
    return train, [held_out_flight()]


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory, flights) -> Path:
    """Three model folders: linear, linear without drag (a folder of its own name), nn-bansal."""
    train, _ = flights
    out = tmp_path_factory.mktemp("models")
    fit_models(
        train,
        model=["linear", "nn-bansal"],
        out_dir=out,
        params={"nn-bansal": {"max_epochs": 5, "n_threads": 1}},
    )
    fit_models(
        train, model="linear", out_dir=out / "linear-nodrag", params={"linear": {"drag": False}}
    )
    return out


def rollout(slope: float, horizon_s: float = 1.0, dt_s: float = 0.02) -> dict:
    steps = [round(dt_s * (k + 1), 6) for k in range(round(horizon_s / dt_s))]
    return {
        "horizon_s": horizon_s,
        "steps": steps,
        "pos_err_m": [slope * s**2 for s in steps],
        "vel_err_m_s": [slope * s for s in steps],
        "att_err_rad": [0.5 * slope * s for s in steps],
        "rate_err_rad_s": [0.1 * slope for _ in steps],
        "diverged": 0,
        "starts": 40,
    }


def scp(pos: float, converged: float) -> dict:
    return {
        "windows": 8,
        "converged_frac": converged,
        "pos_rmse_m": pos,
        "att_rmse_rad": pos / 10,
        "control_rmse": pos / 2,
        "median_solve_s": 0.4,
        "p95_solve_s": 0.9,
    }


def one_step(scale: float) -> dict:
    names = ["d_x", "d_y", "d_z", "d_vx", "d_vy", "d_vz"]
    names += ["d_roll", "d_pitch", "d_yaw", "d_wx", "d_wy", "d_wz"]
    out = {n: scale * (1 + 0.1 * k) for k, n in enumerate(names)}
    out["accel"], out["angular_accel"] = 2 * scale, 3 * scale
    return out


def fake_metrics(datasets: list[FlightDataset]) -> dict:
    """Metrics in the layout of sysid.validate.metrics.validate, with known best values:
    linear-nodrag has the best one-step errors, linear the best rollouts, nn-bansal the best SCP
    position error, and linear the highest converged fraction."""
    data = [
        {
            "flight": ds.meta.flight,
            "segment": ds.meta.segment,
            "path": f"data/{ds.meta.flight}.parquet",
            "sha256": "ab" * 32,
            "samples": ds.n_samples,
            "duration_s": ds.duration_s,
        }
        for ds in datasets
    ]
    return {
        "sysid_version": "0.1.0",
        "data": data,
        "derivative_method": "rts",
        "horizon_s": 1.0,
        "integrator": "rk4",
        "dt_s": 0.004,
        "models": {
            "linear": {
                "family": "linear",
                "fit_time_s": 0.02,
                "one_step_rmse": one_step(0.05),
                "rollout": rollout(0.5),
                "scp": scp(0.3, 1.0),
            },
            "linear-nodrag": {
                "family": "linear",
                "fit_time_s": 0.7,
                "one_step_rmse": one_step(0.03),
                "rollout": rollout(0.8),
                "scp": scp(0.2, 0.75),
            },
            "nn-bansal": {
                "family": "nn-bansal",
                "fit_time_s": 1.5,
                "one_step_rmse": one_step(0.2),
                "rollout": rollout(3.0),
                "scp": scp(0.1, 0.5),
            },
            "naive-cv": {
                "family": "naive-cv",
                "fit_time_s": None,
                "one_step_rmse": one_step(1.0),
                "rollout": rollout(6.0),
                "scp": None,
            },
        },
    }


@pytest.fixture(scope="module")
def report(model_dir, flights) -> str:
    _, test = flights
    return build_report(
        [model_dir],
        test,
        metrics=fake_metrics(test),
        command=["sysid", "report", str(model_dir), "--data", "held-out", "-o", "r.html"],
        config={"horizon_s": 1.0, "note": PAYLOAD},
    )


@pytest.fixture(scope="module")
def report_without_metrics(model_dir, flights) -> str:
    _, test = flights
    return build_report([model_dir], test)


@pytest.fixture(scope="module")
def hostile_report(model_dir, flights) -> str:
    """A held-out dataset whose flight name, a finding's message and a stream name are HTML."""
    _, test = flights
    ds = test[0]
    streams = [{**ds.meta.streams[0], "stream": PAYLOAD}, *ds.meta.streams[1:]]
    findings = [
        {
            "check": "velocity_vs_position",
            "signal": "velocity",
            "axis": "x",
            "factor": 1.02,
            "offset_s": 0.0,
            "correlation": 0.99,
            "problem": "scale",
            "message": PAYLOAD,
        }
    ]
    meta = ds.meta.replace(flight=PAYLOAD, streams=streams, findings=findings)
    return build_report([model_dir], [FlightDataset(ds.frame, meta)])


# -- tests ----------------------------------------------------------------------------------


def test_report_has_every_section_with_its_contents(report):
    page = parse(report)
    assert set(SECTIONS) <= page.ids
    for anchor in SECTIONS:
        assert f'href="#{anchor}"' in report  # the table of contents links every section
    for text in ("Consistency findings", "Flight paths", "Training curves", "Measured against"):
        assert text in report
    assert "moment_gain" in report and "± " in report  # coefficients with standard errors
    assert "100 ReLU" in report  # nn-bansal architecture from model.json
    assert "sysid report" in report and "held-out" in report  # the command
    assert "numpy" in report and "plotly" in report and "torch" in report
    # figures: 3-D path, derivatives, training curves, 2 measured-vs-predicted, rollout, SCP
    assert len(page.figures) == 7
    kinds = [json.loads(f)["data"][0]["type"] for f in page.figures]
    assert kinds.count("scatter3d") == 1 and kinds[-1] == "bar"


def test_report_references_nothing_on_the_network(report):
    assert not re.search(r"<script[^>]+src=", report, re.IGNORECASE)
    assert not re.search(r"<link[^>]+href=[\"']https?:", report, re.IGNORECASE)
    assert not re.search(r"<link\b", report, re.IGNORECASE)
    assert "@import" not in report and "url(http" not in report


def test_report_embeds_plotly_js_once(report):
    page = parse(report)
    bundles = [text for _, text in page.scripts if "Plotly" in text and len(text) > 1_000_000]
    assert len(bundles) == 1
    assert len(page.scripts) == 2  # the bundle and the few lines that draw the figures
    assert report.count("plotly.js v") == page.scripts[0][1].count("plotly.js v")


def test_strings_from_logs_are_escaped_and_never_live(hostile_report):
    page = parse(hostile_report)
    assert len(page.scripts) == 2
    for _, text in page.scripts:
        assert "alert(1)" not in text
    assert ESCAPED in hostile_report
    assert hostile_report.count(ESCAPED) >= 3  # flight, stream and finding message
    # Inside figures the flight name is JSON without a raw "<", and escaped for plotly's labels.
    for raw in page.figures:
        assert "<" not in raw
        json.loads(raw)
    assert not re.search(r"<script>alert", hostile_report)


def test_best_value_per_column_is_marked(report):
    rows = parse(report).rows
    assert set(rows) == {"linear", "linear-nodrag", "nn-bansal", "naive-cv"}

    def best(name: str) -> list[bool]:
        return ["best" in cls.split() for cls, _ in rows[name]]

    # columns: accel, angular_accel, 6 per-axis, pos x3, att x3, diverged, SCP x4, fit time
    assert len(rows["linear"]) == 8 + 7 + 4 + 1
    assert all(best("linear-nodrag")[:8]) and not any(best("linear")[:8])
    assert all(best("linear")[8:14]) and not any(best("linear-nodrag")[8:14])
    assert not any(b for name in rows for b in best(name)[14:15])  # diverged is not ranked
    assert best("nn-bansal")[15] and best("linear")[18]  # lowest SCP error, most converged
    assert best("linear")[19] and not best("naive-cv")[19]  # fastest fit; naive has none
    assert not any(best("naive-cv"))
    cls, text = rows["linear-nodrag"][0]
    assert text.startswith(fmt(0.06, TABLE_DIGITS)) and "★" in text and "(best)" in text
    # rollout at 1 s is the last step; at 0.1 s the 5th (steps of 0.02 s)
    assert rows["linear"][8][1].startswith(fmt(0.5 * 0.1**2, TABLE_DIGITS))
    assert rows["linear"][10][1].startswith(fmt(0.5, TABLE_DIGITS))
    assert rows["naive-cv"][19][1] == "—"


def test_rollout_columns_beyond_the_horizon_are_blank(model_dir, flights):
    _, test = flights
    metrics = fake_metrics(test)
    for m in metrics["models"].values():
        m["rollout"] = rollout(1.0, horizon_s=0.5)
    rows = parse(build_report([model_dir], test, metrics=metrics)).rows
    assert rows["linear"][9][1] != "—"  # 0.5 s
    assert rows["linear"][10][1] == "—"  # 1 s is past a 0.5 s horizon


def test_report_without_metrics_scores_one_step_and_marks_the_rest_not_computed(
    report_without_metrics, model_dir, flights
):
    _, test = flights
    page = parse(report_without_metrics)
    assert set(page.rows) == {*MODELS, "naive-cv", "naive-ca"}
    assert f"Rollouts: {NOT_COMPUTED}" in report_without_metrics.replace("&#96;", "`")
    assert f"SCP: {NOT_COMPUTED}" in report_without_metrics.replace("&#96;", "`")
    expected = one_step_rmse(load_model(model_dir / "linear-nodrag"), test)
    assert page.rows["linear-nodrag"][0][1].startswith(fmt(expected["accel"], TABLE_DIGITS))
    assert len(page.rows["linear-nodrag"]) == 8 + 1  # one-step columns and fit time only
    # training on one flight and reporting on another raises no warning about held-out data
    assert "training errors" not in report_without_metrics


def test_report_warns_when_a_flight_was_used_for_training(model_dir, flights):
    train, _ = flights
    page = build_report([model_dir], train)
    assert "was used to fit" in page


def test_write_report_replaces_the_file_atomically(tmp_path, model_dir, flights):
    _, test = flights
    path = tmp_path / "out" / "report.html"
    write_report([model_dir / "linear"], test, path)
    first = path.read_text()
    assert first.startswith("<!DOCTYPE html>")
    with pytest.raises(Exception, match="not a model folder"):
        write_report([tmp_path / "nothing"], test, path)
    assert path.read_text() == first  # a failed build leaves the old report
    assert [p.name for p in path.parent.iterdir()] == ["report.html"]


def test_scp_controls_are_plotted_when_the_metrics_carry_them(model_dir, flights):
    _, test = flights
    metrics = fake_metrics(test)
    for name in ("linear", "linear-nodrag"):
        metrics["models"][name]["scp"]["series"] = [
            {
                "t_s": [0.0, 0.02, 0.04],
                "columns": ["m1", "m2", "m3", "m4"],
                "u": [[0.5] * 4, [0.55] * 4, [0.6] * 4],
                "u_logged": [[0.52] * 4, [0.56] * 4, [0.58] * 4],
            }
        ]
    page = parse(
        build_report([model_dir / "linear", model_dir / "linear-nodrag"], test, metrics=metrics)
    )
    last = json.loads(page.figures[-1])
    assert len(last["data"]) == 4 * 3  # per control: logged and two models
    assert last["data"][0]["name"] == "logged"
