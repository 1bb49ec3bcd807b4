"""Write a `FlightDataset` as an ArduPilot-style DataFlash log (``.bin``).

pymavlink reads DataFlash logs but writes none, so this module writes the binary format
itself: every record is the header ``0xA3 0x95``, a message id, and a payload packed per the
message type's FMT record (format characters as pymavlink's ``DFReader.FORMAT_TO_STRUCT``
defines them). The file starts with the FMT record of FMT itself, then one FMT record per
message type and the FMTU records that mark instance fields (``#``), then the messages in time
order. Layouts follow ArduPilot 4.5 (ATT as float degrees), so the ``ardupilot`` profile reads
them back:

======  =====================================================  ==========================
type    fields written (ArduPilot's names and units)           from columns
======  =====================================================  ==========================
ATT     Roll Pitch Yaw (deg; Yaw 0..360), AEKF = 3             roll pitch yaw
RATE    R P Y (deg/s, achieved); ROut POut YOut (-1..1)        wx wy wz; u2 u3 u4
IMU     GyrX..Z (rad/s, FRD), AccX..Z (m/s^2, FRD), I = 0       wx wy wz, acc_x ..
XKF1    PN PE PD (m), VN VE VD (m/s) NED, Roll Pitch Yaw, C=0   x .. vz, roll pitch yaw
GPS     Lat Lng (deg x 1e7) Alt (m) about a fixed origin, I=0   x y z, vx vy vz
BAT     Volt VoltR (V), Inst = 0                               vbat
RCOU    C1..C14 (PWM us, 1000 + 1000 c; 0 where unused)        m1 .. mN (normalised c)
CTUN    ThO ThI (0..1), Alt DAlt BAlt (m up), CRt (cm/s up)     u1 (or NaN), -z, -vz
STAT    isFlying (0/1), isFlyProb, Armed, Still                ``landed`` argument
SIDS    Ax Mag FSt FSp TFin TC TR TFout, once at the mode start  ``meta.system_id``
SIDD    Time Targ F, Gx..Gz (deg/s), Ax..Az (m/s^2)            ``sid_input``, wx.., acc_x..
======  =====================================================  ==========================

SIDS and SIDD are ArduCopter's SystemID messages, laid out as ArduCopter/Log.cpp defines them
(``SIDD`` ``Qfffffffff``, ``SIDS`` ``QBfffffff``; ArduPilot commit
00f3ec237e2db3f269db47af51b47d85eddb4419's mode_systemid.cpp writes them): written for a
dataset with a chirp (``sid_input`` and ``meta.system_id``), SIDS once at the mode's start and
SIDD at every sample while the mode runs (its start to the waveform's end), as the mode logs it
at its loop rate. ``Time`` is the time since the mode's start, ``F`` the instantaneous
frequency (Hz).

STAT (ArduPilot's vehicle status, with ``isFlying``) is written where the caller gives the
ground contact (``landed``, the simulator's truth): at 10 Hz and at every change
(`sysid.sim.flights`) with realistic rates, else at every sample.

Values the simulator does not have (the controllers' demands ``DesRoll``, ``RDes``, ...) are
NaN, which ArduPilot never logs, so that no profile takes them for a signal. IMU is written
only where the dataset has ``acc_*``, BAT where it has ``vbat``, RCOU for ``motors`` datasets
(normalised by ``meta.controls.range``); ``ROut POut YOut`` and ``ThO`` hold the
controls of a ``wrench_normalised`` dataset (ArduPilot's mixer input) and are NaN otherwise.

GPS is written as ArduPilot logs it whenever a GPS is fitted (position at a fixed origin,
flat-earth conversion): it is not read back (sysid has no geodetic conversion), but it keeps
the log shaped like a real one, in which pymavlink finds its GPS time base quickly.

``TimeUS`` is ``round(t * 1e6)``, so the dataset's ``t`` is the time since boot.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.DFReader import FORMAT_TO_STRUCT

from sysid.atomic import atomic_path
from sysid.dataset import FlightDataset
from sysid.errors import SchemaError
from sysid.readers.dataflash import HEADER_BYTES, format_dtype
from sysid.sim.rates import apply_rates
from sysid.sim.sidecar import write_sidecar

HEAD = (0xA3, 0x95)
FMT_ID = 0x80
FMT_FORMAT = ("BBnNZ", "Type,Length,Name,Format,Columns")
FMTU_FORMAT = ("QBNN", "TimeUS,FmtType,UnitIds,MultIds")
# name -> (message id, FMT format, FMT columns, FMTU unit ids): ArduPilot 4.5's layouts.
LAYOUTS: dict[str, tuple[int, str, str, str | None]] = {
    "ATT": (
        1, "QffffffffB", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw,AEKF",
        None,
    ),
    "RATE": (
        2, "Qffffffffffff", "TimeUS,RDes,R,ROut,PDes,P,POut,YDes,Y,YOut,ADes,A,AOut", None,
    ),
    "IMU": (
        3, "QBffffffIIfBBHH", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ,EG,EA,T,GH,AH,GHz,AHz",
        "s#EEEooo--O--zz",
    ),
    "XKF1": (
        4, "QBccCfffffffccce", "TimeUS,C,Roll,Pitch,Yaw,VN,VE,VD,dPD,PN,PE,PD,GX,GY,GZ,OH",
        "s#ddhnnnnmmmkkkm",
    ),
    "GPS": (
        5, "QBBIHBcLLeffffB", "TimeUS,I,Status,GMS,GWk,NSats,HDop,Lat,Lng,Alt,Spd,GCrs,VZ,Yaw,U",
        "s#-s-S-DUmnhnh-",
    ),
    "BAT": (6, "QBfffffcf", "TimeUS,Inst,Volt,VoltR,Curr,CurrTot,EnrgTot,Temp,Res", "s#vvAaXOw"),
    "RCOU": (7, "Q" + "H" * 14, "TimeUS," + ",".join(f"C{k}" for k in range(1, 15)), None),
    "CTUN": (
        8, "Qffffffefffhhf", "TimeUS,ThI,ABst,ThO,ThH,DAlt,Alt,BAlt,DSAlt,SAlt,TAlt,DCRt,CRt,N",
        None,
    ),
    "STAT": (10, "QBfBBBBBB", "TimeUS,isFlying,isFlyProb,Armed,Safety,Crash,Still,Stage,Hit", None),
    "SIDD": (11, "Qfffffffff", "TimeUS,Time,Targ,F,Gx,Gy,Gz,Ax,Ay,Az", "ss-zkkkooo"),
    "SIDS": (12, "QBfffffff", "TimeUS,Ax,Mag,FSt,FSp,TFin,TC,TR,TFout", "s--ssssss"),
}  # fmt: skip
FMTU_ID = 9
# Rates (Hz) of a copter logging for tuning (LOG_BITMASK with fast attitude and IMU); the
# real rates depend on LOG_BITMASK and the loop rate. Not applied unless asked for.
ARDUPILOT_DEFAULT_RATES_HZ = {
    "ATT": 50.0,
    "RATE": 50.0,
    "IMU": 50.0,
    "XKF1": 25.0,
    "GPS": 5.0,
    "BAT": 10.0,
    "RCOU": 50.0,
    "CTUN": 10.0,
}
MAX_OUTPUTS = 14  # RCOU C1..C14
PWM_MIN_US = 1000.0
PWM_SPAN_US = 1000.0
GPS_ORIGIN_DEG = (-35.363261, 149.165230)  # ArduPilot SITL's default home (CMAC)
GPS_ORIGIN_ALT_M = 584.0
GPS_WEEK = 2300
EARTH_RADIUS_M = 6378137.0


@dataclass
class _Message:
    """One message type to write: its values per field at the chosen dataset rows."""

    name: str
    index: np.ndarray  # dataset rows written
    values: dict[str, np.ndarray]  # field -> (n_samples,) at every dataset row


def _deg(values: np.ndarray) -> np.ndarray:
    return np.rad2deg(np.asarray(values, dtype=float))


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


def _messages(ds: FlightDataset) -> list[_Message]:
    n = ds.n_samples
    rows = np.arange(n)
    cols = ds.frame.columns
    f = ds.frame
    nan = np.full(n, np.nan)
    zeros = np.zeros(n)
    roll, pitch, yaw = _deg(f["roll"]), _deg(f["pitch"]), np.mod(_deg(f["yaw"]), 360.0)
    kind = ds.control_kind
    if kind == "wrench_si":
        raise SchemaError(
            f"{ds.name}: control kind 'wrench_si' has no ArduPilot message (ArduPilot logs its "
            "mixer input normalised); write motors or a wrench_normalised dataset instead"
        )
    wrench = ds.controls() if kind == "wrench_normalised" else None

    def out(k: int) -> np.ndarray:
        return nan if wrench is None else wrench[:, k]

    att = {"Roll": roll, "Pitch": pitch, "Yaw": yaw, "DesRoll": nan, "DesPitch": nan}
    att |= {"DesYaw": nan, "ErrRP": zeros, "ErrYaw": zeros, "AEKF": np.full(n, 3.0)}
    rate = {"R": _deg(f["wx"]), "P": _deg(f["wy"]), "Y": _deg(f["wz"])}
    rate |= {"ROut": out(1), "POut": out(2), "YOut": out(3)}
    rate |= {k: nan for k in ("RDes", "PDes", "YDes", "ADes", "A", "AOut")}
    xkf1 = {"Roll": roll, "Pitch": pitch, "Yaw": yaw, "dPD": f["vz"].to_numpy()}
    ned = {"VN": "vx", "VE": "vy", "VD": "vz", "PN": "x", "PE": "y", "PD": "z"}
    xkf1 |= {k: f[c].to_numpy() for k, c in ned.items()}
    messages = [
        _Message("ATT", rows, att),
        _Message("RATE", rows, rate),
        _Message("XKF1", rows, xkf1),
        _Message("GPS", rows, _gps(ds)),
    ]
    if all(c in cols for c in ("acc_x", "acc_y", "acc_z")):
        imu = {f"Gyr{a}": f[f"w{a.lower()}"].to_numpy() for a in "XYZ"}
        imu |= {f"Acc{a}": f[f"acc_{a.lower()}"].to_numpy() for a in "XYZ"}
        imu |= {"EG": zeros, "EA": zeros, "T": np.full(n, 45.0), "GH": np.ones(n)}
        imu |= {"AH": np.ones(n), "GHz": np.full(n, 1000.0), "AHz": np.full(n, 1000.0)}
        messages.append(_Message("IMU", rows, imu))
    if "vbat" in cols:
        vbat = f["vbat"].to_numpy()
        messages.append(_Message("BAT", rows, {"Volt": vbat, "VoltR": vbat, "Res": zeros}))
    if kind == "motors":
        n_motors = len(ds.control_columns)
        if n_motors > MAX_OUTPUTS:
            raise SchemaError(
                f"{ds.name}: {n_motors} motors, but ArduPilot's RCOU holds {MAX_OUTPUTS} outputs"
            )
        rng = _control_range(ds)
        normalised = (ds.controls() - rng[:, 0]) / (rng[:, 1] - rng[:, 0])
        pwm = {f"C{k + 1}": PWM_MIN_US + PWM_SPAN_US * normalised[:, k] for k in range(n_motors)}
        messages.append(_Message("RCOU", rows, pwm))
    thrust = out(0)
    ctun = {"ThO": thrust, "ThI": thrust, "ThH": nan, "DAlt": -f["z"].to_numpy()}
    ctun |= {"Alt": -f["z"].to_numpy(), "BAlt": -f["z"].to_numpy(), "N": zeros}
    ctun |= {"DCRt": -100.0 * f["vz"].to_numpy(), "CRt": -100.0 * f["vz"].to_numpy()}
    messages.append(_Message("CTUN", rows, ctun))
    messages += _system_id_messages(ds)
    return messages


def _system_id_messages(ds: FlightDataset) -> list[_Message]:
    """SIDS and SIDD of a chirp flight (module docstring); none without one."""
    from sysid.sim.chirp import Chirp

    system_id = ds.meta.system_id
    if system_id is None or "sid_input" not in ds.frame.columns:
        return []
    f = ds.frame
    start_s = float(system_id.start_s or 0.0)
    sweep = Chirp(
        axis=system_id.axis,
        start_hz=system_id.band_hz[0],
        stop_hz=system_id.band_hz[1],
        magnitude=float(system_id.magnitude or 0.0),
        record_s=float(system_id.record_s or 0.0),
        fade_in_s=float(system_id.fade_in_s or 0.0),
        fade_out_s=float(system_id.fade_out_s or 0.0),
        delay_s=float(system_id.delay_s or 0.0),
    )
    mode_s = ds.t_s - start_s
    rows = np.flatnonzero((mode_s >= 0) & (mode_s <= sweep.end_s))
    n = ds.n_samples
    nan = np.full(n, np.nan)
    sidd = {"Time": mode_s, "Targ": f["sid_input"].to_numpy(), "F": sweep.waveform(mode_s)[1]}
    sidd |= {f"G{a}": _deg(f[f"w{a.lower()}"]) for a in "xyz"}
    sidd |= {f"A{a}": f[f"acc_{a}"].to_numpy() if f"acc_{a}" in f else nan for a in "xyz"}
    first = rows[:1]
    settings = {
        "Ax": float(system_id.ardupilot_axis or 0), "Mag": sweep.magnitude,
        "FSt": sweep.start_hz, "FSp": sweep.stop_hz, "TFin": sweep.fade_in_s,
        "TC": sweep.const_freq_s, "TR": sweep.record_s, "TFout": sweep.fade_out_s,
    }  # fmt: skip
    return [
        _Message("SIDS", first, {k: np.full(n, v) for k, v in settings.items()}),
        _Message("SIDD", rows, sidd),
    ]


def _status_message(ds: FlightDataset, landed: np.ndarray, realistic: bool) -> _Message:
    """STAT from the ground contact ``landed`` ``(n,)`` bool: isFlying is its negation."""
    from sysid.sim.flights import LANDED_RATES_HZ, landed_rows

    on_ground = np.asarray(landed, dtype=bool)
    if on_ground.shape != (ds.n_samples,):
        raise SchemaError(f"landed has shape {on_ground.shape}; one value per sample is needed")
    rows = landed_rows(ds.t_s, on_ground, LANDED_RATES_HZ["dataflash"] if realistic else None)
    flying = (~on_ground).astype(float)
    zeros = np.zeros(ds.n_samples)
    values = {"isFlying": flying, "isFlyProb": flying, "Armed": np.ones(ds.n_samples)}
    values |= {"Still": on_ground.astype(float)}
    values |= {k: zeros for k in ("Safety", "Crash", "Stage", "Hit")}
    return _Message("STAT", rows, values)


def flat_earth_lat_lng_deg(ds: FlightDataset) -> tuple[np.ndarray, np.ndarray]:
    """Latitude and longitude (deg) of `ds`'s NED position about `GPS_ORIGIN_DEG`; a flat
    earth is exact enough over a flight.

    Parameters
    ----------
    ds
        The flight (columns ``x``, ``y`` in m, NED).
    """
    lat0, lng0 = GPS_ORIGIN_DEG
    lat = lat0 + np.rad2deg(ds.frame["x"].to_numpy() / EARTH_RADIUS_M)
    lng = lng0 + np.rad2deg(ds.frame["y"].to_numpy() / (EARTH_RADIUS_M * np.cos(np.deg2rad(lat0))))
    return lat, lng


def _gps(ds: FlightDataset) -> dict[str, np.ndarray]:
    """GPS fields about `GPS_ORIGIN_DEG` (a flat earth is exact enough over a flight)."""
    f = ds.frame
    lat, lng = flat_earth_lat_lng_deg(ds)
    speed = np.hypot(f["vx"].to_numpy(), f["vy"].to_numpy())
    n = ds.n_samples
    return {
        "Status": np.full(n, 3.0),  # 3D fix
        "GMS": np.round(ds.t_s * 1e3),
        "GWk": np.full(n, float(GPS_WEEK)),
        "NSats": np.full(n, 14.0),
        "HDop": np.full(n, 0.8),
        "Lat": lat,
        "Lng": lng,
        "Alt": GPS_ORIGIN_ALT_M - f["z"].to_numpy(),
        "Spd": speed,
        "GCrs": np.mod(np.rad2deg(np.arctan2(f["vy"].to_numpy(), f["vx"].to_numpy())), 360.0),
        "VZ": f["vz"].to_numpy(),
    }


def _stored(values: np.ndarray, char: str) -> np.ndarray:
    """`values` as stored for format character `char`: pymavlink's decode scale undone."""
    mult = FORMAT_TO_STRUCT[char][1]
    if mult is not None:
        values = values / mult
    return values


