"""How much each stretch of a flight tells an identification: an excitation score per axis.

After the excitation metrics of Eschmann et al. 2024 (quadrotor identification from about a
minute of flight): over sliding windows (`WINDOW_S` long, every `STEP_S`), the singular values
and the condition number of the linear-in-parameters regressor of the grey-box's thrust and
moment terms, on commands normalised by their declared range.

The regressor
-------------
Every command is first normalised to a fraction of its declared range (``controls.range``
in the metadata): ``c = (command - lo) / (hi - lo)``, so PWM and normalised logs of one flight
score alike. One column per axis:

- ``motors`` with the vehicle's geometry (``vehicle_params``: motor positions and spins):
  ``u_a = sum_i w_ai f(c_i)``, the per-motor thrust ``f`` (a fraction of full thrust)
  weighted by the rows of the grey-box's moment geometry, ``1`` (thrust), ``-y_i`` (roll),
  ``x_i`` (pitch), ``-spin_i`` (yaw), each row scaled to ``sum_i |w_ai| = 1`` (``u_roll`` is
  then the per-motor thrust change of the roll pattern). ``f`` is the vehicle's nominal
  thrust map (``thrust_coefficients``) normalised by its value at full command, else the
  grey-box's quadratic map ``c^2``. With the map's shape fixed, the grey-box's collective
  thrust and its three moments are each linear in one parameter (map scale times axis gain),
  and ``u_a`` is that parameter's regressor column. The map's shape itself (``c`` against
  ``c^2``) is left out: over a 2 s window the commands stay in a narrow band, where the two
  columns are collinear (a pure roll manoeuvre leaves ``sum_i w_i c_i^2`` exactly
  proportional to ``sum_i w_i c_i``), and every window would look ill-conditioned. Commands
  rather than thrusts would not do either: where thrust goes as ``c^2``, a roll and pitch
  manoeuvre moves the yaw pattern of the commands without any yaw moment.
- ``motors`` without a geometry: ``f(c_i)`` per motor, one axis per motor.
- ``wrench_si`` / ``wrench_normalised``: ``u1 .. u4`` (thrust, roll, pitch, yaw); a column
  without a declared range is normalised by its span over the segment instead.
- ``attitude_thrust``: the thrust ``u1`` and the setpoint's ZYX Euler angles (roll, pitch,
  yaw unwrapped) normalised by their range ``[-pi, pi]``.
- ``none``: no score.

The score
---------
Per window of ``L`` samples, with ``Phi`` the ``(L, p)`` regressor centred on its window mean
(a constant input only sets the operating point, the hover thrust, and tells nothing about
gains), the information matrix is ``G = Phi' Phi / L`` ``(p, p)``. Recorded per window:

- ``singular_values``: of ``Phi / sqrt(L)``, i.e. ``sqrt(eig(G))``, largest first;
- ``condition_number``: the largest over the smallest (None where the smallest is zero);
- ``scores[axis]``: ``s_a = 1 / sqrt((G^-1)_aa)``, the RMS of axis ``a``'s input over the
  window that the other axes' inputs do not explain (the square root of the Schur complement
  of ``G_aa``). The standard error of axis ``a``'s gain in a least-squares fit on the window
  is proportional to ``1 / s_a``: it is low when the axis is not driven and when it only moves
  together with another axis, and it is in units of the command range, whatever the unit.

A window is *excited* on an axis when ``s_a`` reaches that axis's threshold,
``max(EXCITED_FLOOR, EXCITED_FRACTION * best_a)`` with ``best_a`` the segment's best window
on the axis: 0.002 (an RMS of 0.2 % of full thrust) and 0.2. Both numbers are fixed for every
log. The floor sits above the jitter of a steady hover (the simulator's hover scores 1e-4,
PWM quantisation of 1 us in 1000 is 3e-4) and keeps a flight that only hovers, or an axis
that is never driven, unexcited; the fraction keeps a noisy vehicle's hover apart from its
manoeuvres (on the NanoBench Crazyflie flights, real PWM, hover windows score 0.0006-0.003 on
roll, pitch and yaw against 0.007-0.03 in figure eights and circles). Missing samples (NaN)
count as the window mean.

Windows start at the segment's first sample, every `STEP_S`, and the last one ends at or
before its last; a segment shorter than one window is one window. The Gram matrices of all
windows come from cumulative sums, so the cost is a few passes over ``(n, p, p)`` values.

`excited_spans` turns a timeline into the row ranges that `sysid ingest --select excited`
keeps: the union of the windows excited on any axis, runs shorter than `MIN_SELECTED_S`
dropped.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from sysid.frames import quat_to_euler

__all__ = [
    "EXCITED_FLOOR",
    "EXCITED_FRACTION",
    "MIN_SELECTED_S",
    "SELECT_MODES",
    "STEP_S",
    "WINDOW_S",
    "ExcitationTimeline",
    "excitation_timeline",
    "excited_spans",
    "regressor",
]

WINDOW_S = 2.0
STEP_S = 1.0
EXCITED_FLOOR = 0.002  # RMS, fraction of full thrust or of the command range (docstring)
EXCITED_FRACTION = 0.2  # of the segment's best window, per axis
MIN_SELECTED_S = 2.0  # shortest run of excited windows that --select excited keeps
SELECT_MODES = ("all", "excited")
WRENCH_AXES = ("thrust", "roll", "pitch", "yaw")
SETPOINT_COLUMNS = ("qsp_w", "qsp_x", "qsp_y", "qsp_z")
_RIDGE = 1e-12  # added to G's diagonal: a zero-input window scores ~1e-6, not a failure
_DIGITS = 4  # significant digits kept in the metadata


@dataclass(frozen=True)
class ExcitationTimeline:
    """Per-window excitation of one segment.

    Attributes
    ----------
    axes
        Axis names, one per regressor column (``thrust roll pitch yaw``, or ``m1 .. mN``).
    regressor
        What the columns are, in words.
    start_index
        ``(k,)`` first row of each window in the segment.
    window_samples
        Rows per window ``L``.
    t_start_s
        ``(k,)`` time of each window's first row (s, the dataset's ``t``).
    scores
        ``(k, p)`` per-axis score ``s_a`` (fraction of the command range, RMS).
    singular_values
        ``(k, p)`` singular values of the window's centred regressor over ``sqrt(L)``,
        largest first.
    condition_number
        ``(k,)`` largest over smallest singular value (inf where the smallest is zero).
    thresholds
        ``(p,)`` score at and above which a window is excited, per axis.
    window_s, step_s
        Window length and step (s).
    """

    axes: tuple[str, ...]
    regressor: str
    start_index: np.ndarray
    window_samples: int
    t_start_s: np.ndarray
    scores: np.ndarray
    singular_values: np.ndarray
    condition_number: np.ndarray
    thresholds: np.ndarray
    window_s: float = WINDOW_S
    step_s: float = STEP_S

    @property
    def excited(self) -> np.ndarray:
        """``(k, p)`` bool: is the window excited on each axis."""
        return self.scores >= self.thresholds

    def summary(self) -> dict[str, dict[str, Any]]:
        """Per axis: fraction of windows excited, median score, best window (start, score)."""
        out: dict[str, dict[str, Any]] = {}
        excited = self.excited
        for j, axis in enumerate(self.axes):
            s = self.scores[:, j]
            best = int(np.nanargmax(s)) if np.isfinite(s).any() else 0
            out[axis] = {
                "excited_fraction": _round(float(excited[:, j].mean())) if len(s) else 0.0,
                "median_score": _round(float(np.nanmedian(s))) if len(s) else None,
                "best_start_s": _round(float(self.t_start_s[best])) if len(s) else None,
                "best_score": _round(float(s[best])) if len(s) else None,
            }
        return out

    def to_dict(self) -> dict[str, Any]:
        """The compact JSON record kept under ``excitation`` in the metadata."""
        return {
            "method": "eschmann2024-window-regressor",
            "regressor": self.regressor,
            "axes": list(self.axes),
            "window_s": self.window_s,
            "step_s": self.step_s,
            "floor": EXCITED_FLOOR,
            "fraction_of_best": EXCITED_FRACTION,
            "thresholds": {a: _round(v) for a, v in zip(self.axes, self.thresholds, strict=True)},
            "t_start_s": [_round(v) for v in self.t_start_s],
            "scores": {a: [_round(v) for v in self.scores[:, j]] for j, a in enumerate(self.axes)},
            "singular_values": [[_round(v) for v in row] for row in self.singular_values],
            "condition_number": [_round(v) for v in self.condition_number],
            "summary": self.summary(),
        }


def _round(value: float) -> float | None:
    """`value` to `_DIGITS` significant digits; None for NaN and inf (JSON has neither)."""
    v = float(value)
    if not math.isfinite(v):
        return None
    return float(f"{v:.{_DIGITS}g}")


def _ranges(controls: Mapping[str, Any], n_columns: int) -> np.ndarray | None:
    """``(n_columns, 2)`` declared ranges, or None; one ``[lo, hi]`` applies to every column."""
    raw = controls.get("range")
    if not raw:
        return None
    ranges = np.asarray(raw, dtype=float)
    if ranges.shape == (2,):
        ranges = np.tile(ranges, (n_columns, 1))
    return ranges if ranges.shape == (n_columns, 2) else None


def _normalised(values: np.ndarray, ranges: np.ndarray | None) -> np.ndarray:
    """``(n, m)`` commands as fractions of their range; of their span where none is declared."""
    if ranges is None:
        lo, hi = np.nanmin(values, axis=0), np.nanmax(values, axis=0)
    else:
        lo, hi = ranges[:, 0], ranges[:, 1]
    width = np.where(hi - lo > 0, hi - lo, 1.0)
    return (values - lo) / width


def _mixer_rows(vehicle_params: Mapping[str, Any] | None, n_motors: int) -> np.ndarray | None:
    """``(4, N)`` thrust, roll, pitch, yaw weights with ``sum |w| = 1`` per row, or None."""
    if not vehicle_params:
        return None
    try:
        pos = np.asarray(vehicle_params["motor_positions_m"], dtype=float)
        spin = np.asarray(vehicle_params["spin"], dtype=float)
    except (KeyError, TypeError, ValueError):
        return None
    if pos.shape != (n_motors, 3) or spin.shape != (n_motors,):
        return None
    # The grey-box's moment geometry (rows -y, x, -spin), with collective thrust on top.
    rows = np.vstack([np.ones(n_motors), -pos[:, 1], pos[:, 0], -spin])
    scale = np.abs(rows).sum(axis=1, keepdims=True)
    if (scale <= 0).any():
        return None
    return rows / scale


def _thrust_fraction(
    c: np.ndarray, vehicle_params: Mapping[str, Any] | None
) -> tuple[np.ndarray, str]:
    """``(n, N)`` per-motor thrust as a fraction of full thrust, from normalised commands.

    Through the vehicle's nominal thrust map where the metadata has one (its polynomial is in
    the vehicle's command units, so ``c`` is mapped onto the vehicle's command range first),
    else the grey-box's quadratic map ``c^2``.
    """
    params = vehicle_params or {}
    coefficients = params.get("thrust_coefficients") or []
    lo, hi = float(params.get("command_min", 0.0)), float(params.get("command_max", 1.0))
    if coefficients and hi > lo:
        full = float(np.polynomial.polynomial.polyval(hi, coefficients))
        if full > 0:
            thrust = np.polynomial.polynomial.polyval(lo + c * (hi - lo), coefficients)
            return thrust / full, "the vehicle's nominal thrust map"
    return c**2, "quadratic map c^2"


def regressor(
    columns: Mapping[str, np.ndarray],
    controls: Mapping[str, Any],
    vehicle_params: Mapping[str, Any] | None = None,
) -> tuple[np.ndarray, tuple[str, ...], str] | None:
    """The excitation regressor of a segment (module docstring), or None without controls.

    Parameters
    ----------
    columns
        The segment's columns by name, each ``(n,)``: the control columns (and, for
        ``attitude_thrust``, ``qsp_w .. qsp_z``).
    controls
        The ``controls`` metadata record: ``kind``, ``columns``, ``range``.
    vehicle_params
        The ``vehicle_params`` metadata record (``motor_positions_m`` ``(N, 3)`` FRD, ``spin``
        ``(N,)``), or None.

    Returns
    -------
    phi
        ``(n, p)`` regressor, fractions of the command range.
    axes
        ``p`` axis names.
    description
        What the columns are, in words.
    """
    kind = controls.get("kind", "none")
    names = list(controls.get("columns") or [])
    if kind == "none" or not names or any(c not in columns for c in names):
        return None
    raw = np.column_stack([np.asarray(columns[c], dtype=float) for c in names])
    ranges = _ranges(controls, len(names))
    if kind == "motors":
        thrust, how = _thrust_fraction(_normalised(raw, ranges), vehicle_params)
        rows = _mixer_rows(vehicle_params, len(names))
        if rows is None:
            return thrust, tuple(names), f"per-motor thrust fraction ({how}; no vehicle geometry)"
        return thrust @ rows.T, WRENCH_AXES, f"mixer-weighted motor thrust fraction ({how})"
    if kind == "attitude_thrust":
        if any(q not in columns for q in SETPOINT_COLUMNS):
            return None
        thrust = _normalised(raw[:, :1], None if ranges is None else ranges[:1])
        q = np.column_stack([np.asarray(columns[c], dtype=float) for c in SETPOINT_COLUMNS])
        finite = np.isfinite(q).all(axis=1)
        angles = np.full((len(q), 3), np.nan)
        if finite.any():
            angles[finite] = quat_to_euler(q[finite])
            angles[finite, 2] = np.unwrap(angles[finite, 2])
        # An angle's range is [-pi, pi]: a width of 2 pi, as for any other command.
        phi = np.column_stack([thrust[:, 0], angles / (2.0 * np.pi)])
        return phi, WRENCH_AXES, "normalised thrust and setpoint Euler angles"
    return _normalised(raw, ranges), WRENCH_AXES[: len(names)], "normalised u1 .. u4"


def _window_starts(n: int, window: int, step: int) -> np.ndarray:
    if n <= window:
        return np.array([0], dtype=int)
    return np.arange(0, n - window + 1, step, dtype=int)


def _window_grams(phi: np.ndarray, starts: np.ndarray, window: int) -> np.ndarray:
    """``(k, p, p)`` centred Gram matrices ``Phi' Phi / L`` of the windows, by cumulative sums."""
    # Centre on the segment mean first: smaller sums, no cancellation in S2 - S1 S1' / L.
    x = phi - np.nanmean(phi, axis=0)
    x = np.where(np.isfinite(x), x, 0.0)
    zero = np.zeros((1, x.shape[1]))
    s1 = np.concatenate([zero, np.cumsum(x, axis=0)])
    outer = x[:, :, None] * x[:, None, :]
    s2 = np.concatenate([np.zeros((1,) + outer.shape[1:]), np.cumsum(outer, axis=0)])
    ends = starts + window
    w1 = s1[ends] - s1[starts]
    w2 = s2[ends] - s2[starts]
    return (w2 - np.einsum("ki,kj->kij", w1, w1) / window) / window


