"""Consistency checks between redundant signals of one log.

Where a log carries the same quantity twice (Euler angles and a quaternion; body rates and the
derivative of the attitude; velocity and the derivative of position; specific force and the
derivative of velocity), each pair is compared per axis after a low-pass filter: the time offset
by cross-correlation (refined to a fraction of a step), then the scale factor by least squares.
A factor near a known unit ratio (57.3 for degrees read as radians, 9.81 for g read as m/s^2),
a negative factor, matching axes that are swapped, or an offset of more than half a step is
reported as a likely unit, sign, frame or clock error.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.signal import butter, sosfiltfilt
from scipy.spatial.transform import Rotation

from sysid.frames import (
    GRAVITY_M_S2,
    body_rates_from_quaternions,
    body_rotation,
    quat_to_euler,
    quat_to_matrix,
    world_rotation,
)

if TYPE_CHECKING:
    import pandas as pd

    from sysid.prep.align import Segment

LOWPASS_HZ = 5.0
MAX_LAG_S = 0.25
MIN_CORRELATION = 0.5  # below it an estimated factor or offset is not trusted
OFFSET_BLOCKS = 4  # the spread of per-block offsets says how far the estimate can be trusted
UNIT_RATIOS = {
    "degrees read as radians": np.degrees(1.0),
    "radians read as degrees": np.radians(1.0),
    "g read as m/s^2": 1.0 / GRAVITY_M_S2,
    "m/s^2 read as g": GRAVITY_M_S2,
    "cm read as m": 100.0,
    "mm read as m": 1000.0,
}
UNIT_TOLERANCE = 0.15  # relative
AXES = ("x", "y", "z")


@dataclass
class Finding:
    """One comparison of a signal against its redundant reference, per axis."""

    check: str
    signal: str  # signal group whose clock or unit is in question
    axis: str
    factor: float
    offset_s: float
    correlation: float
    offset_std_s: float
    problem: str  # "" when consistent
    message: str

    def to_dict(self) -> dict[str, Any]:
        d = {f.name: getattr(self, f.name) for f in fields(self)}  # all flat: no deep copy
        for key in ("factor", "offset_s", "correlation", "offset_std_s"):
            d[key] = None if not np.isfinite(d[key]) else round(float(d[key]), 5)
        return d


def lowpass(values: np.ndarray, rate_hz: float, cutoff_hz: float = LOWPASS_HZ) -> np.ndarray:
    if len(values) < 30 or cutoff_hz >= 0.45 * rate_hz:
        return values
    return sosfiltfilt(_butter_sos(cutoff_hz / (0.5 * rate_hz)), values, axis=0)


@functools.lru_cache(maxsize=32)
def _butter_sos(normalised_cutoff: float) -> np.ndarray:
    return butter(2, normalised_cutoff, output="sos")


def detrend(values: np.ndarray) -> np.ndarray:
    """`values` less their least-squares straight line (closed form: this runs often)."""
    n = len(values)
    x = np.arange(n, dtype=float) - 0.5 * (n - 1)
    slope = np.dot(x, values) / np.dot(x, x)
    return values - values.mean() - slope * x


def estimate_offset_s(reference: np.ndarray, signal: np.ndarray, dt_s: float) -> float:
    """Time to add to `signal`'s clock so that it lines up with `reference` (both 1-D, same grid).

    A signal whose clock runs 20 ms behind (stamps early) gives +0.02.
    """
    max_lag = max(1, min(len(reference) // 4, int(round(MAX_LAG_S / dt_s))))
    # Correlate over the same overlap at every lag: a full cross-correlation weights lags by
    # their overlap and pulls the peak towards zero on slow signals.
    core = reference[max_lag : len(reference) - max_lag]
    core = core - core.mean()
    m = len(core)
    # All lags in one pass: dot products by a valid-mode correlation, and each window's
    # centred norm from running sums (the inputs are detrended, so nothing cancels badly).
    dots = np.correlate(signal, core, mode="valid")
    sums = np.cumsum(np.r_[0.0, signal])
    squares = np.cumsum(np.r_[0.0, signal * signal])
    window_sum = sums[m:] - sums[:-m]
    window_sq = squares[m:] - squares[:-m]
    norms = np.sqrt(np.maximum(window_sq - window_sum**2 / m, 0.0))
    window = dots / (norms + 1e-300)
    k = int(np.argmax(window))
    shift = float(k - max_lag)
    if 0 < k < len(window) - 1:  # parabolic refinement of the peak
        y0, y1, y2 = window[k - 1 : k + 2]
        denom = y0 - 2 * y1 + y2
        if denom < 0:
            shift += 0.5 * (y0 - y2) / denom
    # signal[n + shift] matches reference[n]: the signal's stamps are `shift` steps late.
    return -shift * dt_s


def _shift(values: np.ndarray, offset_s: float, dt_s: float) -> np.ndarray:
    """Values re-sampled as if their clock were corrected by `offset_s` (linear, edge-held)."""
    n = np.arange(len(values), dtype=float)
    return np.interp(n - offset_s / dt_s, n, values)


def compare_axis(
    check: str,
    group: str,
    axis: str,
    reference: np.ndarray,
    signal: np.ndarray,
    dt_s: float,
    *,
    keep_mean: bool = False,
) -> Finding:
    """Offset, scale and agreement of one axis of a redundant pair, both low-pass filtered."""
    ref_f, sig_f = reference, signal
    ref_std, sig_std = np.std(ref_f), np.std(sig_f)
    if ref_std < 1e-9 or sig_std < 1e-9:
        return Finding(
            check, group, axis, np.nan, np.nan, np.nan, np.nan, "", "too little motion to check"
        )
    ref_d, sig_d = detrend(ref_f), detrend(sig_f)
    offset_std = np.nan
    if np.std(ref_d) < 1e-3 * ref_std or np.std(sig_d) < 1e-3 * sig_std:
        offset = np.nan  # a ramp (a steady turn) fits every lag: no clock to judge
        sig_c = sig_f
    else:
        offset = estimate_offset_s(ref_d, sig_d, dt_s)
        if abs(offset) > _clock_threshold_s(dt_s):  # the spread only matters for a candidate
            offset_std = _offset_spread_s(ref_d, sig_d, dt_s)
        sig_c = _shift(sig_f, offset, dt_s)
    if keep_mean:
        factor = float(np.dot(ref_f, sig_c) / np.dot(ref_f, ref_f))
    else:
        r0, s0 = ref_f - ref_f.mean(), sig_c - sig_c.mean()
        factor = float(np.dot(r0, s0) / np.dot(r0, r0))
    corr = float(np.corrcoef(ref_f, sig_c)[0, 1])
    problem, message = _judge(check, group, axis, factor, offset, offset_std, corr, dt_s)
    return Finding(check, group, axis, factor, offset, corr, offset_std, problem, message)


def _clock_threshold_s(dt_s: float) -> float:
    """Offsets below half a step (or 4 ms) are not worth reporting."""
    return max(0.5 * dt_s, 0.004)


def _offset_spread_s(reference: np.ndarray, signal: np.ndarray, dt_s: float) -> float:
    """Standard error of the offset from its spread over disjoint blocks of the record."""
    n = len(reference) // OFFSET_BLOCKS
    if n < 4 * int(round(MAX_LAG_S / dt_s)):
        return np.nan
    blocks = [
        estimate_offset_s(reference[k * n : (k + 1) * n], signal[k * n : (k + 1) * n], dt_s)
        for k in range(OFFSET_BLOCKS)
    ]
    return float(np.std(blocks, ddof=1) / np.sqrt(OFFSET_BLOCKS))


def _judge(
    check: str,
    group: str,
    axis: str,
    factor: float,
    offset: float,
    offset_std: float,
    corr: float,
    dt_s: float,
) -> tuple[str, str]:
    name = f"{group} {axis}"
    if abs(corr) < MIN_CORRELATION:
        return "weak", f"{name} agrees only weakly with {check} (correlation {corr:.2f})"
    for label, ratio in UNIT_RATIOS.items():
        if abs(abs(factor) / ratio - 1.0) < UNIT_TOLERANCE:
            return "unit", (
                f"{name} is {abs(factor):.3g} times {check}: likely {label}; fix the unit "
                "in the profile"
            )
    if factor < 0 and abs(abs(factor) - 1.0) < 0.3:
        return "sign", f"{name} has the opposite sign of {check}: likely a sign or frame error"
    trusted = np.isfinite(offset_std) and abs(offset) > 3.0 * offset_std
    if np.isfinite(offset) and trusted and abs(offset) > _clock_threshold_s(dt_s):
        # offset > 0: the signal's stamps are early, so its features show up before the
        # reference's (its clock runs behind).
        relation = "leads" if offset > 0 else "lags"
        return "clock_offset", (
            f"{name} {relation} {check} by {abs(offset) * 1e3:.1f} ms; --align-clocks shifts "
            f"its timestamps by {offset * 1e3:+.1f} ms"
        )
    clock = ""
    if np.isfinite(offset):
        spread = f" +- {offset_std * 1e3:.0f}" if np.isfinite(offset_std) else ""
        clock = f", offset {offset * 1e3:+.0f}{spread} ms"
    return "", f"{name} agrees with {check} (factor {factor:.3f}, correlation {corr:.2f}{clock})"


def compare_vectors(
    check: str,
    group: str,
    reference: np.ndarray,
    signal: np.ndarray,
    dt_s: float,
    *,
    axes: tuple[str, ...] = AXES,
    keep_mean: bool = False,
) -> list[Finding]:
    """`compare_axis` for each column of ``(n, 3)`` arrays, filtered once together."""
    rate = 1.0 / dt_s
    ref_f, sig_f = lowpass(reference, rate), lowpass(signal, rate)
    return _compare_filtered(check, group, ref_f, sig_f, dt_s, axes=axes, keep_mean=keep_mean)


def _compare_filtered(
    check: str,
    group: str,
    ref_f: np.ndarray,
    sig_f: np.ndarray,
    dt_s: float,
    *,
    axes: tuple[str, ...] = AXES,
    keep_mean: bool = False,
) -> list[Finding]:
    return [
        compare_axis(check, group, axis, ref_f[:, i], sig_f[:, i], dt_s, keep_mean=keep_mean)
        for i, axis in enumerate(axes)
    ]


def _columns(frame: Segment | pd.DataFrame, names: Sequence[str]) -> np.ndarray:
    """``(n, len(names))`` values of a segment's columns or a DataFrame's."""
    return np.column_stack([np.asarray(frame[name]) for name in names])


def check_segment(
    frame: Segment | pd.DataFrame,
    measured: set[str],
    source_frames: tuple[str, str] = ("ned", "frd"),
) -> list[Finding]:
    """Compare every redundant pair that `frame` carries; `measured` names the logged groups."""
    t = np.asarray(frame["t"])
    if len(t) < 50:
        return []
    dt = float((t[-1] - t[0]) / (len(t) - 1))
    q = _columns(frame, ("qw", "qx", "qy", "qz"))
    findings: list[Finding] = []
    if "body_rates" in measured:
        ref = body_rates_from_quaternions(t, q)
        w = _columns(frame, ("wx", "wy", "wz"))
        findings += compare_vectors("attitude derivative", "body_rates", ref, w, dt)
    p = _columns(frame, ("x", "y", "z"))
    v = _columns(frame, ("vx", "vy", "vz"))
    if "velocity" in measured:
        # Filtered once for both checks.
        ref_f, v_f = lowpass(np.gradient(p, dt, axis=0), 1.0 / dt), lowpass(v, 1.0 / dt)
        findings += _axis_swap("position derivative", "velocity", ref_f, v_f)
        findings += _compare_filtered("position derivative", "velocity", ref_f, v_f, dt)
    if "specific_force" in measured:
        # One difference of the velocity: two of the position amplify its noise too much.
        # The velocity's own clock was checked against the position above.
        source = v if "velocity" in measured else np.gradient(p, dt, axis=0)
        # Unfiltered: both sides are filtered alike below, and a reference filtered twice
        # would shift the small residual of thrust, gravity and tilt.
        dv = np.gradient(source, dt, axis=0)
        dv[:, 2] -= GRAVITY_M_S2
        ref = np.einsum("nji,nj->ni", quat_to_matrix(q), dv)
        acc = _columns(frame, ("acc_x", "acc_y", "acc_z"))
        findings += compare_vectors(
            "velocity derivative less gravity", "specific_force", ref, acc, dt, keep_mean=True
        )
    if all(name in frame for name in ("check_roll", "check_pitch", "check_yaw")):
        c = Rotation.from_matrix(world_rotation(source_frames[0]))
        d = Rotation.from_matrix(body_rotation(source_frames[1]))
        r = c.inv() * Rotation.from_quat(q, scalar_first=True) * d
        ref = np.unwrap(quat_to_euler(r.as_quat(scalar_first=True)), axis=0)
        logged = _columns(frame, ("check_roll", "check_pitch", "check_yaw"))
        findings += compare_vectors(
            "quaternion Euler angles", "euler", ref, logged, dt,
            axes=("roll", "pitch", "yaw"), keep_mean=True,
        )  # fmt: skip
    return findings


def _axis_swap(check: str, group: str, ref: np.ndarray, sig: np.ndarray) -> list[Finding]:
    """A finding where an axis of `sig` matches another axis of `ref` best (both filtered)."""
    if (np.std(ref, axis=0) < 1e-9).any() or (np.std(sig, axis=0) < 1e-9).any():
        return []
    corr = np.corrcoef(sig.T, ref.T)[:3, 3:]
    best = np.argmax(np.abs(corr), axis=1)
    if (best == np.arange(3)).all() or len(set(best.tolist())) < 3:
        return []
    pairs = ", ".join(
        f"{group} {AXES[i]} ~ {'-' if corr[i, j] < 0 else ''}{AXES[j]}" for i, j in enumerate(best)
    )
    return [
        Finding(
            check,
            group,
            "xyz",
            np.nan,
            np.nan,
            float(np.min(np.abs(corr[np.arange(3), best]))),
            np.nan,
            "frame",
            f"{group} axes match {check} axes swapped ({pairs}): likely ENU read as NED or the "
            "reverse; fix the world frame of one of them in the profile",
        )  # fmt: skip
    ]


def problems(findings: list[Finding]) -> list[Finding]:
    return [f for f in findings if f.problem and f.problem != "weak"]


def clock_offsets(findings: list[Finding]) -> dict[str, float]:
    """Clock offset per signal group that showed one: the median over its well-correlated axes."""
    flagged = {f.signal for f in findings if f.problem == "clock_offset" and f.signal != "euler"}
    offsets = {}
    for group in flagged:
        values = [
            f.offset_s
            for f in findings
            if f.signal == group and f.problem in ("", "clock_offset") and np.isfinite(f.offset_s)
        ]
        offsets[group] = float(np.median(values))
    return offsets
