"""Mapping profiles: which stream and field of a log holds each canonical signal.

A profile is a TOML file (built-in ones live in ``sysid/readers/profiles/``; a user passes their
own with ``--mapping FILE``). Each signal group is an array of alternatives; the first
alternative whose streams and fields all exist in the log is used::

    name = "nanobench"
    formats = ["csv"]            # csv, ulog, bag1, db3, mcap, dataflash
    world = "zup"                # ned | enu | zup (z up, x kept), for every group unless overridden
    body = "flu"                 # frd | flu
    vehicle = "crazyflie21"      # default vehicle (optional)

    [time]                       # CSV only: the time column and its unit (s, ms, us, ns)
    column = "t"
    unit = "s"

    [[position]]                 # required: x y z
    fields = ["px", "py", "pz"]
    unit = "m"                   # m | cm | mm
    [[attitude]]                 # required: a quaternion in order w x y z ...
    fields = ["qw", "qx", "qy", "qz"]
    [[attitude]]                 # ... or ZYX Euler angles roll pitch yaw
    euler = true
    fields = ["roll", "pitch", "yaw"]
    unit = "deg"
    [[velocity]]                 # optional (else from position); frame = "body" for body velocity
    fields = ["vx", "vy", "vz"]
    [[body_rates]]               # optional (else from attitude); unit rad/s | deg/s
    fields = ["gx", "gy", "gz"]
    [[specific_force]]           # optional IMU specific force, unit m/s^2 | g -> acc_x acc_y acc_z
    fields = ["ax", "ay", "az"]
    unit = "g"
    [[controls]]                 # optional; kind motors | wrench_si | wrench_normalised | ...
    kind = "motors"
    fields = ["m1", "m2", "m3", "m4"]
    range = [0, 65535]
    unit = "pwm"
    [[extra.vbat]]               # exogenous signals kept under the name after `extra.`
    fields = ["vbat"]
    unit = "V"
    [[euler_check]]              # redundant Euler angles, used only by consistency checks
    fields = ["roll", "pitch", "yaw"]
    [[landed]]                   # optional: the log's own landed state, one field
    stream = "vehicle_land_detected"
    fields = ["landed"]
    ground_values = [1]          # values that mean on the ground (true is 1)
    air_values = [0]             # values that mean in the air; others are unknown

A ``landed`` alternative gives the values meaning on the ground (``ground_values``, required)
and, optionally, those meaning in the air (``air_values``; default: every other value). A value
in neither list (mavros' ``landed_state`` 0, an unrelated ArduPilot event id) says nothing: the
state before it holds, and where no state is known the data decide (`sysid.prep.trim`).

Every alternative may also give ``stream`` (topic or ULog message; a CSV has one stream),
``scale`` (one factor per field, e.g. -1 to flip a sign), ``world``/``body`` overriding the
profile's frames, ``type`` (expected message type) and ``requires`` (fields its stream must
also hold, to tell two layouts of one message apart: ``requires = ["ThrOut"]``). A
``controls`` alternative may take its columns from several streams with
``parts = [{stream, fields, scale, convert}, ...]``; ``convert`` is ``none`` (default),
``attitude`` (a setpoint quaternion re-expressed in NED/FRD) or ``body_vector`` (a body-rate
setpoint re-expressed in FRD).
"""

from __future__ import annotations

import functools
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sysid.dataset import (
    ATTITUDE_THRUST_COLUMNS,
    BODY_RATE_SETPOINT_COLUMNS,
    CONTROL_KINDS,
    WRENCH_COLUMNS,
    motor_columns,
)
from sysid.errors import ProfileError
from sysid.frames import BODY_TO_FRD, WORLD_TO_NED
from sysid.tomlfile import read_toml

PROFILE_DIR = Path(__file__).parent / "profiles"
GROUPS = (
    "position", "velocity", "attitude", "body_rates", "specific_force", "controls", "landed",
)  # fmt: skip
REQUIRED_GROUPS = ("position", "attitude")
TOP_LEVEL_KEYS = {
    "name", "description", "formats", "world", "body", "vehicle", "time", "extra",
    "euler_check", *GROUPS,
}  # fmt: skip
ALTERNATIVE_KEYS = {
    "stream", "fields", "unit", "scale", "world", "body", "type", "frame", "euler", "kind",
    "range", "parts", "convert", "columns", "ground_values", "air_values", "requires",
}  # fmt: skip
PART_KEYS = {"stream", "fields", "scale", "convert", "type"}
FIELD_COUNT = {
    "position": 3, "velocity": 3, "body_rates": 3, "specific_force": 3, "euler_check": 3,
    "landed": 1,
}  # fmt: skip
UNIT_SCALE = {
    "m": 1.0, "cm": 0.01, "mm": 0.001, "m/s": 1.0, "cm/s": 0.01, "mm/s": 0.001,
    "rad": 1.0, "deg": 0.017453292519943295, "rad/s": 1.0, "deg/s": 0.017453292519943295,
    "m/s^2": 1.0, "g": 9.80665, "V": 1.0, "mV": 0.001, "1": 1.0,
}  # fmt: skip
TIME_UNIT_NS = {"s": 1_000_000_000, "ms": 1_000_000, "us": 1_000, "ns": 1}
FORMATS = ("csv", "ulog", "bag1", "db3", "mcap", "dataflash")
CONVERSIONS = ("none", "attitude", "body_vector")


