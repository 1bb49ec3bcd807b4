"""Write a `FlightDataset` as a PX4-style ULog through pyulog's writer.

Messages and fields (a subset of PX4's, with PX4's names, so the ``px4_ulog`` profile reads
them back):

=============================  ==============================================  ==============
message                        fields                                          from columns
=============================  ==============================================  ==============
vehicle_local_position         x y z vx vy vz (NED)                            x .. vz
vehicle_attitude               q[0..3] (w x y z, FRD -> NED)                   qw qx qy qz
vehicle_angular_velocity       xyz[0..2] (FRD)                                 wx wy wz
sensor_combined                gyro_rad[0..2], accelerometer_m_s2[0..2]        wx .., acc_x ..
battery_status                 voltage_v                                       vbat
actuator_motors                control[0..11] (0..1, NaN where unused)         m1 .. mN
vehicle_thrust_setpoint        xyz[0..2] = (0, 0, -u1)                         u1
vehicle_torque_setpoint        xyz[0..2] = (u2, u3, u4)                        u2 u3 u4
vehicle_attitude_setpoint      q_d[0..3], thrust_body[0..2] = (0, 0, -u1)      u1, qsp_*
vehicle_rates_setpoint         roll pitch yaw                                  wsp_x wsp_y wsp_z
vehicle_land_detected          landed (bool)                                   ``landed`` arg
=============================  ==============================================  ==============

vehicle_land_detected is written where the caller gives the ground contact (``landed``, the
simulator's truth): at 1 Hz and at every change (`sysid.sim.flights`) with realistic rates,
else at every sample.

sensor_combined is written only where the dataset has ``acc_*``, battery_status where it has
``vbat``. Controls follow the dataset's kind: ``motors`` are normalised to 0..1 by the command
range in ``meta.controls.range`` (PX4's actuator_motors is normalised); a
``wrench_normalised`` dataset gives the thrust and torque setpoints; ``attitude_thrust`` the
attitude (and rates) setpoint. PX4 logs no SI wrench, so a ``wrench_si`` dataset is refused.

Timestamps are ``round(t * 1e6)`` microseconds with the ULog header's start time at 0, so the
dataset's ``t`` is the time since the log start and also the absolute timestamp.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
from pyulog.core import ULog

import sysid
from sysid.atomic import atomic_path
from sysid.dataset import FlightDataset
from sysid.errors import SchemaError
from sysid.sim.rates import apply_rates
from sysid.sim.sidecar import write_sidecar

# Realistic PX4 logger rates (Hz) for `rates_hz`; not applied unless asked for.
PX4_DEFAULT_RATES_HZ = {
    "vehicle_local_position": 100.0,
    "vehicle_attitude": 250.0,
    "vehicle_angular_velocity": 250.0,
    "sensor_combined": 250.0,
    "actuator_motors": 250.0,
    "vehicle_thrust_setpoint": 250.0,
    "vehicle_torque_setpoint": 250.0,
    "vehicle_attitude_setpoint": 100.0,
    "vehicle_rates_setpoint": 250.0,
    "battery_status": 10.0,
}
MAX_MOTORS = 12  # actuator_motors.control[12] in PX4


@dataclass
class _Message:
    """One ULog message to write: its fields (float32 scalars or arrays) at some samples."""

    name: str
    index: np.ndarray  # dataset rows written
    fields: list[tuple[str, np.ndarray]]  # name -> (n,) or (n, k) values at all rows


def _array(name: str, values: np.ndarray) -> tuple[str, np.ndarray]:
    return name, np.asarray(values, dtype=np.float32)


def _control_range(ds: FlightDataset) -> np.ndarray:
    """Per-column ``(lo, hi)`` of the motor commands, ``(N, 2)``; [0, 1] where unrecorded."""
    declared = ds.meta.controls.range
    n = len(ds.control_columns)
    rng = np.asarray(declared or [0.0, 1.0], dtype=float)
    if rng.shape == (2,):
        rng = np.tile(rng, (n, 1))
    if rng.shape != (n, 2) or not np.all(rng[:, 1] > rng[:, 0]):
        raise SchemaError(
            f"{ds.name}: meta.controls.range {declared!r} is not [lo, hi] "
            f"(lo < hi) or one such pair per motor ({n}); fix the dataset metadata"
        )
    return rng


def _landed_message(ds: FlightDataset, landed: np.ndarray, realistic: bool) -> _Message:
    """vehicle_land_detected from the ground contact ``landed`` ``(n,)`` bool."""
    from sysid.sim.flights import LANDED_RATES_HZ, landed_rows

    on_ground = np.asarray(landed, dtype=bool)
    if on_ground.shape != (ds.n_samples,):
        raise SchemaError(f"landed has shape {on_ground.shape}; one value per sample is needed")
    rows = landed_rows(ds.t_s, on_ground, LANDED_RATES_HZ["ulog"] if realistic else None)
    return _Message("vehicle_land_detected", rows, [("landed", on_ground)])


def _messages(ds: FlightDataset) -> list[_Message]:
    all_rows = np.arange(ds.n_samples)
    cols = ds.frame.columns

    def message(name: str, *fields: tuple[str, np.ndarray]) -> _Message:
        return _Message(name, all_rows, list(fields))

    out = [
        message(
            "vehicle_local_position",
            *(_array(c, ds.frame[c].to_numpy()) for c in ("x", "y", "z", "vx", "vy", "vz")),
        ),
        message("vehicle_attitude", _array("q", ds.columns(["qw", "qx", "qy", "qz"]))),
        message("vehicle_angular_velocity", _array("xyz", ds.columns(["wx", "wy", "wz"]))),
    ]
    if all(c in cols for c in ("acc_x", "acc_y", "acc_z")):
        out.append(
            message(
                "sensor_combined",
                _array("gyro_rad", ds.columns(["wx", "wy", "wz"])),
                _array("accelerometer_m_s2", ds.columns(["acc_x", "acc_y", "acc_z"])),
            )
        )
    if "vbat" in cols:
        out.append(message("battery_status", _array("voltage_v", ds.frame["vbat"].to_numpy())))

    kind = ds.control_kind
    if kind == "motors":
        n_motors = len(ds.control_columns)
        if n_motors > MAX_MOTORS:
            raise SchemaError(
                f"{ds.name}: {n_motors} motors, but PX4's actuator_motors holds {MAX_MOTORS}"
            )
        rng = _control_range(ds)
        normalised = (ds.controls() - rng[:, 0]) / (rng[:, 1] - rng[:, 0])
        control = np.full((ds.n_samples, MAX_MOTORS), np.nan)  # PX4 marks unused slots NaN
        control[:, :n_motors] = normalised
        out.append(message("actuator_motors", _array("control", control)))
    elif kind == "wrench_normalised":
        u = ds.controls()
        zeros = np.zeros(ds.n_samples)
        # PX4 thrust is along body z, negative up: u1 >= 0 is -xyz[2].
        thrust = np.column_stack([zeros, zeros, -u[:, 0]])
        out.append(message("vehicle_thrust_setpoint", _array("xyz", thrust)))
        out.append(message("vehicle_torque_setpoint", _array("xyz", u[:, 1:4])))
    elif kind == "attitude_thrust":
        zeros = np.zeros(ds.n_samples)
        thrust = np.column_stack([zeros, zeros, -ds.frame["u1"].to_numpy()])
        out.append(
            message(
                "vehicle_attitude_setpoint",
                _array("q_d", ds.columns(["qsp_w", "qsp_x", "qsp_y", "qsp_z"])),
                _array("thrust_body", thrust),
            )
        )
        if "wsp_x" in ds.control_columns:
            out.append(
                message(
                    "vehicle_rates_setpoint",
                    _array("roll", ds.frame["wsp_x"].to_numpy()),
                    _array("pitch", ds.frame["wsp_y"].to_numpy()),
                    _array("yaw", ds.frame["wsp_z"].to_numpy()),
                )
            )
    elif kind == "wrench_si":
        raise SchemaError(
            f"{ds.name}: control kind 'wrench_si' has no PX4 ULog message (PX4 logs a "
            "normalised wrench); write motors or a wrench_normalised dataset instead"
        )
    return out


def _ulog_data(msg: _Message, msg_id: int, timestamp_us: np.ndarray) -> ULog.Data:
    """A pyulog ``Data`` built as its parser builds one (flattened fields, packed buffer)."""
    rows = msg.index
    flat: list[tuple[str, str, np.ndarray]] = [("timestamp", "uint64_t", timestamp_us[rows])]
    for name, values in msg.fields:
        if values.dtype == np.bool_:
            flat.append((name, "bool", values[rows]))
        elif values.ndim == 1:
            flat.append((name, "float", values[rows]))
        else:
            flat.extend((f"{name}[{k}]", "float", values[rows, k]) for k in range(values.shape[1]))
    codes = {"uint64_t": "<u8", "bool": "?", "float": "<f4"}
    dtype = np.dtype([(name, codes[kind]) for name, kind, _ in flat])
    packed = np.empty(len(rows), dtype=dtype)
    for name, _, values in flat:
        packed[name] = values
    subscription = SimpleNamespace(
        multi_id=0,
        msg_id=msg_id,
        message_name=msg.name,
        field_data=[ULog._FieldData(name, kind) for name, kind, _ in flat],
        timestamp_idx=0,
        buffer=packed.tobytes(),
        dtype=dtype,
    )
    return ULog.Data(subscription)


def _format(msg: _Message) -> ULog.MessageFormat:
    parts = ["uint64_t timestamp;"]
    for name, values in msg.fields:
        if values.dtype == np.bool_:
            parts.append(f"bool {name};")
        else:
            parts.append(
                f"float {name};" if values.ndim == 1 else f"float[{values.shape[1]}] {name};"
            )
    return ULog.MessageFormat(f"{msg.name}:{''.join(parts)}".encode(), None)


def _info_strings() -> dict[str, str]:
    return {"sys_name": "sysid", "ver_hw": "SYSID_SIM", "ver_sw": f"sysid-{sysid.__version__}"}


def write_ulog(
    dataset: FlightDataset,
    path: str | os.PathLike[str],
    *,
    rates_hz: Mapping[str, float] | None = None,
    params: Mapping[str, Any] | None = None,
    landed: np.ndarray | None = None,
) -> Path:
    """Write `dataset` as a PX4-style ULog (module docstring for the messages).

    Parameters
    ----------
    dataset
        Any `FlightDataset` (NED/FRD canonical columns) except control kind ``wrench_si``;
        ``t`` must not be negative.
    path
        The ``.ulg`` file, replaced atomically (temporary file in the same folder, then
        rename).
    rates_hz
        Message name -> rate (Hz), taking the dataset sample at or after each tick: from a
        high-rate dataset this gives realistic PX4 rates (`PX4_DEFAULT_RATES_HZ`); a rate at
        or above the dataset's keeps every sample. Messages not named keep every dataset
        sample, so that ingest reproduces the same samples.
    params
        Ground truth of a simulated flight, written as JSON to ``<path>.sim.json``.
    landed
        ``(n,)`` bool ground contact per sample (the simulator's ``~airborne``), written as
        vehicle_land_detected; None writes no landed state.

    Returns
    -------
    Path
        The path written.

    Raises
    ------
    SchemaError
        The control kind has no PX4 message, the motor range is unusable, ``t`` is negative,
        or `rates_hz` names a message not written or a rate that is not positive.
    """
    path = Path(path)
    t_s = dataset.t_s
    if t_s[0] < 0:
        raise SchemaError(
            f"{dataset.name}: t starts at {t_s[0]:.6g} s; ULog timestamps are unsigned: shift "
            "t to start at or after 0"
        )
    messages = _messages(dataset)
    apply_rates(messages, rates_hz, t_s)
    if landed is not None:
        messages.append(_landed_message(dataset, landed, realistic=bool(rates_hz)))

    timestamp_us = np.round(t_s * 1e6).astype(np.uint64)
    ulog = ULog(None)
    ulog._file_version = 1
    ulog._start_timestamp = 0
    for msg_id, msg in enumerate(messages):
        ulog._message_formats[msg.name] = _format(msg)
        ulog._data_list.append(_ulog_data(msg, msg_id, timestamp_us))
    for key, value in _info_strings().items():
        ulog._msg_info_dict[key] = value
        ulog._msg_info_dict_types[key] = f"char[{len(value.encode())}]"

    with atomic_path(path) as tmp, open(tmp, "wb") as handle:
        ulog.write_ulog(handle)
    if params is not None:
        write_sidecar(dict(params), path)
    return path
