"""Sample-level screening of one mapped signal: the time window, invalid samples, repairs.

A real log's defects are mostly a few samples: one or two setpoint quaternions of norm 0.985
as a controller switches off, a NaN, a time stamp written twice. Such samples become a gap of
their signal (alignment interpolates over it, or splits the log at a long one) or, for a
quaternion slightly off unit, are normalised; either way a `Repair` says which signal, how many
samples and when. Where more than `MAX_INVALID_FRACTION` of a signal's samples are invalid, the
mapping is wrong (field order, a stream that is not an attitude, an unsorted log) and ingest
refuses it, as before. ARCHITECTURE.md ("The dataset metadata") lists the ``repairs`` key.

The rules, applied to the samples inside ``--start``/``--end`` only (a defect outside the
window is never seen):

- time: a sample whose stamp is not later than every stamp before it repeats or goes back;
  it is dropped (the first of two equal stamps is kept).
- NaN or inf in any field of a sample: dropped. In a CSV a row empty in every field of the
  signal is the merged layout (the sensor did not report then), not a defect: dropped silently.
  A message of another format that is NaN in every field is reported but does not count
  towards the error threshold (the stream said "no value", not a wrong one).
- quaternion: a norm within `QUATERNION_INPUT_TOLERANCE` of 1 is float storage, normalised
  silently; within `QUATERNION_REPAIR_TOLERANCE` it is normalised and reported; beyond, the
  sample is dropped.
- constant: a vector signal of `CONSTANT_MIN_COLUMNS` or more components whose every component
  is exactly constant over the window (zero spread: an IMU's linear acceleration left at 0) is
  flagged (`is_constant`) and left out by the mapping. Only exactly constant: a yaw held at 0
  is constant up to noise in a real log, exactly so only in a noiseless simulation, and a
  scalar (a battery voltage on a bench supply) may legitimately never change.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sysid.errors import IngestError

__all__ = [
    "CONSTANT_MIN_COLUMNS",
    "MAX_INVALID_FRACTION",
    "QUATERNION_INPUT_TOLERANCE",
    "QUATERNION_REPAIR_TOLERANCE",
    "Repair",
    "Screened",
    "is_constant",
    "repair_warnings",
    "screen_samples",
]

QUATERNION_INPUT_TOLERANCE = 1e-3  # float32 storage keeps norms within ~1e-7
# A controller switching off leaves norms of 0.985; a wrong field order or a stream that is not
# an attitude gives norms far from 1 (13.19 for (5, 6, 7, 8)), in most samples.
QUATERNION_REPAIR_TOLERANCE = 0.05
# A few junk samples are a small fraction of any flight; a wrong mapping or an unsorted log
# spoils most of them. Past 10 %, interpolating over the gaps would invent a tenth of the signal.
MAX_INVALID_FRACTION = 0.10
CONSTANT_MIN_COLUMNS = 3
# Samples kept beyond --start/--end, so that the grid's edges still interpolate (and clock
# offsets of --align-clocks can shift a stream); defects in this margin are dropped unreported.
WINDOW_MARGIN_S = 1.0
MAX_LISTED_TIMES = 10


@dataclass(frozen=True)
class Repair:
    """What was done to invalid samples of one signal.

    Attributes
    ----------
    signal
        The signal group (``attitude``, ``controls``, ...).
    stream
        The log stream (topic, ULog message, ``csv``).
    fields
        The stream fields of the signal.
    problem
        ``time repeats``, ``time goes backwards``, ``NaN or inf``, ``NaN in every field``,
        ``quaternion norm off by less than 0.05`` or ``quaternion not unit``.
    action
        ``normalised`` or ``dropped`` (the samples become a gap of the signal).
    samples, of
        How many samples, of how many inside the time window.
    times_s
        The first `MAX_LISTED_TIMES` of their times, s since the log's start.
    first_s, last_s
        Time of the first and the last of them, s since the log's start.
    """

    signal: str
    stream: str
    fields: tuple[str, ...]
    problem: str
    action: str
    samples: int
    of: int
    times_s: tuple[float, ...]
    first_s: float
    last_s: float

    def to_dict(self) -> dict[str, object]:
        """The JSON record kept in the metadata's ``repairs`` list."""
        return {
            "signal": self.signal,
            "stream": self.stream,
            "fields": list(self.fields),
            "problem": self.problem,
            "action": self.action,
            "samples": self.samples,
            "of": self.of,
            "times_s": list(self.times_s),
            "first_s": self.first_s,
            "last_s": self.last_s,
        }


@dataclass
class Screened:
    """A signal's samples after screening: times ``(n,)`` int64 ns, values ``(n, k)``."""

    t_ns: np.ndarray
    values: np.ndarray
    repairs: list[Repair]