@dataclass(frozen=True)
class Part:
    """Fields of one stream feeding some columns of a signal."""

    stream: str
    fields: tuple[str, ...]
    scale: tuple[float, ...]
    convert: str = "none"
    type: str = ""


@dataclass(frozen=True)
class Alternative:
    """One way a log may hold a signal group."""

    group: str
    parts: tuple[Part, ...]
    unit: str = ""
    world: str = "ned"
    body: str = "frd"
    frame: str = "world"  # velocity only: world | body
    euler: bool = False  # attitude only
    kind: str = ""  # controls only
    columns: tuple[str, ...] = ()  # output column names
    range: tuple[tuple[float, float], ...] = ()  # controls only, per column
    ground_values: tuple[float, ...] = ()  # landed only: values meaning on the ground
    air_values: tuple[float, ...] | None = None  # landed only: None = every other value
    # Fields the first part's stream must also hold for this alternative to apply: they tell
    # apart two layouts of one message (ArduCopter 3.2's CURR, with ThrOut, from later ones).
    requires: tuple[str, ...] = ()

    @property
    def streams(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(p.stream for p in self.parts))


@dataclass(frozen=True)
class Profile:
    name: str
    description: str
    formats: tuple[str, ...]
    groups: dict[str, tuple[Alternative, ...]]
    extras: dict[str, tuple[Alternative, ...]]
    time_column: str = "t"
    time_unit: str = "s"
    vehicle: str | None = None
    source: str = ""
    raw: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    def alternatives(self, group: str) -> tuple[Alternative, ...]:
        return self.groups.get(group, ())

    def expected_types(self, namespace: str | None = None) -> dict[str, str]:
        """Message type each stream must have, where the profile says."""
        types = {}
        for alts in (*self.groups.values(), *self.extras.values()):
            for alt in alts:
                for part in alt.parts:
                    if part.type:
                        types[apply_namespace(part.stream, namespace)] = part.type
        return types

    def wanted_fields(self, namespace: str | None = None) -> dict[str, set[str]]:
        """Every stream and field any alternative may need, for readers that read selectively."""
        wanted: dict[str, set[str]] = {}
        for alts in (*self.groups.values(), *self.extras.values()):
            for alt in alts:
                for part in alt.parts:
                    name = apply_namespace(part.stream, namespace)
                    wanted.setdefault(name, set()).update(part.fields)
                if alt.requires:
                    name = apply_namespace(alt.parts[0].stream, namespace)
                    wanted[name].update(alt.requires)
        return wanted


def apply_namespace(stream: str, namespace: str | None) -> str:
    """Re-root an absolute topic name: ``/mavros/x`` under ``/uav1`` is ``/uav1/mavros/x``."""
    if not namespace or not stream.startswith("/"):
        return stream
    return "/" + namespace.strip("/") + stream


def builtin_profiles() -> list[str]:
    return sorted(p.stem for p in PROFILE_DIR.glob("*.toml"))


def load_profile(name_or_path: str | os.PathLike[str]) -> Profile:
    """A built-in profile by name, or a user's mapping file by path."""
    path = Path(name_or_path)
    if path.suffix != ".toml" and not path.exists():
        if not (PROFILE_DIR / f"{name_or_path}.toml").exists():
            raise ProfileError(
                f"unknown profile {str(name_or_path)!r}; built-in profiles are "
                f"{', '.join(builtin_profiles())}, or pass your own file with --mapping FILE"
            )
        return _builtin_profile(str(name_or_path))
    return _read_profile(path)


@functools.cache
def _builtin_profile(name: str) -> Profile:
    # Built-in files do not change while the process runs; profile detection loads each often.
    return _read_profile(PROFILE_DIR / f"{name}.toml")


def _read_profile(path: Path) -> Profile:
    return parse_profile(read_toml(path, ProfileError, "mapping file"), source=str(path))


