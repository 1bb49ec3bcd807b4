"""Write a `FlightDataset` as a ROS1 ``.bag`` or a ROS2 bag (sqlite3 ``.db3`` or ``.mcap``).

Two topic sets, as real vehicles publish them:

``mavros`` (ENU world, FLU body, header stamps)
    ``/mavros/local_position/pose`` PoseStamped, ``/mavros/local_position/velocity_local``
    TwistStamped (linear ENU, angular = body rates FLU), ``/mavros/imu/data`` Imu (orientation
    ENU/FLU, angular velocity and specific force FLU), ``/mavros/battery`` BatteryState (where
    the dataset has ``vbat``), and the controls: ``/mavros/target_actuator_control``
    ActuatorControl for ``wrench_normalised`` (PX4 roll, pitch, yaw, thrust in ``controls[0..3]``,
    FRD, not converted), ``/mavros/rc/out`` RCOut for ``motors`` (the dataset's command range
    mapped to 1000..2000 PWM), ``/mavros/setpoint_raw/target_attitude`` AttitudeTarget for
    ``attitude_thrust`` and wherever the dataset holds the simulator's setpoint columns
    (``thrust_sp``, ``qsp_*``, ``wsp_*``: a bag then carries both); ``/mavros/extended_state``
    ExtendedState (``landed_state`` 1 on the ground, 2 in the air) where the caller gives the
    ground contact.
``px4_ros2`` (NED/FRD, PX4's uXRCE-DDS bridge, microsecond ``timestamp`` in each message)
    ``/fmu/out/vehicle_odometry``, ``/fmu/out/battery_status``, ``/fmu/out/actuator_motors``
    (``control[12]`` normalised to [0, 1], unused NaN) for ``motors``, and
    ``/fmu/out/vehicle_thrust_setpoint`` (``xyz[2] = -u1``) plus
    ``/fmu/out/vehicle_torque_setpoint`` for ``wrench_normalised``;
    ``/fmu/out/vehicle_land_detected`` (``landed``) where the caller gives the ground contact.

The landed state is written at every change and, between changes, at the rate of
`sysid.sim.flights.LANDED_RATES_HZ` when rates are given (else at every sample).

Messages are serialised in bulk: one message of each topic goes through rosbags' serializer as a
template, the byte offsets of its fields come from the same layout walk the reader uses, and
numpy fills every message from the template; the first and last messages are checked against
rosbags' serializer. The bag files are written by rosbags' writers, so they embed their message
definitions (ROS1 connection headers, MCAP schemas, rosbag2 metadata) and read back without
``--msg-dir``. Writing is atomic: a temporary name in the same folder, renamed when complete.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore
from scipy.spatial.transform import Rotation

from sysid.atomic import replace_tree, staging_dir
from sysid.dataset import FlightDataset
from sysid.errors import SysidError
from sysid.frames import BODY_TO_FRD, GRAVITY_M_S2, WORLD_TO_NED, quat_to_matrix
from sysid.readers import rosbag as _rb

BAG_FORMATS = ("bag1", "db3", "mcap")
TOPIC_SETS = ("mavros", "px4_ros2")
# Header stamps and bag times are dataset time plus this epoch (2023-11-14), as on a real robot.
EPOCH_OFFSET_NS = 1_700_000_000 * 1_000_000_000
PWM_MIN_US = 1000.0
PWM_MAX_US = 2000.0

MAVROS_TOPICS = {
    "pose": ("/mavros/local_position/pose", "geometry_msgs/msg/PoseStamped"),
    "velocity": ("/mavros/local_position/velocity_local", "geometry_msgs/msg/TwistStamped"),
    "imu": ("/mavros/imu/data", "sensor_msgs/msg/Imu"),
    "battery": ("/mavros/battery", "sensor_msgs/msg/BatteryState"),
    "actuator_control": ("/mavros/target_actuator_control", "mavros_msgs/msg/ActuatorControl"),
    "rc_out": ("/mavros/rc/out", "mavros_msgs/msg/RCOut"),
    "attitude_target": ("/mavros/setpoint_raw/target_attitude", "mavros_msgs/msg/AttitudeTarget"),
    "extended_state": ("/mavros/extended_state", "mavros_msgs/msg/ExtendedState"),
}
PX4_TOPICS = {
    "odometry": ("/fmu/out/vehicle_odometry", "px4_msgs/msg/VehicleOdometry"),
    "battery": ("/fmu/out/battery_status", "px4_msgs/msg/BatteryStatus"),
    "actuator_motors": ("/fmu/out/actuator_motors", "px4_msgs/msg/ActuatorMotors"),
    "thrust_setpoint": ("/fmu/out/vehicle_thrust_setpoint", "px4_msgs/msg/VehicleThrustSetpoint"),
    "torque_setpoint": ("/fmu/out/vehicle_torque_setpoint", "px4_msgs/msg/VehicleTorqueSetpoint"),
    "land_detected": ("/fmu/out/vehicle_land_detected", "px4_msgs/msg/VehicleLandDetected"),
}

_C_ENU = WORLD_TO_NED["enu"]  # symmetric and its own inverse
_D_FLU = BODY_TO_FRD["flu"]


def writer_typestore(ros1: bool) -> Typestore:
    """Standard types (Noetic for ROS1, Humble for ROS2) plus sysid's mavros_msgs/px4_msgs."""
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    extra = {k: v for k, v in _rb.bundled_types().items() if k not in store.fielddefs}
    store.register(extra)
    return store