def _pack(
    msg_id: int, fmt_chars: str, columns: str, values: Mapping[str, np.ndarray], n: int
) -> np.ndarray:
    """``(n, length)`` uint8 records of one message type; fields not given are 0."""
    payload = format_dtype(fmt_chars, columns.split(","))
    records = np.zeros(n, dtype=payload)
    for char, name in zip(fmt_chars, payload.names or (), strict=True):
        if name not in values:
            continue
        stored = _stored(np.asarray(values[name], dtype=float), char)
        kind = payload[name]
        if kind.kind in "iu":
            info = np.iinfo(kind)
            stored = np.clip(np.round(np.nan_to_num(stored)), info.min, info.max)
        records[name] = stored
    out = np.empty((n, HEADER_BYTES + payload.itemsize), dtype=np.uint8)
    out[:, 0], out[:, 1], out[:, 2] = HEAD[0], HEAD[1], msg_id
    out[:, HEADER_BYTES:] = records.view(np.uint8).reshape(n, payload.itemsize)
    return out


def format_record(msg_id: int, name: str, fmt_chars: str, columns: str) -> bytes:
    """The FMT record defining message `msg_id` (an FMT record's own layout is fixed)."""
    length = HEADER_BYTES + format_dtype(fmt_chars, columns.split(",")).itemsize
    if len(name) > 4 or len(fmt_chars) > 16 or len(columns) > 64:
        raise SchemaError(f"DataFlash type {name}: name, format or columns too long for FMT")
    values = {
        "Type": np.array([msg_id]),
        "Length": np.array([length]),
    }
    record = _pack(FMT_ID, *FMT_FORMAT, values, 1)
    layout = format_dtype(FMT_FORMAT[0], FMT_FORMAT[1].split(","))
    body = record[0, HEADER_BYTES:].view(layout)
    body["Name"], body["Format"], body["Columns"] = name, fmt_chars, columns
    return record.tobytes()


