"""Rate-loop parameter files: a QGC ``.params`` for PX4, a ``.parm`` for ArduPilot.

`TunedGains` is what `sysid tune` writes and `sysid simulate --gains` reads back: the
autopilot, its loop setup (`LoopSetup`), the gains of each axis and the thrust linearisation.
QGroundControl's parameter file has one tab-separated row per parameter, ``vehicle component
name value type`` (type 9 a float, 6 an int32, MAVLink's ``MAV_PARAM_TYPE``); Mission Planner's
``.parm`` one ``NAME,VALUE`` per line, ``#`` starting a comment.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sysid.autopilot.laws import AXES, AxisGains, LoopSetup, default_setup
from sysid.autopilot.output import ArduPilotOutput, OutputStage, Px4Output, px4_mix
from sysid.errors import SysidError

__all__ = ["GainsFileError", "TunedGains", "read_gains", "suffix_for"]

PX4_AXIS = {"roll": "MC_ROLLRATE", "pitch": "MC_PITCHRATE", "yaw": "MC_YAWRATE"}
AP_AXIS = {"roll": "ATC_RAT_RLL", "pitch": "ATC_RAT_PIT", "yaw": "ATC_RAT_YAW"}
PX4_INT_PARAMS = ("IMU_GYRO_RATEMAX",)
AP_INT_PARAMS = ("SCHED_LOOP_RATE",)
# Defaults the files fall back on (PX4 module parameters, ArduPilot Copter).
PX4_THR_MDL_FAC_DEFAULT = 0.0
AP_EXPO_DEFAULT, AP_SPIN_MIN_DEFAULT, AP_SPIN_MAX_DEFAULT = 0.65, 0.15, 0.95


class GainsFileError(SysidError, ValueError):
    """A gains file cannot be read: unknown suffix, malformed line, missing gain."""


def suffix_for(autopilot: str) -> str:
    """The parameter file suffix of an autopilot: ``.params`` (PX4) or ``.parm`` (ArduPilot).

    Parameters
    ----------
    autopilot
        ``px4`` or ``ardupilot``.
    """
    return ".params" if autopilot == "px4" else ".parm"


@dataclass(frozen=True)
class TunedGains:
    """One autopilot's rate loop: setup, per-axis gains and thrust linearisation.

    Attributes
    ----------
    setup
        Loop rate and filters.
    gains
        ``(roll, pitch, yaw)`` gains.
    linearisation
        PX4: ``{"THR_MDL_FAC": f}``; ArduPilot: ``MOT_THST_EXPO``, ``MOT_SPIN_MIN``,
        ``MOT_SPIN_MAX``.
    """

    setup: LoopSetup
    gains: tuple[AxisGains, AxisGains, AxisGains]
    linearisation: dict[str, float] = field(default_factory=dict)

    @property
    def autopilot(self) -> str:
        """``px4`` or ``ardupilot``."""
        return self.setup.autopilot

    def output_stage(self, mixer: np.ndarray) -> OutputStage:
        """The mixer and thrust curve of this autopilot for a rotor geometry.

        Parameters
        ----------
        mixer
            ``(4, n_motors)``, `sysid.vehicles.Vehicle.mixer`.
        """
        lin = self.linearisation
        if self.autopilot == "px4":
            return Px4Output(px4_mix(mixer), lin.get("THR_MDL_FAC", PX4_THR_MDL_FAC_DEFAULT))
        return ArduPilotOutput.for_mixer(
            mixer,
            lin.get("MOT_THST_EXPO", AP_EXPO_DEFAULT),
            lin.get("MOT_SPIN_MIN", AP_SPIN_MIN_DEFAULT),
            lin.get("MOT_SPIN_MAX", AP_SPIN_MAX_DEFAULT),
        )

    def parameters(self) -> dict[str, float]:
        """The parameters the file holds, by name, in the autopilot's units."""
        s = self.setup
        out: dict[str, float] = {}
        if self.autopilot == "px4":
            for axis, g in zip(AXES, self.gains, strict=True):
                stem = PX4_AXIS[axis]
                out |= {f"{stem}_P": g.p, f"{stem}_I": g.i, f"{stem}_D": g.d}
                out |= {f"{stem}_K": 1.0, f"{stem}_FF": g.ff}
            out |= {"IMU_GYRO_CUTOFF": s.gyro_cutoff_hz, "IMU_DGYRO_CUTOFF": s.dterm_cutoff_hz[0]}
            out["IMU_GYRO_RATEMAX"] = s.loop_rate_hz
        else:
            for k, (axis, g) in enumerate(zip(AXES, self.gains, strict=True)):
                stem = AP_AXIS[axis]
                out |= {f"{stem}_P": g.p, f"{stem}_I": g.i, f"{stem}_D": g.d, f"{stem}_FF": g.ff}
                out[f"{stem}_FLTD"] = s.dterm_cutoff_hz[k]
                out[f"{stem}_FLTT"] = s.target_cutoff_hz[k]
                out[f"{stem}_FLTE"] = s.error_cutoff_hz[k]
            out |= {"INS_GYRO_FILTER": s.gyro_cutoff_hz, "SCHED_LOOP_RATE": s.loop_rate_hz}
        return out | dict(self.linearisation)

    def render(self, comments: list[str]) -> str:
        """The file's text, with `comments` as ``#`` lines at the top.

        Parameters
        ----------
        comments
            Lines saying where the gains came from (model, rule, predicted loop).
        """
        head = [f"# {c}" for c in comments]
        rows = []
        for name, value in self.parameters().items():
            if self.autopilot == "px4":
                is_int = name in PX4_INT_PARAMS
                text = f"{int(round(value))}" if is_int else f"{value:.6g}"
                rows.append(f"1\t1\t{name}\t{text}\t{6 if is_int else 9}")
            else:
                text = f"{int(round(value))}" if name in AP_INT_PARAMS else f"{value:.6g}"
                rows.append(f"{name},{text}")
        if self.autopilot == "px4":
            head.append("# Vehicle-Id Component-Id Name Value Type")
        return "\n".join([*head, *rows]) + "\n"


