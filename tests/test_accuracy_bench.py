"""The accuracy benchmark's regression guard (`bench/accuracy.py`) against its committed results.

A change that makes a family's one-step accel or 50-step position error worse than
``bench/results/accuracy.json`` by more than the committed seed spread (at least 2 %) fails
here, unless the same change commits new results (and says why in its message).
"""

from __future__ import annotations

import copy
import json
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))

import accuracy  # noqa: E402


@pytest.fixture
def committed() -> dict:
    return json.loads(accuracy.RESULTS.read_text())


def test_the_committed_results_hold_every_fold_family_and_horizon(committed):
    folds = committed["folds"]
    assert sorted(f["held_out"] for f in folds) == [
        "circle",
        "figure8",
        "helix",
        "linear_ramp",
        "oval",
        "star",
    ]
    for fold in folds:
        assert {"naive-cv", "naive-ca", "greybox", "nn-bansal"} <= set(fold["families"])
        fitted = set(fold["families"]) - {"naive-cv", "naive-ca"}
        plain = {name for name in fitted if not name.endswith(accuracy.ONLINE)}
        assert {name + accuracy.ONLINE for name in plain} <= fitted
        for name in plain:
            force = fold["families"][name + accuracy.ONLINE]
            chosen = f"{force['online_force_s']:g}"
            assert chosen in force["online_force_chosen_on"]["pos_m_at_horizon"]
            # the estimate changes the linear acceleration only
            assert force["angular_accel"] == fold["families"][name]["angular_accel"]
        for family in fold["families"].values():
            assert family["accel"] > 0 and family["angular_accel"] > 0
            assert set(family["horizons"]) == {"1", "10", "25", "50"}
            for cell in family["horizons"].values():
                assert set(cell) == {"pos_m", "vel_m_s", "att_rad", "rate_rad_s"}


def test_the_guard_passes_the_committed_results_and_flags_a_worse_family(committed):
    assert accuracy.regressions(committed, committed) == []
    worse = copy.deepcopy(committed)
    fold = worse["folds"][0]
    fold["families"]["greybox"]["accel"] *= 1.10
    fold["families"]["linear"]["horizons"]["50"]["pos_m"] *= 1.10
    found = accuracy.regressions(worse, committed)
    assert len(found) == 2
    assert any("greybox/accel" in line for line in found)
    assert any("linear/pos_m_50" in line for line in found)


def test_the_guard_allows_the_measured_seed_spread(committed):
    within = copy.deepcopy(committed)
    for fold in within["folds"]:
        spread = fold.get("seed_spread") or committed["seed_spread"]
        for name, family in fold["families"].items():
            family["accel"] *= 1 + 0.9 * max(0.02, spread[name]["accel"])
    assert accuracy.regressions(within, committed) == []


def test_naive_ca_holds_the_previous_acceleration():
    import numpy as np
    import pandas as pd

    class Flight:
        def __init__(self, frame):
            self.frame = frame

    n, dt = 80, 0.01
    t = np.arange(n) * dt
    accel = 2.0  # constant: naive-ca is exact
    frame = pd.DataFrame({"t": t})
    for axis in "xyz":
        frame[axis] = 0.5 * accel * t**2 if axis == "x" else 0.0
        frame["v" + axis] = accel * t if axis == "x" else 0.0
        frame["d_v" + axis] = accel if axis == "x" else 0.0
    for name in ("roll", "pitch", "yaw", "wx", "wy", "wz", "d_wx", "d_wy", "d_wz"):
        frame[name] = 0.0
    scores = accuracy.naive_ca_scores([Flight(frame)], dt)
    assert scores["accel"] == pytest.approx(0.0)
    assert scores["horizons"]["50"]["pos_m"] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.slow
def test_quick_run_matches_the_committed_results(shared_data, tmp_path):
    assert accuracy.main(["--quick", "--quiet", "--out", str(tmp_path / "a.json")]) == 0


@pytest.mark.slow
def test_the_guard_fails_on_a_grey_box_without_drag(shared_data, tmp_path, capsys):
    argv = ["--quick", "--quiet", "--family", "greybox", "--param", "greybox.drag=none"]
    assert accuracy.main(argv) == 1
    assert "greybox/" in capsys.readouterr().out


def test_the_spread_skips_a_family_fitted_on_the_first_seed_only():
    def fold(**families):
        cells = {"50": {"pos_m": 1.0}}
        return {
            "families": {
                n: {"accel": a, "horizons": {"50": {**cells["50"]}}} for n, a in families.items()
            }
        }

    runs = [[fold(greybox=1.0, hybrid=1.0)], [fold(hybrid=1.1)]]
    spread = accuracy.seed_spread(runs)[0]
    assert spread["greybox"]["accel"] == 0.0
    assert spread["hybrid"]["accel"] == pytest.approx(0.1)
    assert accuracy._seeded_only(["greybox", "hybrid"], ["hybrid", "nn-deep"]) == ["hybrid"]
    assert accuracy._seeded_only(None, ["hybrid", "nn-deep"]) == ["hybrid", "nn-deep"]
