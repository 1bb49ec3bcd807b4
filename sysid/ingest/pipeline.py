"""`ingest`: log -> profile -> aligned, trimmed, checked, differentiated `FlightDataset`s.

The orchestrator sits above both layers it drives (see ARCHITECTURE.md): `sysid.readers`
reads and maps logs and knows nothing of `sysid.prep`, which aligns, trims, checks and
differentiates them; only this module imports both.
"""

from __future__ import annotations

import functools
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import ThreadpoolController

from sysid.dataset import (
    CONTROL_PREFERENCE,
    DERIVATIVE_COLUMNS,
    QUATERNION_COLUMNS,
    SPECIFIC_FORCE_COLUMNS,
    STATE_COLUMNS,
    FlightDataset,
    flight_name,
    sha256_path,
)
from sysid.dataset_meta import ControlsMeta, DatasetMeta, ExcitationMeta, RepairMeta, SourceMeta
from sysid.errors import IngestError
from sysid.ingest.summary import (
    AirborneDecision,
    FindingReport,
    IngestOptions,
    IngestResult,
    IngestSummary,
    SegmentReport,
    stream_report,
)
from sysid.ingest.system_id import pad_injection, system_id_meta
from sysid.prep import consistency, excitation
from sysid.prep.align import Alignment, Segment, align
from sysid.prep.derivatives import differentiate
from sysid.prep.flights import detect_flights, landed_on_grid
from sysid.prep.ground import near_ground
from sysid.prep.trim import range_in_use, saturated
from sysid.readers.dispatch import detect_format, inspect_log, read_log
from sysid.readers.mapping import MappedLog, map_log
from sysid.readers.profile import (
    REQUIRED_GROUPS,
    Profile,
    apply_namespace,
    builtin_profiles,
    load_profile,
)
from sysid.vehicles import Vehicle, builtin_vehicles, load_vehicle, vehicle_from_dict


def available_fields(path: Path, fmt: str, options: IngestOptions) -> dict[str, set[str]]:
    """Stream -> field names of a log, cheaply, for profile detection."""
    if fmt == "csv":
        from sysid.readers.csv import csv_columns

        return {"csv": set(csv_columns(path))}
    infos = inspect_log(path, ros_options=options.ros_options())
    return {info.name: set(info.fields) for info in infos if info.count > 0}


def _alternative_found(alt: Any, available: Mapping[str, set[str]], namespace: str | None) -> bool:
    return all(
        set(part.fields) <= available.get(apply_namespace(part.stream, namespace), set())
        for part in alt.parts
    )


def control_kinds_found(
    profile: Profile, available: Mapping[str, set[str]], namespace: str | None = None
) -> list[str]:
    """Control kinds whose fields a log holds under `profile`, in preference order."""
    kinds = {
        a.kind
        for a in profile.alternatives("controls")
        if _alternative_found(a, available, namespace)
    }
    return [k for k in CONTROL_PREFERENCE if k in kinds]


def profile_score(
    profile: Profile, available: Mapping[str, set[str]], namespace: str | None = None
) -> int | None:
    """How many signal groups `profile` finds in a log; None if a required group is missing."""

    def found(group_alts: Sequence[Any]) -> bool:
        return any(_alternative_found(alt, available, namespace) for alt in group_alts)

    if any(not found(profile.alternatives(g)) for g in REQUIRED_GROUPS):
        return None
    return sum(found(alts) for alts in (*profile.groups.values(), *profile.extras.values()))