def _unit_record(msg_id: int, unit_ids: str) -> bytes:
    layout = format_dtype(FMTU_FORMAT[0], FMTU_FORMAT[1].split(","))
    record = _pack(FMTU_ID, *FMTU_FORMAT, {"FmtType": np.array([msg_id])}, 1)
    body = record[0, HEADER_BYTES:].view(layout)
    body["UnitIds"], body["MultIds"] = unit_ids, "-" * len(unit_ids)
    return record.tobytes()


def encode_dataflash(
    layouts: Mapping[str, tuple[int, str, str, str | None]],
    messages: Mapping[str, tuple[np.ndarray, Mapping[str, np.ndarray]]],
) -> bytes:
    """A DataFlash log's bytes: FMT records, FMTU records, then the messages in time order.

    Parameters
    ----------
    layouts
        Message name -> (message id, FMT format characters, comma-separated columns, FMTU
        unit ids or None); ids must not be 0x80 (FMT) or `FMTU_ID`.
    messages
        Message name -> (``TimeUS`` ``(n,)`` uint64 microseconds, field -> values ``(n,)``
        in the units pymavlink decodes to: degrees, not centidegrees, for ``c`` fields).
        Records of equal time keep the order of `messages`.

    Returns
    -------
    bytes
        The log, ready to write to a ``.bin`` file.
    """
    head = [format_record(FMT_ID, "FMT", *FMT_FORMAT), format_record(FMTU_ID, "FMTU", *FMTU_FORMAT)]
    head += [format_record(mid, name, fc, cols) for name, (mid, fc, cols, _) in layouts.items()]
    head += [_unit_record(mid, u) for mid, _, _, u in layouts.values() if u is not None]
    blocks, times, order = [], [], []
    for rank, (name, (time_us, values)) in enumerate(messages.items()):
        msg_id, fmt_chars, columns, _ = layouts[name]
        n = len(time_us)
        fields = {"TimeUS": np.asarray(time_us, dtype=float), **values}
        blocks.append(_pack(msg_id, fmt_chars, columns, fields, n))
        times.append(np.asarray(time_us, dtype=np.uint64))
        order.append(np.full(n, rank))
    if not blocks:
        return b"".join(head)
    lengths = np.concatenate([np.full(len(b), b.shape[1]) for b in blocks])
    sequence = np.lexsort((np.concatenate(order), np.concatenate(times)))
    starts = np.empty(len(sequence), dtype=np.int64)  # byte offset of each record, by input
    starts[sequence] = np.concatenate([[0], np.cumsum(lengths[sequence])[:-1]])
    body = np.empty(int(lengths.sum()), dtype=np.uint8)
    first = 0
    for block in blocks:
        where = starts[first : first + len(block)]
        body[where[:, None] + np.arange(block.shape[1])] = block
        first += len(block)
    return b"".join(head) + body.tobytes()


