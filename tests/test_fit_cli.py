from __future__ import annotations

import json

import pytest

from sysid.cli import main
from sysid.sim.fixtures import FIXTURES_DIR


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    out = tmp_path_factory.mktemp("data") / "data"
    logs = [str(FIXTURES_DIR / n) for n in ("circle.csv", "figure8.ulg", "sine_xy_mavros.bag")]
    assert main(["ingest", *logs, "--deriv", "savgol", "--rate-hz", "100", "-o", str(out)]) == 0
    return out


def test_fit_prints_one_step_rmse_per_group_and_saves_the_model(data, tmp_path, capsys):
    split = tmp_path / "split.toml"
    split.write_text('[split]\ntrain = ["circle", "figure8"]\nval = ["sine_xy_mavros"]\n')
    code = main(["fit", str(data), "--split", str(split), "--model", "greybox",
                 "-o", str(tmp_path / "gb")])  # fmt: skip
    assert code == 0
    output = capsys.readouterr().out
    assert "one-step RMSE on the validation flights" in output
    for column in ("accel", "ang. accel", "d_vz"):
        assert column in output
    manifest = json.loads((tmp_path / "gb" / "model.json").read_text())
    assert manifest["family"] == "greybox"
    assert manifest["fit_time_s"] > 0


def test_fit_all_writes_one_folder_per_family(data, tmp_path):
    # one folder per family is the point; the multi-step stages are tested in tests/models
    quick = ["greybox.objective=equation"]
    quick += [f"{net}.rollout_steps=0" for net in ("nn-bansal", "nn-deep", "hybrid")]
    quick += [f"{net}.max_epochs=5" for net in ("nn-bansal", "nn-deep", "hybrid", "nn-adaptive")]
    params = [arg for q in quick for arg in ("--param", q)]
    code = main(["fit", str(data), "--model", "all", "-o", str(tmp_path / "m"), *params])
    assert code == 0
    assert {p.name for p in (tmp_path / "m").iterdir()} == {
        "linear", "greybox", "nn-bansal", "nn-deep", "hybrid", "greybox-wind", "nn-adaptive"
    }  # fmt: skip


def test_fitting_a_log_without_controls_is_a_clear_error(tmp_path, capsys):
    import pandas as pd

    out = tmp_path / "nocontrols"
    # A CSV without motor columns ingests with control kind none: inspectable, not fittable.
    frame = pd.read_csv(FIXTURES_DIR / "circle.csv")
    frame.drop(columns=[c for c in frame.columns if c.startswith("m")]).to_csv(
        tmp_path / "f.csv", index=False
    )
    assert main(["ingest", str(tmp_path / "f.csv"), "--deriv", "central", "-o", str(out)]) == 0
    assert main(["fit", str(out), "--model", "greybox", "-o", str(tmp_path / "gb")]) == 1
    assert "none" in capsys.readouterr().err
    assert not (tmp_path / "gb").exists()


def test_fit_with_an_unknown_family_lists_the_known_ones(data, tmp_path, capsys):
    assert main(["fit", str(data), "--model", "gp", "-o", str(tmp_path / "x")]) == 2
    assert "nn-bansal" in capsys.readouterr().err


def test_fit_takes_a_familys_hyperparameter_and_names_an_unknown_one(data, tmp_path, capsys):
    out = tmp_path / "gb"
    args = ["fit", str(data), "--model", "greybox", "-o", str(out)]
    assert main([*args, "--param", "greybox.angular_targets=rates"]) == 0
    manifest = json.loads((out / "model.json").read_text())
    assert manifest["hyperparameters"]["angular_targets"] == "rates"
    assert main([*args, "--param", "gp.depth=3"]) == 2
    assert "unknown family 'gp'" in capsys.readouterr().err
    assert main([*args, "--param", "greybox.no_such_setting=1"]) == 2
    assert "no_such_setting" in capsys.readouterr().err


def test_fit_drop_near_ground_leaves_those_samples_out_and_says_how_many(data, tmp_path, capsys):
    assert main(["fit", str(data), "--model", "linear", "-o", str(tmp_path / "all")]) == 0
    capsys.readouterr()
    code = main(["fit", str(data), "--model", "linear", "--drop-near-ground",
                 "-o", str(tmp_path / "away")])  # fmt: skip
    assert code == 0
    line = next(s for s in capsys.readouterr().out.splitlines() if "near-ground" in s)
    left_out, of = (int(w) for w in line.split() if w.isdigit())
    assert 0 < left_out < of
    coefficients = [
        json.loads((tmp_path / name / "model.json").read_text())["coefficients"]
        for name in ("all", "away")
    ]
    assert coefficients[0] != coefficients[1]
    # the online force is chosen on the stretches away from the ground too
    from sysid.dataset import read_datasets
    from sysid.models import load_model
    from sysid.prep.ground import without_near_ground
    from sysid.validate.rollout import online_force_record

    away = load_model(tmp_path / "away")
    stretches = without_near_ground(read_datasets(data))[0]
    assert away.online_force_ == online_force_record(away, stretches)
    assert away.online_force_ != online_force_record(away, read_datasets(data))
