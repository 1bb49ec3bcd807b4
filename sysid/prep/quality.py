"""The log-quality gate: what each signal group's logging lets a fit identify.

Per mapped signal (a signal group's stream, before alignment): its logged rate (the median
interval), the fraction of samples dropped (intervals of k median steps count k - 1 missing),
the clock jitter (the spread of the intervals that are not drops) and, for the controls, the
fraction of samples at an edge of the declared range.

The rule: a group logged below `RATE_FACTOR` times the highest frequency an identification
needs gets a finding that says what it prevents. Two identifications are judged:

- the motor lag, which needs ``1 / (2 pi tau)``, tau the vehicle's motor time constant or
  `DEFAULT_MOTOR_LAG_S`; judged on the controls and the body rates (the lag lies between
  them);
- the moment dynamics, which need the fastest excitation the log shows in flight (the longest
  kept flight, where ingest gives one): the highest frequency at which the body rates of the
  fastest body-rate stream (else the attitude's) stand
  `EXCITATION_ABOVE_FLOOR` above their own noise floor (the median spectral density over the
  top quarter of the band), searched up to `MAX_EXCITATION_HZ` (above it: vibration); judged
  on the controls, the body rates and the attitude.

A log failing the gate still ingests: the findings go to the summary, the metadata (``quality``
and ``findings``), the report and the fit summary (ARCHITECTURE.md, ingest).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.signal import welch

from sysid.prep.consistency import Finding
from sysid.readers.mapping import MappedLog, Signal

__all__ = [
    "DEFAULT_MOTOR_LAG_S",
    "RATE_FACTOR",
    "GroupQuality",
    "QualityReport",
    "assess_quality",
    "stream_stats",
]

RATE_FACTOR = 2.5  # a group's rate over the highest frequency it must show
DEFAULT_MOTOR_LAG_S = 0.030  # a small quadrotor's motor time constant, where none is given
EXCITATION_ABOVE_FLOOR = 10.0  # power ratio (10 dB) over the noise floor that counts as seen
# The top of the rigid-body band searched for excitation: above it a gyro's spectrum is
# propeller and frame vibration (real logs show peaks at 50-200 Hz), which no rigid-body
# model of the moment dynamics fits, not an excitation of them.
MAX_EXCITATION_HZ = 25.0
EDGE_FRACTION = 0.005  # of the declared span: a command this close to an edge is saturated
DROP_FACTOR = 1.5  # an interval longer than this many median steps holds dropped samples
MOTOR_LAG = "motor lag"
MOMENT_DYNAMICS = "moment dynamics"
# Which groups each identification needs at its frequency.
NEEDS = {
    MOTOR_LAG: ("controls", "body_rates"),
    MOMENT_DYNAMICS: ("controls", "body_rates", "attitude"),
}
# The model families each identification concerns: the motor lag is a fitted input lag of the
# physics families (and of the networks built on them); every family fits moment dynamics.
AFFECTS = {
    MOTOR_LAG: ("greybox", "greybox-wind", "hybrid", "nn-adaptive"),
    MOMENT_DYNAMICS: ("all",),
}


@dataclass(frozen=True)
class GroupQuality:
    """How one signal group's stream was logged.

    Attributes
    ----------
    group, stream
        The signal group and the log stream that holds it.
    rate_hz
        The logged rate (Hz, from the median interval).
    dropped_fraction
        Samples missing where intervals are longer than 1.5 median steps, over those expected.
    jitter_ms
        Standard deviation of the intervals that hold no drop (ms).
    saturated_fraction
        Controls only: of the samples with a command off its low edge (idle samples left
        out), those with a command within 0.5 % of an edge of its declared range; None for
        other groups or without a declared range.
    """

    group: str
    stream: str
    rate_hz: float
    dropped_fraction: float
    jitter_ms: float
    saturated_fraction: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """The record as JSON, rounded."""
        return {
            "group": self.group,
            "stream": self.stream,
            "rate_hz": _round(self.rate_hz, 3),
            "dropped_fraction": _round(self.dropped_fraction, 5),
            "jitter_ms": _round(self.jitter_ms, 4),
            "saturated_fraction": _round(self.saturated_fraction, 5),
        }


@dataclass(frozen=True)
class QualityReport:
    """The quality gate of one log: per group its logging, what identification needs, and
    the findings.

    Attributes
    ----------
    groups
        One `GroupQuality` per mapped signal.
    motor_lag_s, motor_lag_source
        The motor time constant the rule used (s) and where it came from (``vehicle`` or
        ``default``).
    needs_hz
        Identification -> the highest frequency it needs (Hz; None where not measured).
    excitation_stream
        The stream whose spectrum gave the moment dynamics' frequency, or ``""``.
    findings
        One `sysid.prep.consistency.Finding` (check ``quality``) per group that is too slow.
    """

    groups: tuple[GroupQuality, ...]
    motor_lag_s: float
    motor_lag_source: str
    needs_hz: Mapping[str, float | None]
    excitation_stream: str = ""
    findings: tuple[Finding, ...] = field(default=())

    def to_dict(self) -> dict[str, Any]:
        """The metadata's ``quality`` record."""
        return {
            "rate_factor": RATE_FACTOR,
            "motor_lag_s": round(self.motor_lag_s, 6),
            "motor_lag_source": self.motor_lag_source,
            "needs_hz": {k: _round(v, 3) for k, v in self.needs_hz.items()},
            "excitation_stream": self.excitation_stream,
            "groups": [g.to_dict() for g in self.groups],
            "findings": [f.to_dict() for f in self.findings],
        }


