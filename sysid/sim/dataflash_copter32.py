"""Write a `FlightDataset` as an ArduCopter 3.2-era DataFlash log (``.bin``).

The layouts are those of ArduCopter 3.2 (ArduPilot/ardupilot, ArduCopter/Log.pde at commit
021485ff and the libraries/DataFlash structures of the same era): times in ``TimeMS``
(milliseconds since boot, uint32), centidegree angles, the first EKF's ``EKF1``, ``RCOU``
outputs named ``Ch1..Ch12``, ``CTUN ThrOut`` an int16 on 0..1000, ``CURR Volt`` an int16 in
centivolts, and ``EV`` records holding only an event ``Id``, no time. There is no ``RATE``:
3.2 logs the body rates only as IMU gyro. The byte format is the one
`sysid.sim.dataflash_writer.encode_dataflash` writes; the message ids below are this writer's
own (ids are per log, read from its FMT records).

======  ===============================================================  =====================
type    fields written (ArduPilot 3.2's names and units)                 from columns
======  ===============================================================  =====================
ATT     Roll Pitch (centideg, int16) Yaw (centideg 0..36000, uint16)     roll pitch yaw
EKF1    Roll Pitch Yaw (centideg); VN VE VD (m/s); PN PE PD (m), NED     x .. vz, attitude
IMU     GyrX..Z (rad/s), AccX..Z (m/s^2), FRD; ErrG ErrA = 0             wx wy wz, acc_*
RCOU    Ch1..Ch12 (PWM us, int16; 0 where unused)                        m1 .. mN
CTUN    ThrOut ThrIn (0..1000), Alt (m up), CRt (cm/s up)                u1 or mean motor
CURR    ThrOut (0..1000), Volt (int16 centivolts), Vcc 5000 mV           vbat
GPS     Status, TimeMS (GPS week ms), Lat Lng (1e-7 deg), Alt, T (boot)  x y z, vx vy vz
EV      Id: 18 LAND_COMPLETE / 28 NOT_LANDED at start and at changes     ``landed``
======  ===============================================================  =====================

`COPTER_3_2_RATES_HZ` are the rates such logs show (motor outputs at 9.5 Hz, attitude at 24 Hz):
the slow motor log that the quality gate of ingest reports (`sysid.prep.quality`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from sysid.dataset import FlightDataset
from sysid.errors import SchemaError
from sysid.sim.dataflash_writer import (
    GPS_ORIGIN_ALT_M,
    GPS_WEEK,
    PWM_MIN_US,
    PWM_SPAN_US,
    flat_earth_lat_lng_deg,
    require_unsigned_time,
    write_messages,
)
from sysid.sim.rates import apply_rates

LAYOUT_NAME = "copter-3.2"
# name -> (message id, FMT format, FMT columns, FMTU unit ids): 3.2 had no FMTU records.
LAYOUTS_COPTER_3_2: dict[str, tuple[int, str, str, str | None]] = {
    "ATT": (1, "IccccCC", "TimeMS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw", None),
    "CTUN": (
        4, "Ihhhffecchh", "TimeMS,ThrIn,AngBst,ThrOut,DAlt,Alt,BarAlt,DSAlt,SAlt,DCRt,CRt", None,
    ),
    "CURR": (11, "IhIhhhf", "TimeMS,ThrOut,ThrInt,Volt,Curr,Vcc,CurrTot", None),
    "EV": (13, "B", "Id", None),
    "GPS": (
        130, "BIHBcLLeeEefI", "Status,TimeMS,Week,NSats,HDop,Lat,Lng,RelAlt,Alt,Spd,GCrs,VZ,T",
        None,
    ),
    "IMU": (131, "IffffffII", "TimeMS,GyrX,GyrY,GyrZ,AccX,AccY,AccZ,ErrG,ErrA", None),
    "RCOU": (134, "I" + "h" * 12, "TimeMS," + ",".join(f"Ch{k}" for k in range(1, 13)), None),
    "EKF1": (140, "IccCffffffccc", "TimeMS,Roll,Pitch,Yaw,VN,VE,VD,PN,PE,PD,GX,GY,GZ", None),
}  # fmt: skip
# What 3.2-era logs show: attitude and EKF at 24 Hz, IMU at 50 Hz, motors and the 10 Hz loop's
# messages at 9.5 Hz, GPS at 5 Hz.
COPTER_3_2_RATES_HZ = {
    "ATT": 24.0,
    "EKF1": 24.0,
    "IMU": 50.0,
    "RCOU": 9.5,
    "CTUN": 9.5,
    "CURR": 9.5,
    "GPS": 5.0,
}
MAX_OUTPUTS = 12  # RCOU Ch1..Ch12
EVENT_LAND_COMPLETE = 18
EVENT_NOT_LANDED = 28
_ACC = ("acc_x", "acc_y", "acc_z")


class _Message:
    """One message type to write: its values per field at the chosen dataset rows."""

    def __init__(self, name: str, index: np.ndarray, values: dict[str, np.ndarray]) -> None:
        self.name, self.index, self.values = name, index, values


def _deg(values: Any) -> np.ndarray:
    return np.rad2deg(np.asarray(values, dtype=float))


def _normalised_motors(ds: FlightDataset) -> np.ndarray:
    """``(n, N)`` motor commands on [0, 1] by the declared range."""
    n_motors = len(ds.control_columns)
    if n_motors > MAX_OUTPUTS:
        raise SchemaError(
            f"{ds.name}: {n_motors} motors, but ArduCopter 3.2's RCOU holds {MAX_OUTPUTS}"
        )
    rng = np.asarray(ds.meta.controls.range or [0.0, 1.0], dtype=float)
    rng = np.tile(rng, (n_motors, 1)) if rng.shape == (2,) else rng
    if rng.shape != (n_motors, 2) or not np.all(rng[:, 1] > rng[:, 0]):
        raise SchemaError(
            f"{ds.name}: meta.controls.range {ds.meta.controls.range!r} is not [lo, hi] or one "
            "pair per motor; fix the dataset metadata"
        )
    return (ds.controls() - rng[:, 0]) / (rng[:, 1] - rng[:, 0])


def _messages(ds: FlightDataset) -> list[_Message]:
    f, n, rows = ds.frame, ds.n_samples, np.arange(ds.n_samples)
    zeros = np.zeros(n)
    if ds.control_kind not in ("motors", "wrench_normalised"):
        raise SchemaError(
            f"{ds.name}: control kind {ds.control_kind!r} has no ArduCopter 3.2 message; write "
            "a motors dataset (RCOU) or a wrench_normalised one (CTUN ThrOut only)"
        )
    roll, pitch, yaw = _deg(f["roll"]), _deg(f["pitch"]), np.mod(_deg(f["yaw"]), 360.0)
    att = {"Roll": roll, "Pitch": pitch, "Yaw": yaw}
    ekf1 = {"Roll": roll, "Pitch": pitch, "Yaw": yaw}
    ned = {"VN": "vx", "VE": "vy", "VD": "vz", "PN": "x", "PE": "y", "PD": "z"}
    ekf1 |= {k: f[c].to_numpy() for k, c in ned.items()}
    nan = np.full(n, np.nan)
    imu = {f"Gyr{a}": f[f"w{a.lower()}"].to_numpy() for a in "XYZ"}
    imu |= {f"Acc{a}": f[c].to_numpy() if c in f else nan for a, c in zip("XYZ", _ACC, strict=True)}
    messages = [
        _Message("ATT", rows, att),
        _Message("EKF1", rows, ekf1),
        _Message("IMU", rows, imu),
        _Message("GPS", rows, _gps(ds)),
    ]
    if ds.control_kind == "motors":
        normalised = _normalised_motors(ds)
        pwm = {
            f"Ch{k + 1}": PWM_MIN_US + PWM_SPAN_US * normalised[:, k]
            for k in range(normalised.shape[1])
        }
        messages.append(_Message("RCOU", rows, pwm))
        throttle = 1000.0 * normalised.mean(axis=1)
    else:
        throttle = 1000.0 * ds.controls()[:, 0]
    up = -f["z"].to_numpy()
    ctun = {"ThrIn": throttle, "ThrOut": throttle, "AngBst": zeros, "DAlt": up, "Alt": up}
    ctun |= {"BarAlt": up, "CRt": -100.0 * f["vz"].to_numpy()}
    messages.append(_Message("CTUN", rows, ctun))
    if "vbat" in f:
        curr = {"ThrOut": throttle, "Volt": 100.0 * f["vbat"].to_numpy(), "Vcc": np.full(n, 5000.0)}
        messages.append(_Message("CURR", rows, curr))
    return messages


def _gps(ds: FlightDataset) -> dict[str, np.ndarray]:
    """GPS about the writer's fixed origin (flat earth); ``T`` is the time since boot, ms."""
    f, n = ds.frame, ds.n_samples
    lat, lng = flat_earth_lat_lng_deg(ds)
    return {
        "Status": np.full(n, 3.0),
        "TimeMS": np.round(ds.t_s * 1e3) + 3.6e8,  # GPS time of week, not boot time
        "Week": np.full(n, float(GPS_WEEK)),
        "NSats": np.full(n, 10.0),
        "HDop": np.full(n, 1.2),
        "Lat": lat,
        "Lng": lng,
        "RelAlt": -f["z"].to_numpy(),
        "Alt": GPS_ORIGIN_ALT_M - f["z"].to_numpy(),
        "Spd": np.hypot(f["vx"].to_numpy(), f["vy"].to_numpy()),
        "VZ": f["vz"].to_numpy(),
        "T": np.round(ds.t_s * 1e3),
    }