def choose_profile(path: Path, fmt: str, options: IngestOptions) -> tuple[Profile, str]:
    """The profile to apply and why: the user's mapping, a named profile, or detection."""
    if options.mapping is not None:
        return load_profile(options.mapping), f"mapping file {options.mapping}"
    if options.profile != "auto":
        profile = load_profile(options.profile)
        if fmt not in profile.formats:
            raise IngestError(
                f"{path}: profile {profile.name!r} is for {', '.join(profile.formats)} logs, "
                f"not {fmt}; use --profile auto or a profile for {fmt}"
            )
        return profile, "given with --profile"
    candidates = [p for p in builtin_profiles() if fmt in load_profile(p).formats]
    if len(candidates) == 1:
        # One profile for this format: no need to scan the log to choose; mapping says what
        # is missing, if anything.
        return load_profile(candidates[0]), f"the built-in profile for {fmt} logs"
    matches = rank_profiles(path, fmt, options)
    if not matches or matches[0][1] is None:
        names = ", ".join(p.name for p, _ in matches) or "none"
        raise IngestError(
            f"{path}: no built-in {fmt} profile finds position and attitude in this log "
            f"(tried {names}); run `sysid inspect {path}` to see its contents and pass "
            "--profile NAME or your own --mapping FILE"
        )
    best, score = matches[0]
    return best, f"detected (--profile auto): it finds {score} signal groups"


def rank_profiles(path: Path, fmt: str, options: IngestOptions) -> list[tuple[Profile, int | None]]:
    """Built-in profiles for this format, best match first (None: not applicable)."""
    available = available_fields(path, fmt, options)
    ranked = []
    for name in builtin_profiles():
        profile = load_profile(name)
        if fmt not in profile.formats:
            continue
        score = profile_score(profile, available, options.namespace)
        if fmt == "csv" and profile.time_column not in available.get("csv", set()):
            score = None
        ranked.append((profile, score))
    ranked.sort(key=lambda item: -1 if item[1] is None else item[1], reverse=True)
    return ranked


SIDECAR_SUFFIX = ".sim.json"


def sidecar_vehicle(path: Path) -> str | None:
    """The vehicle named by a simulated log's ground-truth sidecar (``<log>.sim.json``)."""
    vehicle = _truth_vehicle(sidecar_truth(path))
    return str(vehicle["name"]) if vehicle and "name" in vehicle else None


def _truth_vehicle(truth: dict[str, Any] | None) -> dict[str, Any] | None:
    vehicle = truth.get("vehicle") if truth else None
    return vehicle if isinstance(vehicle, dict) else None


def sidecar_truth(path: Path) -> dict[str, Any] | None:
    """A simulated log's ground-truth sidecar (``<log>.sim.json``) as a dict, or None.

    Carried into the metadata as ``sim_truth`` for validation and reports; no model reads it.
    """
    sidecar = path.with_name(path.name + SIDECAR_SUFFIX)
    if not sidecar.exists():
        return None
    try:
        params = json.loads(sidecar.read_text())
    except ValueError:
        return None
    return params if isinstance(params, dict) else None


def _vehicle(
    options: IngestOptions, profile: Profile, truth: dict[str, Any] | None
) -> Vehicle | None:
    if options.vehicle:
        return load_vehicle(options.vehicle)
    simulated = _truth_vehicle(truth)
    if simulated and simulated.get("name") in builtin_vehicles():
        return load_vehicle(str(simulated["name"]))
    if simulated and "motor_positions_m" in simulated:
        # simulated with a vehicle file: the sidecar holds the whole vehicle
        return vehicle_from_dict(simulated)
    return load_vehicle(profile.vehicle) if profile.vehicle else None


@functools.cache
def _blas_controller() -> ThreadpoolController:
    # Made once: finding the loaded BLAS libraries reads /proc/self/maps (~1 ms). numpy's and
    # scipy's are loaded by the imports above.
    return ThreadpoolController()


def ingest_log(path: str | os.PathLike[str], options: IngestOptions | None = None) -> IngestResult:
    """Ingest one log into datasets (one per kept segment) and a summary.

    Parameters
    ----------
    path
        A log file or a ROS2 bag folder.
    options
        The settings of `sysid ingest` (default: its defaults).
    """
    # The arrays here are long but the matrices small: BLAS threads only add contention.
    with _blas_controller().limit(limits=1, user_api="blas"):
        return _ingest_log(Path(path), options or IngestOptions())


