"""The command line's tables fit an 80-column terminal: names whole, nothing cut with "…"."""

from __future__ import annotations

from types import SimpleNamespace as NS

import pytest
from rich.console import Console

import sysid.cli.printing as printing
from sysid.cli.options import MODEL_FAMILIES

NAMES = (*MODEL_FAMILIES, "naive-cv", "naive-ca")


@pytest.fixture
def console(monkeypatch):
    console = Console(width=80, record=True, force_terminal=False, color_system=None)
    monkeypatch.setattr(printing, "out", console)
    return console


def lines(console: Console) -> list[str]:
    text = console.export_text()
    assert "…" not in text
    found = text.splitlines()
    assert max(len(line) for line in found) <= 80
    return found


def verdict() -> NS:
    rows = [
        NS(name=n, baseline=n.startswith("naive"), pos_err_m=0.0123 * (i + 1),
           att_err_rad=1.23e-3, accel=0.4172, angular_accel=12.34)
        for i, n in enumerate(NAMES)
    ]  # fmt: skip
    picks = [NS(use=u, name="greybox-wind", value=0.0123, unit="m", reason="lowest")
             for u in ("prediction", "control", "export")]  # fmt: skip
    return NS(horizon_s=0.5, primary_label="position error at 0.5 s", rows=rows, picks=picks)


def test_the_fit_table_fits_80_columns_with_every_family_whole(console):
    columns = ["accel", "angular_accel", "d_vx", "d_vy", "d_vz", "d_wx", "d_wy", "d_wz"]
    models = {
        n: NS(rmse={c: 0.123456 * (i + 1) for c in columns}, fit_time_s=123.4, notes=[], quality=[])
        for i, n in enumerate(MODEL_FAMILIES)
    }
    report = NS(evaluated_on="val", models=models, skipped={}, near_ground_dropped=None,
                out_dir="models")  # fmt: skip
    printing.print_fit_report(report)
    found = lines(console)
    for name in MODEL_FAMILIES:
        assert any(line.startswith(f"{name} ") for line in found), name


def test_the_metrics_and_verdict_tables_fit_80_columns_with_every_name_whole(console, monkeypatch):
    class Rollout:
        diverged = 0

        def at(self, horizon_s):
            return 0.0123 * horizon_s

    scp = NS(pos_rmse_m=0.05, control_rmse=0.01, converged_frac=1.0)
    models = {n: NS(one_step_rmse={"accel": 0.417, "angular_accel": 12.3}, rollout=Rollout(),
                    scp=scp, online_force_s=None) for n in NAMES}  # fmt: skip
    models["greybox"].online_force_s = 0.2
    monkeypatch.setattr("sysid.validate.verdict.verdict", lambda metrics, horizon_s: verdict())
    printing.print_metrics(NS(models=models, extra={}))
    found = lines(console)
    assert "online force estimate" in " ".join(found) and "greybox 0.2 s" in " ".join(found)
    for name in NAMES:
        assert any(line.startswith(f"{name} ") for line in found), name
        assert any(line.startswith(f"{name} (baseline)") for line in found) == name.startswith(
            "naive"
        )