# -- frames ----------------------------------------------------------------------------------


def _enu(v_ned: np.ndarray) -> np.ndarray:
    return np.asarray(v_ned, dtype=float) @ _C_ENU  # inverse of vectors_to_ned(., "enu")


def _flu(v_frd: np.ndarray) -> np.ndarray:
    return np.asarray(v_frd, dtype=float) @ _D_FLU


def _quat_enu_flu(q_ned_frd: np.ndarray) -> np.ndarray:
    """R_enu_flu = C^T R_ned_frd D, the inverse of `attitude_to_ned_frd(., "enu", "flu")`."""
    c = Rotation.from_matrix(_C_ENU)
    d = Rotation.from_matrix(_D_FLU)
    q = np.asarray(q_ned_frd, dtype=float)
    r = Rotation.from_quat(q, scalar_first=True)
    # Rotation normalises: keep the norm, so that a non-unit quaternion that a test wrote on
    # purpose (sysid.sim.defects) reaches the bag; a unit one is unchanged.
    return (c.inv() * r * d).as_quat(scalar_first=True) * np.linalg.norm(q, axis=1, keepdims=True)


def _specific_force_frd(ds: FlightDataset) -> np.ndarray:
    """IMU specific force in FRD: the logged one, else R^T (a - g e3) from the velocities."""
    cols = ["acc_x", "acc_y", "acc_z"]
    if all(c in ds.frame.columns for c in cols):
        return ds.columns(cols)
    v = ds.columns(["vx", "vy", "vz"])
    a = np.gradient(v, ds.t_s, axis=0)
    a[:, 2] -= GRAVITY_M_S2
    r = quat_to_matrix(ds.columns(["qw", "qx", "qy", "qz"]))
    return np.einsum("nji,nj->ni", r, a)


# -- bulk serialisation ----------------------------------------------------------------------


def _default_message(store: Typestore, typename: str) -> Any:
    """A message of `typename` with zeros, empty strings and empty sequences."""
    cls = store.types[typename]
    args = []
    for _, desc in store.fielddefs[typename][1]:
        kind = desc[0]
        if kind == Nodetype.BASE:
            base = desc[1][0]
            args.append("" if base == "string" else False if base == "bool" else 0)
        elif kind == Nodetype.NAME:
            args.append(_default_message(store, desc[1]))
        else:
            (subkind, sub), count = desc[1]
            n = count if kind == Nodetype.ARRAY else 0
            if subkind == Nodetype.BASE and sub[0] != "string":
                args.append(np.zeros(n, dtype=_rb._BASE_DTYPES[sub[0]]))
            elif subkind == Nodetype.BASE:
                args.append([""] * n)
            else:
                args.append([_default_message(store, sub) for _ in range(n)])
    return cls(*args)


