from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sysid.prep.flights import (
    LIFTOFF_HEIGHT_M,
    TOUCHDOWN_MARGIN_S,
    detect_flights,
    landed_on_grid,
)
from sysid.readers.mapping import LandedState

MOTORS = {"kind": "motors", "columns": ["m1", "m2", "m3", "m4"], "range": [[0.0, 1.0]] * 4}
DT_S = 0.01


def _frame(height_m: np.ndarray, command: np.ndarray, seed: int = 0) -> pd.DataFrame:
    """A segment with position noise of 2 mm; velocity from the noise-free height."""
    rng = np.random.default_rng(seed)
    t = np.arange(len(height_m)) * DT_S
    vz = -np.gradient(height_m, t)
    z = -height_m + 0.002 * rng.standard_normal(len(t))
    zero = np.zeros(len(t))
    return pd.DataFrame(
        {"t": t, "z": z, "vx": zero, "vy": zero, "vz": vz} | {f"m{i}": command for i in range(1, 5)}
    )


def _smooth(height_m: np.ndarray, window_s: float = 1.5) -> np.ndarray:
    """The height through a Hann window: accelerations a vehicle can fly (about 2 m/s^2 for
    the ramps here), where a step of height or speed would be a ground strike."""
    kernel = np.hanning(int(round(window_s / DT_S)) + 1)
    half = len(kernel) // 2
    padded = np.pad(height_m, half, mode="edge")
    return np.convolve(padded, kernel / kernel.sum(), mode="same")[half:-half]


def _hops(n_flights: int) -> tuple[np.ndarray, np.ndarray]:
    """Ground 2 s, then per flight: 1 m up for 6 s, 3 s idle on the ground."""
    height, command = [np.zeros(200)], [np.zeros(200)]
    for _ in range(n_flights):
        t = np.arange(600) * DT_S
        height.append(np.clip(np.minimum(t, 6.0 - t), 0.0, 1.0))
        command += [np.full(600, 0.6)]
        height.append(np.zeros(300))
        command.append(np.full(300, 0.1))  # idle spin on the ground
    smooth = _smooth(np.concatenate(height))
    # Flight thrust wherever the vehicle is off the ground: the motion follows the commands.
    return smooth, np.where(smooth > 0.002, 0.6, np.concatenate(command))


def test_each_take_off_becomes_its_own_flight_in_order():
    height, command = _hops(3)
    detection = detect_flights(_frame(height, command), MOTORS)
    assert detection.source == "estimate"
    assert len(detection.flights) == 3
    takeoffs = [f.takeoff for f in detection.flights]
    assert takeoffs == sorted(takeoffs) and None not in takeoffs
    for f in detection.flights:
        # Lift-off where the (noisy, 2 mm) height passes 5 cm above the rest level.
        assert height[f.takeoff] == pytest.approx(LIFTOFF_HEIGHT_M, abs=0.01)
        assert f.end == f.touchdown - round(TOUCHDOWN_MARGIN_S / DT_S)


def test_a_log_that_starts_in_the_air_and_never_lands_is_airborne_throughout():
    t = np.arange(5000) * DT_S
    height = 2.0 + 0.3 * np.sin(0.5 * t)
    detection = detect_flights(_frame(height, np.full(len(t), 0.55)), MOTORS)
    assert len(detection.flights) == 1
    flight = detection.flights[0]
    assert (flight.start, flight.end, flight.takeoff) == (0, len(t), None)
    assert "no rest phase" in detection.reason


def test_a_low_pass_near_the_ground_with_the_motors_at_hover_is_not_a_landing():
    height, command = _hops(1)
    # Down to 15 cm for a second in the middle of the flight, still at flight thrust.
    low = slice(200 + 250, 200 + 350)
    height[low] = 0.15
    height = _smooth(height)
    detection = detect_flights(_frame(height, command), MOTORS)
    assert len(detection.flights) == 1
    assert detection.flights[0].start < low.start and detection.flights[0].end > low.stop


def test_a_bounce_after_touch_down_is_dropped():
    height, command = _hops(1)
    bounce = slice(200 + 620, 200 + 640)  # 0.2 s hop, 20 cm, after touching down
    height[bounce] = 0.2
    command[200 + 600 : 200 + 650] = 0.6
    flight = detect_flights(_frame(height, command), MOTORS).flights[0]
    assert flight.touchdown <= bounce.start


def test_the_logged_landed_state_decides_and_unknown_samples_are_estimated():
    height, command = _hops(2)
    t_ns = np.round(np.arange(len(height)) * DT_S * 1e9).astype(np.int64)
    on_ground = height < 0.02
    # Sent when it changes, from 1 s on: before that the state is unknown.
    changes = np.r_[100, np.flatnonzero(np.diff(on_ground.astype(int))) + 1]
    values = np.where(on_ground[changes], 1.0, 2.0)
    landed = LandedState(t_ns[changes], values, (1.0,), (2.0, 3.0, 4.0), "s", "f")
    grid = landed_on_grid(landed, t_ns)
    assert np.isnan(grid[:100]).all() and (grid[100:] == on_ground[100:]).all()
    frame = _frame(height, command)
    from_flag = detect_flights(frame, MOTORS, on_ground=grid, landed_stream="s f")
    estimated = detect_flights(frame, MOTORS)
    assert from_flag.source == "landed_state+estimate"
    assert "unknown in 100 of" in from_flag.reason
    pairs = zip(from_flag.flights, estimated.flights, strict=True)
    assert all(abs(a.start - b.start) <= 2 and abs(a.end - b.end) <= 2 for a, b in pairs)


def test_motors_idle_throughout_never_fly_even_when_carried():
    detection = detect_flights(_frame(np.linspace(0.0, 1.0, 300), np.zeros(300)), MOTORS)
    assert detection.flights == []


@pytest.mark.parametrize("noise_m", [0.002, 0.05])
def test_the_up_threshold_grows_with_the_height_noise_at_rest(noise_m):
    height, command = _hops(1)
    frame = _frame(height, command)
    rng = np.random.default_rng(1)
    frame["z"] = -height + noise_m * rng.standard_normal(len(height))
    detection = detect_flights(frame, MOTORS)
    assert len(detection.flights) == 1
    expected_m = max(LIFTOFF_HEIGHT_M, 5 * noise_m)
    assert detection.thresholds["up_m"] == pytest.approx(expected_m, rel=0.3)
