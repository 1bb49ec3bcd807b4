"""Alignment of streams at different rates onto one uniform grid, gaps and segments.

A gap is judged against each stream's own median interval: a stream at 10 Hz has no gap every
0.1 s; an interval more than `gap_factor` times its median is a gap, and grid samples inside any
gap of any stream are dropped, splitting the log into segments.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sysid.errors import IngestError
from sysid.frames import (
    body_rates_from_quaternions,
    canonical_sign,
    quat_to_euler,
    quat_to_matrix,
    slerp,
)
from sysid.readers.mapping import MappedLog, Signal

DEFAULT_GAP_FACTOR = 5.0
DEFAULT_MIN_SEGMENT_S = 1.0
MAX_DEFAULT_RATE_HZ = 250.0

Segment = dict[str, np.ndarray]
"""One aligned segment as columns: name (``t``, ``x``, ..., ``check_roll``) -> ``(n,)`` float
array, all of one length. Plain arrays, not a DataFrame: trimming and checking a segment
touches many columns, and each pandas column lookup costs more than the arithmetic."""


@dataclass
class StreamReport:
    """What alignment saw of one stream; goes into the summary and the metadata."""

    stream: str
    group: str
    count: int
    rate_hz: float
    time_source: str
    gaps_s: list[tuple[float, float]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {
            "stream": self.stream,
            "group": self.group,
            "count": self.count,
            "rate_hz": round(self.rate_hz, 3),
            "time_source": self.time_source,
            "gaps_s": [[round(a, 4), round(b, 4)] for a, b in self.gaps_s],
        }


@dataclass
class Alignment:
    """Aligned segments (`Segment` columns on a uniform grid, ``t`` in s since the log's start)."""

    segments: list[Segment]
    rate_hz: float
    rate_source: str
    origin_ns: int
    streams: list[StreamReport]
    dropped: list[str] = field(default_factory=list)
    derived: list[str] = field(default_factory=list)


def default_rate_hz(mapped: MappedLog) -> float:
    """The mean rate of the fastest position or attitude stream, rounded, at most 250 Hz.

    The mean, not the median interval: a 100 Hz stream picked from 250 Hz ticks alternates
    8 and 12 ms intervals, whose median says 83 or 125 Hz.
    """
    rates = [_mean_rate_hz(s.t_ns) for s in mapped.signals if s.group in ("position", "attitude")]
    rate = max(r for r in rates if np.isfinite(r))
    return float(min(MAX_DEFAULT_RATE_HZ, max(1.0, round(rate))))


def _mean_rate_hz(t_ns: np.ndarray) -> float:
    if len(t_ns) < 2:
        return float("nan")
    return (len(t_ns) - 1) * 1e9 / float(t_ns[-1] - t_ns[0])


def find_gaps(
    t_ns: np.ndarray,
    gap_factor: float = DEFAULT_GAP_FACTOR,
    *,
    median_step_ns: float | None = None,
) -> list[tuple[int, int]]:
    """Intervals ``(t_before_ns, t_after_ns)`` longer than `gap_factor` median intervals.

    `median_step_ns` is the median interval of `t_ns`, where the caller has it already.
    """
    if len(t_ns) < 3:
        return []
    steps = np.diff(t_ns)
    if median_step_ns is None:
        median_step_ns = float(np.median(steps))
    limit = gap_factor * median_step_ns
    idx = np.flatnonzero(steps > limit)
    return [(int(t_ns[i]), int(t_ns[i + 1])) for i in idx]


def interpolate_linear(t_ns: np.ndarray, values: np.ndarray, grid_ns: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``(n, k)`` samples onto a grid inside their span.

    Returns ``(len(grid_ns), k)`` in Fortran order: each column is contiguous.
    """
    # Work in float seconds relative to the first sample: int64 ns would overflow float precision.
    t = (t_ns - t_ns[0]) * 1e-9
    g = (grid_ns - t_ns[0]) * 1e-9
    hi = np.clip(np.searchsorted(t, g, side="right"), 1, len(t) - 1)
    lo = hi - 1
    w = (g - t[lo]) / (t[hi] - t[lo])
    w_lo = 1.0 - w
    # Column by column: broadcasting over rows of 3 or 4 values runs numpy's loop per row.
    out = np.empty((len(g), values.shape[1]), order="F")
    for j, column in enumerate(values.T):
        out[:, j] = column[lo] * w_lo + column[hi] * w
    return out


def interpolate_quaternions(
    t_ns: np.ndarray, q_wxyz: np.ndarray, grid_ns: np.ndarray
) -> np.ndarray:
    """Spherical linear interpolation of attitudes onto a grid inside their span."""
    t = (t_ns - t_ns[0]) * 1e-9
    g = (grid_ns - t_ns[0]) * 1e-9
    return canonical_sign(slerp(t, q_wxyz, g))


def align(
    mapped: MappedLog,
    *,
    rate_hz: float | None = None,
    start_s: float | None = None,
    end_s: float | None = None,
    gap_factor: float = DEFAULT_GAP_FACTOR,
    min_segment_s: float = DEFAULT_MIN_SEGMENT_S,
    time_offsets_s: dict[str, float] | None = None,
) -> Alignment:
    """Resample every signal of `mapped` onto one grid and split it at gaps.

    `time_offsets_s` shifts the clocks of signal groups (``{"body_rates": 0.02}``: added to
    their times) before alignment, as ``--align-clocks`` does with the estimated offsets.
    """
    path = mapped.raw.path
    signals = [s for s in mapped.signals if len(s.t_ns)]
    if time_offsets_s:
        signals = [_shifted(s, time_offsets_s.get(s.group, 0.0)) for s in signals]
    for s in signals:
        if len(s.t_ns) < 2:
            raise IngestError(f"{path}: stream {s.stream!r} ({s.group}) has {len(s.t_ns)} sample")
    rate_source = "given"
    if rate_hz is None:
        rate_hz, rate_source = default_rate_hz(mapped), "fastest position/attitude stream"
    if not rate_hz > 0:
        raise IngestError(f"--rate-hz must be positive, got {rate_hz}")
    step_ns = int(round(1e9 / rate_hz))
    origin_ns = int(min(int(s.t_ns[0]) for s in mapped.raw.streams.values() if len(s.t_ns)))
    origin_ns = min(origin_ns, min(int(s.t_ns[0]) for s in signals))
    first = max(int(s.t_ns[0]) for s in signals)
    last = min(int(s.t_ns[-1]) for s in signals)
    if start_s is not None:
        first = max(first, origin_ns + int(round(start_s * 1e9)))
    if end_s is not None:
        last = min(last, origin_ns + int(round(end_s * 1e9)))
    if last <= first:
        spans = ", ".join(
            f"{s.stream} {(s.t_ns[0] - origin_ns) * 1e-9:.2f}-"
            f"{(s.t_ns[-1] - origin_ns) * 1e-9:.2f} s"
            for s in signals
        )
        raise IngestError(
            f"{path}: the streams (and --start/--end) do not overlap in time ({spans}); "
            "check the clocks or the time window"
        )
    # Start the grid on a multiple of the step from the log's origin so that logs at the same
    # rate share grid points.
    k0 = -(-(first - origin_ns) // step_ns)
    grid_ns = origin_ns + step_ns * np.arange(k0, (last - origin_ns) // step_ns + 1, dtype=np.int64)

    valid = np.ones(len(grid_ns), dtype=bool)
    reports: dict[str, StreamReport] = {}
    for s in signals:
        median_step_ns = float(np.median(np.diff(s.t_ns)))  # at least 2 samples, checked above
        gaps = find_gaps(s.t_ns, gap_factor, median_step_ns=median_step_ns)
        for a, b in gaps:
            valid &= ~((grid_ns > a) & (grid_ns < b))
        report = reports.setdefault(
            s.stream + "|" + s.group,
            StreamReport(s.stream, s.group, len(s.t_ns), 1e9 / median_step_ns, s.time_source),
        )
        report.gaps_s = [((a - origin_ns) * 1e-9, (b - origin_ns) * 1e-9) for a, b in gaps]

    columns: dict[str, np.ndarray] = {"t": (grid_ns - origin_ns) * 1e-9}
    for s in signals:
        if s.kind == "quaternion":
            values = interpolate_quaternions(s.t_ns, s.values, grid_ns)
        else:
            values = interpolate_linear(s.t_ns, s.values, grid_ns)
        prefix = "check_" if s.group == "euler_check" else ""
        for i, name in enumerate(s.columns):
            columns[prefix + name] = values[:, i]
    segments: list[Segment] = []
    dropped: list[str] = []
    derived: list[str] = []
    t_grid = columns["t"]
    # Euler angles are pointwise: one conversion for the grid, not one per segment.
    q_grid = np.column_stack([columns[c] for c in ("qw", "qx", "qy", "qz")])
    euler_grid = quat_to_euler(q_grid)
    for lo, hi in true_runs(valid):
        duration = (hi - lo - 1) / rate_hz
        if duration < min_segment_s:
            if hi - lo > 0:
                dropped.append(
                    f"segment {t_grid[lo]:.2f}-{t_grid[hi - 1]:.2f} s shorter than "
                    f"{min_segment_s} s"
                )
            continue
        seg = {name: values[lo:hi] for name, values in columns.items()}
        derived = _complete_states(seg, mapped, q_grid[lo:hi], euler_grid[lo:hi])
        segments.append(seg)
    return Alignment(segments, float(rate_hz), rate_source, origin_ns, list(reports.values()),
                     dropped, derived)  # fmt: skip


def _shifted(signal: Signal, offset_s: float) -> Signal:
    if not offset_s:
        return signal
    return Signal(
        signal.group,
        signal.t_ns + int(round(offset_s * 1e9)),
        signal.values,
        signal.columns,
        signal.stream,
        signal.kind,
        signal.frame,
        signal.time_source,
        signal.source_frames,
    )


def true_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Half-open index ranges of the runs of True in `mask`.

    Parameters
    ----------
    mask
        ``(n,)`` booleans.
    """
    padded = np.r_[False, mask, False].astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))


