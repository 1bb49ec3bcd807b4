"""The networks' input lag (`sysid.models.nn_lag`): none by default, estimated from the flights
with ``"auto"``, kept when given, none (and said so) where the data cannot tell it, and old
folders loading with the lag they were fitted with."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sysid.dataset import FlightDataset
from sysid.errors import FitError
from sysid.fit import identification_notes
from sysid.models import BansalNN, DeepNN, load_model, model_inputs
from sysid.models.nn_lag import choose_input_lag
from sysid.sim.synthetic import synthetic_flight

# A lag twice generic_x's 30 ms, so the estimate cannot come from the vehicle file's value
# (the grey-box's starting point).
TRUE_LAG_S = 0.06
NOISE = {"noise_accel_m_s2": 0.3, "noise_angular_rad_s2": 1.0}
SMALL = {"hidden": [16], "max_epochs": 3, "n_threads": 1, "rollout_steps": 0}
AUTO = {**SMALL, "input_lag_s": "auto"}


@pytest.fixture(scope="module")
def lagged() -> list:
    return [synthetic_flight(n=3000, seed=s, lag_s=TRUE_LAG_S, **NOISE)[0] for s in (31, 32)]


@pytest.fixture(scope="module")
def auto_model(lagged) -> BansalNN:
    return BansalNN(**AUTO).fit(lagged)


@pytest.mark.parametrize("kind", ["motors", "wrench_si"])
def test_auto_estimates_a_known_motor_lag(lagged, kind) -> None:
    flights = lagged
    if kind != "motors":  # the same lag on a logged thrust and moments
        flights = [
            synthetic_flight(n=3000, seed=s, lag_s=TRUE_LAG_S, kind=kind, **NOISE)[0]
            for s in (31, 32)
        ]
    choice = choose_input_lag("nn-bansal", "auto", kind, flights)
    assert choice.source == "estimated"
    # 60 s of motor commands excited to 8 Hz: the grey-box's lag has a standard error near
    # 1 % of it (test_greybox's 3 % on 200 s is the same fit); 5 % leaves room for the shorter
    # flights and is still far from the vehicle's 30 ms and from none.
    assert abs(choice.lag_s - TRUE_LAG_S) < 0.05 * TRUE_LAG_S
    assert 0 < choice.stderr_s < 0.02 * TRUE_LAG_S
    assert "estimated from the training flights" in choice.why


def test_a_fitted_net_takes_the_estimate_and_records_how_it_was_found(
    auto_model, lagged, tmp_path: Path
) -> None:
    lag = auto_model.input_lag_s_
    assert auto_model.lag_choice_.source == "estimated"
    np.testing.assert_allclose(lag, np.full(4, auto_model.lag_choice_.lag_s))
    assert abs(lag[0] - TRUE_LAG_S) < 0.05 * TRUE_LAG_S
    # the fit summary's notes say it
    assert any("estimated from the training flights" in n for n in identification_notes(auto_model))
    auto_model.save(tmp_path)
    record = json.loads((tmp_path / "model.json").read_text())
    assert record["hyperparameters"]["input_lag_s"] == "auto"
    assert record["input_lag_s"] == pytest.approx(list(lag))
    assert record["state"]["input_lag"]["source"] == "estimated"
    assert record["state"]["input_lag"]["lag_s"] == pytest.approx(lag[0])
    assert record["identification"]["findings"] == [auto_model.lag_choice_.why]  # the report's
    loaded = load_model(tmp_path)
    assert loaded.lag_choice_ == auto_model.lag_choice_
    np.testing.assert_array_equal(
        model_inputs(loaded, lagged[0]), model_inputs(auto_model, lagged[0])
    )


def test_the_default_is_no_lag_as_given(lagged) -> None:
    model = BansalNN(**SMALL).fit(lagged[:1])
    assert model.input_lag_s == 0.0 and model.input_lag_s_ is None
    assert model.lag_choice_.source == "given"
    assert identification_notes(model) == ("nn-bansal: no input lag (given)",)


def test_a_given_lag_is_kept_and_zero_is_none(lagged) -> None:
    given = DeepNN(**{**SMALL, "hidden": [8, 8]}, input_lag_s=0.02).fit(lagged[:1])
    np.testing.assert_array_equal(given.input_lag_s_, np.full(4, 0.02))
    assert given.lag_choice_.source == "given"
    assert "20.0 ms as given" in given.lag_choice_.why
    none = choose_input_lag("nn-deep", 0, "motors", lagged)
    assert (none.lag_s, none.source) == (0.0, "given")


def test_auto_takes_none_and_says_so_where_the_data_show_no_lag() -> None:
    # motors without a lag: the grey-box's lag runs to its lower bound
    flights = [synthetic_flight(n=2000, seed=s, lag_s=0.0, **NOISE)[0] for s in (41, 42)]
    model = BansalNN(**AUTO).fit(flights)
    assert model.input_lag_s_ is None
    assert model.lag_choice_.source == "none"
    note = " ".join(identification_notes(model))
    assert "no input lag" in note and "pass input_lag_s to set one" in note


def test_auto_takes_none_for_attitude_setpoints_and_says_why(lagged) -> None:
    choice = choose_input_lag("nn-deep", "auto", "attitude_thrust", lagged)
    assert (choice.lag_s, choice.source) == (0.0, "none")
    assert "attitude loop" in choice.why


def test_auto_takes_none_when_the_estimating_fit_fails(lagged) -> None:
    # 15 rows: too few for the grey-box, which refuses (it asks for 20)
    short = FlightDataset(lagged[0].frame.iloc[:15].reset_index(drop=True), lagged[0].meta)
    choice = choose_input_lag("nn-bansal", "auto", "motors", [short])
    assert (choice.lag_s, choice.source) == (0.0, "none")
    assert "grey-box fit that estimates it failed" in choice.why


@pytest.mark.parametrize("bad", ["fit", -0.01, float("nan"), True])
def test_a_lag_that_is_neither_auto_nor_seconds_is_refused(bad, lagged) -> None:
    with pytest.raises(FitError, match="input_lag_s"):
        BansalNN(**{**SMALL, "input_lag_s": bad}).fit(lagged[:1])


def test_a_folder_written_before_auto_loads_with_the_lag_it_was_fitted_with(
    lagged, tmp_path: Path
) -> None:
    old = BansalNN(**SMALL).fit(lagged[:1])
    old.save(tmp_path)
    path = tmp_path / "model.json"
    record = json.loads(path.read_text())
    # as written before: no input_lag_s hyperparameter (the oldest) and no state.input_lag
    del record["hyperparameters"]["input_lag_s"]
    del record["state"]["input_lag"], record["identification"]
    path.write_text(json.dumps(record))
    loaded = load_model(tmp_path)
    assert loaded.input_lag_s == 0.0
    assert loaded.input_lag_s_ is None and loaded.lag_choice_ is None
    u = model_inputs(loaded, lagged[0])[:5]
    np.testing.assert_array_equal(u, lagged[0].frame[list(old.input_columns)].to_numpy()[:5])
    states = np.zeros((5, 12))
    np.testing.assert_array_equal(loaded.derivative(states, u), old.derivative(states, u))