def excitation_timeline(
    t_s: np.ndarray,
    phi: np.ndarray,
    axes: Sequence[str],
    description: str = "",
    *,
    window_s: float = WINDOW_S,
    step_s: float = STEP_S,
    floor: float = EXCITED_FLOOR,
    fraction: float = EXCITED_FRACTION,
) -> ExcitationTimeline:
    """Per-window singular values, condition number and per-axis scores of a regressor.

    Parameters
    ----------
    t_s
        ``(n,)`` uniform sample times (s).
    phi
        ``(n, p)`` regressor (`regressor`), fractions of the command range.
    axes
        ``p`` axis names.
    description
        What the regressor's columns are.
    window_s, step_s
        Window length and step (s).
    floor, fraction
        The excitation threshold of each axis is ``max(floor, fraction * best window)``.
    """
    t = np.asarray(t_s, dtype=float)
    n = len(t)
    dt = float((t[-1] - t[0]) / (n - 1)) if n > 1 else 1.0
    window = max(2, min(n, int(round(window_s / dt))))
    step = max(1, int(round(step_s / dt)))
    starts = _window_starts(n, window, step)
    gram = _window_grams(np.asarray(phi, dtype=float), starts, window)
    p = gram.shape[1]
    eig = np.clip(np.linalg.eigvalsh(gram)[:, ::-1], 0.0, None)
    sv = np.sqrt(eig)
    with np.errstate(divide="ignore", invalid="ignore"):
        cond = np.where(sv[:, -1] > 0, sv[:, 0] / sv[:, -1], np.inf)
    inv = np.linalg.inv(gram + _RIDGE * np.eye(p))
    scores = 1.0 / np.sqrt(np.einsum("kii->ki", inv))
    thresholds = np.maximum(floor, fraction * np.nanmax(scores, axis=0, initial=0.0))
    return ExcitationTimeline(
        axes=tuple(axes),
        regressor=description,
        start_index=starts,
        window_samples=window,
        t_start_s=t[starts],
        scores=scores,
        singular_values=sv,
        condition_number=cond,
        thresholds=thresholds,
        window_s=window_s,
        step_s=step_s,
    )


def excited_spans(
    timeline: ExcitationTimeline, n_samples: int, dt_s: float, *, min_s: float = MIN_SELECTED_S
) -> list[tuple[int, int]]:
    """Half-open row ranges covered by windows excited on any axis, at least `min_s` long.

    Parameters
    ----------
    timeline
        The segment's timeline.
    n_samples
        Rows of the segment.
    dt_s
        Grid step (s).
    min_s
        Shortest run kept (s); shorter runs are dropped.
    """
    keep = np.zeros(n_samples + 1, dtype=np.int64)
    ends = np.minimum(timeline.start_index + timeline.window_samples, n_samples)
    ends[-1:] = n_samples  # the last window also speaks for the tail shorter than a step
    excited = timeline.excited.any(axis=1)
    np.add.at(keep, timeline.start_index[excited], 1)
    np.add.at(keep, ends[excited], -1)
    mask = np.cumsum(keep[:-1]) > 0
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    min_rows = int(round(min_s / dt_s)) if dt_s > 0 else 0
    return [
        (int(lo), int(hi)) for lo, hi in zip(edges[::2], edges[1::2], strict=True)
        if hi - lo >= max(min_rows, 3)
    ]  # fmt: skip