def write_dataflash(
    dataset: FlightDataset,
    path: str | os.PathLike[str],
    *,
    rates_hz: Mapping[str, float] | None = None,
    params: Mapping[str, Any] | None = None,
    landed: np.ndarray | None = None,
) -> Path:
    """Write `dataset` as an ArduPilot-style DataFlash log (module docstring for the messages).

    Parameters
    ----------
    dataset
        Any `FlightDataset` (NED/FRD canonical columns) except control kind ``wrench_si``;
        ``t`` must not be negative.
    path
        The ``.bin`` file, replaced atomically.
    rates_hz
        Message name -> rate (Hz), taking the dataset sample at or after each tick
        (`ARDUPILOT_DEFAULT_RATES_HZ` gives a realistic log from a high-rate dataset).
        Messages not named keep every dataset sample.
    params
        Ground truth of a simulated flight, written as JSON to ``<path>.sim.json``.
    landed
        ``(n,)`` bool ground contact per sample (the simulator's ``~airborne``), written as
        STAT ``isFlying``; None writes no STAT.

    Returns
    -------
    Path
        The path written.

    Raises
    ------
    SchemaError
        The control kind has no ArduPilot message, the motor range is unusable, ``t`` is
        negative, or `rates_hz` names a message not written or a rate that is not positive.
    """
    require_unsigned_time(dataset, "TimeUS")
    messages = _messages(dataset)
    apply_rates(messages, rates_hz, dataset.t_s)
    if landed is not None:
        messages.append(_status_message(dataset, landed, realistic=bool(rates_hz)))
    return write_messages(path, messages, LAYOUTS, dataset.t_s, params=params)