def _events(ds: FlightDataset, landed: np.ndarray) -> _Message:
    """EV from the ground contact ``landed`` ``(n,)`` bool: the land detector's state at the
    first sample and at each change (LAND_COMPLETE on the ground, NOT_LANDED in the air)."""
    on_ground = np.asarray(landed, dtype=bool)
    if on_ground.shape != (ds.n_samples,):
        raise SchemaError(f"landed has shape {on_ground.shape}; one value per sample is needed")
    rows = np.concatenate([[0], np.flatnonzero(np.diff(on_ground.astype(int))) + 1])
    state = np.where(on_ground, EVENT_LAND_COMPLETE, EVENT_NOT_LANDED).astype(float)
    return _Message("EV", rows, {"Id": state})


def write_dataflash_copter32(
    dataset: FlightDataset,
    path: str | os.PathLike[str],
    *,
    rates_hz: Mapping[str, float] | None = None,
    params: Mapping[str, Any] | None = None,
    landed: np.ndarray | None = None,
) -> Path:
    """Write `dataset` as an ArduCopter 3.2-era DataFlash log (module docstring).

    Parameters
    ----------
    dataset
        A ``motors`` or ``wrench_normalised`` `FlightDataset` (NED/FRD canonical columns) whose
        ``t`` is not negative.
    path
        The ``.bin`` file, replaced atomically.
    rates_hz
        Message name -> rate (Hz), taking the dataset sample at or after each tick
        (`COPTER_3_2_RATES_HZ` gives a 3.2-era log); messages not named keep every sample.
    params
        Ground truth of a simulated flight, written as JSON to ``<path>.sim.json``.
    landed
        ``(n,)`` bool ground contact per sample, written as ``EV`` records (no time field);
        None writes no EV.

    Returns
    -------
    Path
        The path written.

    Raises
    ------
    SchemaError
        The control kind has no 3.2 message, the motor range is unusable, ``t`` is negative,
        or `rates_hz` names a message not written.
    """
    require_unsigned_time(dataset, "TimeMS")
    messages = _messages(dataset)
    apply_rates(messages, rates_hz, dataset.t_s)
    if landed is not None:
        messages.append(_events(dataset, landed))
    return write_messages(
        path, messages, LAYOUTS_COPTER_3_2, dataset.t_s, params=params, time_ms_field="TimeMS"
    )
