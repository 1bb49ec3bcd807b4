"""Write a flight dataset as a CSV file, canonical or laid out as another lab's export.

By default the header is the dataset's own column names (``t`` in seconds, ``x y z``, ...,
``m1 .. mN``, ``vbat``, ``acc_*``, ``saturated``), in NED/FRD, so the file needs no mapping
profile to be ingested. A `CsvLayout` writes it as a log from elsewhere would be: a z-up world
and FLU body, the quaternion scalar last, motor commands in PWM with a declared range of its
own, no battery column; the mapping that reads it back is written beside it
(``<log>.mapping.toml``), as a user would write one. Floats are written at full precision
(shortest repr that reads back exactly), ``saturated`` as ``True``/``False``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sysid.atomic import atomic_path, atomic_write_text
from sysid.dataset import EULER_COLUMNS, FlightDataset, motor_columns
from sysid.errors import SysidError
from sysid.sim.sidecar import write_sidecar

MAPPING_SUFFIX = ".mapping.toml"
CSV_FRAMES = ("ned-frd", "zup-flu")
# zup (z up, x kept) and FLU are both 180 degrees about x from NED and FRD (sysid.frames)
_FLIP = np.array([1.0, -1.0, -1.0])
_VECTORS = (
    ("x", "y", "z"), ("vx", "vy", "vz"), ("wx", "wy", "wz"), ("acc_x", "acc_y", "acc_z"),
    ("wsp_x", "wsp_y", "wsp_z"),  # the body-rate setpoint is a body vector too
)  # fmt: skip
_SETPOINT_Q = ("qsp_w", "qsp_x", "qsp_y", "qsp_z")
THRUST_SETPOINTS = ("thrust", "throttle")


@dataclass(frozen=True)
class CsvLayout:
    """How a CSV export lays out its columns; the default is sysid's canonical CSV.

    Attributes
    ----------
    frames
        ``ned-frd`` (canonical) or ``zup-flu``: a z-up world keeping x and an FLU body.
    scalar_last
        The quaternion's columns in the order ``qx qy qz qw``.
    pwm_span_us
        ``(lowest, highest)`` PWM (us) the flown motor commands span, written as PWM mapped
        affinely from the command range (`sysid.sim.defects.writer_pwm_range`); None keeps
        the commands in the vehicle's units. The map depends on the flight: use
        ``pwm_ends_us`` for one vehicle flown in several flights.
    pwm_ends_us
        The PWM (us) of the command range's two ends: one fixed affine map to PWM, as an
        autopilot's output range (overrides ``pwm_span_us``).
    declared_range
        The motor command range the mapping declares (the log's units); None for the PWM of
        the command range's ends (or the vehicle's range without PWM).
    vbat
        Write the battery-voltage column.
    thrust_setpoint
        What ``thrust_sp`` logs: ``thrust`` (the requested collective thrust over the most
        the motors give, `sysid.sim.setpoints`) or ``throttle`` (the autopilot's collective
        output, the motors' mean command as a fraction of the declared range: what a
        vehicle without thrust linearisation logs; on the ground, the stopped level).
    """

    frames: str = "ned-frd"
    scalar_last: bool = False
    pwm_span_us: tuple[float, float] | None = None
    pwm_ends_us: tuple[float, float] | None = None
    declared_range: tuple[float, float] | None = None
    vbat: bool = True
    thrust_setpoint: str = "thrust"

    def __post_init__(self) -> None:
        if self.frames not in CSV_FRAMES:
            raise SysidError(f"unknown CSV frames {self.frames!r}; use {' or '.join(CSV_FRAMES)}")
        if self.thrust_setpoint not in THRUST_SETPOINTS:
            raise SysidError(
                f"unknown thrust setpoint {self.thrust_setpoint!r}; use "
                + " or ".join(THRUST_SETPOINTS)
            )

    @property
    def canonical(self) -> bool:
        return self == CsvLayout()


def write_csv(
    dataset: FlightDataset,
    path: str | os.PathLike[str],
    *,
    params: dict[str, Any] | None = None,
    layout: CsvLayout | None = None,
) -> Path:
    """Write ``dataset`` to ``path`` atomically, and ``params`` as ``<path>.sim.json``.

    Parameters
    ----------
    dataset
        The flight to write; every column of its frame is written, in order.
    path
        Output CSV file; its folder is created where missing.
    params
        Ground truth of a simulated flight (`SimResult.params`); written beside the file.
    layout
        How to lay the columns out; None (or the default) for the canonical CSV. Any other
        layout also writes the mapping that reads the file back (`mapping_path`).

    Returns
    -------
    Path
        The CSV file written.
    """
    path = Path(path)
    layout = layout or CsvLayout()
    frame = dataset.frame if layout.canonical else _laid_out(dataset, layout)
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as handle:
        frame.to_csv(handle, index=False)
    if not layout.canonical:
        atomic_write_text(mapping_path(path), _mapping(dataset, layout, frame))
    if params is not None:
        write_sidecar(params, path)
    return path


def mapping_path(path: str | os.PathLike[str]) -> Path:
    """``<path>.mapping.toml``: the mapping that reads a non-canonical CSV export back.

    Parameters
    ----------
    path
        The CSV file.
    """
    path = Path(path)
    return path.with_name(path.name + MAPPING_SUFFIX)


def pwm_ends(dataset: FlightDataset, layout: CsvLayout) -> tuple[float, float] | None:
    """The PWM (us) of the command range's two ends in `layout`, or None for no PWM.

    Parameters
    ----------
    dataset
        The flight (a flown span is mapped from its commands).
    layout
        The CSV layout.
    """
    from sysid.sim.defects import writer_pwm_range

    if layout.pwm_ends_us is not None:
        return (float(layout.pwm_ends_us[0]), float(layout.pwm_ends_us[1]))
    return writer_pwm_range(dataset, layout.pwm_span_us) if layout.pwm_span_us else None


def _laid_out(dataset: FlightDataset, layout: CsvLayout) -> pd.DataFrame:
    """The dataset's columns in the layout's frames, quaternion order and command units."""
    frame = dataset.frame.copy()
    # Euler angles of another frame would only invite a wrong cross-check: a mocap export
    # gives the quaternion
    frame = frame.drop(columns=[c for c in EULER_COLUMNS if c in frame.columns])
    if layout.frames == "zup-flu":
        for cols in _VECTORS:
            if set(cols) <= set(frame.columns):
                frame.loc[:, list(cols)] = frame.loc[:, list(cols)].to_numpy() * _FLIP
        # the same rotation on both sides: q -> (w, x, -y, -z), the setpoint's too
        flipped = ["qy", "qz"] + (["qsp_y", "qsp_z"] if set(_SETPOINT_Q) <= set(frame) else [])
        frame.loc[:, flipped] = -frame.loc[:, flipped].to_numpy()
    if layout.scalar_last:
        rest = [c for c in frame.columns if c not in ("qw", "qx", "qy", "qz")]
        at = list(frame.columns).index("qw")
        frame = frame.loc[:, rest[:at] + ["qx", "qy", "qz", "qw"] + rest[at:]]
    pwm = pwm_ends(dataset, layout)
    if pwm is not None:
        lo, hi = np.asarray(dataset.meta.controls.range, dtype=float).reshape(-1, 2)[0]
        cols = list(motor_columns(_n_motors(dataset)))
        u = frame.loc[:, cols].to_numpy()
        frame.loc[:, cols] = np.round(pwm[0] + (u - lo) * (pwm[1] - pwm[0]) / (hi - lo), 3)
    if layout.thrust_setpoint == "throttle" and "thrust_sp" in frame.columns:
        lo, hi = _declared(dataset, layout)
        cols = list(motor_columns(_n_motors(dataset)))
        frame["thrust_sp"] = (frame.loc[:, cols].to_numpy().mean(axis=1) - lo) / (hi - lo)
    if not layout.vbat and "vbat" in frame.columns:
        frame = frame.drop(columns=["vbat"])
    return frame


def _declared(dataset: FlightDataset, layout: CsvLayout) -> tuple[float, float]:
    """The motor command range the mapping declares (the log's units)."""
    declared = layout.declared_range or pwm_ends(dataset, layout)
    if declared is None:
        declared = np.asarray(dataset.meta.controls.range, dtype=float).reshape(-1, 2)[0]
    return float(declared[0]), float(declared[1])


def _n_motors(dataset: FlightDataset) -> int:
    return sum(1 for c in dataset.frame.columns if c[:1] == "m" and c[1:].isdigit())


def _mapping(dataset: FlightDataset, layout: CsvLayout, frame: pd.DataFrame) -> str:
    """The mapping profile (TOML) that reads the laid-out CSV back into NED/FRD."""
    world, body = ("zup", "flu") if layout.frames == "zup-flu" else ("ned", "frd")
    pwm = pwm_ends(dataset, layout)
    declared = _declared(dataset, layout)
    unit = "pwm" if pwm is not None else dataset.meta.controls.unit or "normalised"
    motors = ", ".join(f'"{c}"' for c in motor_columns(_n_motors(dataset)))
    lines = [
        "# Written by sysid's simulator beside its CSV export: the mapping a user would write.",
        'name = "sim_export"',
        'formats = ["csv"]',
        f'world = "{world}"',
        f'body = "{body}"',
        "",
        "[time]",
        'column = "t"',
        'unit = "s"',
        "",
        "[[position]]",
        'fields = ["x", "y", "z"]',
        "[[velocity]]",
        'fields = ["vx", "vy", "vz"]',
        "[[attitude]]",
        'fields = ["qw", "qx", "qy", "qz"]  # w x y z, whatever the file\'s column order',
        "[[body_rates]]",
        'fields = ["wx", "wy", "wz"]',
    ]
    if "acc_x" in frame.columns:
        lines += ["[[specific_force]]", 'fields = ["acc_x", "acc_y", "acc_z"]']
    lines += [
        "",
        "[[controls]]",
        'kind = "motors"',
        f"fields = [{motors}]",
        f"range = [{float(declared[0])!r}, {float(declared[1])!r}]",
        f'unit = "{unit}"',
    ]
    if {"thrust_sp", *_SETPOINT_Q} <= set(frame.columns):
        lines += _setpoint_controls("wsp_x" in frame.columns)
    if "vbat" in frame.columns:
        lines += ["", "[[extra.vbat]]", 'fields = ["vbat"]', 'unit = "V"']
    return "\n".join(lines) + "\n"


def _setpoint_controls(rates: bool) -> list[str]:
    """The attitude-setpoint controls (``--controls attitude_thrust``) in the file's frames,
    re-expressed in NED/FRD by the reader (`sysid.readers.profile`: convert)."""
    ranges = "[0, 1], [-1, 1], [-1, 1], [-1, 1], [-1, 1]" + ", [-35, 35]" * (3 * rates)
    quat = ", ".join(f'"{c}"' for c in _SETPOINT_Q)
    lines = [
        "",
        "# the attitude setpoints: sysid ingest --controls attitude_thrust",
        "[[controls]]",
        'kind = "attitude_thrust"',
        'unit = "1"',
        f"range = [{ranges}]",
        "parts = [",
        '    { fields = ["thrust_sp"] },',
        f'    {{ fields = [{quat}], convert = "attitude" }},',
    ]
    if rates:
        lines.append('    { fields = ["wsp_x", "wsp_y", "wsp_z"], convert = "body_vector" },')
    return [*lines, "]"]
