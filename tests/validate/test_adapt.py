"""Validation with adaptation, on simulated calm and windy flights (sidecars moved aside)."""

from __future__ import annotations

import copy
import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from wind_flights import wind_flight  # noqa: E402

from sysid.models import GreyBox, GreyBoxWind, NNAdaptive  # noqa: E402
from sysid.validate import validate_metrics  # noqa: E402

ADAPT_S = 4.0


@pytest.fixture(scope="module")
def flights(tmp_path_factory) -> dict:
    folder = tmp_path_factory.mktemp("wind")
    specs = {
        "calm": {"seed": 1},
        "w4": {"speed_m_s": 4.0, "from_deg": 90.0, "seed": 2},
        "w8": {"speed_m_s": 8.0, "from_deg": 30.0, "seed": 3},
        "calm_test": {"seed": 4},
        "dryden": {"speed_m_s": 8.0, "from_deg": 30.0, "seed": 5, "profile": "dryden"},
    }
    return {name: wind_flight(folder, name, **kw) for name, kw in specs.items()}


@pytest.fixture(scope="module")
def models(flights) -> tuple[GreyBoxWind, GreyBox, NNAdaptive]:
    train = [flights["calm"][0], flights["w4"][0]]
    adaptive = NNAdaptive(max_epochs=40, n_threads=1)
    return GreyBoxWind().fit(train), GreyBox().fit(train), adaptive.fit(train)


def restore_truth(flight: tuple) -> None:
    """Give the held-out flight its truth (after the fit), in its metadata as ingest would
    have carried it: validation compares with it, no model reads it."""
    ds, aside = flight
    ds.meta = ds.meta.replace(sim_truth=json.loads(Path(aside).read_text()))


def test_adapt_uses_only_samples_before_until_s(flights, models) -> None:
    ds = flights["w8"][0]
    until = float(ds.frame["t"].iloc[0]) + ADAPT_S
    frame = ds.frame.copy()
    later = frame["t"] >= until
    rng = np.random.default_rng(0)
    for col in ("vx", "vy", "d_vx", "d_vy", "m1", "m2"):
        frame.loc[later, col] = rng.normal(0, 50, int(later.sum()))
    corrupt = type(ds)(frame, ds.meta)
    a = copy.deepcopy(models[0]).adapt(ds, until_s=until)
    b = copy.deepcopy(models[0]).adapt(corrupt, until_s=until)
    np.testing.assert_array_equal(a.wind_m_s_, b.wind_m_s_)


def test_steady_8_m_s_wind_is_estimated_and_scored_near_calm_air(flights, models) -> None:
    restore_truth(flights["w8"])
    windy = validate_metrics(list(models), [flights["w8"][0]], adapt_s=ADAPT_S, horizon_s=0.5)
    calm = validate_metrics(list(models), [flights["calm_test"][0]], adapt_s=ADAPT_S, horizon_s=0.5)
    assert windy.adapt_s == ADAPT_S and windy.to_json()["adapt_mode"] == "window"
    assert {"naive-cv", "naive-ca"} <= set(windy.models)
    families = ("greybox", "greybox-wind", "nn-adaptive")
    best = min(families, key=lambda n: windy.models[n].one_step_rmse["accel"])
    assert best != "greybox"
    ratio = windy.models[best].one_step_rmse["accel"] / calm.models[best].one_step_rmse["accel"]
    assert ratio <= 1.5
    (est,) = windy.models["greybox-wind"].wind_estimate
    truth = np.asarray(est["truth_m_s"])
    error = np.linalg.norm(np.asarray(est["wind_m_s"]) - truth)
    assert error <= max(0.5, 0.1 * np.linalg.norm(truth))
    assert windy.models["greybox-wind"].rollout.diverged == 0
    assert windy.models["nn-adaptive"].rollout.diverged == 0
    assert windy.models["nn-adaptive"].wind_estimate is None  # a head is not a wind


def test_in_turbulence_online_adaptation_halves_the_grey_box_error(flights, models) -> None:
    metrics = validate_metrics(
        list(models), [flights["dryden"][0]], adapt_s=ADAPT_S, adapt_mode="online", horizon_s=0.5
    )
    still = metrics.models["greybox"].one_step_rmse["accel"]
    for family in ("greybox-wind", "nn-adaptive"):
        assert metrics.models[family].one_step_rmse["accel"] <= 0.5 * still, family
        assert metrics.models[family].rollout.diverged == 0, family


def test_nn_adaptive_adapts_its_head_from_samples_before_until_s_only(flights, models) -> None:
    ds = flights["w8"][0]
    until = float(ds.frame["t"].iloc[0]) + ADAPT_S
    frame = ds.frame.copy()
    later = frame["t"] >= until
    frame.loc[later, ["vx", "d_vx", "m1"]] = 50.0
    corrupt = type(ds)(frame, ds.meta)
    model = models[2]
    a = copy.deepcopy(model).adapt(ds, until_s=until)
    b = copy.deepcopy(model).adapt(corrupt, until_s=until)
    np.testing.assert_array_equal(a.head_, b.head_)
    assert not np.array_equal(a.head_, model.head_)  # the model itself is left alone
    np.testing.assert_array_equal(model.head_, model.pooled_head_)


def test_nn_adaptive_online_prediction_uses_only_samples_strictly_before(flights, models) -> None:
    ds = flights["dryden"][0]
    t = ds.frame["t"].to_numpy()
    from_s = float(t[0]) + ADAPT_S
    model = copy.deepcopy(models[2]).adapt(ds, until_s=from_s)
    n = int(np.searchsorted(t, from_s)) + 150
    frame = ds.frame.copy()
    frame.loc[n:, ["vx", "vz", "wx", "d_vz"]] += 3.0
    corrupt = type(ds)(frame, ds.meta)
    clean = model.predict_online(ds, from_s=from_s).derivatives
    dirty = model.predict_online(corrupt, from_s=from_s).derivatives
    # Row n's prediction reads its own state, but its head has seen samples < n only.
    np.testing.assert_allclose(dirty[:n], clean[:n])
    assert not np.allclose(dirty[n + 2 :], clean[n + 2 :])


def test_greybox_wind_normalises_each_datasets_commands_as_the_grey_box_does(tmp_path):
    # PWM and normalised logs of one vehicle pool: the wind model sees the grey-box's control
    # space, after a save and load too.
    from sysid.ingest import IngestOptions, ingest_log
    from sysid.models import GreyBox, load_model
    from sysid.models.greybox_wind import GreyBoxWind
    from sysid.sim.fixtures import FIXTURES_DIR
    from sysid.validate.scoring import one_step_rmse

    options = IngestOptions(deriv="savgol")
    train = [
        ds
        for name in ("circle.csv", "sine_xy_mavros.bag")
        for ds in ingest_log(FIXTURES_DIR / name, options).datasets
    ]
    model = GreyBoxWind().fit(train)
    model.save(tmp_path / "gw")
    loaded = load_model(tmp_path / "gw")
    grey = GreyBox().fit(train)
    for ds in train:
        limit = 3.0 * one_step_rmse(grey, [ds])["accel"]
        assert one_step_rmse(model, [ds])["accel"] < limit, ds.name
        assert one_step_rmse(loaded, [ds])["accel"] < limit, ds.name
