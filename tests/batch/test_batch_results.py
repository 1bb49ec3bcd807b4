"""The results table's rollout columns: which step of a rollout curve is an error at h."""

from __future__ import annotations

import pytest

from sysid.batch.results import ROLLOUT_HORIZONS_S, results_rows


def _metrics(curve):
    entry = {"one_step_rmse": {"accel": 1.0}, "rollout": curve}
    log = {
        "path": "a.csv",
        "format": "csv",
        "profile": None,
        "group": "g",
        "role": "train",
        "tags": {},
        "conditions": {},
        "status": "ok",
        "error": None,
        "metrics": {"models": {"linear": entry}},
    }
    return {"logs": {"a": log}}


def test_rollout_columns_take_the_matching_step_else_the_nearest_within_half_a_step():
    assert ROLLOUT_HORIZONS_S == (0.1, 0.5, 1.0)
    # steps every 0.03 s: no horizon is a step; the nearest steps, 0.09, 0.51 and 0.99 s, are
    # within half a step of 0.1, 0.5 and 1 s
    steps = [round(0.03 * k, 6) for k in range(1, 35)]
    curve = {"steps": steps, "pos_err_m": [10.0 * s for s in steps]}
    (row,) = results_rows(_metrics(curve))
    assert row["pos_err_m_100ms"] == pytest.approx(0.9)
    assert row["pos_err_m_500ms"] == pytest.approx(5.1)
    assert row["pos_err_m_1000ms"] == pytest.approx(9.9)
    assert row["vel_err_m_s_100ms"] is None  # no such curve


def test_rollout_columns_beyond_the_horizon_are_empty():
    steps = [0.1, 0.2, 0.3]
    (row,) = results_rows(_metrics({"steps": steps, "pos_err_m": [1.0, 2.0, 3.0]}))
    assert row["pos_err_m_100ms"] == 1.0
    assert row["pos_err_m_500ms"] is None
    assert row["pos_err_m_1000ms"] is None
