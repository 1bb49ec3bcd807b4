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
    normalise_quaternions,
    vectors_to_frd,
    vectors_to_ned,
)
from sysid.ingest.profile import UNIT_SCALE, Alternative, Part, Profile, apply_namespace
from sysid.ingest.streams import RawLog, Stream

QUATERNION_INPUT_TOLERANCE = 1e-3  # float32 storage keeps norms within ~1e-7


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
    return True


def missing_for(raw: RawLog, alt: Alternative, namespace: str | None = None) -> list[str]:
    """What an alternative needs that the log lacks, as readable names."""
    missing = []
    for part in alt.parts:
        name = apply_namespace(part.stream, namespace)
        stream = raw.streams.get(name)
        if stream is None:
            missing.append(name if raw.format != "csv" else "/".join(part.fields))
            continue
        for f in part.fields:
            if f not in stream.fields or not np.isfinite(stream.fields[f]).any():
                missing.append(f if raw.format == "csv" else f"{name}.{f}")
    return missing


def map_log(
    raw: RawLog,
    profile: Profile,
    *,
    controls: str | None = None,
    namespace: str | None = None,
) -> MappedLog:
    """Pick each group's first available alternative and convert it to canonical form."""
    if controls is not None and controls not in CONTROL_KINDS:
        raise IngestError(f"--controls {controls!r} unknown; use one of {', '.join(CONTROL_KINDS)}")
    signals: list[Signal] = []
    warnings: list[str] = []
    for group in ("position", "attitude"):
        alt = _first_available(raw, profile, group, namespace)
        if alt is None:
            raise IngestError(_missing_message(raw, profile, group, namespace))
        signals += _signals(raw, alt, namespace)
    for group in ("velocity", "body_rates", "specific_force", "euler_check"):
        alt = _first_available(raw, profile, group, namespace)
        if alt is not None:
            signals += _signals(raw, alt, namespace)
    for alts in profile.extras.values():
        alt = next((a for a in alts if alternative_available(raw, a, namespace)), None)
        if alt is not None:
            signals += _signals(raw, alt, namespace)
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
        signals += _signals(raw, alt, namespace)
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
    landed = _landed_state(raw, profile, namespace)
    return MappedLog(raw, profile, signals, control_meta, warnings, landed)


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


def _missing_message(raw: RawLog, profile: Profile, group: str, namespace: str | None) -> str:
    options = [", ".join(missing_for(raw, a, namespace)) for a in profile.alternatives(group)]
    what = "column(s)" if raw.format == "csv" else "topic(s)/field(s)"
    if raw.format == "csv":
        have = sorted(raw.streams["csv"].fields) if "csv" in raw.streams else []
    else:
        have = sorted(raw.streams)
    shown = ", ".join(have[:40]) + (" ..." if len(have) > 40 else "")
    return (
        f"{raw.path}: no {group} for profile {profile.name!r}: missing {what} "
        f"{' or '.join(options)}. The log has: {shown or 'nothing'}. "
        "Pick another --profile or map the columns in your own --mapping file"
    )


def _part_values(raw: RawLog, part: Part, namespace: str | None) -> tuple[Stream, np.ndarray]:
    stream = raw.streams[apply_namespace(part.stream, namespace)]
    values = np.column_stack([stream.fields[f] for f in part.fields]).astype(float, copy=False)
    if any(factor != 1.0 for factor in part.scale):  # a new array either way
        values = values * np.asarray(part.scale)
    return stream, values


def _signals(raw: RawLog, alt: Alternative, namespace: str | None) -> list[Signal]:
    unit_scale = UNIT_SCALE.get(alt.unit, 1.0) if alt.group != "controls" else 1.0
    out = []
    offset = 0
    for part in alt.parts:
        stream, values = _part_values(raw, part, namespace)
        t_ns = stream.t_ns
        finite = np.isfinite(values)
        if not finite.all():  # row by row only then: numpy reduces rows of 3 values slowly
            keep = finite.all(axis=1)
            partial = finite.any(axis=1) & ~keep
            if partial.any():
                row = int(np.argmax(partial))
                bad = [f for f, ok in zip(part.fields, finite[row], strict=True) if not ok]
                raise IngestError(
                    f"{raw.path}: {_describe(raw, stream, part)}: {', '.join(bad)} empty or NaN "
                    f"at sample {row} (t={(stream.t_ns[row] - stream.t_ns[0]) * 1e-9:.3f} s) "
                    f"while the other fields are set, in {int(partial.sum())} samples; fill or "
                    "drop those rows"
                )
            # A merged CSV leaves a sensor's cells empty where it did not report.
            t_ns, values = t_ns[keep], values[keep]
        columns = alt.columns[offset : offset + len(part.fields)] if alt.columns else ()
        offset += len(part.fields)
        where = f"{raw.path}: {_describe(raw, stream, part)}"
        _check_time(t_ns, where)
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


def _check_time(t_ns: np.ndarray, where: str) -> None:
    steps = np.diff(t_ns)
    if len(steps) and not (steps > 0).all():
        row = int(np.argmax(steps <= 0)) + 1
        what = "repeats" if steps[row - 1] == 0 else "goes backwards"
        raise IngestError(
            f"{where}: time {what} at sample {row} ({t_ns[row] * 1e-9:.6f} s after "
            f"{t_ns[row - 1] * 1e-9:.6f} s); sort the log by time or drop the duplicated samples"
        )


def _convert(alt: Alternative, part: Part, values: np.ndarray, where: str) -> Signal:
    group = alt.group
    frames = (alt.world, alt.body)
    if group == "attitude":
        if alt.euler:
            q = euler_to_quat(values)
        else:
            q = _unit_quaternions(values, where)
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
            q = attitude_to_ned_frd(_unit_quaternions(values, where), alt.world, alt.body)
            return Signal(group, np.empty(0), q, (), "", "quaternion")
        if part.convert == "body_vector":
            return Signal(group, np.empty(0), vectors_to_frd(values, alt.body), (), "")
        return Signal(group, np.empty(0), values, (), "")
    # exogenous signals (extra.NAME)
    return Signal(group, np.empty(0), values, alt.columns, "")


def _unit_quaternions(q: np.ndarray, where: str) -> np.ndarray:
    norms = np.linalg.norm(q, axis=1)
    bad = np.abs(norms - 1.0) > QUATERNION_INPUT_TOLERANCE
    if bad.any():
        row = int(np.argmax(bad))
        raise IngestError(
            f"{where}: quaternion is not unit at sample {row} (values "
            f"{np.array2string(q[row], precision=4)}, norm {norms[row]:.4g}) in "
            f"{int(bad.sum())} of {len(q)} samples; check the field order (w x y z) and that "
            "the stream really holds an attitude"
        )
    return normalise_quaternions(q)
