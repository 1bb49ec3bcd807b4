"""Apply a profile to a raw log: pick alternatives, convert units and frames once, to NED/FRD."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sysid.dataset import CONTROL_KINDS, CONTROL_PREFERENCE, SPECIFIC_FORCE_COLUMNS
from sysid.errors import IngestError
from sysid.frames import (
    attitude_to_ned_frd,
    euler_to_quat,
    vectors_to_frd,
    vectors_to_ned,
)
from sysid.readers.missing import missing_group_message
from sysid.readers.profile import UNIT_SCALE, Alternative, Part, Profile, apply_namespace
from sysid.readers.streams import RawLog, Stream
from sysid.readers.validity import (
    QUATERNION_INPUT_TOLERANCE,
    Repair,
    is_constant,
    repair_warnings,
    screen_samples,
)

__all__ = ["QUATERNION_INPUT_TOLERANCE", "MappedLog", "Signal", "map_log", "log_origin_ns"]

# Optional measured vectors that a constant (dead) sensor may leave out: the dataset derives
# velocity and body rates instead, and has no specific force. Position, attitude and the
# controls are never left out: without them there is no dataset, or another one.
DROPPABLE_WHEN_CONSTANT = ("velocity", "body_rates", "specific_force")


@dataclass
class Signal:
    """Samples of one part of a signal group, in canonical units and frames.

    ``kind`` is ``vector`` (interpolated linearly), ``quaternion`` (spherically) or ``euler``.
    ``frame`` is ``body`` for a velocity still expressed in the body frame.
    """

    group: str
    t_ns: np.ndarray
    values: np.ndarray  # (n, k)
    columns: tuple[str, ...]
    stream: str
    kind: str = "vector"
    frame: str = "world"
    time_source: str = "log"
    source_frames: tuple[str, str] = ("ned", "frd")


@dataclass
class LandedState:
    """The log's own landed state, as logged: one value per message, not yet interpreted.

    Kept apart from the signals: a landed flag is a state held between messages (often sent
    only when it changes), so it is neither interpolated nor judged for gaps.

    Attributes
    ----------
    t_ns
        ``(n,)`` int64 message times (ns, the log's clock).
    values
        ``(n,)`` float64 logged values (booleans as 0/1).
    ground_values, air_values
        Values meaning on the ground, and in the air (None: every value not on the ground).
    stream, field
        Where the state came from, for the summary.
    """

    t_ns: np.ndarray
    values: np.ndarray
    ground_values: tuple[float, ...]
    air_values: tuple[float, ...] | None
    stream: str
    field: str


@dataclass
class MappedLog:
    """A log's signals after the profile, before alignment."""

    raw: RawLog
    profile: Profile
    signals: list[Signal]
    controls: dict[str, Any]
    warnings: list[str] = field(default_factory=list)
    repairs: list[Repair] = field(default_factory=list)
    findings: list[dict[str, Any]] = field(default_factory=list)  # as consistency findings
    landed: LandedState | None = None

    def group(self, name: str) -> list[Signal]:
        return [s for s in self.signals if s.group == name]

    def has(self, name: str) -> bool:
        return any(s.group == name for s in self.signals)


def alternative_available(raw: RawLog, alt: Alternative, namespace: str | None = None) -> bool:
    for part in alt.parts:
        stream = raw.streams.get(apply_namespace(part.stream, namespace))
        if stream is None or len(stream) == 0:
            return False
        for name in part.fields:
            values = stream.fields.get(name)
            if values is None or not np.isfinite(values).any():
                return False
    first = raw.streams[apply_namespace(alt.parts[0].stream, namespace)]
    return all(name in first.fields for name in alt.requires)


def map_log(
    raw: RawLog,
    profile: Profile,
    *,
    controls: str | None = None,
    namespace: str | None = None,
    start_s: float | None = None,
    end_s: float | None = None,
) -> MappedLog:
    """Pick each group's first available alternative and convert it to canonical form.

    Parameters
    ----------
    raw
        The log as read; never modified.
    profile
        The profile that says where each signal is.
    controls
        The control kind to use (``--controls``), or None for the preferred one.
    namespace
        A ROS namespace prefixed to the profile's topics, or None.
    start_s, end_s
        ``--start``/``--end``, s since the log's start: samples outside are cut before any
        check (`sysid.readers.validity`), so that a defect outside the window is never seen.

    Returns
    -------
    MappedLog
        The signals, the controls' record, and what was repaired, left out or guessed.
    """
    if controls is not None and controls not in CONTROL_KINDS:
        raise IngestError(f"--controls {controls!r} unknown; use one of {', '.join(CONTROL_KINDS)}")
    origin_ns = log_origin_ns(raw)
    window_ns = tuple(
        None if s is None else origin_ns + int(round(s * 1e9)) for s in (start_s, end_s)
    )
    screen = _Screen(origin_ns, window_ns)  # type: ignore[arg-type]
    signals: list[Signal] = []
    warnings: list[str] = []
    for group in ("position", "attitude"):
        alt = _first_available(raw, profile, group, namespace)
        if alt is None:
            raise IngestError(missing_group_message(raw, profile, group, namespace))
        signals += _signals(raw, alt, namespace, screen)
    for group in ("velocity", "body_rates", "specific_force", "euler_check"):
        signals += _optional_group(raw, profile, group, namespace, screen)
    for alts in profile.extras.values():
        alt = next((a for a in alts if alternative_available(raw, a, namespace)), None)
        if alt is not None:
            signals += _signals(raw, alt, namespace, screen)
    control_meta: dict[str, Any] = {"kind": "none", "columns": []}
    available = [
        a for a in profile.alternatives("controls") if alternative_available(raw, a, namespace)
    ]
    if controls not in (None, "none"):
        chosen = [a for a in available if a.kind == controls]
        if not chosen:
            kinds = sorted({a.kind for a in available}) or ["none"]
            raise IngestError(
                f"{raw.path}: no {controls!r} controls found by profile {profile.name!r}; "
                f"the log has: {', '.join(kinds)}. Pick one of those with --controls"
            )
        available = chosen
    if available and controls != "none":
        rank = {k: i for i, k in enumerate(CONTROL_PREFERENCE)}
        alt = min(available, key=lambda a: rank[a.kind])  # stable: profile order breaks ties
        signals += _signals(raw, alt, namespace, screen)
        control_meta = {
            "kind": alt.kind,
            "columns": list(alt.columns),
            "unit": alt.unit,
            "range": [list(r) for r in alt.range] if alt.range else None,
            "streams": list(apply_namespace(s, namespace) for s in alt.streams),
        }
        others = sorted({a.kind for a in available} - {alt.kind})
        if others:
            warnings.append(
                f"controls: used {alt.kind}; the log also has {', '.join(others)} "
                "(choose with --controls)"
            )
    warnings += repair_warnings(screen.repairs)
    warnings += [f["message"] for f in screen.findings]
    landed = _landed_state(raw, profile, namespace)
    return MappedLog(
        raw, profile, signals, control_meta, warnings, screen.repairs, screen.findings, landed
    )


def log_origin_ns(raw: RawLog) -> int:
    """The log's time origin (``t = 0``), ns: the first stamp of its earliest stream.

    Alignment (ARCHITECTURE.md, prep) measures ``t`` and ``--start``/``--end`` from it.
    """
    firsts = [int(s.t_ns[0]) for s in raw.streams.values() if len(s.t_ns)]
    return min(firsts) if firsts else 0


@dataclass
class _Screen:
    """The time window of the checks, and what they repaired or left out, across signals."""

    origin_ns: int
    window_ns: tuple[int | None, int | None]
    repairs: list[Repair] = field(default_factory=list)
    findings: list[dict[str, Any]] = field(default_factory=list)


def _optional_group(
    raw: RawLog, profile: Profile, group: str, namespace: str | None, screen: _Screen
) -> list[Signal]:
    """The signals of the first alternative of `group` that the log has and that moves.

    An exactly constant vector (`is_constant`) is a dead sensor: it is left out with a
    finding, and the next alternative, if any, is tried.
    """
    for alt in profile.alternatives(group):
        if not alternative_available(raw, alt, namespace):
            continue
        signals = _signals(raw, alt, namespace, screen)
        if group not in DROPPABLE_WHEN_CONSTANT:
            return signals
        dead = [s for s in signals if is_constant(s.values)]
        if not dead:
            return signals
        for s in dead:
            value = np.array2string(s.values[0], precision=4)
            screen.findings.append(
                {
                    "check": "constant signal",
                    "signal": group,
                    "axis": "all",
                    "factor": None,
                    "offset_s": None,
                    "correlation": None,
                    "offset_std_s": None,
                    "problem": "constant",
                    "message": (
                        f"{raw.path}: {s.stream} ({group}, {', '.join(s.columns)}) is exactly "
                        f"{value} in all {len(s.t_ns)} samples: a sensor that never changes; "
                        "left out"
                    ),
                }
            )
    return []


def _landed_state(raw: RawLog, profile: Profile, namespace: str | None) -> LandedState | None:
    """The first available ``landed`` alternative's messages, finite values only."""
    alt = _first_available(raw, profile, "landed", namespace)
    if alt is None:
        return None
    part = alt.parts[0]
    stream, values = _part_values(raw, part, namespace)
    values = values[:, 0]
    keep = np.isfinite(values)
    return LandedState(
        t_ns=stream.t_ns[keep],
        values=values[keep],
        ground_values=alt.ground_values,
        air_values=alt.air_values,
        stream=stream.name,
        field=part.fields[0],
    )


def _first_available(
    raw: RawLog, profile: Profile, group: str, namespace: str | None
) -> Alternative | None:
    return next(
        (a for a in profile.alternatives(group) if alternative_available(raw, a, namespace)), None
    )


def _part_values(raw: RawLog, part: Part, namespace: str | None) -> tuple[Stream, np.ndarray]:
    stream = raw.streams[apply_namespace(part.stream, namespace)]
    values = np.column_stack([stream.fields[f] for f in part.fields]).astype(float, copy=False)
    if any(factor != 1.0 for factor in part.scale):  # a new array either way
        values = values * np.asarray(part.scale)
    return stream, values


def _is_quaternion(alt: Alternative, part: Part) -> bool:
    if alt.group == "attitude":
        return not alt.euler
    return alt.group == "controls" and part.convert == "attitude"


def _signals(raw: RawLog, alt: Alternative, namespace: str | None, screen: _Screen) -> list[Signal]:
    unit_scale = UNIT_SCALE.get(alt.unit, 1.0) if alt.group != "controls" else 1.0
    out = []
    offset = 0
    for part in alt.parts:
        stream, values = _part_values(raw, part, namespace)
        where = f"{raw.path}: {_describe(raw, stream, part)}"
        # The window first, then every check (sysid.readers.validity); the quaternions come
        # back normalised.
        screened = screen_samples(
            stream.t_ns,
            values,
            where=where,
            signal=alt.group,
            stream=stream.name,
            fields=tuple(part.fields),
            quaternion=_is_quaternion(alt, part),
            csv_layout=raw.format == "csv",
            origin_ns=screen.origin_ns,
            window_ns=screen.window_ns,
        )
        screen.repairs += screened.repairs
        t_ns, values = screened.t_ns, screened.values
        columns = alt.columns[offset : offset + len(part.fields)] if alt.columns else ()
        offset += len(part.fields)
        signal = _convert(alt, part, values * unit_scale if unit_scale != 1.0 else values, where)
        signal.t_ns = t_ns
        signal.stream = stream.name
        signal.time_source = stream.time_source
        if not signal.columns:
            signal.columns = columns
        out.append(signal)
    return out


def _describe(raw: RawLog, stream: Stream, part: Part) -> str:
    if raw.format == "csv":
        return f"column(s) {', '.join(part.fields)}"
    return f"{stream.name} field(s) {', '.join(part.fields)}"


def _convert(alt: Alternative, part: Part, values: np.ndarray, where: str) -> Signal:
    group = alt.group
    frames = (alt.world, alt.body)
    if group == "attitude":
        if alt.euler:
            q = euler_to_quat(values)
        else:
            q = values  # unit: normalised by screen_samples
        q = attitude_to_ned_frd(q, alt.world, alt.body)
        return Signal(group, np.empty(0), q, ("qw", "qx", "qy", "qz"), "", "quaternion")
    if group == "position":
        return Signal(group, np.empty(0), vectors_to_ned(values, alt.world), ("x", "y", "z"), "")
    if group == "velocity":
        columns = ("vx", "vy", "vz")
        if alt.frame == "body":
            v = vectors_to_frd(values, alt.body)
            return Signal(group, np.empty(0), v, columns, "", frame="body")
        return Signal(group, np.empty(0), vectors_to_ned(values, alt.world), columns, "")
    if group == "body_rates":
        return Signal(group, np.empty(0), vectors_to_frd(values, alt.body), ("wx", "wy", "wz"), "")
    if group == "specific_force":
        return Signal(
            group, np.empty(0), vectors_to_frd(values, alt.body), SPECIFIC_FORCE_COLUMNS, ""
        )
    if group == "euler_check":
        return Signal(
            group, np.empty(0), values, ("roll", "pitch", "yaw"), "", "euler", source_frames=frames
        )
    if group == "controls":
        if part.convert == "attitude":
            q = attitude_to_ned_frd(values, alt.world, alt.body)
            return Signal(group, np.empty(0), q, (), "", "quaternion")
        if part.convert == "body_vector":
            return Signal(group, np.empty(0), vectors_to_frd(values, alt.body), (), "")
        return Signal(group, np.empty(0), values, (), "")
    # exogenous signals (extra.NAME)
    return Signal(group, np.empty(0), values, alt.columns, "")
