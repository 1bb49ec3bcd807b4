from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sysid.prep.trim import airborne_span, motors_running, range_in_use, saturated
from sysid.sim import NoiseConfig, simulate

MOTORS = {"kind": "motors", "columns": ["m1", "m2", "m3", "m4"], "range": [[0.0, 1.0]] * 4}


@pytest.fixture(scope="module")
def flight():
    return simulate(trajectory="hover", duration_s=14.0, takeoff_land=True,
                    noise=NoiseConfig.zero(), seed=3).dataset.frame  # fmt: skip


def test_airborne_span_runs_from_5_cm_up_with_motors_running_to_touch_down(flight):
    lo, hi = airborne_span(flight, MOTORS)
    height = flight["z"].iloc[0] - flight["z"].to_numpy()
    assert height[lo] > 0.05 >= height[lo - 1]
    touch_down = lo + int(np.argmax(height[lo:] <= 0.05))
    assert hi == touch_down - 10  # 0.1 s before touch-down at 100 Hz
    assert (height[lo:hi] > 0.05).all()
    running = motors_running(flight, MOTORS)
    # The motors spin on the ground for about a second before lift-off.
    first_running = int(np.argmax(running))
    assert 0.5 < flight["t"].iloc[lo] - flight["t"].iloc[first_running] < 3.0


def test_a_log_that_never_leaves_the_ground_has_no_airborne_span(flight):
    ground = flight[flight["t"] < 1.5].reset_index(drop=True)
    assert airborne_span(ground, MOTORS) is None


def test_a_bounce_on_landing_ends_the_flight_at_the_first_touch_down():
    t = np.arange(1000) * 0.01
    height = np.clip(np.minimum(t - 1.0, 7.0 - t), 0.0, 1.0)  # up at 1 s, down at 7 s
    height[(t > 7.2) & (t < 7.5)] = 0.2  # bounces back up after the impact
    # Motors idle at rest before lift-off and after the bounce: a landing needs a rest.
    motors = np.where((t > 0.9) & (t < 7.6), 0.6, 0.0)
    frame = pd.DataFrame({"t": t, "z": -height, **{f"m{i}": motors for i in range(1, 5)}})
    lo, hi = airborne_span(frame, MOTORS)
    assert t[lo] == pytest.approx(1.05, abs=0.011)
    assert t[hi - 1] < 6.95 - 0.09


def test_lifting_without_motors_is_not_flight():
    # Carried by hand: height changes with every command at zero.
    frame = pd.DataFrame({"t": np.arange(300) * 0.01, "z": -np.linspace(0, 1, 300),
                          **{f"m{i}": np.zeros(300) for i in range(1, 5)}})  # fmt: skip
    assert airborne_span(frame, MOTORS) is None


def _motors_frame(m1: np.ndarray, rate_hz: float = 100.0) -> pd.DataFrame:
    n = len(m1)
    return pd.DataFrame({"t": np.arange(n) / rate_hz, "m1": m1,
                         **{f"m{i}": np.full(n, 0.5) for i in (2, 3, 4)}})  # fmt: skip


def test_a_plateau_at_either_edge_of_the_range_is_saturated():
    m1 = np.full(40, 0.5)
    m1[5:12] = 1.0  # 70 ms at the top
    m1[20:26] = 0.0  # 60 ms at the bottom
    m1[30:36] = 0.998  # within 0.5 % of the top
    flags = saturated(_motors_frame(m1), MOTORS)
    np.testing.assert_array_equal(np.flatnonzero(flags), [*range(5, 12), *range(20, 26),
                                                          *range(30, 36)])  # fmt: skip
    assert not saturated(_motors_frame(m1), {**MOTORS, "range": None}).any()


def test_a_single_touch_or_a_short_run_at_an_edge_is_not_saturated():
    m1 = np.full(40, 0.5)
    m1[5] = 1.0  # one touch
    m1[20:24] = 0.0  # 40 ms: shorter than SATURATION_MIN_RUN_S
    assert not saturated(_motors_frame(m1), MOTORS).any()
    # At 10 Hz, three samples (0.3 s) at the top are a plateau.
    slow = np.full(20, 0.5)
    slow[5:8] = 1.0
    assert saturated(_motors_frame(slow, rate_hz=10.0), MOTORS).sum() == 3


def test_saturation_uses_the_range_in_use_where_ingest_estimated_it():
    m1 = np.full(40, 0.5)
    m1[10:20] = 0.8  # a plateau at the top of the range in use [0.2, 0.8]
    controls = {**MOTORS, "range_in_use": [[0.2, 0.8]] * 4}
    assert saturated(_motors_frame(m1), controls).sum() == 10
    assert not saturated(_motors_frame(m1), MOTORS).any()


def test_range_in_use_is_the_declared_range_while_the_commands_stay_inside_it():
    commands = [np.linspace(0.1, 0.9, 50)] * 4
    ranges, estimated, message = range_in_use(commands, MOTORS)
    assert ranges == [[0.0, 1.0]] * 4 and not estimated and message == ""


def test_range_in_use_is_the_span_of_all_motors_where_commands_leave_the_declared_range():
    pwm = {"kind": "motors", "columns": ["m1", "m2", "m3", "m4"], "unit": "us",
           "range": [[1000.0, 2000.0]] * 4}  # fmt: skip
    commands = [np.linspace(780.0, 1390.0, 50), *[np.linspace(900.0, 1200.0, 50)] * 3]
    ranges, estimated, message = range_in_use(commands, pwm)
    assert estimated and ranges == [[780.0, 1390.0]] * 4
    assert "m1..m4 span 780-1390 us, outside the declared 1000-2000" in message


def test_range_in_use_of_attitude_thrust_estimates_the_thrust_only():
    controls = {"kind": "attitude_thrust", "columns": ["u1", "qsp_w", "qsp_x", "qsp_y", "qsp_z"],
                "range": [[0.0, 1.0]] + [[-1.0, 1.0]] * 4}  # fmt: skip
    commands = [np.linspace(0.0, 1.3, 20)] + [np.full(20, 5.0)] * 4
    ranges, estimated, _ = range_in_use(commands, controls)
    assert estimated and ranges[0] == [0.0, 1.3] and ranges[1:] == [[-1.0, 1.0]] * 4
