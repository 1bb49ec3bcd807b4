"""The command line as a contract: renamed options keep their old names (with a warning), list
options take comma lists and repeats that add up, flags show no value, `--param` is checked."""

from __future__ import annotations

import pytest
import typer
from conftest import FIXTURES

from sysid.cli import COMMANDS, main
from sysid.cli.options import (
    MODEL_FAMILIES,
    names,
    numbers,
    parse_params,
    rename_deprecated,
)
from sysid.errors import SysidError


class Stop(SysidError):
    """Raised by a stand-in for a stage's function once it has seen its arguments."""


def capture(monkeypatch, target: str) -> dict:
    """Replace `target` (module.function) by one that records its arguments and stops."""
    seen: dict = {}

    def stand_in(*args, **kwargs):
        seen.update(kwargs, args=args)
        raise Stop("stopped")

    monkeypatch.setattr(target, stand_in)
    return seen


def test_rename_deprecated_rewrites_old_names_and_warns_once_per_use():
    warnings: list[str] = []
    args = ["log.csv", "--rate", "50", "--rate=60", "--rated", "--", "--rate"]
    renamed = rename_deprecated(args, {"--rate": "--rate-hz"}, warnings.append)
    assert renamed == ["log.csv", "--rate-hz", "50", "--rate-hz=60", "--rated", "--", "--rate"]
    assert warnings == ["--rate is deprecated and goes in the next release; use --rate-hz"] * 2


def test_ingest_rate_is_a_deprecated_alias_of_rate_hz(monkeypatch, tmp_path, capsys):
    seen = capture(monkeypatch, "sysid.ingest.ingest_log")
    log = str(FIXTURES / "circle.csv")
    assert main(["ingest", log, "-o", str(tmp_path / "x.parquet"), "--rate", "50"]) == 1
    assert seen["args"][1].rate_hz == 50.0
    assert "--rate is deprecated" in capsys.readouterr().err
    assert main(["ingest", log, "-o", str(tmp_path / "x.parquet"), "--rate-hz", "40"]) == 1
    assert seen["args"][1].rate_hz == 40.0
    assert "deprecated" not in capsys.readouterr().err


def test_control_horizon_steps_and_its_old_name(monkeypatch, tmp_path, capsys):
    args = ["control", str(tmp_path), "-o", str(tmp_path / "c.json")]
    # the old name keeps its old meaning, steps, for one release
    assert main([*args, "--horizon", "1"]) == 2
    err = capsys.readouterr().err
    assert "--horizon is deprecated" in err and "use --horizon-steps" in err
    assert "--horizon-steps must be >= 2" in err
    seen = capture(monkeypatch, "sysid.control.run_control")
    assert main([*args, "--horizon", "20"]) == 1
    assert seen["mpc"].horizon_steps == 20
    assert main([*args, "--horizon-steps", "12"]) == 1
    assert seen["mpc"].horizon_steps == 12


def test_report_horizon_is_in_seconds_and_horizon_s_its_old_name(monkeypatch, tmp_path, capsys):
    seen = capture(monkeypatch, "sysid.report.write_report")
    monkeypatch.setattr("sysid.dataset.read_datasets", lambda paths: [])
    args = ["report", str(tmp_path), "--data", str(tmp_path), "-o", str(tmp_path / "r.html")]
    assert main([*args, "--horizon", "0.3"]) == 1
    assert seen["horizon_s"] == 0.3
    assert main([*args, "--horizon-s", "0.2"]) == 1
    assert seen["horizon_s"] == 0.2
    assert "--horizon-s is deprecated" in capsys.readouterr().err


def test_fit_model_takes_comma_lists_and_repeats_that_add_up(monkeypatch, tmp_path):
    seen = capture(monkeypatch, "sysid.fit.fit_models")
    monkeypatch.setattr("sysid.dataset.dataset_files", lambda path: [path])
    monkeypatch.setattr("sysid.dataset.read_datasets", lambda paths: [])
    args = ["fit", str(tmp_path), "-o", str(tmp_path / "m")]
    assert main([*args, "--model", "linear,greybox"]) == 1
    assert seen["model"] == ["linear", "greybox"]
    assert main([*args, "--model", "linear", "--model", "greybox,hybrid"]) == 1
    assert seen["model"] == ["linear", "greybox", "hybrid"]
    assert main([*args, "--model", "greybox"]) == 1
    assert seen["model"] == "greybox"  # one family: saved into -o itself