@dataclass
class _Mapped:
    """A log read and mapped onto the canonical signals, with the vehicle it flew."""

    fmt: str
    profile: Profile
    reason: str
    mapped: MappedLog
    vehicle: Vehicle | None
    controls: dict[str, Any]
    warnings: list[str]
    truth: dict[str, Any] | None  # a simulated log's sidecar (`sidecar_truth`)


@dataclass
class _Aligned:
    """The aligned log, its kept segments and what the consistency checks found."""

    alignment: Alignment
    segments: list[Segment]
    dropped: list[str]
    findings: list[consistency.Finding]
    offsets: dict[str, float]
    applied: bool
    flights: list[dict[str, Any]] = field(default_factory=list)  # one per kept segment
    airborne: list[dict[str, Any]] = field(default_factory=list)  # one per aligned segment
    # Per kept segment: the NED height of the ground it rested on, None without a rest.
    rest_levels: list[float | None] = field(default_factory=list)

    @functools.cached_property
    def contact_findings(self) -> list[dict[str, Any]]:
        """The ground contacts' findings, for the metadata and the summary alike."""
        return _contact_findings(self.airborne)


def _ingest_log(path: Path, options: IngestOptions) -> IngestResult:
    read = _read_and_map(path, options)
    aligned = _align_and_check(path, read, options)
    if not aligned.segments:
        raise IngestError(_nothing_kept_message(path, aligned.alignment, aligned.dropped, options))
    selected = _select(aligned, read, options)
    datasets, seg_reports, deriv_settings = _datasets(path, read, aligned, options, selected)
    summary = _summary(path, read, aligned, seg_reports, deriv_settings, options)
    return IngestResult(datasets, summary)


def _read_and_map(path: Path, options: IngestOptions) -> _Mapped:
    """Read the log with the chosen profile and map it; fill a motor range from the vehicle."""
    fmt = detect_format(path)
    profile, reason = choose_profile(path, fmt, options)
    raw = read_log(
        path,
        wanted=profile.wanted_fields(options.namespace),
        time_column=profile.time_column,
        time_unit=profile.time_unit,
        ros_options=options.ros_options(),
        expected_types=profile.expected_types(options.namespace),
    )
    mapped = map_log(
        raw,
        profile,
        controls=options.controls,
        namespace=options.namespace,
        start_s=options.start_s,
        end_s=options.end_s,
    )
    mapped = pad_injection(mapped)
    truth = sidecar_truth(path)
    vehicle = _vehicle(options, profile, truth)
    controls = dict(mapped.controls)
    if controls["kind"] == "motors" and not controls.get("range") and vehicle is not None:
        lo_hi = [vehicle.command_min, vehicle.command_max]
        controls["range"] = [lo_hi] * len(controls["columns"])
        controls["unit"] = controls.get("unit") or vehicle.command_unit
    warnings = list(raw.warnings) + mapped.warnings
    in_use_message = _range_in_use(mapped, controls)
    if in_use_message:
        warnings.append(in_use_message)
    return _Mapped(fmt, profile, reason, mapped, vehicle, controls, warnings, truth)


def _range_in_use(mapped: MappedLog, controls: dict[str, Any]) -> str:
    """Record the command range in use beside the declared one; a warning if estimated.

    The samples are the log's own inside ``--start``/``--end`` (before interpolation), so the
    estimate is the span the stack really wrote. ``range`` itself is kept: models normalise
    by the declared range (ARCHITECTURE.md, the model contract).
    """
    if not controls.get("range"):
        return ""
    commands: list[np.ndarray] = []
    for s in mapped.group("controls"):
        commands += [s.values[:, j] for j in range(s.values.shape[1])]
    if len(commands) != len(controls["columns"]):
        return ""  # a layout this rule does not know: keep the declared range alone
    ranges, estimated, message = range_in_use(commands, controls)
    controls["range_in_use"] = ranges
    controls["range_estimated"] = estimated
    return message