def _complete_states(
    seg: Segment, mapped: MappedLog, q: np.ndarray, euler: np.ndarray
) -> list[str]:
    """Fill Euler angles, world velocity and body rates of a segment; say what was derived.

    `q` ``(n, 4)`` and `euler` ``(n, 3)`` are the segment's attitude and its Euler angles.
    """
    derived = []
    t = seg["t"]
    seg["roll"], seg["pitch"], seg["yaw"] = (
        np.unwrap(euler[:, 0]),
        euler[:, 1],
        np.unwrap(euler[:, 2]),
    )
    velocity = mapped.group("velocity")
    if not velocity:
        p = np.column_stack([seg["x"], seg["y"], seg["z"]])
        v = np.gradient(p, t, axis=0) if len(t) > 2 else np.zeros_like(p)
        seg["vx"], seg["vy"], seg["vz"] = v.T
        derived.append("velocity from central differences of position")
    elif velocity[0].frame == "body":
        v_body = np.column_stack([seg["vx"], seg["vy"], seg["vz"]])
        v = np.einsum("nij,nj->ni", quat_to_matrix(q), v_body)
        seg["vx"], seg["vy"], seg["vz"] = v.T
        derived.append("world velocity from body-frame velocity and attitude")
    if not mapped.has("body_rates"):
        w = body_rates_from_quaternions(t, q)
        seg["wx"], seg["wy"], seg["wz"] = w.T
        derived.append("body rates from differences of the attitude")
    return derived