def _parse(path: Path, autopilot: str) -> dict[str, float]:
    """Name -> value of a ``.params`` or ``.parm`` file."""
    values: dict[str, float] = {}
    try:
        text_lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as err:
        raise GainsFileError(
            f"{path}: cannot be read as a text parameter file ({err}); write it with `sysid tune`"
        ) from err
    for number, raw in enumerate(text_lines, start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        if autopilot == "px4":
            parts = line.split("\t") if "\t" in line else line.split()
            if len(parts) < 4:
                raise GainsFileError(
                    f"{path}:{number}: a QGC parameter row has 'vehicle component name value "
                    f"type'; got {raw!r}"
                )
            name, text = parts[2], parts[3]
        else:
            parts = line.replace(",", " ").split()
            if len(parts) < 2:
                raise GainsFileError(f"{path}:{number}: a .parm row is NAME,VALUE; got {raw!r}")
            name, text = parts[0], parts[1]
        try:
            values[name] = float(text)
        except ValueError:
            raise GainsFileError(f"{path}:{number}: {name}'s value {text!r} is no number") from None
        if not math.isfinite(values[name]):
            raise GainsFileError(f"{path}:{number}: {name}'s value {text!r} is not finite")
    return values


def read_gains(path: str | os.PathLike[str]) -> TunedGains:
    """Read a gains file written by `sysid tune` (or by hand, or saved from a vehicle).

    The autopilot comes from the suffix: ``.params`` PX4, ``.parm`` ArduPilot. A missing
    filter, loop-rate or linearisation parameter takes the autopilot's default; a missing
    P, I or D gain is an error.

    Parameters
    ----------
    path
        The file.
    """
    path = Path(path)
    autopilot = {".params": "px4", ".parm": "ardupilot"}.get(path.suffix)
    if autopilot is None:
        raise GainsFileError(
            f"{path}: a gains file is a PX4 .params or an ArduPilot .parm (from `sysid tune`); "
            f"got the suffix {path.suffix!r}"
        )
    if not path.is_file():
        raise GainsFileError(f"{path} does not exist; write it with `sysid tune`")
    v = _parse(path, autopilot)
    stems = PX4_AXIS if autopilot == "px4" else AP_AXIS

    def need(name: str) -> float:
        if name not in v:
            raise GainsFileError(f"{path}: no {name}; every axis needs its P, I and D")
        return v[name]

    rate_name = "IMU_GYRO_RATEMAX" if autopilot == "px4" else "SCHED_LOOP_RATE"
    if v.get(rate_name, 400.0) <= 0:
        raise GainsFileError(
            f"{path}: {rate_name} is {v[rate_name]:g}; the loop rate must be > 0 Hz"
        )
    gains = []
    for axis in AXES:
        stem = stems[axis]
        k = v.get(f"{stem}_K", 1.0) if autopilot == "px4" else 1.0
        gains.append(
            AxisGains(
                k * need(f"{stem}_P"),
                k * need(f"{stem}_I"),
                k * need(f"{stem}_D"),
                v.get(f"{stem}_FF", 0.0),
            )
        )
    if autopilot == "px4":
        base = default_setup("px4", v.get("IMU_GYRO_RATEMAX", 400.0))
        d = v.get("IMU_DGYRO_CUTOFF", base.dterm_cutoff_hz[0])
        setup = LoopSetup("px4", base.loop_rate_hz, v.get("IMU_GYRO_CUTOFF", base.gyro_cutoff_hz),
                          (d, d, d))  # fmt: skip
        lin = {"THR_MDL_FAC": v.get("THR_MDL_FAC", PX4_THR_MDL_FAC_DEFAULT)}
    else:
        base = default_setup("ardupilot", v.get("SCHED_LOOP_RATE", 400.0))

        def per_axis(suffix: str, defaults: tuple[float, float, float]) -> Any:
            return tuple(v.get(f"{stems[a]}_{suffix}", defaults[k]) for k, a in enumerate(AXES))

        setup = LoopSetup(
            "ardupilot",
            base.loop_rate_hz,
            v.get("INS_GYRO_FILTER", base.gyro_cutoff_hz),
            per_axis("FLTD", base.dterm_cutoff_hz),
            per_axis("FLTT", base.target_cutoff_hz),
            per_axis("FLTE", base.error_cutoff_hz),
        )
        lin = {
            "MOT_THST_EXPO": v.get("MOT_THST_EXPO", AP_EXPO_DEFAULT),
            "MOT_SPIN_MIN": v.get("MOT_SPIN_MIN", AP_SPIN_MIN_DEFAULT),
            "MOT_SPIN_MAX": v.get("MOT_SPIN_MAX", AP_SPIN_MAX_DEFAULT),
        }
    return TunedGains(setup, tuple(gains), lin)  # type: ignore[arg-type]