def _round(value: float | None, digits: int) -> float | None:
    if value is None or not math.isfinite(value):
        return None
    return round(float(value), digits)


def stream_stats(t_ns: np.ndarray) -> tuple[float, float, float]:
    """Rate (Hz), dropped fraction and jitter (ms) of one stream's time stamps.

    Parameters
    ----------
    t_ns
        ``(n,)`` int64 time stamps (ns), increasing.

    Returns
    -------
    tuple of float
        NaN for each with fewer than two distinct stamps.
    """
    steps = np.diff(np.asarray(t_ns, dtype=np.int64)).astype(float)
    steps = steps[steps > 0]
    if len(steps) == 0:
        return float("nan"), float("nan"), float("nan")
    median = float(np.median(steps))
    missing = np.maximum(np.round(steps / median) - 1.0, 0.0)
    missing[steps <= DROP_FACTOR * median] = 0.0
    expected = len(steps) + 1 + missing.sum()
    regular = steps[steps <= DROP_FACTOR * median]
    jitter_ms = float(np.std(regular)) * 1e-6 if len(regular) else float("nan")
    return 1e9 / median, float(missing.sum() / expected), jitter_ms


def _saturated_fraction(signals: Sequence[Signal], ranges: Sequence[Sequence[float]]) -> float:
    """The largest fraction, over the parts of the controls, of samples at an edge."""
    fractions, first = [], 0
    for s in signals:  # parts may come from streams on different clocks: each on its own
        width = s.values.shape[1]
        part = ranges[first : first + width]
        first += width
        edge = _at_edge(s.values, part) if len(part) == width else np.zeros(0, bool)
        if len(edge):
            fractions.append(float(edge.mean()))
    return max(fractions) if fractions else float("nan")


def _at_edge(values: np.ndarray, ranges: Sequence[Sequence[float]]) -> np.ndarray:
    """Per sample with a command off its low edge: whether a command is at an edge. Samples
    with every command at the low edge (motors idle, on the ground) are left out."""
    lo = np.array([r[0] for r in ranges], dtype=float)
    hi = np.array([r[1] for r in ranges], dtype=float)
    margin = EDGE_FRACTION * (hi - lo)
    low, high = values <= lo + margin, values >= hi - margin
    running = ~low.all(axis=1)
    return (low | high).any(axis=1)[running]


def excitation_hz(signal: Signal) -> float | None:
    """The highest frequency (Hz) at which `signal` stands above its own noise floor.

    Parameters
    ----------
    signal
        A body-rate (or attitude) signal; its channels are resampled onto their median step.

    Returns
    -------
    float or None
        The highest frequency, up to `MAX_EXCITATION_HZ`, at which any channel's spectral
        density is `EXCITATION_ABOVE_FLOOR` times the median density over the top quarter of
        its band; 0 where none is; None for fewer than 64 samples.
    """
    rate_hz, _, _ = stream_stats(signal.t_ns)
    if len(signal.t_ns) < 64 or not math.isfinite(rate_hz):
        return None
    t_s = (signal.t_ns - signal.t_ns[0]) * 1e-9
    grid = np.arange(0.0, t_s[-1], 1.0 / rate_hz)
    best = 0.0
    for k in range(signal.values.shape[1]):
        values = np.interp(grid, t_s, signal.values[:, k])
        nperseg = int(min(len(grid), 2 ** math.ceil(math.log2(max(4.0 * rate_hz, 64.0)))))
        freq, density = welch(values, fs=rate_hz, nperseg=nperseg, detrend="linear")
        top = density[freq >= 0.75 * freq[-1]]
        floor = float(np.median(top)) if len(top) else 0.0
        seen = (density > EXCITATION_ABOVE_FLOOR * floor) & (freq <= MAX_EXCITATION_HZ)
        above = np.flatnonzero(seen[1:]) + 1
        if floor > 0 and len(above):
            best = max(best, float(freq[above[-1]]))
    return best


