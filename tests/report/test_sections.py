"""Section contexts: the comparison table reads the typed metrics, horizons by RolloutCurve.at."""

from __future__ import annotations

from sysid.report.sections import TABLE_DIGITS, comparison_context, fmt, summary_cards
from sysid.validate.results import Metrics, ModelScores, RolloutCurve
from sysid.validate.verdict import verdict


def _curve(n: int, dt: float, slope: float) -> RolloutCurve:
    steps = tuple(round(dt * (k + 1), 9) for k in range(n))
    return RolloutCurve(
        horizon_s=steps[-1],
        steps=steps,
        pos_err_m=tuple(slope * s for s in steps),
        vel_err_m_s=(0.0,) * n,
        att_err_rad=tuple(2 * slope * s for s in steps),
        rate_err_rad_s=(0.0,) * n,
        diverged=1,
        starts=40,
    )


def test_rollout_cells_are_the_curve_at_each_horizon_and_blank_past_it():
    metrics = Metrics(
        models={
            "a": ModelScores("linear", rollout=_curve(100, 0.01, 1.0), fit_time_s=2.0),
            "b": ModelScores("linear", rollout=_curve(50, 0.01, 3.0), fit_time_s=1.0),
        }
    )
    table = comparison_context(metrics)
    labels = [c["label"] for c in table["columns"]]
    row = {r["name"]: dict(zip(labels, r["cells"], strict=True)) for r in table["rows"]}
    a, b = metrics.models["a"].rollout, metrics.models["b"].rollout
    assert row["a"]["pos 0.1 s"]["text"] == fmt(a.at(0.1), TABLE_DIGITS)
    assert row["a"]["att 1 s"]["text"] == fmt(a.at(1.0, "att_err_rad"), TABLE_DIGITS)
    assert row["a"]["pos 0.5 s"]["title"] == "step 0.5 s"
    assert row["b"]["pos 0.5 s"]["text"] == fmt(b.at(0.5), TABLE_DIGITS)
    assert row["b"]["pos 1 s"]["text"] == "—"  # past b's 0.5 s horizon
    assert row["a"]["diverged"]["text"] == "1 / 40"
    assert table["best"]["pos@0.1"] == ["a"] and table["best"]["fit_time_s"] == ["b"]


def test_the_best_for_prediction_card_reads_the_curve_at_the_horizon_and_skips_baselines():
    metrics = Metrics(
        models={
            "a": ModelScores("linear", rollout=_curve(100, 0.01, 1.0)),
            "b": ModelScores("greybox", rollout=_curve(100, 0.01, 3.0)),
            "naive-ca": ModelScores("naive-ca", rollout=_curve(100, 0.01, 0.1)),
        }
    )
    for horizon_s in (0.5, 1.0):
        cards = {c["label"]: c for c in summary_cards([], metrics, verdict(metrics, horizon_s))}
        a = metrics.models["a"].rollout
        assert cards["Best for prediction"]["value"] == "a"
        assert cards["Best for prediction"]["detail"].startswith(f"{fmt(a.at(horizon_s))} m")
        assert cards["Best for export"]["value"] == "b"  # the only grey-box family
        assert not any(c["value"].startswith("naive") for c in cards.values())


def test_a_model_scored_with_its_online_force_says_so_in_the_table():
    metrics = Metrics(
        models={
            "a": ModelScores("greybox", rollout=_curve(50, 0.01, 1.0), online_force_s=0.2),
            "b": ModelScores("linear", rollout=_curve(50, 0.01, 2.0), online_force_s=0.0),
            "naive-cv": ModelScores("naive-cv", rollout=_curve(50, 0.01, 3.0)),
        }
    )
    table = comparison_context(metrics)
    assert {r["name"]: r["force_s"] for r in table["rows"]} == {
        "a": 0.2,
        "b": None,
        "naive-cv": None,
    }
    assert table["has_force"]
    alone = Metrics(models={"b": metrics.models["b"], "naive-cv": metrics.models["naive-cv"]})
    assert not comparison_context(alone)["has_force"]