def _window(t_ns: np.ndarray, window_ns: tuple[int | None, int | None]) -> np.ndarray | None:
    """Samples inside the window widened by the margin; None when there is no window."""
    lo, hi = window_ns
    if lo is None and hi is None:
        return None
    margin = int(WINDOW_MARGIN_S * 1e9)
    keep = np.ones(len(t_ns), dtype=bool)
    if lo is not None:
        keep &= t_ns >= lo - margin
    if hi is not None:
        keep &= t_ns <= hi + margin
    return keep


def _inside(t_ns: np.ndarray, window_ns: tuple[int | None, int | None]) -> np.ndarray | None:
    """Samples strictly inside ``--start``/``--end``; None when there is no window."""
    lo, hi = window_ns
    if lo is None and hi is None:
        return None
    inside = np.ones(len(t_ns), dtype=bool)
    if lo is not None:
        inside &= t_ns >= lo
    if hi is not None:
        inside &= t_ns <= hi
    return inside


def screen_samples(
    t_ns: np.ndarray,
    values: np.ndarray,
    *,
    where: str,
    signal: str,
    stream: str,
    fields: tuple[str, ...],
    quaternion: bool,
    csv_layout: bool,
    origin_ns: int,
    window_ns: tuple[int | None, int | None] = (None, None),
) -> Screened:
    """Cut one signal to the time window, drop or repair its invalid samples, say what was done.

    Parameters
    ----------
    t_ns
        ``(n,)`` int64 sample times, ns, as the stream holds them (not necessarily sorted).
    values
        ``(n, k)`` float samples of the signal's fields; never modified.
    where
        How errors name the signal (``"log.csv: column(s) qw, qx, qy, qz"``).
    signal, stream, fields
        The signal group, its stream and its fields, for the `Repair` records.
    quaternion
        The fields are a quaternion ``(w, x, y, z)``: check and normalise the norms.
    csv_layout
        Rows empty in every field are a merged CSV's layout, not defects.
    origin_ns
        The log's time origin (``t = 0``), ns.
    window_ns
        ``(start, end)`` of ``--start``/``--end`` in ns (None: open); checks see only this.

    Returns
    -------
    Screened
        The kept samples (normalised quaternions where `quaternion`) and the repairs.

    Raises
    ------
    IngestError
        When more than `MAX_INVALID_FRACTION` of the window's samples are invalid.
    """
    rows = np.arange(len(t_ns))
    keep_window = _window(t_ns, window_ns)
    if keep_window is not None:
        rows, t_ns, values = rows[keep_window], t_ns[keep_window], values[keep_window]
    finite = np.isfinite(values)
    bad = np.zeros(len(t_ns), dtype=bool)
    problems: list[tuple[str, str, np.ndarray, bool]] = []  # problem, action, mask, counts
    if not finite.all():  # row by row only then: numpy reduces rows of 3 values slowly
        row_ok = finite.all(axis=1)
        empty = np.isnan(values).all(axis=1)
        if csv_layout:
            silent = empty
        else:
            silent = np.zeros(len(t_ns), dtype=bool)
            problems.append(("NaN in every field", "dropped", empty, False))
        problems.append(("NaN or inf", "dropped", ~row_ok & ~empty, True))
        bad |= ~row_ok
        if silent.any():  # not part of the signal: drop before the time checks see them
            keep = ~silent
            rows, t_ns, values, bad = rows[keep], t_ns[keep], values[keep], bad[keep]
            problems = [(p, a, m[keep], c) for p, a, m, c in problems]
    if len(t_ns) > 1:
        latest = np.maximum.accumulate(t_ns)
        late = np.zeros(len(t_ns), dtype=bool)
        late[1:] = t_ns[1:] <= latest[:-1]
        if late.any():
            repeat = np.zeros(len(t_ns), dtype=bool)
            repeat[1:] = t_ns[1:] == latest[:-1]
            problems.append(("time repeats", "dropped", repeat & ~bad, True))
            problems.append(("time goes backwards", "dropped", late & ~repeat & ~bad, True))
            bad |= late
    as_read = values  # the refusal quotes the norms as read
    if quaternion:
        values, bad = _screen_quaternions(values, bad, problems)
    inside = _inside(t_ns, window_ns)
    n_inside = len(t_ns) if inside is None else int(inside.sum())
    counted = sum(
        int(m.sum() if inside is None else (m & inside).sum()) for _, _, m, c in problems if c
    )
    if n_inside and counted > MAX_INVALID_FRACTION * n_inside:
        raise IngestError(
            _refusal(where, fields, problems, rows, t_ns, as_read, inside, n_inside, origin_ns)
        )
    repairs = []
    for problem, action, mask, _ in problems:
        shown = mask if inside is None else mask & inside
        if shown.any():
            times = (t_ns[shown] - origin_ns) * 1e-9
            repairs.append(
                Repair(signal, stream, fields, problem, action, int(shown.sum()), n_inside,
                       tuple(round(float(x), 4) for x in times[:MAX_LISTED_TIMES]),
                       round(float(times[0]), 4), round(float(times[-1]), 4))
            )  # fmt: skip
    if bad.any():
        t_ns, values = t_ns[~bad], values[~bad]
    return Screened(t_ns, values, repairs)


