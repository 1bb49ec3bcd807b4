from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sysid.prep.trim import airborne_span, motors_running, saturated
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


def test_commands_at_either_edge_of_their_range_are_saturated():
    frame = pd.DataFrame({"m1": [0.5, 1.0, 0.0, 0.9995], "m2": [0.5] * 4, "m3": [0.5] * 4,
                          "m4": [0.5] * 4})  # fmt: skip
    np.testing.assert_array_equal(saturated(frame, MOTORS), [False, True, True, True])
    assert not saturated(frame, {**MOTORS, "range": None}).any()
