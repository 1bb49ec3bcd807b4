"""A starting mapping profile for a log no profile matches (`sysid inspect --suggest-mapping`).

The column or field names say which fields may form a signal group (``px py pz``,
``q[0] .. q[3]``, ``roll pitch yaw``, ``esc1 .. esc4``); the values then decide what the names
cannot, each guess with its evidence written beside it as a TOML comment:

- a quaternion is a group of 4 with unit norm; the scalar's place (first or last) and the sign
  convention are the ones whose derivative agrees best with the body rates,
  q_dot = 0.5 q (x) (0, w), else the place of the component that stays near 1 when level;
- where several groups qualify as the attitude (the state and a setpoint), the one whose
  derivative agrees with the body rates wins among those named alike;
- units from the consistency of redundant signals (d(angle)/dt against the gyro, d2(position)/dt2
  against the specific force, d(position)/dt against the velocity), else from magnitudes;
- the world's vertical from gravity in the specific force rotated to the world, else from where
  the vehicle spends its time (a z-up world has the vehicle mostly high, NED mostly low);
- the command range seen, matched to PWM, Crazyflie or normalised ranges.

The evidence thresholds are module constants below; the README documents them.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.signal import butter, sosfiltfilt

from sysid.atomic import atomic_write_text
from sysid.errors import IngestError
from sysid.frames import (
    GRAVITY_M_S2,
    body_rates_from_quaternions,
    canonical_sign,
    euler_rate_matrix,
    normalise_quaternions,
    quat_to_matrix,
)
from sysid.readers.profile import TIME_UNIT_NS
from sysid.readers.streams import RawLog
from sysid.readers.suggest_names import (
    BATTERY_TOKENS,
    MOTOR_TOKENS,
    TIME_NAMES,
    TIME_UNIT_WORDS,
    Candidate,
    field_groups,
)

UNIT_NORM_TOLERANCE = 0.02  # |norm - 1| of a sample of a quaternion candidate
UNIT_NORM_FRACTION = 0.95  # share of samples within it
MIN_AGREEMENT = 0.5  # mean correlation below which two signals are not said to agree
UNIT_MATCH_LOG = math.log(1.5)  # a scale within a factor 1.5 of a unit ratio matches it
MAX_RAD = 2.0 * math.pi + 0.2  # an angle beyond it is in degrees
MAX_RAD_S = 35.0  # a body rate beyond it is in deg/s
LOWPASS_HZ = 5.0  # both sides of a comparison are low-passed alike
ACCEL_LOWPASS_HZ = 1.0  # a second derivative of position needs more: noise grows with f^2
RATE_RANGE_HZ = (5.0, 20_000.0)  # a plausible sample rate picks the time unit
DEG = math.pi / 180.0


@dataclass
class Suggestion:
    """A suggested profile: its TOML text and what was found, for the CLI to show."""

    text: str
    notes: list[str] = field(default_factory=list)
    groups: dict[str, tuple[str, ...]] = field(default_factory=dict)


@dataclass
class _Series:
    t_s: np.ndarray
    values: np.ndarray  # (n, k)

    @property
    def rate_hz(self) -> float:
        return 1.0 / float(np.median(np.diff(self.t_s))) if len(self.t_s) > 1 else float("nan")


# --------------------------------------------------------------------------- reading


def guess_time_column(path: str | os.PathLike[str]) -> tuple[str, str, str]:
    """A CSV's time column, its unit and the evidence, from names, monotony and step.

    Parameters
    ----------
    path
        The CSV file.

    Returns
    -------
    tuple of str
        The column, its unit (``s``, ``ms``, ``us`` or ``ns``) and why, in words.
    """
    path = Path(path)
    import pandas as pd

    from sysid.readers.csv import csv_columns

    header = csv_columns(path)
    by_name = [c for c in header if c.lower() in TIME_NAMES]
    by_name += [c for c in header if c not in by_name and re.search("time|stamp", c.lower())]
    frame = pd.read_csv(path, usecols=by_name or header[:1], skipinitialspace=True)
    for column in [*by_name, header[0]]:
        if column not in frame:
            continue
        t = pd.to_numeric(frame[column], errors="coerce").to_numpy(dtype=float)
        steps = np.diff(t[np.isfinite(t)])
        if len(steps) and (steps > 0).mean() > 0.99:
            unit, why = _time_unit(column, float(np.median(steps)), float(np.nanmax(np.abs(t))))
            return column, unit, why
    raise IngestError(
        f"{path}: no column looks like time (named t/time/stamp and increasing); columns are "
        f"{', '.join(header[:10])}. Write the [time] table of the mapping by hand"
    )


def _time_unit(column: str, step: float, magnitude: float) -> tuple[str, str]:
    rates = {u: 1e9 / (step * ns) for u, ns in TIME_UNIT_NS.items()}
    shown = f"median step {step:.6g}"
    words = set(re.split(r"[^a-z]+", column.lower()))
    named = next((TIME_UNIT_WORDS[w] for w in words if w in TIME_UNIT_WORDS), None)
    if named is not None:
        return named, f"the name says {named}; {shown} gives {rates[named]:.4g} Hz"
    lo, hi = RATE_RANGE_HZ
    plausible = [u for u, r in rates.items() if lo <= r <= hi]
    unit = plausible[0] if plausible else "s"
    why = f"{shown}: {rates[unit]:.4g} Hz in {unit}"
    if len(plausible) > 1:
        why += f" (also plausible: {', '.join(plausible[1:])})"
    # Epoch stamps are decisive: 1.7e9 s, 1.7e12 ms, 1.7e15 us, 1.7e18 ns.
    for u, ns in TIME_UNIT_NS.items():
        if 1e9 < magnitude * ns / 1e9 < 1e10 and u in plausible:
            unit, why = u, f"epoch-like stamps ({magnitude:.4g}) and {shown}: {rates[u]:.4g} Hz"
    return unit, why


def _read(path: Path, ros_options: dict[str, Any] | None) -> tuple[RawLog, list[str]]:
    from sysid.readers.dispatch import detect_format, read_log

    lines: list[str] = []
    if detect_format(path) == "csv":
        column, unit, why = guess_time_column(path)
        lines += ["[time]", f"column = {_q(column)}", f"unit = {_q(unit)}  # {why}"]
        return read_log(path, time_column=column, time_unit=unit), lines
    return read_log(path, ros_options=ros_options), lines


def _series(raw: RawLog, cand: Candidate) -> _Series:
    stream = raw.streams[cand.stream]
    values = np.column_stack([stream.fields[f] for f in cand.fields]).astype(float)
    ok = np.isfinite(values).all(axis=1)
    return _Series(stream.t_ns[ok] * 1e-9, values[ok])


def _on(base: _Series, other: _Series) -> tuple[_Series, np.ndarray]:
    """`base` within the overlap and `other` interpolated onto its times."""
    lo, hi = max(base.t_s[0], other.t_s[0]), min(base.t_s[-1], other.t_s[-1])
    keep = (base.t_s >= lo) & (base.t_s <= hi)
    t = base.t_s[keep]
    moved = np.column_stack(
        [np.interp(t, other.t_s, other.values[:, i]) for i in range(other.values.shape[1])]
    )
    return _Series(t, base.values[keep]), moved


# --------------------------------------------------------------------------- checks


def _smooth(values: np.ndarray, rate_hz: float, cutoff_hz: float = LOWPASS_HZ) -> np.ndarray:
    if len(values) < 30 or not cutoff_hz < 0.45 * rate_hz:
        return values
    return sosfiltfilt(butter(2, cutoff_hz / (0.5 * rate_hz), output="sos"), values, axis=0)


def _agreement(reference: np.ndarray, signal: np.ndarray) -> tuple[np.ndarray, float]:
    """Per-axis correlation ``(k,)`` and the factor taking `signal` to `reference` over all
    axes together (both ``(n, k)``, already filtered)."""
    corr = []
    for a, b in zip(reference.T, signal.T, strict=True):
        ok = np.std(a) > 1e-9 and np.std(b) > 1e-9
        corr.append(float(np.corrcoef(a, b)[0, 1]) if ok else np.nan)
    r0, s0 = reference - reference.mean(axis=0), signal - signal.mean(axis=0)
    # The ratio of spreads, signed: least squares would shrink the factor by the noise of the
    # side it regresses on (a gyro's against a differentiated attitude's, say).
    cov = float(np.sum(r0 * s0))
    factor = math.copysign(math.sqrt(np.sum(r0 * r0) / max(np.sum(s0 * s0), 1e-300)), cov)
    return np.asarray(corr), factor


def _mean(corr: np.ndarray) -> float:
    return float(np.nanmean(corr)) if np.isfinite(corr).any() else float("nan")


def _unit(factor: float, units: dict[str, float]) -> str | None:
    """The unit whose ratio is within a factor 1.5 of `factor`, if any."""
    if not factor > 0:
        return None
    best = min(units, key=lambda u: abs(math.log(factor / units[u])))
    return best if abs(math.log(factor / units[best])) < UNIT_MATCH_LOG else None


def _is_unit_norm(values: np.ndarray) -> tuple[bool, float]:
    norms = np.linalg.norm(values, axis=1)
    share = float(np.mean(np.abs(norms - 1.0) < UNIT_NORM_TOLERANCE)) if len(norms) else 0.0
    return share >= UNIT_NORM_FRACTION, float(np.median(norms)) if len(norms) else float("nan")


@dataclass
class _Attitude:
    cand: Candidate
    q_wxyz: _Series  # in the log's own frames, scalar first, after order and sign
    scale: tuple[float, ...]  # per field as written in the mapping
    fields: tuple[str, ...]  # in mapping order
    euler_unit: str = ""
    rates_agreement: float = float("nan")
    rates_corr: np.ndarray | None = None
    rates_factor: float = float("nan")  # gyro raw -> rad/s
    evidence: list[str] = field(default_factory=list)


def _quaternion_hypotheses(cand: Candidate) -> list[tuple[str, tuple[int, ...]]]:
    if cand.kind == "quaternion":
        return [("w x y z as named", (0, 1, 2, 3))]
    return [("scalar first", (0, 1, 2, 3)), ("scalar last", (3, 0, 1, 2))]


def _attitude_options(raw: RawLog, cand: Candidate, rates: _Series | None) -> _Attitude | None:
    """The best reading of one attitude candidate, or None when it is no attitude."""
    series = _series(raw, cand)
    if len(series.t_s) < 10:
        return None
    if cand.kind == "euler":
        return _euler_option(cand, series, rates)
    unit, norm = _is_unit_norm(series.values)
    if not unit:
        return None
    options = []
    for label, order in _quaternion_hypotheses(cand):
        for conj in (False, True):
            q = series.values[:, order] * (np.array([1.0, -1.0, -1.0, -1.0]) if conj else 1.0)
            q = canonical_sign(normalise_quaternions(q))
            text = label + (", conjugated (world -> body)" if conj else "")
            options.append((text, order, conj, _Series(series.t_s, q)))
    scored = []
    for text, order, conj, q in options:
        corr, factor = (np.full(3, np.nan), np.nan)
        if rates is not None:
            base, w = _on(q, rates)
            derived = body_rates_from_quaternions(base.t_s, base.values)
            corr, factor = _agreement(_smooth(derived, base.rate_hz), _smooth(w, base.rate_hz))
        level = np.abs(np.median(q.values[:, 0]))  # the scalar of a level vehicle: near 1
        # Without rates the static test decides: the scalar is the largest component when level.
        scored.append((_mean(corr) if rates is not None else level, text, order, conj, q, corr,
                       factor, level))  # fmt: skip
    score, text, order, conj, q, corr, factor, level = max(scored, key=lambda s: s[0])
    fields = tuple(cand.fields[i] for i in order)
    evidence = [f"unit norm (median {norm:.4f})"]
    if rates is not None:
        alternatives = ", ".join(f"{s[1]} {s[0]:.2f}" for s in scored if s[1] != text)
        evidence.append(f"{text}: d/dt agrees with the body rates (corr {score:.2f}; "
                        f"{alternatives})")  # fmt: skip
    else:
        evidence.append(f"{text}: median |scalar| {level:.2f} (no body rates to check against)")
    scale = (1.0, -1.0, -1.0, -1.0) if conj else (1.0,) * 4
    return _Attitude(cand, q, scale, fields, "", score if rates is not None else np.nan, corr,
                     factor, evidence)  # fmt: skip


def _euler_option(cand: Candidate, series: _Series, rates: _Series | None) -> _Attitude:
    raw_angles = series.values
    peak = float(np.max(np.abs(raw_angles)))
    by_magnitude = "deg" if peak > MAX_RAD else None
    evidence = [f"max |angle| {peak:.3g}" + (" > 2 pi" if by_magnitude else " <= 2 pi")]
    best = None
    if rates is not None:
        for unit in ("rad", "deg"):
            angles = np.unwrap(raw_angles * (DEG if unit == "deg" else 1.0), axis=0)
            base, w = _on(_Series(series.t_s, angles), rates)
            e = euler_rate_matrix(base.values[:, 0], base.values[:, 1])
            # d(angle)/dt = E(roll, pitch) w: compare with the gyro in its raw unit.
            predicted = np.einsum("nij,nj->ni", e, w)
            corr, factor = _agreement(
                _smooth(np.gradient(base.values, base.t_s, axis=0), base.rate_hz),
                _smooth(predicted, base.rate_hz),
            )
            rate_unit = _unit(factor, {"rad/s": 1.0, "deg/s": DEG})
            plausible = rate_unit is not None and (by_magnitude in (None, unit))
            entry = (plausible, _mean(corr), unit, factor, corr)
            best = entry if best is None or entry[:2] > best[:2] else best
    if best is not None and best[0]:
        _, agree, unit, factor, corr = best
        evidence.append(f"d/dt agrees with the body rates in {unit} (corr {agree:.2f}, "
                        f"gyro factor {factor:.4g})")  # fmt: skip
    else:
        unit, agree, factor, corr = by_magnitude or "rad", np.nan, np.nan, None
        if by_magnitude is None:
            evidence.append("small angles and nothing to check against: rad assumed")
    angles = raw_angles * (DEG if unit == "deg" else 1.0)
    from sysid.frames import euler_to_quat

    q = _Series(series.t_s, euler_to_quat(angles))
    return _Attitude(cand, q, (1.0,) * 3, cand.fields, unit, agree, corr, factor, evidence)


def _why_not(option: _Attitude, best: _Attitude) -> str:
    reasons = []
    if option.cand.name_class > best.cand.name_class:
        reasons.append(
            ("named like an estimate", "named like a setpoint")[option.cand.name_class - 1]
        )
    agree = option.rates_agreement
    if option.cand.kind == "euler" and best.cand.kind != "euler":
        reasons.append("Euler angles, and a quaternion is preferred")
    if np.isfinite(agree):
        less = np.isfinite(best.rates_agreement) and agree < best.rates_agreement
        reasons.append(f"d/dt {'agrees less' if less else 'agrees'} with the body rates "
                       f"(corr {agree:.2f})")  # fmt: skip
    return "; ".join(reasons) or "ranked lower"


def choose_attitude(
    raw: RawLog, candidates: list[Candidate], rates: _Series | None
) -> tuple[_Attitude | None, list[str]]:
    """The attitude among the candidates: by name class, then agreement with the body rates.

    Parameters
    ----------
    raw
        The log.
    candidates
        Quaternion and Euler candidates, in log order.
    rates
        The body rates chosen (raw unit, the log's body frame), or None.

    Returns
    -------
    tuple
        The chosen reading (None where no candidate is an attitude) and comment lines naming
        the candidates that lost, and why.
    """
    options = [o for c in candidates if (o := _attitude_options(raw, c, rates)) is not None]
    if not options:
        return None, []

    def rank(o: _Attitude) -> tuple[float, ...]:
        agree = o.rates_agreement if np.isfinite(o.rates_agreement) else -1.0
        return (o.cand.name_class, -(agree >= MIN_AGREEMENT), o.cand.kind == "euler", -agree)

    options.sort(key=rank)
    best = options[0]
    others = [
        f"not {'' if o.cand.stream == 'csv' else o.cand.stream + ' '}{', '.join(o.cand.fields)}: "
        f"{_why_not(o, best)}"
        for o in options[1:]
    ]
    return best, others


def _vertical(
    att: _Attitude | None, accel: _Series | None, accel_factor: float, pos: _Series | None
) -> tuple[bool, bool, list[str]]:
    """Whether the world's z points up, whether the body's does, and the evidence."""
    evidence: list[str] = []
    world_up: bool | None = None
    body_up_acc: bool | None = None
    if accel is not None:
        fz_body = float(np.median(accel.values[:, 2])) * accel_factor
        if abs(fz_body) > 0.5 * GRAVITY_M_S2:
            body_up_acc = fz_body > 0
    if att is not None and accel is not None:
        base, f = _on(att.q_wxyz, accel)
        f_world = np.einsum("nij,nj->ni", quat_to_matrix(base.values), f * accel_factor)
        fz = float(np.median(f_world[:, 2]))
        if 0.5 * GRAVITY_M_S2 < abs(fz) < 1.5 * GRAVITY_M_S2:
            world_up = fz > 0
            evidence.append(f"gravity: specific force rotated to the world has median z "
                            f"{fz:+.2f} m/s^2 ({'up' if world_up else 'down'})")  # fmt: skip
    if world_up is None and pos is not None:
        z = pos.values[:, 2]
        above, below = np.median(z - z.min()), np.median(z.max() - z)
        world_up = bool(above > below)
        evidence.append(f"height: z sits {'near its maximum' if world_up else 'near its minimum'}"
                        f" most of the time (median {np.median(z):+.3g})")  # fmt: skip
    if world_up is None:
        world_up = True
        evidence.append("nothing tells the vertical: z up assumed")
    if att is not None:
        r33 = float(np.median(quat_to_matrix(att.q_wxyz.values)[:, 2, 2]))
        body_up = world_up == (r33 > 0)
        evidence.append(f"body z {'along' if r33 > 0 else 'against'} world z when level "
                        f"(median R33 {r33:+.2f})")  # fmt: skip
        if body_up_acc is not None and body_up_acc != body_up:
            evidence.append("but the specific force says the opposite: check the IMU's frame")
    else:
        body_up = world_up if body_up_acc is None else body_up_acc
        if body_up_acc is not None:
            evidence.append(f"specific force z {'+' if body_up_acc else '-'}g at rest")
    return world_up, body_up, evidence


def _position_unit(
    pos: _Series, att: _Attitude | None, accel: _Series | None, accel_factor: float
) -> tuple[str, str]:
    units = {"m": 1.0, "cm": 0.01, "mm": 0.001}
    if att is not None and accel is not None:
        base, f = _on(pos, accel)
        _, q = _on(base, att.q_wxyz)
        a_world = np.einsum("nij,nj->ni", quat_to_matrix(normalise_quaternions(q)), f)
        rate = base.rate_hz
        smooth_p = _smooth(base.values, rate, ACCEL_LOWPASS_HZ)
        d2p = np.gradient(np.gradient(smooth_p, base.t_s, axis=0), base.t_s, axis=0)
        corr, factor = _agreement(_smooth(a_world * accel_factor, rate, ACCEL_LOWPASS_HZ), d2p)
        unit = _unit(factor, units)
        if unit is not None and _mean(corr) >= MIN_AGREEMENT:
            return unit, (f"d2/dt2 agrees with the specific force at scale {factor:.4g} "
                          f"(corr {_mean(corr):.2f})")  # fmt: skip
    span = float(
        np.max(np.percentile(pos.values, 99, axis=0) - np.percentile(pos.values, 1, axis=0))
    )
    unit = "mm" if span > 100.0 else "m"
    return unit, f"from magnitudes only: span {span:.4g} ({'> 100' if unit == 'mm' else '<= 100'})"


def _velocity(
    vel: _Series, pos: _Series, pos_scale: float, att: _Attitude | None
) -> tuple[str, str, str] | None:
    """Velocity unit, frame and evidence; None where it agrees with no position derivative."""
    base, v = _on(pos, vel)
    rate = base.rate_hz
    dp = _smooth(np.gradient(base.values * pos_scale, base.t_s, axis=0), rate)
    v = _smooth(v, rate)
    units = {"m/s": 1.0, "cm/s": 0.01, "mm/s": 0.001}
    corr, factor = _agreement(dp, v)
    if _mean(corr) >= MIN_AGREEMENT and (unit := _unit(factor, units)):
        return (
            unit,
            "world",
            f"agrees with d(position)/dt at scale {factor:.4g} (corr {_mean(corr):.2f})",
        )
    if att is not None:
        _, q = _on(base, att.q_wxyz)
        dp_body = np.einsum("nji,nj->ni", quat_to_matrix(normalise_quaternions(q)), dp)
        corr, factor = _agreement(dp_body, v)
        if _mean(corr) >= MIN_AGREEMENT and (unit := _unit(factor, units)):
            return unit, "body", (f"agrees with d(position)/dt in the body frame at scale "
                                  f"{factor:.4g} (corr {_mean(corr):.2f})")  # fmt: skip
    return None


def _rates_unit(rates: _Series, att: _Attitude | None) -> tuple[str, tuple[float, ...], str]:
    if (
        att is not None
        and np.isfinite(att.rates_agreement)
        and att.rates_agreement >= MIN_AGREEMENT
    ):
        unit = _unit(att.rates_factor, {"rad/s": 1.0, "deg/s": DEG})
        if unit is not None:
            corr = att.rates_corr if att.rates_corr is not None else np.ones(3)
            scale = tuple(-1.0 if c < -MIN_AGREEMENT else 1.0 for c in corr)
            why = (f"agrees with d(attitude)/dt at scale {att.rates_factor:.4g} (corr "
                   f"{att.rates_agreement:.2f})")  # fmt: skip
            if -1.0 in scale:
                why += "; axes of opposite sign flipped by scale"
            return unit, scale, why
    peak = float(np.max(np.abs(rates.values)))
    unit = "deg/s" if peak > MAX_RAD_S else "rad/s"
    return (
        unit,
        (1.0, 1.0, 1.0),
        f"from magnitudes only: max {peak:.3g} ({'>' if peak > MAX_RAD_S else '<='} 35)",
    )


def _command_range(values: np.ndarray) -> tuple[list[float], str, str]:
    lo, hi = float(np.nanmin(values)), float(np.nanmax(values))
    seen = f"seen {lo:.4g} .. {hi:.4g}"
    if lo >= -0.05 and hi <= 1.05:
        return [0.0, 1.0], "normalised", f"{seen}: normalised 0-1"
    if lo >= 0.0 and 2.5 < hi <= 2200.0:
        return [1000.0, 2000.0], "pwm", f"{seen}: PWM-like (us); check your ESC range"
    if lo >= 0.0 and 2200.0 < hi <= 65535.0:
        return [0.0, 65535.0], "pwm", f"{seen}: Crazyflie-like 0-65535"
    return [lo, hi], "", f"{seen}: no known command scale, the range seen"


def _q(text: str) -> str:
    """A TOML basic string (JSON's escapes are TOML's for these names)."""
    import json

    return json.dumps(text)


def _list(items: tuple[str, ...] | list[str]) -> str:
    return "[" + ", ".join(_q(i) for i in items) + "]"


def _num(values: tuple[float, ...] | list[float]) -> str:
    return "[" + ", ".join(f"{v:g}" if v != int(v) else f"{v:.1f}" for v in values) + "]"


class _Writer:
    """The profile's tables as they are drafted, with the notes and groups found on the way."""

    def __init__(self, multi_stream: bool) -> None:
        self.lines: list[str] = []
        self.notes: list[str] = []
        self.groups: dict[str, tuple[str, ...]] = {}
        self.multi_stream = multi_stream  # only then does a table name its stream

    def table(
        self,
        group: str,
        cand: Candidate | None,
        fields: tuple[str, ...],
        comments: Sequence[str] = (),
        **keys: str,
    ) -> None:
        """One ``[[group]]`` table; `cand` None marks placeholder fields, not a group found."""
        self.lines += [""] + [f"# {c}" for c in comments] + [f"[[{group}]]"]
        if self.multi_stream and cand is not None:
            self.lines.append(f"stream = {_q(cand.stream)}")
        self.lines.append(f"fields = {_list(fields)}")
        self.lines += [f"{key} = {value}" for key, value in keys.items()]
        if cand is not None:
            self.groups[group] = fields


def _pick(
    candidates: list[Candidate], role: str, prefer: set[str] = frozenset()
) -> list[Candidate]:
    """Vector candidates of a role, best first: by name class, preferred tokens, log order."""
    found = [c for c in candidates if c.kind == "vector" and c.role == role]

    def preferred(c: Candidate) -> bool:  # the stream's name counts too: /mavros/imu/data
        return bool((set(c.tokens) | set(re.split(r"[^a-z0-9]+", c.stream.lower()))) & prefer)

    return sorted(found, key=lambda c: (c.name_class, not preferred(c), c.order))


def suggest_mapping(
    path: str | os.PathLike[str], *, ros_options: dict[str, Any] | None = None
) -> Suggestion:
    """Guess a mapping profile for a log from its field names and values.

    Parameters
    ----------
    path
        The log (any format sysid reads).
    ros_options
        Options for bag readers (``ros_distro``, ``msg_dir``), as `read_log` takes them.

    Returns
    -------
    Suggestion
        The profile as TOML text (readable by `load_profile`), every guess with its evidence
        as a comment; where no attitude or position is found, the group is written with
        placeholder fields for the user to fill in, and says so.
    """
    path = Path(path)
    raw, time_lines = _read(path, ros_options)
    candidates: list[Candidate] = []
    for stream in raw.streams.values():
        candidates += field_groups(stream.name, list(stream.fields), len(candidates) * 100)
    out = _Writer(raw.format != "csv")
    rates_c = next(iter(_pick(candidates, "body_rates", {"gyro", "gyr", "imu"})), None)
    rates = _series(raw, rates_c) if rates_c else None
    accel_c = next(iter(_pick(candidates, "specific_force", {"imu", "acc", "accel"})), None)
    accel, accel_unit, accel_why = _specific_force(raw, accel_c, out)
    accel_factor = GRAVITY_M_S2 if accel_unit == "g" else 1.0
    attitude_c = [c for c in candidates if c.kind in ("quaternion", "quaternion_indexed", "euler")]
    att, losers = choose_attitude(raw, attitude_c, rates)
    pos_c = next(iter(_pick(candidates, "position")), None)
    pos = _series(raw, pos_c) if pos_c else None
    header = _header(path, raw.format, _vertical(att, accel, accel_factor, pos), pos_c)
    pos_scale = _position_table(candidates, pos_c, pos, att, accel, accel_factor, out)
    vel_c = next(iter(_pick(candidates, "velocity")), None)
    if vel_c is not None and pos is not None:
        _velocity_table(_series(raw, vel_c), vel_c, pos, pos_scale, att, out)
    _attitude_table(att, losers, out)
    if rates_c is not None and rates is not None:
        unit, scale, why = _rates_unit(rates, att)
        keys = {"unit": f"{_q(unit)}  # {why}"}
        if -1.0 in scale:
            keys["scale"] = _num(scale)
        out.table("body_rates", rates_c, rates_c.fields, **keys)
    if accel is not None and accel_c is not None:
        unit_line = f"{_q(accel_unit)}  # {accel_why}"
        out.table("specific_force", accel_c, accel_c.fields, unit=unit_line)
    _controls(raw, candidates, out)
    _battery(raw, out)
    lines = [*header, "", *time_lines] if time_lines else header
    if out.notes:
        lines += ["", *(f"# NOTE: {n}" for n in out.notes)]
    return Suggestion("\n".join(lines + out.lines) + "\n", out.notes, out.groups)


def _specific_force(
    raw: RawLog, cand: Candidate | None, out: _Writer
) -> tuple[_Series | None, str, str]:
    """The specific force, its unit (g or m/s^2, by its median norm) and why; None where the
    norm is neither (an IMU message whose acceleration is left at zero)."""
    if cand is None:
        return None, "", ""
    accel = _series(raw, cand)
    norm = float(np.median(np.linalg.norm(accel.values, axis=1))) if len(accel.t_s) else 0.0
    unit = _unit(norm, {"g": 1.0, "m/s^2": GRAVITY_M_S2})
    if unit is None:
        out.notes.append(f"specific force {', '.join(cand.fields)} left out: median norm "
                         f"{norm:.3g} is neither 1 g nor 9.81 m/s^2")  # fmt: skip
        return None, "", ""
    return accel, unit, f"median norm {norm:.3g}"


def _header(
    path: Path, fmt: str, vertical: tuple[bool, bool, list[str]], pos_c: Candidate | None
) -> list[str]:
    world_up, body_up, why = vertical
    if world_up and pos_c is not None and pos_c.world == "enu":
        world, world_why = "enu", "the axis names say e n u"
    elif world_up:
        world, world_why = (
            "zup",
            (
                "ENU and z-up-with-x-kept differ by a yaw of 90 degrees that nothing in the data "
                "fixes: zup assumed, as motion capture does; use enu if x is east"
            ),
        )
    else:
        world, world_why = "ned", "z down"
    return [
        f"# Suggested by `sysid inspect {path.name} --suggest-mapping`: a starting point. Check",
        "# every guess (the comments give the evidence), then ingest with --mapping THIS_FILE.",
        f"name = {_q('suggested_' + re.sub(r'[^A-Za-z0-9_]+', '_', path.stem))}",
        f"formats = {_list([fmt])}",
        f"world = {_q(world)}  # {'; '.join(why[:1])}; {world_why}",
        f"body = {_q('flu' if body_up else 'frd')}  # {'; '.join(why[1:])}",
    ]


def _position_table(
    candidates: list[Candidate],
    pos_c: Candidate | None,
    pos: _Series | None,
    att: _Attitude | None,
    accel: _Series | None,
    accel_factor: float,
    out: _Writer,
) -> float:
    """Write the position table (placeholders where none is found); its unit in m."""
    if pos_c is None or pos is None:
        out.notes.append("no position found: fill in the [[position]] fields")
        out.table("position", None, ("FILL_IN_x", "FILL_IN_y", "FILL_IN_z"),
                  ["NO POSITION FOUND: no x y z columns named like a position. Fill these in."],
                  unit=_q("m"))  # fmt: skip
        return 1.0
    unit, why = _position_unit(pos, att, accel, accel_factor)
    others = [", ".join(c.fields) for c in _pick(candidates, "position")[1:]]
    comments = [f"also seen, ranked lower by name: {'; '.join(others)}"] if others else []
    out.table("position", pos_c, pos_c.fields, comments, unit=f"{_q(unit)}  # {why}")
    return {"m": 1.0, "cm": 0.01, "mm": 0.001}[unit]


def _velocity_table(
    vel: _Series,
    vel_c: Candidate,
    pos: _Series,
    pos_scale: float,
    att: _Attitude | None,
    out: _Writer,
) -> None:
    found = _velocity(vel, pos, pos_scale, att)
    if found is None:
        out.notes.append(
            f"velocity {', '.join(vel_c.fields)} left out: it agrees with no derivative of the "
            "position (ingest derives the velocity from the position)"
        )
        return
    unit, frame, why = found
    keys = {"unit": f"{_q(unit)}  # {why}"}
    if frame == "body":
        keys["frame"] = _q("body")
    out.table("velocity", vel_c, vel_c.fields, **keys)


def _attitude_table(att: _Attitude | None, losers: list[str], out: _Writer) -> None:
    if att is None:
        out.notes.append("no attitude found: fill in the [[attitude]] fields")
        out.table("attitude", None, ("FILL_IN_qw", "FILL_IN_qx", "FILL_IN_qy", "FILL_IN_qz"),
                  ["NO ATTITUDE FOUND: no group of 4 columns has unit norm and no roll pitch yaw",
                   "columns were found. Fill in a quaternion (w x y z) or, with euler = true,",
                   "roll pitch yaw with their unit, before ingesting."])  # fmt: skip
        return
    comments = [*att.evidence, *losers]
    keys: dict[str, str] = {}
    if att.cand.kind == "euler":  # the evidence is the unit's
        keys = {"euler": "true", "unit": f"{_q(att.euler_unit)}  # {'; '.join(att.evidence)}"}
        comments = losers
    if any(s != 1.0 for s in att.scale):
        keys["scale"] = _num(att.scale)
    out.table("attitude", att.cand, att.fields, comments, **keys)


def _controls(raw: RawLog, candidates: list[Candidate], out: _Writer) -> None:
    motors = [c for c in candidates if c.kind == "indexed" and set(c.tokens) & MOTOR_TOKENS]
    motors = [c for c in motors if not _is_unit_norm(_series(raw, c).values)[0]]
    motors.sort(key=lambda c: (c.name_class == 2 and "motor" not in c.key.lower(), c.order))
    if not motors:
        out.notes.append("no motor commands found (indexed columns named m/motor/esc/pwm ...): "
                     "map [[controls]] by hand to fit models")  # fmt: skip
        return
    cand = motors[0]
    stream = raw.streams[cand.stream]
    # Unused slots (PX4's actuator_motors has 12, NaN beyond the vehicle's motors) are left out.
    fields = tuple(f for f in cand.fields if np.isfinite(stream.fields[f]).any())[:8]
    values = _series(raw, Candidate(cand.stream, fields, cand.key, "indexed")).values
    if len(fields) < 3 or len(values) == 0:
        out.notes.append(f"commands {cand.key} hold no values: map [[controls]] by hand")
        return
    lo_hi, unit, why = _command_range(values)
    out.table("controls", cand, fields, [f"{len(fields)} motor commands, in the vehicle file's "
              "motor order: check it"], kind=_q("motors"),
              range=f"{_num(lo_hi)}  # {why}", unit=_q(unit or "1"))  # fmt: skip


def _battery(raw: RawLog, out: _Writer) -> None:
    for stream in raw.streams.values():
        for name, values in stream.fields.items():
            tokens = set(re.split(r"[^a-z0-9]+", re.sub(r"([a-z])([A-Z])", r"\1_\2", name).lower()))
            if tokens & BATTERY_TOKENS or name.lower() in BATTERY_TOKENS:
                level = float(np.nanmedian(values)) if np.isfinite(values).any() else float("nan")
                if not level > 0:
                    continue
                unit = "mV" if level > 100.0 else "V"
                cand = Candidate(stream.name, (name,), name, "scalar")
                out.table("extra.vbat", cand, (name,), unit=f"{_q(unit)}  # median {level:.4g}")
                return


def write_suggested_mapping(
    log: str | os.PathLike[str],
    output: str | os.PathLike[str],
    *,
    ros_options: dict[str, Any] | None = None,
) -> Suggestion:
    """Write `suggest_mapping` of `log` to `output` atomically, and return it.

    Parameters
    ----------
    log
        The log to map.
    output
        The TOML file to write.
    ros_options
        Options for bag readers, as `suggest_mapping` takes them.

    Returns
    -------
    Suggestion
        What was written.
    """
    suggestion = suggest_mapping(log, ros_options=ros_options)
    atomic_write_text(output, suggestion.text)
    return suggestion
