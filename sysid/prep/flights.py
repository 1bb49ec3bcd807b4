"""Flights in a segment: when the vehicle rests on the ground and when it flies.

A log may start or end in the air, hold several flights, or fly low passes near the ground.
Two sources say where the vehicle rests:

- the log's own landed state (profile group ``landed``), held from message to message;
- else an estimate from the data: a sample is *at rest* when its collective command is below
  `REST_THRUST_FRACTION` of the way from the rest level up to the hover command (both
  estimated from the log) and its speed is below a stillness threshold. Below half the hover
  command a convex thrust curve through zero gives at most half the hover thrust, so an
  unsupported vehicle would fall at g/2 or more and gain ~2.5 m/s in `REST_MIN_S`: a stretch
  that stays still that long at that thrust is held by the ground. Where the landed state is
  unknown (before its first message, or values that mean nothing), the estimate fills in.

The rest level is the commands' own, not the bottom of the declared range (a PWM log declared
[0, 2000] whose motors stop at 670 rests at a third of its range; issue 22): the still stretch
with the lowest command, where the free-flight thrust line fitted to the samples flown above
it says the vehicle could not hover (`_rest_floor`). A still hover in the air commands what
holds it up, so a flight that starts airborne and never lands keeps the range's bottom and all
its rows. The level found is recorded (``rest_floor_command``, ``rest_floor_raw`` in the
thresholds, and the reason).

A rest shorter than `REST_MIN_S` is no landing. Each rest of at least that length gives a
ground level (median height) and a height noise (robust standard deviation of the height's
sample-to-sample changes); the vehicle is *up* when it is more than
``max(LIFTOFF_HEIGHT_M, NOISE_FACTOR * noise)`` above it: the floor covers the few cm that
landing gear and ground effect move while the motors spin up, the noise term a noisy height
source (barometer, GPS). Between two rests:

- lift-off is the first sample up (with the motors running, for the estimate);
- touch-down is the end of the last stretch up of at least `MIN_AIRBORNE_S` before the next
  rest: a shorter hop after it is a bounce. The last `TOUCHDOWN_MARGIN_S` before touch-down
  go too (smoothed derivatives smear the impact into them).

A low pass near the ground, with the motors at flight thrust, is no rest and so no landing. A
segment with no rest at all is airborne throughout, wherever every motor runs: whatever the
source, a sample with a motor stopped is not flight (the landed flag says where the vehicle
rests, not that it can fly without thrust).
Without controls (kind ``none``) the thrust says nothing: a rest is then a still stretch at the
lowest level held still, and a still hover at the log's lowest height cannot be told from it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from sysid.frames import GRAVITY_M_S2
from sysid.prep import ground
from sysid.prep.align import true_runs

if TYPE_CHECKING:
    from sysid.prep.align import Segment
    from sysid.readers.mapping import LandedState

LIFTOFF_HEIGHT_M = 0.05  # floor of the up threshold: gear and ground-effect travel
NOISE_FACTOR = 5.0  # noise multiples for the up and the stillness thresholds
REST_MIN_S = 0.5  # a rest (and so a landing) lasts at least this long
REST_THRUST_FRACTION = 0.5  # of the hover command: below it, only the ground holds the vehicle
STILL_MIN_M_S = 0.25  # floor of the stillness threshold: 1/10 of a half-g fall over REST_MIN_S
MIN_AIRBORNE_S = 0.5  # a stretch up shorter than this after touch-down is a bounce
TOUCHDOWN_MARGIN_S = 0.1
HOVER_PERCENTILE = 75.0  # of the running collective command: flight, not idle, dominates it
RUNNING_FRACTION = 0.05  # of the command range: below it a motor counts as stopped


@dataclass(frozen=True)
class Flight:
    """One flight of a segment: rows ``[start, end)`` kept, in the segment's rows.

    ``takeoff`` is the row of lift-off (None: already in the air at the segment's start);
    ``touchdown`` the row of touch-down (None: still in the air at its end);
    ``rest_level_z_m`` the height (m, NED) of the ground it rested on, None without a rest.
    """

    start: int
    end: int
    takeoff: int | None
    touchdown: int | None
    rest_level_z_m: float | None = None  # NED height of the rest before it (else after it)


@dataclass
class FlightDetection:
    """The flights of one segment, which source decided and why, and the thresholds used."""

    flights: list[Flight]
    source: str  # "landed_state", "estimate" or "landed_state+estimate"
    reason: str
    thresholds: dict[str, float] = field(default_factory=dict)
    # Ground contacts that ended or split a flight (`sysid.prep.ground`), with what was done.
    contacts: list[dict[str, Any]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        out = {
            "source": self.source,
            "reason": self.reason,
            "thresholds": {k: round(float(v), 6) for k, v in self.thresholds.items()},
        }
        if self.contacts:
            out["contacts"] = [dict(c) for c in self.contacts]
        return out


def landed_on_grid(landed: LandedState, grid_ns: np.ndarray) -> np.ndarray:
    """The logged landed state on a grid: 1 on the ground, 0 in the air, NaN unknown.

    Held from each message with a meaning to the next (zero-order hold): PX4 and ArduPilot
    publish it when it changes. Before the first such message the state is unknown.

    Parameters
    ----------
    landed
        The log's landed messages (`sysid.readers.mapping.LandedState`).
    grid_ns
        ``(n,)`` int64 grid times (ns, the log's clock).
    """
    ground = np.isin(landed.values, landed.ground_values)
    if landed.air_values is None:
        air = ~ground
    else:
        air = np.isin(landed.values, landed.air_values) & ~ground
    known = ground | air
    t_k, state = landed.t_ns[known], np.where(ground[known], 1.0, 0.0)
    idx = np.searchsorted(t_k, grid_ns, side="right") - 1
    out = np.full(len(grid_ns), np.nan)
    have = idx >= 0
    out[have] = state[idx[have]]
    return out


def _column(frame: Segment | pd.DataFrame, name: str) -> np.ndarray:
    return np.asarray(frame[name], dtype=float)


def _has(frame: Segment | pd.DataFrame, name: str) -> bool:
    return name in frame.columns if isinstance(frame, pd.DataFrame) else name in frame


def _noise_std(values: np.ndarray) -> float:
    """Robust white-noise standard deviation from sample-to-sample changes (MAD / sqrt 2)."""
    steps = np.diff(values)
    if len(steps) < 2:
        return 0.0
    mad = float(np.median(np.abs(steps - np.median(steps))))
    return 1.4826 * mad / np.sqrt(2.0)


def collective_command(frame: Segment | pd.DataFrame, controls: Mapping[str, Any]) -> np.ndarray:
    """``(n,)`` collective command, 0 at the bottom of its range; NaN without controls.

    Motors: the mean of the commands normalised by their range (the data's span without one);
    thrust kinds: ``u1`` normalised likewise.

    Parameters
    ----------
    frame
        The segment or a DataFrame with ``t`` and the control columns.
    controls
        The controls' metadata (``kind``, ``columns``, ``range``).
    """
    kind = controls.get("kind", "none")
    if kind == "none":
        return np.full(len(_column(frame, "t")), np.nan)
    columns = list(controls["columns"]) if kind == "motors" else ["u1"]
    u = np.column_stack([_column(frame, c) for c in columns])
    # The range in use where ingest estimated one (commands outside the declared range).
    ranges = controls.get("range_in_use") or controls.get("range")
    if ranges:
        r = np.asarray(ranges, dtype=float).reshape(-1, 2)[: len(columns)]
        lo, hi = r[:, 0], r[:, 1]
    else:
        lo, hi = np.nanmin(u, axis=0), np.nanmax(u, axis=0)
    span = np.where(hi > lo, hi - lo, 1.0)
    return np.mean((u - lo) / span, axis=1)


def _speed(frame: Segment | pd.DataFrame, t: np.ndarray) -> np.ndarray:
    """``(n, k)`` velocity components: the logged ones, else differences of position."""
    if all(_has(frame, c) for c in ("vx", "vy", "vz")):
        return np.column_stack([_column(frame, c) for c in ("vx", "vy", "vz")])
    names = [c for c in ("x", "y", "z") if _has(frame, c)]
    p = np.column_stack([_column(frame, c) for c in names])
    return np.gradient(p, t, axis=0) if len(t) > 2 else np.zeros_like(p)


def _estimated_rest(
    frame: Segment | pd.DataFrame, controls: Mapping[str, Any], running: np.ndarray
) -> tuple[np.ndarray, dict[str, float], str]:
    """Per sample: at rest by the data; the thresholds; what the thrust test used."""
    t = _column(frame, "t")
    c = collective_command(frame, controls)
    thresholds: dict[str, float] = {}
    v = _speed(frame, t)
    speed = np.linalg.norm(v, axis=1)
    if np.isfinite(c).any() and running.any():
        floor = _rest_floor(frame, controls, c, v, running)
        flying = running & np.isfinite(c)
        if floor is not None:
            level, raw = floor
            thresholds["rest_floor_command"] = level
            thresholds["rest_floor_raw"] = raw
            # Hover from the commands above the rest level: not the ground time's.
            flying &= c > level + RUNNING_FRACTION * (1.0 - level)
        else:
            level = 0.0  # the bottom of the command range
        hover = float(np.percentile(c[flying if flying.any() else running], HOVER_PERCENTILE))
        rest_command = level + REST_THRUST_FRACTION * (hover - level)
        low_thrust = c < rest_command
        thresholds["hover_command"] = hover
        thresholds["rest_command"] = rest_command
        if floor is not None:
            how = (
                f"collective command below {REST_THRUST_FRACTION:g} of the way from the rest "
                f"level found in the data ({level:.3g}, raw {floor[1]:.4g}) to hover ({hover:.3g})"
            )
        else:
            how = f"collective command below {REST_THRUST_FRACTION:g} x hover ({hover:.3g})"
    elif np.isfinite(c).any():
        low_thrust = np.ones(len(t), dtype=bool)  # the motors never run
        how = "motors never running"
    else:
        low_thrust = np.ones(len(t), dtype=bool)
        how = "no controls: stillness alone"
    quiet = low_thrust if low_thrust.sum() > 2 else np.ones(len(t), dtype=bool)
    noise = max((_noise_std(v[quiet, k]) for k in range(v.shape[1])), default=0.0)
    still_m_s = max(NOISE_FACTOR * noise, STILL_MIN_M_S)
    thresholds["still_m_s"] = still_m_s
    return low_thrust & (speed < still_m_s), thresholds, how


def _rest_floor(
    frame: Segment | pd.DataFrame,
    controls: Mapping[str, Any],
    c: np.ndarray,
    v: np.ndarray,
    running: np.ndarray,
) -> tuple[float, float] | None:
    """The commands' own rest level, whatever the declared range: ``(collective, raw)``.

    The candidate is the still stretch of at least `REST_MIN_S` with the lowest median
    collective command. It is a rest on the ground only if the vehicle could not hover
    there: the free-flight thrust line (`sysid.prep.ground.thrust_fit`), fitted to the samples
    clearly above the stretch's height, predicts at its command a fall that would leave the
    stillness threshold within `REST_MIN_S` and that stands out of the fit's noise. A still
    hover in the air (a flight that starts airborne and never lands) commands what holds it
    up, so it is no rest level. None where no stretch qualifies: the range's bottom is used.
    """
    t, z = _column(frame, "t"), _column(frame, "z")
    n = len(t)
    dt = float((t[-1] - t[0]) / max(n - 1, 1)) or 1.0
    min_rows = max(2, int(round(REST_MIN_S / dt)))
    speed = np.linalg.norm(v, axis=1)
    # Stillness from the whole segment's noise: the quiet samples are not known yet.
    noise = max((_noise_std(v[:, k]) for k in range(v.shape[1])), default=0.0)
    still_m_s = max(NOISE_FACTOR * noise, STILL_MIN_M_S)
    runs = [(a, b) for a, b in true_runs((speed < still_m_s) & np.isfinite(c)) if b - a >= min_rows]
    if not runs:
        return None
    a, b = min(runs, key=lambda r: float(np.median(c[r[0] : r[1]])))
    level = float(np.median(c[a:b]))
    level_z = float(np.median(z[a:b]))
    up = (level_z - z > max(LIFTOFF_HEIGHT_M, NOISE_FACTOR * _noise_std(z[a:b]))) & running
    up &= np.isfinite(c)
    if up.sum() < min_rows:
        return None  # nothing flown above it to compare with
    vz = _column(frame, "vz") if _has(frame, "vz") else np.gradient(z, t)
    accel = ground.vertical_accel(t, vz)
    coef, _, spread = ground.thrust_fit(accel[up], c[up], _tilt_cos(frame)[up])
    if coef is None:
        return None
    fall_m_s2 = GRAVITY_M_S2 - (coef[0] + coef[1] * level)  # NED: positive is down
    if fall_m_s2 * REST_MIN_S <= still_m_s or fall_m_s2 <= NOISE_FACTOR * spread:
        return None
    columns = list(controls["columns"]) if controls.get("kind") == "motors" else ["u1"]
    raw = np.mean([_column(frame, col)[a:b] for col in columns], axis=0)
    return level, float(np.median(raw))


@dataclass(frozen=True)
class _Rest:
    start: int
    end: int
    level_z_m: float  # NED: larger is lower
    up_m: float  # height above the level that counts as up


def _rests(z: np.ndarray, rest: np.ndarray, min_rows: int, *, lowest_only: bool) -> list[_Rest]:
    out = []
    for a, b in true_runs(rest):
        if b - a < min_rows:
            continue
        level = float(np.median(z[a:b]))
        out.append(_Rest(a, b, level, max(LIFTOFF_HEIGHT_M, NOISE_FACTOR * _noise_std(z[a:b]))))
    if lowest_only and out:
        # Without thrust, only the lowest still level is taken for the ground.
        lowest = max(r.level_z_m for r in out)
        out = [r for r in out if r.level_z_m >= lowest - r.up_m]
    return out


def _touchdown(
    z: np.ndarray, rest: _Rest, lo: int, min_rows: int, running: np.ndarray
) -> int | None:
    """Row of touch-down before `rest`: the end of the last stretch up with every motor
    running, of `min_rows` or more, in ``[lo, rest.end)`` (later, shorter hops are bounces;
    a fall with the motors cut is not flight); None if there is none."""
    up = ((rest.level_z_m - z[lo : rest.end]) > rest.up_m) & running[lo : rest.end]
    long_runs = [(a, b) for a, b in true_runs(up) if b - a >= min_rows]
    return lo + long_runs[-1][1] if long_runs else None


def detect_flights(
    frame: Segment | pd.DataFrame,
    controls: Mapping[str, Any],
    *,
    on_ground: np.ndarray | None = None,
    landed_stream: str = "",
) -> FlightDetection:
    """Split one segment into flights (module docstring for the rule).

    Parameters
    ----------
    frame
        The segment: ``t`` (s), ``z`` (m, NED), ``vx vy vz`` (m/s, NED; else differences of
        position) and the control columns.
    controls
        The controls' metadata (``kind``, ``columns``, ``range``).
    on_ground
        ``(n,)`` the log's landed state on the segment's rows (1 on the ground, 0 in the
        air, NaN unknown; `landed_on_grid`), or None where the log has none.
    landed_stream
        Where the landed state came from, for the reason.

    Returns
    -------
    FlightDetection
        Flights in order, the deciding source and why, and the thresholds used.
    """
    t, z = _column(frame, "t"), _column(frame, "z")
    n = len(t)
    dt = float((t[-1] - t[0]) / max(n - 1, 1)) or 1.0
    rest_rows = max(2, int(round(REST_MIN_S / dt)))
    airborne_rows = max(1, int(round(MIN_AIRBORNE_S / dt)))
    margin_rows = int(round(TOUCHDOWN_MARGIN_S / dt))
    # A multirotor flies only with every motor turning: one motor stopped means on the ground.
    running = motors_running(frame, controls, every=True)
    estimated, thresholds, how = _estimated_rest(frame, controls, running)
    known = np.isfinite(on_ground) if on_ground is not None else np.zeros(n, dtype=bool)
    if known.any():
        rest = np.where(known, np.nan_to_num(on_ground) > 0.5, estimated)
        source = "landed_state" if known.all() else "landed_state+estimate"
        reason = f"the log's landed state ({landed_stream})"
        if not known.all():
            reason += f"; unknown in {int((~known).sum())} of {n} samples, estimated there ({how})"
    else:
        rest, source = estimated, "estimate"
        reason = "no landed state in the log; estimated from the data: rest = " + how
        reason += f" and speed below {thresholds['still_m_s']:.3g} m/s"
    # The flag says where the vehicle rests; flying also needs thrust, whatever the source.
    gate = running
    rests = _rests(z, rest, rest_rows, lowest_only=controls.get("kind", "none") == "none")
    if rests:
        thresholds["up_m"] = min(r.up_m for r in rests)
    flights = _flights(z, rests, gate, running, n, (airborne_rows, margin_rows))
    if not rests:
        reason += "; no rest phase: airborne " + (
            "throughout" if gate.all() else "wherever the motors run"
        )
    flights, contacts = _without_contacts(frame, controls, flights)
    return FlightDetection(flights, source, reason, thresholds, contacts)


def _without_contacts(
    frame: Segment | pd.DataFrame, controls: Mapping[str, Any], flights: list[Flight]
) -> tuple[list[Flight], list[dict[str, Any]]]:
    """The flights ended or split before their ground contacts (`sysid.prep.ground`)."""
    checked = [f for f in flights if f.rest_level_z_m is not None]
    if not checked:
        return flights, []
    t, z = _column(frame, "t"), _column(frame, "z")
    vz = _column(frame, "vz") if _has(frame, "vz") else np.gradient(z, t)
    accel = ground.vertical_accel(t, vz)
    collective = collective_command(frame, controls)
    tilt = _tilt_cos(frame)
    out, contacts = [], []
    for flight in flights:
        if flight.rest_level_z_m is None:
            out.append(flight)
            continue
        rows = slice(flight.start, flight.end)
        if np.isfinite(collective[rows]).all():
            residual, spread = ground.thrust_residual(accel[rows], collective[rows], tilt[rows])
        else:  # no commands: the acceleration's own spread
            residual = accel[rows] - np.median(accel[rows])
            spread = ground.robust_std(residual)
        height = flight.rest_level_z_m - z
        found = ground.find_contacts(t[rows], height[rows], accel[rows], residual, spread)
        if not found:
            out.append(flight)
            continue
        found = [replace(c, start=c.start + flight.start, end=c.end + flight.start) for c in found]
        parts = ground.flight_parts(flight.start, flight.end, found, t, height)
        action = "split" if len(parts) > 1 else "ended" if parts else "dropped"
        contacts += [{**c.to_dict(), "action": action} for c in found]
        for k, (a, b) in enumerate(parts):
            takeoff = flight.takeoff if k == 0 else None
            touchdown = found[k].start if k < len(found) else flight.touchdown
            out.append(Flight(a, b, takeoff, touchdown, flight.rest_level_z_m))
    return out, contacts


def _tilt_cos(frame: Segment | pd.DataFrame) -> np.ndarray:
    """``cos(roll) cos(pitch)``: how much of the thrust points along the world's z axis."""
    if _has(frame, "roll") and _has(frame, "pitch"):
        return np.cos(_column(frame, "roll")) * np.cos(_column(frame, "pitch"))
    if all(_has(frame, c) for c in ("qx", "qy")):
        qx, qy = _column(frame, "qx"), _column(frame, "qy")
        return 1.0 - 2.0 * (qx**2 + qy**2)  # R[2, 2] of a unit quaternion
    return np.ones(len(_column(frame, "t")))


def _flights(
    z: np.ndarray,
    rests: list[_Rest],
    gate: np.ndarray,
    running: np.ndarray,
    n: int,
    rows: tuple[int, int],
) -> list[Flight]:
    """Flights between consecutive rests (and before the first, after the last).

    ``rows`` is the shortest stretch up that is a flight and the touch-down margin, in rows.
    """
    airborne_rows, margin_rows = rows
    if not rests:
        idx = np.flatnonzero(gate)
        return [Flight(int(idx[0]), int(idx[-1]) + 1, None, None)] if len(idx) else []
    flights = []
    bounds: list[tuple[_Rest | None, _Rest | None]] = [(None, rests[0])]
    bounds += list(zip(rests[:-1], rests[1:], strict=True)) + [(rests[-1], None)]
    for before, after in bounds:
        if before is None:
            if after.start == 0:
                continue
            takeoff = None
            start = int(np.argmax(gate[: after.start])) if gate[: after.start].any() else None
        else:
            limit = after.end if after is not None else n
            up = ((before.level_z_m - z[before.start : limit]) > before.up_m) & gate[
                before.start : limit
            ]
            start = before.start + int(np.argmax(up)) if up.any() else None
            takeoff = start
        if start is None:
            continue
        level = (before or after).level_z_m
        if after is None:
            flights.append(Flight(start, n, takeoff, None, level))
            continue
        touchdown = _touchdown(z, after, start, airborne_rows, running)
        if touchdown is None:
            continue  # only a hop shorter than MIN_AIRBORNE_S
        end = max(start + 1, touchdown - margin_rows)
        flights.append(Flight(start, end, takeoff, touchdown, level))
    return flights


def motors_running(
    frame: Segment | pd.DataFrame, controls: Mapping[str, Any], *, every: bool = False
) -> np.ndarray:
    """Per sample: do the controls ask for thrust? True throughout for a log without controls.

    Parameters
    ----------
    frame
        The segment or a DataFrame with the control columns.
    controls
        The controls' metadata (``kind``, ``columns``, ``range``).
    every
        For motor commands: every motor must run (else any one).
    """
    kind = controls.get("kind", "none")
    n = len(_column(frame, "t"))
    if kind == "none":
        return np.ones(n, dtype=bool)
    if kind == "motors":
        u = np.column_stack([_column(frame, c) for c in controls["columns"]])
        ranges = controls.get("range_in_use") or controls.get("range")
        if ranges:
            r = np.asarray(ranges, dtype=float).reshape(-1, 2)
            lo, hi = r[:, 0], r[:, 1]
        else:
            lo, hi = np.nanmin(u, axis=0), np.nanmax(u, axis=0)
        running = u > lo + RUNNING_FRACTION * (hi - lo)
        return running.all(axis=1) if every else running.any(axis=1)
    thrust = _column(frame, "u1")
    return thrust > (RUNNING_FRACTION if kind != "wrench_si" else 0.0)