def parse_profile(raw: Mapping[str, Any], *, source: str = "profile") -> Profile:
    unknown = set(raw) - TOP_LEVEL_KEYS
    if unknown:
        raise ProfileError(
            f"{source}: unknown key(s) {', '.join(sorted(unknown))}; a profile may hold "
            f"{', '.join(sorted(TOP_LEVEL_KEYS))}"
        )
    name = str(raw.get("name") or Path(source).stem)
    formats = tuple(raw.get("formats", ("csv",)))
    bad = [f for f in formats if f not in FORMATS]
    if bad:
        raise ProfileError(f"{source}: unknown format(s) {bad}; use {', '.join(FORMATS)}")
    world = _frame(raw.get("world", "ned"), WORLD_TO_NED, "world", source)
    body = _frame(raw.get("body", "frd"), BODY_TO_FRD, "body", source)
    groups: dict[str, tuple[Alternative, ...]] = {}
    for group in (*GROUPS, "euler_check"):
        if group in raw:
            groups[group] = _alternatives(raw[group], group, world, body, source)
    missing = [g for g in REQUIRED_GROUPS if g not in groups]
    if missing:
        raise ProfileError(
            f"{source}: no [[{missing[0]}]] table; a profile must say where position and "
            "attitude are"
        )
    extras = {}
    extra = raw.get("extra", {})
    if not isinstance(extra, Mapping):
        raise ProfileError(f"{source}: `extra` must be tables like [[extra.vbat]]")
    for key, alts in extra.items():
        extras[key] = _alternatives(alts, f"extra.{key}", world, body, source, columns=(key,))
    time = raw.get("time", {})
    time_unit = str(time.get("unit", "s"))
    if time_unit not in TIME_UNIT_NS:
        raise ProfileError(
            f"{source}: time unit {time_unit!r} unknown; use {', '.join(TIME_UNIT_NS)}"
        )
    return Profile(
        name=name,
        description=str(raw.get("description", "")),
        formats=formats,
        groups=groups,
        extras=extras,
        time_column=str(time.get("column", "t")),
        time_unit=time_unit,
        vehicle=raw.get("vehicle"),
        source=source,
        raw=dict(raw),
    )


def _frame(value: object, table: Mapping[str, Any], what: str, source: str) -> str:
    if value not in table:
        raise ProfileError(f"{source}: unknown {what} frame {value!r}; use {', '.join(table)}")
    return str(value)


def _alternatives(
    entries: object,
    group: str,
    world: str,
    body: str,
    source: str,
    *,
    columns: tuple[str, ...] = (),
) -> tuple[Alternative, ...]:
    if isinstance(entries, Mapping):
        entries = [entries]
    if not isinstance(entries, Sequence) or not entries:
        raise ProfileError(f"{source}: [[{group}]] must be a list of tables")
    return tuple(_alternative(e, group, world, body, source, columns) for e in entries)


def _alternative(
    entry: Mapping[str, Any],
    group: str,
    world: str,
    body: str,
    source: str,
    columns: tuple[str, ...],
) -> Alternative:
    where = f"{source} [[{group}]]"
    unknown = set(entry) - ALTERNATIVE_KEYS
    if unknown:
        raise ProfileError(
            f"{where}: unknown key(s) {', '.join(sorted(unknown))}; allowed: "
            f"{', '.join(sorted(ALTERNATIVE_KEYS))}"
        )
    unit = str(entry.get("unit", ""))
    if unit and unit not in UNIT_SCALE and group != "controls":
        raise ProfileError(f"{where}: unit {unit!r} unknown; use one of {', '.join(UNIT_SCALE)}")
    if "parts" in entry:
        for part in entry["parts"]:
            if set(part) - PART_KEYS:
                raise ProfileError(
                    f"{where}: unknown key(s) {', '.join(sorted(set(part) - PART_KEYS))} in "
                    f"parts; allowed: {', '.join(sorted(PART_KEYS))}"
                )
        parts = tuple(_part(p, where) for p in entry["parts"])
    else:
        parts = (_part(entry, where),)
    n_fields = sum(len(p.fields) for p in parts)
    expected = FIELD_COUNT.get(group)
    euler = bool(entry.get("euler", False))
    if group == "attitude":
        expected = 3 if euler else 4
    if group.startswith("extra."):
        expected = 1
    if expected is not None and n_fields != expected:
        raise ProfileError(f"{where}: needs {expected} field(s), got {n_fields}")
    kind = str(entry.get("kind", ""))
    out_columns = tuple(entry.get("columns", columns))
    ranges: tuple[tuple[float, float], ...] = ()
    if group == "controls":
        if kind not in CONTROL_KINDS or kind == "none":
            raise ProfileError(
                f"{where}: kind {kind!r} unknown; use one of "
                f"{', '.join(k for k in CONTROL_KINDS if k != 'none')}"
            )
        out_columns = out_columns or _control_columns(kind, n_fields, where)
        if len(out_columns) != n_fields:
            raise ProfileError(f"{where}: {n_fields} fields for columns {list(out_columns)}")
        ranges = _ranges(entry.get("range"), n_fields, where)
    ground_values, air_values = _landed_values(entry, group, where)
    return Alternative(
        group=group,
        parts=parts,
        unit=unit,
        world=_frame(entry.get("world", world), WORLD_TO_NED, "world", where),
        body=_frame(entry.get("body", body), BODY_TO_FRD, "body", where),
        frame=str(entry.get("frame", "world")),
        euler=euler,
        kind=kind,
        columns=out_columns,
        range=ranges,
        ground_values=ground_values,
        air_values=air_values,
        requires=_names(entry.get("requires", ()), "requires", where),
    )


