"""`sysid.validate.verdict`: which family to use for prediction, control and export."""

from __future__ import annotations

import pytest

from sysid.validate.results import Metrics, ModelScores, RolloutCurve, ScpSummary
from sysid.validate.verdict import verdict


def _curve(slope: float, n: int = 100, dt: float = 0.01) -> RolloutCurve:
    steps = tuple(round(dt * (k + 1), 9) for k in range(n))
    return RolloutCurve(
        horizon_s=steps[-1], steps=steps, pos_err_m=tuple(slope * s for s in steps),
        vel_err_m_s=(0.0,) * n, att_err_rad=tuple(slope * s for s in steps),
        rate_err_rad_s=(0.0,) * n, diverged=0, starts=10,
    )  # fmt: skip


def _metrics() -> Metrics:
    return Metrics(
        models={
            "linear": ModelScores("linear", rollout=_curve(2.0), one_step_rmse={"accel": 0.5},
                                  scp=ScpSummary(pos_rmse_m=0.02)),
            "greybox": ModelScores("greybox", rollout=_curve(3.0), one_step_rmse={"accel": 0.4},
                                   scp=ScpSummary(pos_rmse_m=0.05)),
            "nn-bansal": ModelScores("nn-bansal", rollout=_curve(1.0),
                                     one_step_rmse={"accel": 0.6}),
            "naive-ca": ModelScores("naive-ca", rollout=_curve(0.1), one_step_rmse={"accel": 0.02}),
            "naive-cv": ModelScores("naive-cv", rollout=_curve(0.5)),
        }
    )  # fmt: skip


def test_prediction_goes_to_the_lowest_rollout_error_at_the_horizon_never_a_baseline():
    chosen = verdict(_metrics(), 0.5)
    assert chosen.primary == "pos@0.5s"
    assert chosen.pick("prediction").name == "nn-bansal"
    assert chosen.pick("prediction").value == pytest.approx(0.5)
    assert not any(p.name and p.name.startswith("naive") for p in chosen.picks)
    assert [r.name for r in chosen.rows] == [
        "nn-bansal", "linear", "greybox", "naive-ca", "naive-cv",
    ]  # fmt: skip


def test_control_goes_to_the_best_scp_tracking_and_export_to_the_best_grey_box():
    chosen = verdict(_metrics())
    assert (chosen.pick("control").name, chosen.pick("control").metric) == ("linear", "scp_pos")
    assert chosen.pick("export").name == "greybox"


def test_without_rollouts_the_one_step_accel_is_the_metric_and_said_so():
    models = {n: ModelScores(m.family, one_step_rmse=m.one_step_rmse)
              for n, m in _metrics().models.items()}  # fmt: skip
    chosen = verdict(Metrics(models=models))
    assert chosen.primary == "accel" and "no rollout" in chosen.primary_label
    assert chosen.pick("prediction").name == "greybox"  # naive-ca's 0.02 does not count


def test_without_a_grey_box_export_names_none_and_says_what_to_fit():
    models = {n: m for n, m in _metrics().models.items() if n != "greybox"}
    pick = verdict(Metrics(models=models)).pick("export")
    assert pick.name is None and "fit greybox" in pick.reason


def test_a_horizon_that_is_not_positive_is_refused():
    with pytest.raises(ValueError, match="positive"):
        verdict(_metrics(), 0.0)


def test_a_verdict_on_models_scored_with_their_online_force_says_so():
    import dataclasses

    assert "online force" not in verdict(_metrics()).primary_label
    models = dict(_metrics().models)
    models["greybox"] = dataclasses.replace(models["greybox"], online_force_s=0.2)
    assert "online force" in verdict(Metrics(models=models)).primary_label