def require_unsigned_time(dataset: FlightDataset, field: str) -> None:
    """Refuse a `dataset` whose ``t`` starts below 0: DataFlash's time `field` is unsigned.

    Parameters
    ----------
    dataset
        The flight to write.
    field
        The log's time field (``TimeUS``, or 3.2's ``TimeMS``), named in the error.
    """
    t0 = dataset.t_s[0]
    if t0 < 0:
        raise SchemaError(
            f"{dataset.name}: t starts at {t0:.6g} s; DataFlash {field} is unsigned: shift "
            "t to start at or after 0"
        )


def write_messages(
    path: str | os.PathLike[str],
    messages: Sequence[_Message],
    layouts: Mapping[str, Any],
    t_s: np.ndarray,
    *,
    params: Mapping[str, Any] | None = None,
    time_ms_field: str | None = None,
) -> Path:
    """Encode `messages` (each at its rows of `t_s`) in `layouts`, write them atomically to
    `path`, and the sidecar truth beside it.

    Parameters
    ----------
    path
        The ``.bin`` file, replaced atomically.
    messages
        The messages, their rows already decimated to their rates.
    layouts
        Message name -> its layout (`LAYOUTS`, or the ArduCopter 3.2 ones).
    t_s
        The dataset's time (s) the messages' rows index.
    params
        Ground truth written as JSON to ``<path>.sim.json``; None writes none.
    time_ms_field
        A time field in ms that every message carries besides the encoder's (3.2's
        ``TimeMS``); None for none.
    """
    path = Path(path)
    time_us = np.round(t_s * 1e6).astype(np.uint64)
    time_ms = np.round(t_s * 1e3)
    encoded = encode_dataflash(
        {m.name: layouts[m.name] for m in messages},
        {
            m.name: (
                time_us[m.index],
                ({time_ms_field: time_ms[m.index]} if time_ms_field else {})
                | {k: np.asarray(v)[m.index] for k, v in m.values.items()},
            )
            for m in messages
        },
    )
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(encoded)
    if params is not None:
        write_sidecar(dict(params), path)
    return path