def _align_and_check(path: Path, read: _Mapped, options: IngestOptions) -> _Aligned:
    """Align, trim and check; once more with the estimated clock offsets if asked to."""
    mapped, controls = read.mapped, read.controls
    measured = {s.group for s in mapped.signals}
    alignment = align(mapped, rate_hz=options.rate_hz, start_s=options.start_s, end_s=options.end_s)
    segments, dropped, flights, airborne, levels = _trim(alignment, controls, options, mapped)
    source_frames = next(
        (s.source_frames for s in mapped.signals if s.group == "euler_check"), ("ned", "frd")
    )
    findings = _check(segments, measured, source_frames)
    offsets = consistency.clock_offsets(findings)
    applied = False
    if options.align_clocks and offsets:
        alignment = align(
            mapped,
            rate_hz=alignment.rate_hz,
            start_s=options.start_s,
            end_s=options.end_s,
            time_offsets_s=offsets,
        )
        segments, dropped, flights, airborne, levels = _trim(alignment, controls, options, mapped)
        applied = True
    return _Aligned(
        alignment, segments, dropped, findings, offsets, applied, flights, airborne, levels
    )


@dataclass
class _Selected:
    """The pieces of the kept segments that become datasets, with their excitation records."""

    segments: list[Segment]
    excitation: list[dict[str, Any] | None]
    selection: list[dict[str, Any]]


def _select(aligned: _Aligned, read: _Mapped, options: IngestOptions) -> _Selected:
    """Score each segment's excitation; with ``select="excited"`` keep its excited stretches.

    Every piece carries its parent segment's whole timeline and the record of what was kept.
    """
    if options.select not in excitation.SELECT_MODES:
        raise IngestError(
            f"--select {options.select!r}: use one of {', '.join(excitation.SELECT_MODES)}"
        )
    vehicle_params = read.vehicle.to_dict() if read.vehicle else None
    out = _Selected([], [], [])
    for seg in aligned.segments:
        t = seg["t"]
        reg = excitation.regressor(seg, read.controls, vehicle_params)
        timeline = None if reg is None else excitation.excitation_timeline(t, *reg)
        spans = [(0, len(t))]
        if options.select == "excited" and timeline is not None:
            dt = float((t[-1] - t[0]) / max(len(t) - 1, 1))
            spans = excitation.excited_spans(timeline, len(t), dt)
            aligned.dropped.extend(_unselected(t, spans))
        record = {
            "mode": options.select if timeline is not None else "all",
            "min_segment_s": excitation.MIN_SELECTED_S,
            "kept_s": [[round(float(t[lo]), 4), round(float(t[hi - 1]), 4)] for lo, hi in spans],
            "segment_s": [round(float(t[0]), 4), round(float(t[-1]), 4)],
        }
        for lo, hi in spans:
            out.segments.append({name: values[lo:hi] for name, values in seg.items()})
            out.excitation.append(None if timeline is None else timeline.to_dict())
            out.selection.append(record)
    return out


def _unselected(t: np.ndarray, spans: Sequence[tuple[int, int]]) -> list[str]:
    """The summary's lines for the stretches of a segment that `--select excited` dropped."""
    edges = [0, *(i for span in spans for i in span), len(t)]
    lines = []
    for lo, hi in zip(edges[::2], edges[1::2], strict=True):
        if hi > lo:
            lines.append(
                f"{float(t[lo]):.2f}-{float(t[hi - 1]):.2f} s not excited on any axis "
                f"(--select excited; runs under {excitation.MIN_SELECTED_S:g} s count as such)"
            )
    return lines


