"""Model families on the real NanoBench Crazyflie flights, on the split and on the swapped split.

The goals are checked on the flights as ingested and scored by `sysid.fit.one_step_rmse`, and
on the same flights cut at the first touch-down (`sysid.models.base.touchdown_row`): ingest ends
a segment at the *last* sample above lift-off height, so in 13 of the 18 flights the landing
impact (-10 to -22 m/s^2 for a few samples) and the bounce after it are scored. Those rows are
ground contact, no flight model predicts them, and they carry 70-85 % of the squared one-step
error of the physics models on the flights that have them. The goals on `accel` are asserted on
the cut flights; on the flights as ingested the families keep their order.

Networks stop early on held-out training flights, never on the validation flights. The goals
here are one step ahead, so every family is fitted one step ahead (`ONE_STEP`: the grey-box by
equation error, the networks without their multi-step stage); the defaults, with those stages,
are held on these flights by `bench/accuracy.py`'s guard (tests/test_accuracy_bench.py).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from sysid.dataset import FlightDataset
from sysid.fit import read_split
from sysid.ingest import IngestOptions, ingest_log
from sysid.models import ALL_MODELS
from sysid.models.base import touchdown_row
from sysid.validate.scoring import one_step_rmse

REPO = Path(__file__).resolve().parents[2]
SPLIT = REPO / "pipelines" / "nanobench-split.toml"
NETS = {"n_threads": 1, "rollout_steps": 0}
ONE_STEP = {
    "linear": {},
    "greybox": {"objective": "equation"},
    "hybrid": {**NETS, "greybox": {"objective": "equation"}},
}
FAST = ("linear", "greybox", "nn-bansal", "hybrid")


def until_touchdown(ds: FlightDataset) -> FlightDataset:
    """The flight up to its first touch-down."""
    row = touchdown_row(-ds.frame["z"].to_numpy())
    if row is None:
        return ds
    return FlightDataset(ds.frame.iloc[:row].reset_index(drop=True), ds.meta)


@pytest.fixture(scope="module")
def nanobench() -> dict[str, list[FlightDataset]]:
    # module-scoped, so it cannot take the shared_data fixture; the tests do, and skip with it
    data = REPO.parent / "shared" / "data" / "nanobench"
    if not data.is_dir():
        pytest.skip(f"NanoBench flights not found at {data}")
    options = IngestOptions(deriv="savgol")
    datasets = [
        ds for path in sorted(data.glob("*.csv")) for ds in ingest_log(path, options).datasets
    ]
    chosen = read_split(SPLIT).select(datasets)
    assert len(chosen.train) == 12 and len(chosen.val) == 6
    return {"train": chosen.train, "val": chosen.val}


def fit_and_score(
    names: tuple[str, ...], train: list[FlightDataset], val: list[FlightDataset]
) -> dict[str, dict[str, dict[str, float]]]:
    cut = [until_touchdown(ds) for ds in val]
    out = {}
    for name in names:
        kwargs = ONE_STEP.get(name, NETS)
        model = ALL_MODELS[name](**kwargs).fit(train)
        out[name] = {"raw": one_step_rmse(model, val), "cut": one_step_rmse(model, cut)}
    return out


@pytest.fixture(scope="module")
def on_split(nanobench) -> dict[str, dict[str, dict[str, float]]]:
    return fit_and_score(FAST, nanobench["train"], nanobench["val"])


@pytest.fixture(scope="module")
def on_swapped_split(nanobench) -> dict[str, dict[str, dict[str, float]]]:
    return fit_and_score(("linear", "greybox", "hybrid"), nanobench["val"], nanobench["train"])


def test_touchdown_cut_removes_the_landing_impact(shared_data, nanobench) -> None:
    for ds in nanobench["val"]:
        cut = until_touchdown(ds)
        assert cut.n_samples > 0.9 * ds.n_samples
        assert abs(cut.frame["d_vz"]).max() < 5.0


def test_best_family_is_below_half_a_metre_per_second_squared(shared_data, on_split) -> None:
    best = min(r["cut"]["accel"] for r in on_split.values())
    assert best < 0.5


def test_hybrid_is_at_least_20_percent_better_than_linear(shared_data, on_split) -> None:
    assert on_split["hybrid"]["cut"]["accel"] < 0.8 * on_split["linear"]["cut"]["accel"]
    assert on_split["hybrid"]["raw"]["accel"] < on_split["linear"]["raw"]["accel"]


def test_greybox_is_not_worse_than_linear_overall_and_vertically(shared_data, on_split) -> None:
    gb, lin = on_split["greybox"], on_split["linear"]
    for scored in ("raw", "cut"):
        assert gb[scored]["accel"] < lin[scored]["accel"]
        assert gb[scored]["d_vz"] < lin[scored]["d_vz"]


def test_networks_beat_linear(shared_data, on_split) -> None:
    for name in ("nn-bansal", "hybrid"):
        assert on_split[name]["cut"]["accel"] < on_split["linear"]["cut"]["accel"]
        assert on_split[name]["raw"]["accel"] < on_split["linear"]["raw"]["accel"]


def test_physics_gains_hold_on_the_swapped_split(shared_data, on_swapped_split) -> None:
    lin = on_swapped_split["linear"]
    for name in ("greybox", "hybrid"):
        for scored in ("raw", "cut"):
            assert on_swapped_split[name][scored]["accel"] < lin[scored]["accel"]
    assert on_swapped_split["hybrid"]["cut"]["accel"] < 0.85 * lin["cut"]["accel"]


@pytest.mark.slow
def test_deep_network_beats_linear(shared_data, nanobench, on_split) -> None:
    deep = fit_and_score(("nn-deep",), nanobench["train"], nanobench["val"])["nn-deep"]
    assert deep["cut"]["accel"] < on_split["linear"]["cut"]["accel"]
    assert deep["raw"]["accel"] < on_split["linear"]["raw"]["accel"]
