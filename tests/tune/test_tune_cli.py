"""`sysid tune` and `sysid simulate --gains` on the command line, and the report's section."""

from __future__ import annotations

import json

import pytest

from sysid.cli import main
from sysid.report.tune_section import tune_context
from tests.tune.helpers import truth_greybox


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    path = tmp_path_factory.mktemp("tune") / "greybox"
    truth_greybox().save(path)
    return path


CASES = [("px4", ".params", "pitch"), ("ardupilot", ".parm", "roll")]


@pytest.mark.parametrize(("autopilot", "suffix", "axis"), CASES)
def test_tune_then_simulate_flies_the_predicted_step(tmp_path, model_dir, autopilot, suffix, axis):
    gains, predicted = tmp_path / f"gains{suffix}", tmp_path / "tune.json"
    code = main(["tune", str(model_dir), "--autopilot", autopilot, "-o", str(gains),
                 "--json", str(predicted)])  # fmt: skip
    assert code == 0
    record = json.loads(predicted.read_text())
    assert record["autopilot"] == autopilot and record["step_deg_s"] == 20.0
    assert all(a["phase_margin_deg"] >= 45 for a in record["axes"].values())
    flight = tmp_path / "steps.csv"
    code = main(["simulate", "-o", str(flight), "--gains", str(gains), "--trajectory",
                 "rate-steps", "--axis", axis, "--step-deg-s", "20", "--duration", "5",
                 "--no-noise"])  # fmt: skip
    assert code == 0
    measured = json.loads((tmp_path / "steps.csv.sim.json").read_text())["rate_loop"]["measured"]
    want = record["axes"][axis]
    assert measured["rise_time_s"] == pytest.approx(want["rise_time_s"], rel=0.2)
    assert abs(measured["overshoot_pct"] - want["overshoot_pct"]) <= 5.0
    context = tune_context(predicted, lambda fig, caption: {"fig": fig, "caption": caption})
    assert [r["axis"] for r in context["rows"]] == ["roll", "pitch", "yaw"]
    assert len(context["bode"]["fig"].data) == 6  # magnitude and phase per axis


def test_an_existing_output_needs_force_and_nothing_is_written(tmp_path, model_dir, capsys):
    gains, predicted = tmp_path / "gains.params", tmp_path / "tune.json"
    gains.write_text("keep me\n")
    code = main(["tune", str(model_dir), "--autopilot", "px4", "-o", str(gains),
                 "--json", str(predicted)])  # fmt: skip
    assert code == 1
    assert "--force" in capsys.readouterr().err
    assert gains.read_text() == "keep me\n" and not predicted.exists()
    assert main(["tune", str(model_dir), "--autopilot", "px4", "-o", str(gains), "--force"]) == 0
    assert "MC_ROLLRATE_P" in gains.read_text()


def test_a_gains_file_must_carry_its_autopilots_suffix(tmp_path, model_dir):
    out = tmp_path / "gains.params"
    assert main(["tune", str(model_dir), "--autopilot", "ardupilot", "-o", str(out)]) == 2
    assert not out.exists()


def test_unidentified_moment_gains_name_the_fix_and_write_nothing(tmp_path, capsys):
    model = truth_greybox()
    model.identification_ = {"not_identified": ["moment_gain[1] (pitch): not identified"]}
    model.save(tmp_path / "gb")
    out = tmp_path / "gains.parm"
    assert main(["tune", str(tmp_path / "gb"), "--autopilot", "ardupilot", "-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert "moment gains are not identified" in err and "--trajectory chirp" in err
    assert not out.exists()


def test_a_network_family_is_refused_naming_the_grey_box(tmp_path, capsys):
    from sysid.models import BansalNN
    from sysid.sim import SimConfig, simulate

    data = simulate(SimConfig(trajectory="hover", duration_s=3.0, takeoff_land=False)).truth
    BansalNN(max_epochs=1).fit([data]).save(tmp_path / "nn")
    out = tmp_path / "gains.params"
    assert main(["tune", str(tmp_path / "nn"), "--autopilot", "px4", "-o", str(out)]) == 1
    assert "--model greybox" in capsys.readouterr().err
    assert not out.exists()


def test_rate_steps_need_a_gains_file(tmp_path):
    code = main(["simulate", "-o", str(tmp_path / "x.csv"), "--trajectory", "rate-steps"])
    assert code == 2