def _names(value: object, key: str, where: str) -> tuple[str, ...]:
    if not isinstance(value, Sequence) or isinstance(value, str):
        raise ProfileError(f"{where}: `{key}` must be a list of field names")
    if not all(isinstance(v, str) for v in value):
        raise ProfileError(f"{where}: `{key}` must be a list of field names")
    return tuple(value)


def _landed_values(
    entry: Mapping[str, Any], group: str, where: str
) -> tuple[tuple[float, ...], tuple[float, ...] | None]:
    """``ground_values`` and ``air_values`` of a ``landed`` alternative (booleans as 0/1)."""
    if group != "landed":
        if "ground_values" in entry or "air_values" in entry:
            raise ProfileError(f"{where}: ground_values/air_values belong in [[landed]] only")
        return (), None

    def numbers(key: str) -> tuple[float, ...] | None:
        value = entry.get(key)
        if value is None:
            return None
        if not isinstance(value, Sequence) or not all(
            isinstance(v, (bool, int, float)) for v in value
        ):
            raise ProfileError(f"{where}: `{key}` must be a list of numbers or booleans")
        return tuple(float(v) for v in value)

    ground = numbers("ground_values")
    if not ground:
        raise ProfileError(
            f"{where}: a [[landed]] table needs `ground_values`, the values that mean on the "
            "ground (e.g. [1] or [true])"
        )
    return ground, numbers("air_values")


def _part(entry: Mapping[str, Any], where: str) -> Part:
    fields = entry.get("fields")
    if not fields or not all(isinstance(f, str) for f in fields):
        raise ProfileError(f"{where}: `fields` must be a non-empty list of column/field names")
    scale = entry.get("scale", [1.0] * len(fields))
    if isinstance(scale, (int, float)):
        scale = [float(scale)] * len(fields)
    if len(scale) != len(fields):
        raise ProfileError(f"{where}: `scale` needs one factor per field ({len(fields)})")
    convert = str(entry.get("convert", "none"))
    if convert not in CONVERSIONS:
        raise ProfileError(f"{where}: convert {convert!r} unknown; use {', '.join(CONVERSIONS)}")
    return Part(
        stream=str(entry.get("stream", "csv")),
        fields=tuple(fields),
        scale=tuple(float(s) for s in scale),
        convert=convert,
        type=str(entry.get("type", "")),
    )


def _control_columns(kind: str, n_fields: int, where: str) -> tuple[str, ...]:
    if kind == "motors":
        return motor_columns(n_fields)
    if kind in ("wrench_si", "wrench_normalised"):
        if n_fields != 4:
            raise ProfileError(f"{where}: a wrench needs 4 fields (u1 u2 u3 u4)")
        return WRENCH_COLUMNS
    if n_fields == 5:
        return ATTITUDE_THRUST_COLUMNS
    if n_fields == 8:
        return ATTITUDE_THRUST_COLUMNS + BODY_RATE_SETPOINT_COLUMNS
    raise ProfileError(
        f"{where}: attitude_thrust needs 5 fields (thrust, qw qx qy qz) or 8 (plus body rates)"
    )


def _ranges(value: object, n: int, where: str) -> tuple[tuple[float, float], ...]:
    if value is None:
        return ()
    try:
        if len(value) == 2 and all(isinstance(v, (int, float)) for v in value):  # type: ignore[arg-type]
            lo, hi = (float(v) for v in value)  # type: ignore[union-attr]
            return ((lo, hi),) * n
        ranges = tuple((float(lo), float(hi)) for lo, hi in value)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise ProfileError(f"{where}: `range` must be [min, max] or one per column") from None
    if len(ranges) != n:
        raise ProfileError(f"{where}: `range` lists {len(ranges)} ranges for {n} columns")
    return ranges