def test_fit_rejects_an_unknown_family_or_all_with_others_before_loading_anything(capsys):
    assert main(["fit", "nowhere", "-o", "m", "--model", "linear,gp"]) == 2
    assert "unknown family gp" in capsys.readouterr().err
    assert main(["fit", "nowhere", "-o", "m", "--model", "all,linear"]) == 2
    assert "give all alone" in capsys.readouterr().err


def test_the_family_names_the_cli_checks_are_the_models():
    from sysid.models import ALL_MODELS

    assert MODEL_FAMILIES == tuple(ALL_MODELS)


def test_control_wind_and_controller_take_comma_lists_and_repeats(monkeypatch, tmp_path, capsys):
    seen = capture(monkeypatch, "sysid.control.run_control")
    args = ["control", str(tmp_path), "-o", str(tmp_path / "c.json")]
    assert main([*args, "--wind", "0,4.2", "--wind", "8", "--controller", "lqr",
                 "--controller", "mpc"]) == 1  # fmt: skip
    assert seen["winds_m_s"] == [0.0, 4.2, 8.0] and seen["controllers"] == ["lqr", "mpc"]
    assert main(args) == 1
    assert seen["winds_m_s"] == [0.0] and seen["controllers"] == ["lqr", "mpc", "adaptive-mpc"]
    assert main([*args, "--wind", "calm"]) == 2
    assert "--wind 0,4.2" in capsys.readouterr().err


def test_list_parsers_keep_order_and_name_bad_entries():
    assert names(["a,b", "c", "a"], "--x") == ["a", "b", "c"]
    assert names(None, "--x") == []
    with pytest.raises(typer.BadParameter, match="empty entry"):
        names(["a,,b"], "--x")
    assert numbers(["0,4.2", "8"], "--wind") == [0.0, 4.2, 8.0]
    with pytest.raises(typer.BadParameter, match="got 'x'"):
        numbers(["x"], "--wind")


def test_param_keeps_text_for_a_text_key_and_lists_a_familys_keys():
    from sysid.models import ALL_MODELS

    params = parse_params(
        ["greybox.input_lag=none", "greybox.drag=none", "greybox.vehicle=none",
         "greybox.max_nfev=50", "greybox.thrust_tilt=true", "nn-deep.learning_rate=0.01"],
        ALL_MODELS,
    )  # fmt: skip
    assert params["greybox"] == {
        "input_lag": "none", "drag": "none", "vehicle": None, "max_nfev": 50, "thrust_tilt": True,
    }  # fmt: skip
    assert params["nn-deep"] == {"learning_rate": 0.01}
    with pytest.raises(typer.BadParameter, match=r"greybox has no hyperparameter 'lr'.*input_lag"):
        parse_params(["greybox.lr=0.1"], ALL_MODELS)


def test_a_greybox_with_input_lag_none_and_drag_none_fits(tmp_path):
    from sysid.models import ALL_MODELS
    from sysid.sim.synthetic import synthetic_flight

    params = parse_params(["greybox.input_lag=none", "greybox.drag=none"], ALL_MODELS)
    model = ALL_MODELS["greybox"](**params["greybox"])  # was: "input_lag None; use one of ..."
    assert (model.input_lag, model.drag) == ("none", "none")
    model.fit([synthetic_flight(n=500, seed=1)[0]])


def test_param_with_an_unknown_key_is_bad_usage_listing_the_keys(capsys):
    assert main(["fit", "nowhere", "-o", "m", "--model", "greybox", "--param", "greybox.lr=1"]) == 2
    err = capsys.readouterr().err
    assert "TypeError" not in err and "angular_targets" in err


def test_no_flag_shows_a_value_in_help(capsys):
    for command in ("", *(m.__name__.rpartition(".")[2] for m in COMMANDS)):
        assert main([command, "--help"] if command else ["--help"]) == 0
        text = capsys.readouterr().out
        assert "--help" in text
        assert "<bool>" not in text, command
    main(["fit", "--help"])
    (quiet,) = [line for line in capsys.readouterr().out.splitlines() if "--quiet" in line]
    assert quiet.split("--quiet")[1].split()[:2] == ["no", "progress"]  # no value between


def test_simulate_defects_take_comma_lists_and_repeats(monkeypatch, tmp_path):
    seen = capture(monkeypatch, "sysid.sim.export.simulate_log")
    args = ["simulate", "-o", str(tmp_path / "f.csv"), "--defects", "junk-tail,zero-imu-acc"]
    assert main([*args, "--defects", "ground-strike"]) == 1
    defects = seen["args"][0].defects
    assert defects.junk_tail and defects.zero_imu_acc and defects.ground_strike
