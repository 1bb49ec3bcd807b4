"""Ground contact inside a flight (`sysid.prep.ground`, through `detect_flights`)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sysid.frames import GRAVITY_M_S2
from sysid.prep import ground
from sysid.prep.flights import detect_flights

MOTORS = {"kind": "motors", "columns": ["m1", "m2", "m3", "m4"], "range": [[0.0, 1.0]] * 4}
DT_S = 0.01
HOVER = 0.5  # command; thrust per unit command: g / HOVER


def _ramp(t: np.ndarray, t0: float, t1: float, z0: float, z1: float) -> np.ndarray:
    """A cosine ramp from z0 to z1 between t0 and t1 (m, NED)."""
    x = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
    return z0 + (z1 - z0) * 0.5 * (1.0 - np.cos(np.pi * x))


def _fly(z_ref: np.ndarray, motors_on: np.ndarray, spin_up_s: float = 2.0):
    """A vehicle on a PD height loop, a_z = g - (g / HOVER) c, from rest on the ground at
    z = 0. The ground stops a touch-down slower than 0.5 m/s and throws a faster one back up
    at 0.4 of its speed (a strike). Motors off where `motors_on` is False.

    Returns the frame (2 mm position noise) and the row of the first strike (None if none).
    """
    n = len(z_ref)
    z, vz, c = np.zeros(n), np.zeros(n), np.zeros(n)
    first_strike = None
    for k in range(n - 1):
        if motors_on[k]:
            a_want = 25.0 * (z_ref[k] - z[k]) - 10.0 * vz[k]
            c[k] = np.clip(HOVER * (1.0 - a_want / GRAVITY_M_S2), 0.1, 1.0)
        a = GRAVITY_M_S2 - GRAVITY_M_S2 / HOVER * c[k]
        vz[k + 1] = vz[k] + a * DT_S
        z[k + 1] = z[k] + vz[k + 1] * DT_S
        if z[k + 1] > 0:
            if vz[k + 1] > 0.5:
                first_strike = k + 1 if first_strike is None else first_strike
                vz[k + 1] = -0.4 * vz[k + 1]
            else:
                vz[k + 1] = 0.0
            z[k + 1] = 0.0
    c[-1] = c[-2]
    rng = np.random.default_rng(0)
    t = np.arange(n) * DT_S
    frame = pd.DataFrame(
        {"t": t, "z": z + 0.002 * rng.standard_normal(n), "vx": 0.0, "vy": 0.0, "vz": vz}
        | {f"m{i}": c for i in range(1, 5)}
    )
    return frame, first_strike


T = np.arange(int(16.0 / DT_S)) * DT_S


def test_a_strike_at_flight_thrust_ends_the_flight_before_it():
    # Climb to 1 m, fly, then dive into the ground (the reference 0.3 m below it) and hold
    # 12 cm at flight thrust for 1.5 s (bouncing at 5-20 cm) before the motors stop.
    z_ref = _ramp(T, 2.0, 4.0, 0.0, -1.0) + _ramp(T, 10.0, 11.0, 0.0, 1.3)
    z_ref[T >= 11.0] = np.where(T[T >= 11.0] < 11.2, 0.3, -0.12)
    frame, strike = _fly(z_ref, (T >= 1.5) & (T < 12.5))
    assert strike is not None
    detection = detect_flights(frame, MOTORS)
    assert len(detection.flights) == 1
    flight = detection.flights[0]
    t = frame["t"].to_numpy()
    assert t[flight.end - 1] < t[strike] and t[strike] - t[flight.end - 1] < 0.6
    (contact,) = detection.contacts
    assert contact["action"] == "ended"
    assert abs(contact["t_s"] - t[strike]) < 0.1 and contact["height_m"] < 0.1
    kept_accel = ground.vertical_accel(t, frame["vz"].to_numpy())[flight.start : flight.end]
    assert np.abs(kept_accel).max() < 0.5 * GRAVITY_M_S2


def test_a_touch_and_go_splits_the_flight_around_the_strike():
    z_ref = _ramp(T, 2.0, 4.0, 0.0, -1.0) + _ramp(T, 6.0, 6.7, 0.0, 1.3)
    z_ref += _ramp(T, 6.8, 8.5, 0.0, -1.3) + _ramp(T, 13.0, 15.0, 0.0, 1.05)
    frame, strike = _fly(z_ref, (T >= 1.5) & (T < 15.5))
    detection = detect_flights(frame, MOTORS)
    assert [c["action"] for c in detection.contacts] == ["split"]
    first, second = detection.flights
    t = frame["t"].to_numpy()
    assert t[first.end - 1] < t[strike] < t[second.start]
    assert -frame["z"].to_numpy()[second.start : second.end].min() > ground.CONTACT_HEIGHT_M


def test_a_landing_and_a_low_pass_at_flight_thrust_are_no_contact():
    z_ref = _ramp(T, 2.0, 4.0, 0.0, -1.0) + _ramp(T, 5.0, 6.5, 0.0, 0.9)
    z_ref += _ramp(T, 7.5, 9.0, 0.0, -0.9) + _ramp(T, 11.0, 14.0, 0.0, 1.02)
    frame, strike = _fly(z_ref, (T >= 1.5) & (T < 14.5))
    assert strike is None and -frame["z"].to_numpy()[600:800].max() < 0.15  # down to 10 cm
    detection = detect_flights(frame, MOTORS)
    assert detection.contacts == [] and len(detection.flights) == 1


def test_the_residual_is_what_the_collective_does_not_explain():
    rng = np.random.default_rng(3)
    c = rng.uniform(0.3, 0.7, 2000)
    accel = GRAVITY_M_S2 - 15.0 * c - 1.0 + 0.05 * rng.standard_normal(2000)
    accel[1000] += 20.0
    residual, spread = ground.thrust_residual(accel, c, np.ones(2000))
    assert spread == pytest.approx(0.05, rel=0.2)
    assert residual[1000] == pytest.approx(20.0, abs=0.3)
    assert np.abs(np.delete(residual, 1000)).max() < 0.3


def test_near_ground_marks_samples_below_the_threshold():
    height = np.array([0.0, 0.1, 0.149, 0.15, 0.3])
    assert ground.near_ground(height).tolist() == [True, True, True, False, False]
    assert ground.near_ground(height, 0.05).tolist() == [True, False, False, False, False]


def test_scoring_away_from_the_ground_cuts_each_flight_into_its_stretches():
    from conftest import analytic_flight

    from sysid.dataset import FlightDataset

    columns = analytic_flight(np.arange(100) * DT_S)
    near = np.zeros(100, dtype=bool)
    near[:10] = near[40:42] = near[98:] = True
    frame = pd.DataFrame(columns | {"near_ground": near})
    ds = FlightDataset(frame, {"flight": "f", "controls": MOTORS})
    stretches, source = ground.without_near_ground([ds, ds])
    assert [len(s.frame) for s in stretches] == [30, 56, 30, 56] and source == [0, 0, 1, 1]
    assert not any(s.frame["near_ground"].any() for s in stretches)
    assert ground.near_ground_fraction([ds]) == (14, 100)
    (marked,) = ground.leave_out_near_ground([ds])
    assert marked.meta.selection["near_ground"] == "dropped" and len(marked.frame) == 100
