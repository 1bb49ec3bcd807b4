"""The issue's check end to end: a grey-box fitted to simulated generic_x chirp flights (one
per axis), tuned for each autopilot, its predicted step against the simulator's vehicle.

Slow (three minute-long flights and a fit); `test_design.py` checks the same prediction
against the simulator on the vehicle's true grey-box in seconds.
"""

from __future__ import annotations

import json

import pytest

from sysid.cli import main
from sysid.models import load_model
from sysid.tune import tune_model
from tests.tune.helpers import simulated_step

pytestmark = pytest.mark.slow
STEP_DEG_S = 20.0


@pytest.fixture(scope="module")
def chirp_model(tmp_path_factory):
    root = tmp_path_factory.mktemp("chirps")
    logs = []
    for axis in ("roll", "pitch", "yaw"):
        log = root / f"chirp_{axis}.csv"
        assert main(["simulate", "-o", str(log), "--trajectory", "chirp", "--axis", axis,
                     "--chirp-band", "0.2,3", "--duration", "60"]) == 0  # fmt: skip
        logs.append(str(log))
    assert main(["ingest", *logs, "-o", str(root / "chirps")]) == 0
    assert main(["fit", str(root / "chirps"), "-o", str(root / "gb"), "--model", "greybox",
                 "--quiet"]) == 0  # fmt: skip
    return root / "gb"


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_chirp_fitted_greybox_is_tuned_with_a_45_degree_margin(chirp_model, autopilot, tmp_path):
    out = tmp_path / ("g.params" if autopilot == "px4" else "g.parm")
    assert main(["tune", str(chirp_model), "--autopilot", autopilot, "-o", str(out),
                 "--json", str(tmp_path / "t.json")]) == 0  # fmt: skip
    record = json.loads((tmp_path / "t.json").read_text())
    for axis in record["axes"].values():
        assert axis["phase_margin_deg"] >= 45.0


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_chirp_fitted_prediction_matches_the_simulated_vehicle(chirp_model, autopilot):
    result = tune_model(load_model(chirp_model), autopilot, step_deg_s=STEP_DEG_S)
    for design in result.axes:
        flown = simulated_step(result.tuned, design.axis, STEP_DEG_S)
        assert flown.rise_time_s == pytest.approx(design.rise_time_s, rel=0.2), design.axis
        assert abs(flown.overshoot_pct - design.overshoot_pct) <= 5.0, design.axis