def _set(message: Any, path: str, value: Any) -> None:
    tokens = _rb._parse_path(path)
    target = message
    for name, index in tokens[:-1]:
        target = getattr(target, name)
        if index is not None:
            target = target[index]
    name, index = tokens[-1]
    if index is None:
        setattr(target, name, value)
    else:
        getattr(target, name)[index] = value


def _serialise_bulk(
    store: Typestore,
    typename: str,
    columns: Mapping[str, np.ndarray],
    *,
    ros1: bool,
    template: Callable[[Any], None] | None = None,
) -> list[bytes]:
    """Serialise n messages whose fields `columns` (path -> (n,)) vary; all else as template.

    The template fixes strings and sequence lengths (frame_id, number of RC channels), so every
    message has the template's layout.
    """
    n = len(next(iter(columns.values())))
    message = _default_message(store, typename)
    if template is not None:
        template(message)
    serialise = store.serialize_ros1 if ros1 else store.serialize_cdr
    bases = _field_bases(store, typename)
    casts = {path: _CASTS[bases[re.sub(r"\[\d+\]$", "", path)]] for path in columns}

    def one(i: int) -> bytes:
        for path, values in columns.items():
            _set(message, path, casts[path](values[i]))
        return bytes(serialise(message, typename))

    first = one(0)
    mat = np.tile(np.frombuffer(first, dtype=np.uint8), (n, 1))
    layouts, left = _rb._layouts(mat[:1], _rb._ops(store, typename), store, ros1=ros1)
    if len(left) or len(layouts) != 1:
        return [one(i) for i in range(n)]  # no fixed layout: message by message
    placed = layouts[0].placed
    names, formats, offsets = [], [], []
    for j, path in enumerate(columns):
        hit = _rb._locate_field(placed, path)
        if hit is None:
            raise SysidError(f"{typename}: no field {path} to write")  # a bug in this module
        names.append(f"f{j}")
        formats.append(_rb._BASE_DTYPES[hit[1]])
        offsets.append(hit[0])
    dtype = np.dtype(
        {"names": names, "formats": formats, "offsets": offsets, "itemsize": mat.shape[1]}
    )
    view = mat.view(dtype).ravel()
    for name, values in zip(names, columns.values(), strict=True):
        view[name] = values
    rows = [row.tobytes() for row in mat]
    if rows[-1] != one(n - 1):  # guard: the bulk bytes are rosbags' bytes
        raise SysidError(f"bulk serialisation of {typename} differs from rosbags'")  # a bug
    return rows


_CASTS: dict[str, Callable[[Any], Any]] = {
    **{name: (lambda v: int(np.round(v))) for name in _rb._BASE_DTYPES},
    "bool": lambda v: bool(v),
    "float32": lambda v: float(np.float32(v)),
    "float64": float,
}


def _field_bases(store: Typestore, typename: str) -> dict[str, str]:
    """Field path (array paths without their index) -> base type name."""
    return {op[1]: op[2] for op in _rb._ops(store, typename) if op[0] in ("prim", "array", "seq")}


