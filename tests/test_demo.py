"""`sysid demo` end to end, and its report drawn by headless Chromium (Debian's packages)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
from conftest import REPO

CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"


def browser():
    if not Path(CHROMIUM).exists() or not Path(CHROMEDRIVER).exists():
        pytest.skip(
            "headless Chromium not installed: apt-get install chromium chromium-driver "
            "(.ci/run does this)"
        )
    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is in the [dev] extra")
    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in (
        "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
        "--enable-unsafe-swiftshader", "--use-angle=swiftshader", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run", "--window-size=1600,1200",
    ):  # fmt: skip
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    service = webdriver.ChromeService(executable_path=CHROMEDRIVER)
    return webdriver.Chrome(options=options, service=service)


def checkout_files() -> dict[Path, int]:
    """The files, with their modification times, of the checkout's folders the demo reads or
    once wrote to (reports/, pipelines/, fixtures/)."""
    folders = [REPO / "reports", REPO / "pipelines", REPO / "fixtures"]
    return {p: p.stat().st_mtime_ns for f in folders for p in f.rglob("*") if p.is_file()}


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    """`sysid demo` run from a folder outside the checkout: (that folder, checkout files before,
    checkout files after)."""
    from sysid.cli import main

    cwd = tmp_path_factory.mktemp("elsewhere")
    before = checkout_files()
    old = os.getcwd()
    os.chdir(cwd)
    try:
        assert main(["demo"]) == 0
    finally:
        os.chdir(old)
    return cwd, before, checkout_files()


@pytest.fixture(scope="module")
def demo_out(demo_run):
    return demo_run[0] / "reports" / "demo"


@pytest.fixture(scope="module")
def demo_report(demo_out):
    out = demo_out / "report.html"
    assert out.exists()
    return out


def test_demo_writes_under_the_current_directory_and_nothing_into_the_checkout(demo_run):
    cwd, before, after = demo_run
    assert (cwd / "reports" / "demo" / "metrics.json").exists()
    changed = sorted(str(p) for p in set(before) ^ set(after)) + sorted(
        str(p) for p in set(before) & set(after) if before[p] != after[p]
    )
    assert changed == []


def test_demo_writes_under_o_dir(tmp_path, monkeypatch):
    import inspect

    from sysid.batch.demo import DEMO_OUTPUT
    from sysid.cli.demo import demo

    # the command's default is the library's (the command cannot import it before it runs)
    assert inspect.signature(demo).parameters["output"].default == DEMO_OUTPUT
    seen = {}
    monkeypatch.setattr("sysid.batch.run_demo", lambda **kw: seen.update(kw))
    monkeypatch.setattr("sysid.cli.demo.print_pipeline_result", lambda result: None)
    from sysid.cli import main

    assert main(["demo", "-o", str(tmp_path / "mine")]) == 0
    assert seen["output"] == tmp_path / "mine"


def test_demo_runs_every_input_format_and_every_model_family(demo_report, demo_out):
    import json

    from sysid.batch import read_results

    batch = json.loads((demo_out / "metrics.json").read_text())
    comparison = batch["groups"]["generic_x"]["comparison"]
    assert set(comparison["models"]) == {
        "linear", "greybox", "nn-bansal", "nn-deep", "hybrid", "greybox-wind", "nn-adaptive",
        "naive-cv", "naive-ca",
    }  # fmt: skip
    assert batch["failures"] == {}
    results = read_results(demo_out / "results")
    assert {"circle", "figure8", "sine_xy_mavros", "sine_yz_px4", "waypoints_mavros"} <= set(
        results["flight"].to_pylist()
    )
    html = demo_report.read_text()
    for flight in ("sine_yz_px4", "waypoints_mavros"):
        assert flight in html


def test_demo_models_beat_naive_cv_clearly_and_are_checked_against_the_truth(demo_report, demo_out):
    import json

    batch = json.loads((demo_out / "metrics.json").read_text())
    comparison = batch["groups"]["generic_x"]["comparison"]
    rmse = {n: m["one_step_rmse"]["angular_accel"] for n, m in comparison["models"].items()}
    naive = rmse.pop("naive-cv")
    assert min(rmse.values()) <= 0.3 * naive  # issue 11: was 0.90x
    rows = comparison["truth_comparison"]
    assert {r["model"] for r in rows} >= {"greybox", "hybrid"}
    greybox = [r for r in rows if r["model"] == "greybox"]
    thrust = [r for r in greybox if r["quantity"].startswith("thrust at")]
    assert thrust and all(abs(r["rel_err"]) < 0.03 for r in thrust)
    # the angular data fix the moment per unit command, the gain times the thrust slope
    per_command = [r for r in greybox if r["quantity"].startswith("moment per unit command")]
    assert len(per_command) == 3
    assert all(abs(r["rel_err"]) < 0.05 for r in per_command[:2])  # the gains alone: 10 %
    assert "against the simulator" in demo_report.read_text()


def test_demo_adapts_to_its_held_out_wind_flight_and_beats_naive_cv(demo_report, demo_out):
    import json

    batch = json.loads((demo_out / "metrics.json").read_text())
    comparison = batch["groups"]["generic_x"]["comparison"]
    assert comparison["adapt_s"] == 2.0 and comparison["adapt_mode"] == "online"
    models = comparison["models"]
    rmse = {n: m["one_step_rmse"]["accel"] for n, m in models.items() if not n.startswith("naive")}
    assert min(rmse.values()) <= 0.45 * models["naive-cv"]["one_step_rmse"]["accel"]  # issue 12
    for family in ("greybox-wind", "nn-adaptive"):
        assert models[family]["rollout"]["diverged"] == 0
        assert models[family]["scp"]["converged_frac"] >= 0.9


def test_demo_report_loads_without_errors_and_every_plot_draws(demo_report):
    driver = browser()
    try:
        driver.get(demo_report.as_uri())
        driver.implicitly_wait(2)
        # Figures render lazily: wait until plotly has drawn every one.
        driver.set_script_timeout(120)
        count = driver.execute_async_script(
            """
            const done = arguments[arguments.length - 1];
            const figures = document.querySelectorAll('div.plot');
            const start = Date.now();
            (function poll() {
              const drawn = [...figures].filter(f =>
                f.querySelector('svg.main-svg') || f.querySelector('canvas'));
              if (drawn.length === figures.length || Date.now() - start > 100000) {
                done([figures.length, drawn.length]);
              } else { setTimeout(poll, 250); }
            })();
            """
        )
        total, drawn = count
        assert total > 5
        assert drawn == total, f"{total - drawn} of {total} plots did not draw"
        errors = [entry for entry in driver.get_log("browser") if entry["level"] == "SEVERE"]
        assert errors == [], errors
        screenshot = demo_report.parent / "demo.png"
        driver.save_screenshot(str(screenshot))
        print(f"screenshot: {screenshot}")
    finally:
        driver.quit()


def test_demo_report_has_no_network_references(demo_report):
    import re

    html = demo_report.read_text()
    assert not re.search(r"<script[^>]+src=", html)
    assert not re.search(r"<link[^>]+href=[\"']https?:", html)
    assert html.count("Plotly.newPlot") >= 1


def test_demo_report_names_no_baseline_best_and_fits_1400_px_with_control_and_wind(
    demo_report, tmp_path
):
    driver = browser()
    try:
        driver.get(demo_report.as_uri())
        driver.implicitly_wait(2)
        cards = driver.execute_script(
            """return [...document.querySelectorAll('.card')].map(c => [
                c.querySelector('.label').textContent, c.querySelector('.value').textContent]);"""
        )
        best = {label: value for label, value in cards if label.startswith("Best")}
        assert set(best) == {"Best for prediction", "Best for control", "Best for export"}
        assert not any(value.startswith("naive") for value in best.values()), best
        links = driver.execute_script(
            "return [...document.querySelectorAll('nav.toc a')].map(a => a.getAttribute('href'));"
        )
        assert {"#control", "#wind", "#verdict"} <= set(links)
        for width in (1400, 1024):
            driver.set_window_size(width, 1000)
            sizes = driver.execute_script(
                "return [document.documentElement.scrollWidth, window.innerWidth];"
            )
            shot = tmp_path / f"demo_{width}.png"
            driver.save_screenshot(str(shot))
            print(f"screenshot: {shot} scrollWidth, innerWidth = {sizes}")
            if width == 1400:
                assert sizes[0] <= sizes[1], sizes
            # the comparison table scrolls inside its card, its model column fixed
            sticky = driver.execute_script(
                """const th = document.querySelector('table.comparison tbody th');
                return getComputedStyle(th).position;"""
            )
            assert sticky == "sticky"
    finally:
        driver.quit()