def _screen_quaternions(
    q: np.ndarray, bad: np.ndarray, problems: list[tuple[str, str, np.ndarray, bool]]
) -> tuple[np.ndarray, np.ndarray]:
    """Normalise ``(n, 4)`` quaternions near unit, mark the others bad; a new array."""
    norms = np.sqrt(np.einsum("ij,ij->i", q, q))
    off = np.abs(norms - 1.0)
    off = np.where(bad, 0.0, off)  # NaN rows and late stamps are reported once, as such
    far = off >= QUATERNION_REPAIR_TOLERANCE  # NaN-free: bad rows were zeroed above
    near = (off > QUATERNION_INPUT_TOLERANCE) & ~far
    problems.append(
        (f"quaternion norm off by less than {QUATERNION_REPAIR_TOLERANCE}", "normalised", near,
         False)
    )  # fmt: skip
    problems.append(("quaternion not unit", "dropped", far, True))
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = q / norms[:, None]
    return unit, bad | far


def _refusal(
    where: str,
    fields: tuple[str, ...],
    problems: list[tuple[str, str, np.ndarray, bool]],
    rows: np.ndarray,
    t_ns: np.ndarray,
    values: np.ndarray,
    inside: np.ndarray | None,
    n_inside: int,
    origin_ns: int,
) -> str:
    """The error for a signal with too many invalid samples, naming its commonest problem."""
    counts = [
        (int(m.sum() if inside is None else (m & inside).sum()), p, m)
        for p, _, m, c in problems
        if c
    ]
    n, problem, mask = max(counts, key=lambda item: item[0])
    if inside is not None:
        mask = mask & inside
    i = int(np.argmax(mask))
    row = int(rows[i])
    limit = f"more than {MAX_INVALID_FRACTION:.0%} of the samples are invalid"
    if problem.startswith("quaternion"):
        norm = float(np.linalg.norm(values[i]))
        return (
            f"{where}: quaternion is not unit at sample {row} (norm {norm:.4g}) in {n} of "
            f"{n_inside} samples ({limit}); check the field order (w x y z) and that the stream "
            "really holds an attitude"
        )
    if problem == "NaN or inf":
        bad = [f for f, v in zip(fields, values[i], strict=True) if not np.isfinite(v)]
        return (
            f"{where}: {', '.join(bad)} empty or NaN at sample {row} "
            f"(t={(t_ns[i] - origin_ns) * 1e-9:.3f} s) while the other fields are set, in {n} "
            f"of {n_inside} samples ({limit}; inf counts too); fill or drop those rows"
        )
    before = int(t_ns[:i].max()) if i else int(t_ns[0])
    return (
        f"{where}: {problem} at sample {row} ({t_ns[i] * 1e-9:.6f} s after "
        f"{before * 1e-9:.6f} s) in {n} of {n_inside} samples ({limit}); sort the log by time "
        "or drop the duplicated samples"
    )


def is_constant(values: np.ndarray) -> bool:
    """Is a vector signal of `CONSTANT_MIN_COLUMNS`+ components exactly constant?

    Parameters
    ----------
    values
        ``(n, k)`` samples, finite.

    Returns
    -------
    bool
        True when ``k >= CONSTANT_MIN_COLUMNS``, ``n >= 2`` and every column has zero spread.
    """
    if values.ndim != 2 or values.shape[1] < CONSTANT_MIN_COLUMNS or len(values) < 2:
        return False
    # Column by column, stopping at the first that moves (the common case: at once).
    return all(column.min() == column.max() for column in values.T)


def repair_warnings(repairs: list[Repair]) -> list[str]:
    """One summary line per problem, stream and set of times, naming every signal it hit.

    A CSV's time column is shared: one repeated stamp hits every signal of the file.
    """
    merged: dict[tuple[object, ...], list[str]] = {}
    first: dict[tuple[object, ...], Repair] = {}
    for r in repairs:
        key = (r.stream, r.problem, r.action, r.samples, r.times_s)
        merged.setdefault(key, []).append(r.signal)
        first.setdefault(key, r)
    lines = []
    for key, signals in merged.items():
        r = first[key]
        when = ", ".join(f"{x:.3f}" for x in r.times_s)
        if r.samples > len(r.times_s):
            when += f", ... {r.last_s:.3f}"
        what = "normalised" if r.action == "normalised" else "dropped (a gap of the signal)"
        lines.append(
            f"{r.stream} ({', '.join(dict.fromkeys(signals))}): {r.problem} in {r.samples} of "
            f"{r.of} samples at {when} s: {what}"
        )
    return lines