def _datasets(
    path: Path, read: _Mapped, aligned: _Aligned, options: IngestOptions, selected: _Selected
) -> tuple[list[FlightDataset], list[SegmentReport], dict[str, Any]]:
    """One dataset per kept segment, the segments' reports and the derivative's settings."""
    alignment, vehicle = aligned.alignment, read.vehicle
    # The same for every segment of the log: built once and shared (the records are frozen).
    source = SourceMeta(path=str(path), sha256=sha256_path(path), format=read.fmt)
    controls = ControlsMeta.from_json(read.controls)
    vehicle_params = vehicle.to_dict() if vehicle else None
    streams = [s.to_dict() for s in alignment.streams]
    gaps = [g for s in streams for g in s["gaps_s"]]
    problems = [f.to_dict() for f in consistency.problems(aligned.findings)]
    problems += read.mapped.findings + aligned.contact_findings
    repairs = tuple(RepairMeta.from_json(r.to_dict()) for r in read.mapped.repairs)
    truth = read.truth
    datasets, seg_reports, deriv_settings = [], [], {}
    for k, seg in enumerate(selected.segments):
        level = aligned.rest_levels[k]
        columns, deriv_settings = _finish_segment(seg, read.controls, options, level)
        t, n_saturated = columns["t"], int(columns["saturated"].sum())
        near = columns.get("near_ground")
        flight, timeline = aligned.flights[k], selected.excitation[k]
        meta = DatasetMeta(
            source=source,
            format=read.fmt,
            profile=read.profile.name,
            vehicle=vehicle.name if vehicle else "unknown",
            vehicle_params=vehicle_params,
            flight=flight_name(path),
            segment=k,
            controls=controls,
            rate_hz=alignment.rate_hz,
            streams=streams,
            gaps=gaps,
            clock_offsets_s=aligned.offsets,
            clock_offsets_applied=aligned.applied,
            findings=problems if near is not None else [*problems, _no_rest_finding(options)],
            derived=alignment.derived,
            derivative=deriv_settings,
            warnings=read.warnings,
            repairs=repairs,
            saturated_samples=n_saturated,
            tags=dict(options.tags),
            excitation=None if timeline is None else ExcitationMeta.from_json(timeline),
            selection=selected.selection[k],
            flight_index=flight["flight_index"],
            takeoff_index=flight["takeoff_index"],
            takeoff_s=flight["takeoff_s"],
            airborne=flight["airborne"],
        )
        if truth is not None:  # only a simulated log's datasets hold the key
            meta = meta.replace(sim_truth=truth)
        system_id = system_id_meta(
            read.mapped.raw.info.get("system_id"),
            alignment.origin_ns,
            (float(t[0]), float(t[-1])),
        )
        if system_id is not None:  # only a SystemID flight's datasets hold the key
            meta = meta.replace(system_id=system_id)
        datasets.append(FlightDataset.from_columns(columns, meta))
        seg_reports.append(
            SegmentReport(
                segment=k,
                start_s=round(float(t[0]), 4),
                end_s=round(float(t[-1]), 4),
                samples=len(t),
                saturated_samples=n_saturated,
                flight_index=flight["flight_index"],
                takeoff_s=flight["takeoff_s"],
                near_ground_fraction=None if near is None else round(float(near.mean()), 4),
            )
        )
    return datasets, seg_reports, deriv_settings


def _summary(
    path: Path,
    read: _Mapped,
    aligned: _Aligned,
    seg_reports: list[SegmentReport],
    deriv_settings: dict[str, Any],
    options: IngestOptions,
) -> IngestSummary:
    alignment = aligned.alignment
    findings = [f.to_dict() for f in aligned.findings] + read.mapped.findings
    findings += aligned.contact_findings
    if any(seg.near_ground_fraction is None for seg in seg_reports):
        findings.append(_no_rest_finding(options))
    return IngestSummary(
        path=path,
        format=read.fmt,
        profile=read.profile.name,
        profile_reason=read.reason,
        vehicle=read.vehicle.name if read.vehicle else "unknown",
        controls=ControlsMeta.from_json(read.controls),
        rate_hz=alignment.rate_hz,
        rate_source=alignment.rate_source,
        # Through their JSON: the summary shows what the metadata holds (rounded rates, gaps).
        streams=[stream_report(s.to_dict()) for s in alignment.streams],
        segments=seg_reports,
        dropped=aligned.dropped,
        derived=alignment.derived,
        findings=[FindingReport.from_json(f) for f in findings],
        clock_offsets_s=aligned.offsets,
        clock_offsets_applied=aligned.applied,
        warnings=read.warnings,
        derivative=deriv_settings,
        repairs=list(read.mapped.repairs),
        airborne=[AirborneDecision.from_json(a) for a in aligned.airborne],
    )