def _stamp_columns(t_ns: np.ndarray, *, ros1: bool) -> dict[str, np.ndarray]:
    cols = {
        "header.stamp.sec": (t_ns // 1_000_000_000).astype(np.int64),
        "header.stamp.nanosec": (t_ns % 1_000_000_000).astype(np.int64),
    }
    if ros1:
        cols["header.seq"] = np.arange(len(t_ns), dtype=np.int64)
    return cols


# -- topic sets ------------------------------------------------------------------------------


def _select(t_s: np.ndarray, rate_hz: float | None) -> np.ndarray:
    """Sample indices at `rate_hz` (nearest dataset sample at or after each tick)."""
    if not rate_hz:
        return np.arange(len(t_s))
    ticks = np.arange(t_s[0], t_s[-1] + 1e-12, 1.0 / rate_hz)
    return np.unique(np.clip(np.searchsorted(t_s, ticks - 1e-9), 0, len(t_s) - 1))


def _control_range(ds: FlightDataset) -> tuple[float, float]:
    rng = ds.meta.controls.range or [0.0, 1.0]
    if rng and isinstance(rng[0], (list, tuple)):
        rng = rng[0]
    lo, hi = float(rng[0]), float(rng[1])
    if not hi > lo:
        raise SysidError(f"controls range {rng} is empty; set meta.controls.range")
    return lo, hi


def _motor_commands(ds: FlightDataset) -> tuple[np.ndarray, float, float] | None:
    """Motor commands and their range: the controls of a ``motors`` dataset, or extra columns.

    A dataset of another control kind may also hold ``m1 .. mN`` (range from
    ``meta.motor_range``, default [0, 1]); both its controls and its motors are written.
    """
    if ds.control_kind == "motors":
        return (ds.controls(), *_control_range(ds))
    names = []
    while f"m{len(names) + 1}" in ds.frame.columns:
        names.append(f"m{len(names) + 1}")
    if not names:
        return None
    lo, hi = (float(v) for v in ds.meta.motor_range or [0.0, 1.0])
    return ds.columns(names), lo, hi


def _attitude_setpoint(ds: FlightDataset) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Thrust ``(n,)``, attitude ``(n, 4)`` and body-rate ``(n, 3)`` setpoints (NED/FRD), or None.

    The controls of an ``attitude_thrust`` dataset, else the simulator's logged setpoint
    (``thrust_sp``, ``qsp_*``, ``wsp_*``, `sysid.sim.setpoints`) beside other controls.
    """
    columns = set(ds.frame.columns)
    quat = ["qsp_w", "qsp_x", "qsp_y", "qsp_z"]
    if ds.control_kind == "attitude_thrust":
        thrust = ds.columns(["u1"])[:, 0]
    elif {"thrust_sp", *quat} <= columns:
        thrust = ds.columns(["thrust_sp"])[:, 0]
    else:
        return None
    rates = ["wsp_x", "wsp_y", "wsp_z"]
    wsp = ds.columns(rates) if set(rates) <= columns else np.zeros((ds.n_samples, 3))
    return thrust, ds.columns(quat), wsp


def _landed_rows(
    ds: FlightDataset, landed: np.ndarray | None, rates: Mapping[str, float], topics: str
) -> tuple[np.ndarray, np.ndarray] | None:
    """The ground contact ``(n,)`` bool and the rows its messages are written at, or None."""
    if landed is None:
        return None
    from sysid.sim.flights import LANDED_RATES_HZ, landed_rows

    on_ground = np.asarray(landed, dtype=bool)
    if on_ground.shape != (ds.n_samples,):
        raise SysidError(f"landed has shape {on_ground.shape}; one value per sample is needed")
    return on_ground, landed_rows(ds.t_s, on_ground, LANDED_RATES_HZ[topics] if rates else None)


def _mavros_messages(
    ds: FlightDataset,
    store: Typestore,
    ros1: bool,
    rates: Mapping[str, float],
    pwm_range_us: tuple[float, float] = (PWM_MIN_US, PWM_MAX_US),
    landed: np.ndarray | None = None,
) -> list[tuple[str, str, np.ndarray, list[bytes]]]:
    t_s = ds.t_s
    kind = ds.control_kind
    out = []
    motors = _motor_commands(ds)
    n_channels = 0 if motors is None else motors[0].shape[1]
    ground = _landed_rows(ds, landed, rates, "mavros")

    def emit(key: str, columns: Callable[[np.ndarray], dict[str, np.ndarray]], frame: str) -> None:
        topic, typename = MAVROS_TOPICS[key]
        idx = ground[1] if key == "extended_state" and ground else _select(t_s, rates.get(key))
        t_ns = EPOCH_OFFSET_NS + np.round(t_s[idx] * 1e9).astype(np.int64)
        cols = {**_stamp_columns(t_ns, ros1=ros1), **columns(idx)}

        def template(message: Any) -> None:
            message.header.frame_id = frame
            if key == "rc_out":
                message.channels = np.zeros(n_channels, dtype=np.uint16)

        out.append(
            (
                topic,
                typename,
                t_ns,
                _serialise_bulk(store, typename, cols, ros1=ros1, template=template),
            )
        )

    pos_enu = _enu(ds.columns(["x", "y", "z"]))
    vel_enu = _enu(ds.columns(["vx", "vy", "vz"]))
    q_enu = _quat_enu_flu(ds.columns(["qw", "qx", "qy", "qz"]))
    w_flu = _flu(ds.columns(["wx", "wy", "wz"]))
    f_flu = _flu(_specific_force_frd(ds))

    def xyz(prefix: str, v: np.ndarray, idx: np.ndarray) -> dict[str, np.ndarray]:
        return {f"{prefix}.{a}": v[idx, i] for i, a in enumerate("xyz")}

    def quat(prefix: str, q: np.ndarray, idx: np.ndarray) -> dict[str, np.ndarray]:
        return {f"{prefix}.{a}": q[idx, i] for i, a in enumerate("wxyz")}

    emit(
        "pose",
        lambda i: {**xyz("pose.position", pos_enu, i), **quat("pose.orientation", q_enu, i)},
        "map",
    )
    emit(
        "velocity",
        lambda i: {**xyz("twist.linear", vel_enu, i), **xyz("twist.angular", w_flu, i)},
        "map",
    )
    emit(
        "imu",
        lambda i: {
            **quat("orientation", q_enu, i),
            **xyz("angular_velocity", w_flu, i),
            **xyz("linear_acceleration", f_flu, i),
        },
        "base_link",
    )
    if "vbat" in ds.frame.columns:
        vbat = ds.columns(["vbat"])[:, 0]
        emit("battery", lambda i: {"voltage": vbat[i]}, "")
    u = ds.controls()
    if kind == "wrench_normalised":
        # PX4 actuator controls: [0..2] roll, pitch, yaw moments, [3] thrust (FRD, no conversion)
        order = (1, 2, 3, 0)
        emit(
            "actuator_control",
            lambda i: {f"controls[{j}]": u[i, c] for j, c in enumerate(order)},
            "",
        )
    setpoint = _attitude_setpoint(ds)
    if setpoint is not None:
        thrust, qsp, wsp = setpoint
        emit(
            "attitude_target",
            lambda i: {
                **quat("orientation", _quat_enu_flu(qsp), i),
                **xyz("body_rate", _flu(wsp), i),
                "thrust": thrust[i],
            },
            "",
        )
    motors = _motor_commands(ds)
    if motors is not None:
        m, lo, hi = motors
        pwm_lo, pwm_hi = pwm_range_us
        pwm = pwm_lo + (pwm_hi - pwm_lo) * (m - lo) / (hi - lo)
        pwm = np.clip(np.round(pwm), 0, 65535).astype(np.uint16)
        n_motors = pwm.shape[1]
        emit("rc_out", lambda i: {f"channels[{j}]": pwm[i, j] for j in range(n_motors)}, "")
    if ground is not None:
        from sysid.sim.flights import MAV_LANDED_STATE_IN_AIR, MAV_LANDED_STATE_ON_GROUND

        state = np.where(ground[0], MAV_LANDED_STATE_ON_GROUND, MAV_LANDED_STATE_IN_AIR)
        emit("extended_state", lambda i: {"landed_state": state[i]}, "")
    return out


def _px4_messages(
    ds: FlightDataset,
    store: Typestore,
    ros1: bool,
    rates: Mapping[str, float],
    landed: np.ndarray | None = None,
) -> list[tuple[str, str, np.ndarray, list[bytes]]]:
    t_s = ds.t_s
    out = []
    ground = _landed_rows(ds, landed, rates, "px4_ros2")

    def emit(key: str, columns: Callable[[np.ndarray], dict[str, np.ndarray]]) -> None:
        topic, typename = PX4_TOPICS[key]
        idx = ground[1] if key == "land_detected" and ground else _select(t_s, rates.get(key))
        t_ns = EPOCH_OFFSET_NS + np.round(t_s[idx] * 1e9).astype(np.int64)
        # PX4 stamps its own messages in microseconds since boot; boot is the dataset start
        stamp_us = np.round((t_s[idx] - t_s[0]) * 1e6).astype(np.int64)
        cols = {"timestamp": stamp_us, **columns(idx)}
        if "timestamp_sample" in dict(store.fielddefs[typename][1]):
            cols["timestamp_sample"] = stamp_us
        out.append((topic, typename, t_ns, _serialise_bulk(store, typename, cols, ros1=ros1)))

    pos = ds.columns(["x", "y", "z"])
    vel = ds.columns(["vx", "vy", "vz"])
    q = ds.columns(["qw", "qx", "qy", "qz"])
    w = ds.columns(["wx", "wy", "wz"])

    def arr(name: str, v: np.ndarray, idx: np.ndarray) -> dict[str, np.ndarray]:
        return {f"{name}[{j}]": v[idx, j] for j in range(v.shape[1])}

    emit(
        "odometry",
        lambda i: {
            "pose_frame": np.ones(len(i)),
            "velocity_frame": np.ones(len(i)),
            **arr("position", pos, i),
            **arr("q", q, i),
            **arr("velocity", vel, i),
            **arr("angular_velocity", w, i),
        },
    )
    if "vbat" in ds.frame.columns:
        vbat = ds.columns(["vbat"])[:, 0]
        emit("battery", lambda i: {"connected": np.ones(len(i)), "voltage_v": vbat[i]})
    u = ds.controls()
    motors = _motor_commands(ds)
    if motors is not None:
        m, lo, hi = motors
        norm = np.full((len(t_s), 12), np.nan)  # PX4: NaN = unused / disarmed
        norm[:, : m.shape[1]] = (m - lo) / (hi - lo)
        emit("actuator_motors", lambda i: arr("control", norm, i))
    if ds.control_kind == "wrench_normalised":
        thrust = np.zeros((len(t_s), 3))
        thrust[:, 2] = -u[:, 0]
        emit("thrust_setpoint", lambda i: arr("xyz", thrust, i))
        emit("torque_setpoint", lambda i: arr("xyz", u[:, 1:4], i))
    if ground is not None:
        on_ground = ground[0].astype(np.uint8)
        emit("land_detected", lambda i: {"landed": on_ground[i], "maybe_landed": on_ground[i]})
    return out


# -- writing ---------------------------------------------------------------------------------


def write_bag(
    dataset: FlightDataset,
    path: str | os.PathLike[str],
    *,
    fmt: str = "bag1",
    topics: str = "mavros",
    rates_hz: Mapping[str, float] | None = None,
    overwrite: bool = False,
    pwm_range_us: tuple[float, float] | None = None,
    landed: np.ndarray | None = None,
) -> Path:
    """Write `dataset` (canonical NED/FRD) as a bag of mavros or px4_ros2 topics.

    Parameters
    ----------
    dataset
        Any `FlightDataset`; its control kind picks the control topics.
    path
        ``bag1``: the ``.bag`` file. ``db3`` / ``mcap``: a rosbag2 folder (``metadata.yaml`` and
        ``<name>.db3`` / ``<name>.mcap`` inside), or a path ending in ``.db3`` / ``.mcap`` for the
        bare storage file.
    fmt
        ``bag1``, ``db3`` or ``mcap``.
    topics
        ``mavros`` or ``px4_ros2`` (module docstring).
    rates_hz
        Rate per topic key (``pose``, ``velocity``, ``imu``, ``battery``, ``actuator_control``,
        ``rc_out``, ``attitude_target``; px4: ``odometry``, ``battery``, ``actuator_motors``,
        ``thrust_setpoint``, ``torque_setpoint``), taking the dataset sample at or after each
        tick; topics not named keep every dataset sample.
    overwrite
        Replace an existing file or folder (after the new one is complete).
    pwm_range_us
        mavros only: the PWM range, us, onto which ``/mavros/rc/out`` maps the command range;
        None for the nominal 1000-2000 (`sysid.sim.defects`: a stack with another range).
    landed
        ``(n,)`` bool ground contact per sample (the simulator's ``~airborne``), written as
        ``/mavros/extended_state`` or ``/fmu/out/vehicle_land_detected``; None writes none.

    Returns
    -------
    Path
        The path written.
    """
    if fmt not in BAG_FORMATS:
        raise SysidError(f"bag format {fmt!r} is unknown; use one of {', '.join(BAG_FORMATS)}")
    if topics not in TOPIC_SETS:
        raise SysidError(f"topic set {topics!r} is unknown; use one of {', '.join(TOPIC_SETS)}")
    path = Path(path)
    if path.exists() and not overwrite:
        raise SysidError(f"{path} exists; remove it or pass overwrite=True")
    keys = MAVROS_TOPICS if topics == "mavros" else PX4_TOPICS
    unknown = sorted(set(rates_hz or {}) - set(keys))
    if unknown:
        raise SysidError(
            f"rates_hz names unknown topic key(s) {', '.join(unknown)} for {topics}; "
            f"use {', '.join(keys)}"
        )
    ros1 = fmt == "bag1"
    store = writer_typestore(ros1)
    if topics == "mavros":
        pwm = pwm_range_us or (PWM_MIN_US, PWM_MAX_US)
        messages = _mavros_messages(dataset, store, ros1, dict(rates_hz or {}), pwm, landed)
    else:
        if pwm_range_us is not None:
            raise SysidError("pwm_range_us is for mavros bags (/mavros/rc/out); px4_ros2 has none")
        messages = _px4_messages(dataset, store, ros1, dict(rates_hz or {}), landed)
    with staging_dir(path) as staging:
        if ros1:
            built = staging / path.name
            _write_ros1(built, store, messages)
        else:
            bare = path.suffix in (".db3", ".mcap")
            folder = staging / (path.stem if bare else path.name)
            _write_ros2(folder, store, messages, fmt)
            built = folder / f"{folder.name}.{fmt}" if bare else folder
        replace_tree(built, path)
    return path


def _time_order(messages: list[tuple[str, str, np.ndarray, list[bytes]]]) -> np.ndarray:
    times = np.concatenate([m[2] for m in messages])
    which = np.concatenate([np.full(len(m[2]), i) for i, m in enumerate(messages)])
    order = np.argsort(times, kind="stable")
    return np.stack([which[order], np.concatenate([np.arange(len(m[2])) for m in messages])[order]])


def _write_ros1(path: Path, store: Typestore, messages: list) -> None:
    from rosbags.rosbag1 import Writer

    with Writer(path) as writer:
        conns = [
            writer.add_connection(topic, typename, typestore=store, callerid="/mavros")
            for topic, typename, _, _ in messages
        ]
        which, index = _time_order(messages)
        for w, i in zip(which.tolist(), index.tolist(), strict=True):
            writer.write(conns[w], int(messages[w][2][i]), messages[w][3][i])


def _write_ros2(path: Path, store: Typestore, messages: list, fmt: str) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer

    plugin = StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        conns = [
            writer.add_connection(topic, typename, typestore=store)
            for topic, typename, _, _ in messages
        ]
        which, index = _time_order(messages)
        for w, i in zip(which.tolist(), index.tolist(), strict=True):
            writer.write(conns[w], int(messages[w][2][i]), messages[w][3][i])