def _group_words(group: str, kind: str) -> str:
    if group == "controls":
        return {
            "motors": "motor outputs",
            "wrench_normalised": "thrust and moment commands",
            "wrench_si": "thrust and moment commands",
            "attitude_thrust": "attitude and thrust setpoints",
        }.get(kind, "controls")
    return group.replace("_", " ")


def assess_quality(
    mapped: MappedLog,
    controls: Mapping[str, Any],
    motor_lag_s: float | None = None,
    *,
    flight_ns: tuple[int, int] | None = None,
) -> QualityReport:
    """The quality gate of a mapped log (module docstring for the rule).

    Parameters
    ----------
    mapped
        The log after the profile, before alignment.
    controls
        The controls' record (``kind``, ``range`` per column, ...), as ingest holds it.
    motor_lag_s
        The vehicle's motor time constant (s); None or 0 for `DEFAULT_MOTOR_LAG_S`.
    flight_ns
        ``(start, end)`` of a flight on the log's clock (ns): the excitation is measured
        there only (on the ground a gyro shows noise and vibration); None for the whole log.
        The rates, drops and jitter are the whole log's.
    """
    tau_s, source = (motor_lag_s, "vehicle") if motor_lag_s else (DEFAULT_MOTOR_LAG_S, "default")
    groups = []
    by_group: dict[str, list[Signal]] = {}
    for s in mapped.signals:
        by_group.setdefault(s.group, []).append(s)
    for group, signals in by_group.items():
        ranges = controls.get("range") if group == "controls" else None
        saturated = _saturated_fraction(signals, ranges) if ranges else None
        for s in signals:
            rate_hz, dropped, jitter_ms = stream_stats(s.t_ns)
            groups.append(GroupQuality(group, s.stream, rate_hz, dropped, jitter_ms, saturated))
    fastest = _fastest(by_group.get("body_rates") or by_group.get("attitude") or [])
    needs: dict[str, float | None] = {
        MOTOR_LAG: 1.0 / (2.0 * math.pi * tau_s),
        MOMENT_DYNAMICS: None if fastest is None else excitation_hz(_during(fastest, flight_ns)),
    }
    findings = _findings(groups, needs, tau_s, source, fastest, str(controls.get("kind", "")))
    return QualityReport(
        tuple(groups), tau_s, source, needs, "" if fastest is None else fastest.stream, findings
    )


def _during(signal: Signal, span_ns: tuple[int, int] | None) -> Signal:
    """`signal` cut to ``span_ns`` (a copy), or itself for None."""
    if span_ns is None:
        return signal
    keep = (signal.t_ns >= span_ns[0]) & (signal.t_ns <= span_ns[1])
    return dataclasses.replace(signal, t_ns=signal.t_ns[keep], values=signal.values[keep])


def _fastest(signals: Sequence[Signal]) -> Signal | None:
    timed = [(stream_stats(s.t_ns)[0], s) for s in signals]
    timed = [(rate, s) for rate, s in timed if math.isfinite(rate)]
    return max(timed, key=lambda item: item[0])[1] if timed else None


def _findings(
    groups: Sequence[GroupQuality],
    needs: Mapping[str, float | None],
    tau_s: float,
    source: str,
    fastest: Signal | None,
    kind: str,
) -> tuple[Finding, ...]:
    out = []
    nan = float("nan")
    for what, need_hz in needs.items():
        if not need_hz:
            continue
        for g in groups:
            if g.group not in NEEDS[what] or not g.rate_hz < RATE_FACTOR * need_hz:
                continue
            if what == MOTOR_LAG:
                why = f"the bandwidth of a {1e3 * tau_s:.0f} ms motor lag (the {source}'s)"
            else:
                seen = "" if fastest is None else f" in {fastest.stream}"
                why = f"the fastest excitation seen{seen}"
            message = (
                f"{what} not identifiable: {_group_words(g.group, kind)} at {g.rate_hz:.1f} Hz "
                f"({g.stream}), below {RATE_FACTOR:g} x {need_hz:.1f} Hz = "
                f"{RATE_FACTOR * need_hz:.1f} Hz, {why}; log {g.stream} faster (ArduPilot: "
                "LOG_BITMASK, PX4: SDLOG_PROFILE)"
            )
            problem = f"{what} not identifiable"
            out.append(Finding("quality", g.group, "all", nan, nan, nan, nan, problem, message))
    return tuple(out)


def affects(finding_problem: str, family: str) -> bool:
    """Whether a quality finding's ``problem`` concerns a model family's fit.

    Parameters
    ----------
    finding_problem
        The finding's ``problem`` (``motor lag not identifiable``, ...).
    family
        A model family's name (``greybox``, ``nn-bansal``, ...).
    """
    for what, families in AFFECTS.items():
        if finding_problem.startswith(what):
            return "all" in families or family in families
    return False