def _trim(
    alignment: Alignment, controls: dict[str, Any], options: IngestOptions, mapped: MappedLog
) -> tuple[
    list[Segment], list[str], list[dict[str, Any]], list[dict[str, Any]], list[float | None]
]:
    """Each flight of each aligned segment as its own segment (`sysid.prep.flights`).

    Returns the kept segments, what was dropped, each kept segment's flight metadata
    (``flight_index``, ``takeoff_index``, ``takeoff_s``, ``airborne``), per aligned segment
    which source decided and why, and each kept segment's rest level (NED height, m; None
    where its flight has none).
    """
    dropped = list(alignment.dropped)
    if options.keep_ground:
        kept = list(alignment.segments)
        keep_all = {"source": "keep_ground", "reason": "--keep-ground: nothing trimmed"}
        meta = [_flight_meta(k, None, alignment.rate_hz, keep_all) for k in range(len(kept))]
        return kept, dropped, meta, [keep_all] * len(kept), [None] * len(kept)
    kept, meta, decided, levels = [], [], [], []
    for seg in alignment.segments:
        t = seg["t"]
        on_ground, stream = None, ""
        if mapped.landed is not None:
            grid_ns = alignment.origin_ns + np.round(t * 1e9).astype(np.int64)
            on_ground = landed_on_grid(mapped.landed, grid_ns)
            stream = f"{mapped.landed.stream} {mapped.landed.field}"
        detection = detect_flights(seg, controls, on_ground=on_ground, landed_stream=stream)
        airborne = detection.to_dict()
        decided.append({"start_s": round(float(t[0]), 4), **airborne})
        t0, t1 = float(t[0]), float(t[-1])
        if not detection.flights:
            dropped.append(f"segment {t0:.2f}-{t1:.2f} s never leaves the ground")
            continue
        previous_end = 0
        for flight in detection.flights:
            lo, hi = flight.start, flight.end
            if lo > previous_end:
                what = "before lift-off" if previous_end == 0 else "between flights"
                dropped.append(f"{float(t[previous_end]):.2f}-{float(t[lo]):.2f} s {what}")
            previous_end = hi
            if hi - lo < 3:
                continue
            kept.append({name: values[lo:hi] for name, values in seg.items()})
            takeoff_s = float(t[flight.takeoff]) if flight.takeoff is not None else None
            meta.append(_flight_meta(len(meta), takeoff_s, alignment.rate_hz, airborne))
            levels.append(flight.rest_level_z_m)
        if previous_end < len(t):
            dropped.append(f"{float(t[previous_end - 1]):.2f}-{t1:.2f} s after touch-down")
    return kept, dropped, meta, decided, levels


def _flight_meta(
    index: int, takeoff_s: float | None, rate_hz: float, airborne: dict[str, Any]
) -> dict[str, Any]:
    """Metadata of one flight: its number, its lift-off (None: in the air from the start)."""
    return {
        "flight_index": index,
        # Grid sample k is at k / rate_hz from the log's origin (`sysid.prep.align`).
        "takeoff_index": None if takeoff_s is None else int(round(takeoff_s * rate_hz)),
        "takeoff_s": None if takeoff_s is None else round(takeoff_s, 6),
        "airborne": airborne,
    }


def _check(
    segments: Sequence[Segment], measured: set[str], source_frames: tuple[str, str]
) -> list[consistency.Finding]:
    if not segments:
        return []
    # Offsets and factors are properties of the log: the longest segment says most.
    longest = max(segments, key=lambda seg: len(seg["t"]))
    return consistency.check_segment(longest, measured, source_frames)


def _nothing_kept_message(
    path: Path, alignment: Alignment, dropped: list[str], options: IngestOptions
) -> str:
    reasons = "; ".join(dropped) or "no overlapping samples"
    hint = (
        "use --keep-ground to keep time on the ground"
        if not options.keep_ground
        else "check the time window (--start/--end)"
    )
    return f"{path}: no segment kept ({reasons}); {hint}"


def _finish_segment(
    seg: Segment, controls: dict[str, Any], options: IngestOptions, rest_level_z_m: float | None
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The dataset columns of one segment, in canonical order, with saturation flags, the
    near-ground flags (where the flight has a rest level) and derivative targets; and the
    derivative's settings."""
    t = seg["t"]
    dt = float((t[-1] - t[0]) / (len(t) - 1))
    result = differentiate(
        np.column_stack([seg[c] for c in STATE_COLUMNS]),
        dt,
        method=options.deriv,
        **options.deriv_options,
    )
    finite = np.isfinite(result.derivative)
    # Rows with a derivative; all of them (and no copies) for most methods.
    keep = slice(None) if finite.all() else finite.all(axis=1)
    first = ["t", *STATE_COLUMNS, *QUATERNION_COLUMNS, *controls.get("columns", [])]
    exo = [c for c in seg if c not in first and not c.startswith("check_")]
    exo = [c for c in exo if c not in SPECIFIC_FORCE_COLUMNS]
    acc = [c for c in SPECIFIC_FORCE_COLUMNS if c in seg]
    data = {c: np.asarray(seg[c], dtype=float)[keep] for c in first + exo + acc}
    data["saturated"] = saturated(seg, controls)[keep]
    if rest_level_z_m is not None:
        height_m = rest_level_z_m - np.asarray(seg["z"], dtype=float)
        data["near_ground"] = near_ground(height_m, options.near_ground_m)[keep]
    for i, name in enumerate(DERIVATIVE_COLUMNS):
        data[name] = result.derivative[keep, i]
    return data, dict(result.settings)


def _contact_findings(airborne: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One finding per ground contact that ended or split a flight (`sysid.prep.ground`)."""
    out = []
    for decision in airborne:
        for c in decision.get("contacts", ()):
            what = {
                "ended": "the flight ends before it",
                "split": "the flight is split around it",
                "dropped": "the flight is left out",
            }[c["action"]]
            message = (
                f"ground contact at {c['t_s']:.2f} s, {c['height_m']:.2f} m above the rest "
                f"level: vertical acceleration {c['peak_accel_m_s2']:+.1f} m/s^2, "
                f"{c['residual_m_s2']:+.1f} m/s^2 beyond what the collective explains; {what}"
            )
            out.append(_finding("ground_contact", "position", "z", "ground contact", message))
    return out


def _no_rest_finding(options: IngestOptions) -> dict[str, Any]:
    message = (
        f"no near_ground column: the flight has no rest level (in the air from the log's start "
        f"to its end{', or --keep-ground' if options.keep_ground else ''}) to measure "
        "the height above the ground from"
    )
    return _finding("near_ground", "position", "z", "no rest level", message)


def _finding(check: str, signal: str, axis: str, problem: str, message: str) -> dict[str, Any]:
    """A finding in the metadata's layout (`sysid.prep.consistency.Finding`), nothing compared."""
    nan = float("nan")
    return consistency.Finding(check, signal, axis, nan, nan, nan, nan, problem, message).to_dict()


def profile_matches(
    path: str | os.PathLike[str], options: IngestOptions | None = None
) -> list[tuple[str, int | None, list[str]]]:
    """For `sysid inspect`: each built-in profile for the format, how many signal groups it
    finds (None: it does not apply) and the control kinds it finds."""
    options = options or IngestOptions()
    path = Path(path)
    fmt = detect_format(path)
    available = available_fields(path, fmt, options)
    return [
        (p.name, score, control_kinds_found(p, available, options.namespace))
        for p, score in rank_profiles(path, fmt, options)
    ]
