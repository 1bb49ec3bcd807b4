"""Ground contact inside a flight: strikes and bounces end or split it; near-ground samples.

A flight ends where the vehicle touches down, but a strike at flight thrust (a hard landing, a
crash at the end of an aggressive run) has no rest after it while the motors still push: the
vehicle bounces on the ground, and that is not free-flight dynamics. It is found from the data
alone, with no model:

- the vertical acceleration ``a_z`` (NED), the Savitzky-Golay derivative of ``vz`` over
  `ACCEL_WINDOW_S`, is compared with what the collective command explains in free flight,
  ``a_z = g - cos(roll) cos(pitch) (k0 + k1 c)``, fitted to the flight by least squares with
  outliers left out (`OUTLIER_SIGMAS` robust standard deviations, twice);
- a *contact* is a run of samples within `CONTACT_HEIGHT_M` of the flight's rest level whose
  residual is larger than both `CONTACT_SIGMAS` times the flight's own robust residual
  spread and `CONTACT_FLOOR_G` g: more than any aerodynamic effect near the ground gives
  (ground effect adds at most about a third of the hover thrust). Its extent is the run of
  residuals above `EXTENT_SIGMAS` spreads (and `EXTENT_FLOOR_G` g) around it, so the approach
  and the bounce go too.
- the flight ends `MARGIN_S` before the first contact's extent (the derivative targets of the
  kept rows must not see the impulse); where the vehicle flies on after a contact (a touch and
  go: at least `MIN_AIRBORNE_S` that climbs above `CONTACT_HEIGHT_M`), that part is a flight
  of its own.

A low pass near the ground at flight thrust follows its commands and is kept. A flight with no
rest level (airborne from the start of the log to its end) cannot be checked by height; the
check says so instead.

Samples below ``near_ground_m`` above the rest level are *near the ground* (ground effect is
strong below about one rotor diameter): a column marks them, and fitting may leave them out.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.signal import savgol_filter

from sysid.dataset import FlightDataset
from sysid.frames import GRAVITY_M_S2
from sysid.prep.align import true_runs

ACCEL_WINDOW_S = 0.11  # the held-out targets' Savitzky-Golay window
CONTACT_HEIGHT_M = 0.3  # an arm tip of a 0.6 m frame touches down with the centre this high
CONTACT_SIGMAS = 8.0
EXTENT_SIGMAS = 4.0
CONTACT_FLOOR_G = 0.5
EXTENT_FLOOR_G = 0.15  # about what ground effect adds for a large vehicle at 15 cm
OUTLIER_SIGMAS = 4.0
RESIDUAL_FLOOR_M_S2 = 0.01  # below any real log's noise
MARGIN_S = 0.2
MIN_AIRBORNE_S = 0.5
NEAR_GROUND_M = 0.15


@dataclass(frozen=True)
class Contact:
    """One ground contact inside a flight, in the segment's rows and times.

    Attributes
    ----------
    start, end
        Rows ``[start, end)`` of the contact's extent.
    t_s
        Time of the largest residual (s, the segment's ``t``).
    height_m
        Height above the rest level there (m).
    peak_accel_m_s2
        Vertical acceleration there (m/s^2, NED: negative is upwards).
    residual_m_s2
        What the collective command does not explain there (m/s^2).
    """

    start: int
    end: int
    t_s: float
    height_m: float
    peak_accel_m_s2: float
    residual_m_s2: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "t_s": round(self.t_s, 3),
            "height_m": round(self.height_m, 3),
            "peak_accel_m_s2": round(self.peak_accel_m_s2, 2),
            "residual_m_s2": round(self.residual_m_s2, 2),
        }


def vertical_accel(t: np.ndarray, vz: np.ndarray) -> np.ndarray:
    """``(n,)`` vertical acceleration (m/s^2, NED): the Savitzky-Golay derivative of ``vz``.

    Parameters
    ----------
    t, vz
        ``(n,)`` uniform times (s) and vertical velocity (m/s, NED).
    """
    n = len(t)
    dt = float((t[-1] - t[0]) / max(n - 1, 1)) or 1.0
    rows = max(3, int(round(ACCEL_WINDOW_S / dt)) | 1)
    if n < rows:
        return np.gradient(vz, t) if n > 2 else np.zeros(n)
    return savgol_filter(vz, rows, 2, deriv=1, delta=dt)


def thrust_residual(
    accel_z: np.ndarray, collective: np.ndarray, tilt_cos: np.ndarray
) -> tuple[np.ndarray, float]:
    """What the collective command does not explain of the vertical acceleration.

    Fits ``a_z = g - tilt_cos (k0 + k1 c)`` by least squares, twice leaving out residuals
    beyond `OUTLIER_SIGMAS` robust standard deviations (`thrust_fit`).

    Parameters
    ----------
    accel_z
        ``(n,)`` vertical acceleration (m/s^2, NED).
    collective
        ``(n,)`` collective command, 0 at the bottom of its range.
    tilt_cos
        ``(n,)`` ``cos(roll) cos(pitch)``.

    Returns
    -------
    residual, spread
        ``(n,)`` residuals (m/s^2) and their robust standard deviation.
    """
    _, residual, spread = thrust_fit(accel_z, collective, tilt_cos)
    return residual, spread


def thrust_fit(
    accel_z: np.ndarray, collective: np.ndarray, tilt_cos: np.ndarray
) -> tuple[np.ndarray | None, np.ndarray, float]:
    """The free-flight thrust line ``a_z = g - tilt_cos (k0 + k1 c)``, fitted robustly.

    Least squares, twice leaving out residuals beyond `OUTLIER_SIGMAS` robust standard
    deviations.

    Parameters
    ----------
    accel_z
        ``(n,)`` vertical acceleration (m/s^2, NED).
    collective
        ``(n,)`` collective command.
    tilt_cos
        ``(n,)`` ``cos(roll) cos(pitch)``.

    Returns
    -------
    coef, residual, spread
        ``[k0, k1]`` (m/s^2; None with fewer than 3 finite rows), the ``(n,)`` residuals
        (m/s^2) and their robust standard deviation.
    """
    a = np.column_stack([-tilt_cos, -tilt_cos * collective])
    y = accel_z - GRAVITY_M_S2
    finite = np.isfinite(y) & np.isfinite(a).all(axis=1)
    if finite.sum() < 3:
        return None, np.full(len(y), np.nan), float("nan")
    keep = finite
    for _ in range(3):
        coef, *_ = np.linalg.lstsq(a[keep], y[keep], rcond=None)
        residual = y - a @ coef
        # A floor: exact (simulated) data have no spread to judge outliers by.
        spread = max(robust_std(residual[finite]), RESIDUAL_FLOOR_M_S2)
        keep = finite & (np.abs(residual) <= OUTLIER_SIGMAS * spread)
        if keep.sum() < finite.sum() // 2:
            break  # outliers cannot be half the flight: keep this fit
    return coef, residual, max(robust_std(residual[finite]), RESIDUAL_FLOOR_M_S2)


def robust_std(values: np.ndarray) -> float:
    """Robust standard deviation (1.4826 MAD) of `values`; NaN when empty.

    Parameters
    ----------
    values
        ``(n,)`` samples.
    """
    if len(values) == 0:
        return float("nan")
    return float(1.4826 * np.median(np.abs(values - np.median(values))))


def find_contacts(
    t: np.ndarray,
    height_m: np.ndarray,
    accel_z: np.ndarray,
    residual: np.ndarray,
    spread: float,
) -> list[Contact]:
    """The ground contacts of one flight (module docstring for the rule).

    Parameters
    ----------
    t
        ``(n,)`` times (s).
    height_m
        ``(n,)`` height above the flight's rest level (m).
    accel_z, residual
        ``(n,)`` vertical acceleration and its residual against the thrust (m/s^2).
    spread
        The residual's robust standard deviation over the flight (m/s^2).
    """
    if not np.isfinite(spread):
        return []
    threshold = max(CONTACT_SIGMAS * spread, CONTACT_FLOOR_G * GRAVITY_M_S2)
    size = np.abs(np.nan_to_num(residual))
    low = height_m < CONTACT_HEIGHT_M
    hits = low & (size > threshold)
    if not hits.any():
        return []
    extent = size > max(EXTENT_SIGMAS * spread, EXTENT_FLOOR_G * GRAVITY_M_S2)
    contacts = []
    for a, b in true_runs(extent | hits):
        if not hits[a:b].any():
            continue
        peak = a + int(np.argmax(np.where(hits[a:b], size[a:b], -np.inf)))
        contacts.append(
            Contact(
                a,
                b,
                float(t[peak]),
                float(height_m[peak]),
                float(accel_z[peak]),
                float(residual[peak]),
            )
        )
    return _merged(contacts, t)


def _merged(contacts: list[Contact], t: np.ndarray) -> list[Contact]:
    """Contacts closer than `MIN_AIRBORNE_S` are one (a bounce is part of its strike)."""
    out: list[Contact] = []
    for c in contacts:
        if out and t[c.start] - t[out[-1].end - 1] < MIN_AIRBORNE_S:
            last = out[-1]
            keep = last if abs(last.residual_m_s2) >= abs(c.residual_m_s2) else c
            out[-1] = Contact(
                last.start,
                c.end,
                keep.t_s,
                keep.height_m,
                keep.peak_accel_m_s2,
                keep.residual_m_s2,
            )
        else:
            out.append(c)
    return out


def flight_parts(
    start: int, end: int, contacts: list[Contact], t: np.ndarray, height_m: np.ndarray
) -> list[tuple[int, int]]:
    """The rows ``[a, b)`` of ``[start, end)`` that stay flight around the contacts.

    Each part ends `MARGIN_S` before a contact and starts `MARGIN_S` after one; a part
    shorter than `MIN_AIRBORNE_S`, or one after a contact that never climbs above
    `CONTACT_HEIGHT_M` (the vehicle settling after a strike), goes.

    Parameters
    ----------
    start, end
        The flight's rows.
    contacts
        Its contacts (`find_contacts`), in order.
    t
        ``(n,)`` the segment's times (s).
    height_m
        ``(n,)`` the segment's height above the rest level (m).
    """
    dt = float((t[-1] - t[0]) / max(len(t) - 1, 1)) or 1.0
    margin = int(round(MARGIN_S / dt))
    min_rows = int(round(MIN_AIRBORNE_S / dt))
    parts, a = [], start
    for c in [*contacts, None]:
        b = end if c is None else max(a, c.start - margin)
        flies_on = a == start or bool((height_m[a:b] > CONTACT_HEIGHT_M).any())
        if b - a >= min_rows and flies_on:
            parts.append((a, b))
        if c is not None:
            a = min(end, c.end + margin)
    return parts


def near_ground(height_m: np.ndarray, near_ground_m: float = NEAR_GROUND_M) -> np.ndarray:
    """``(n,)`` True where the vehicle is below `near_ground_m` above its rest level.

    Parameters
    ----------
    height_m
        ``(n,)`` height above the rest level (m).
    near_ground_m
        The threshold (m); ground effect is strong below about one rotor diameter.
    """
    return np.asarray(height_m, dtype=float) < near_ground_m


def near_ground_fraction(datasets: Sequence[FlightDataset]) -> tuple[int, int]:
    """How many samples of `datasets` are near the ground, of how many (those with the
    column).

    Parameters
    ----------
    datasets
        Flights, with or without a ``near_ground`` column.
    """
    flagged = [ds.frame["near_ground"].to_numpy(dtype=bool) for ds in datasets if _has(ds)]
    return sum(int(f.sum()) for f in flagged), sum(len(f) for f in flagged)


def leave_out_near_ground(datasets: Sequence[FlightDataset]) -> list[FlightDataset]:
    """The flights with their near-ground samples marked for fitting to leave out.

    The rows stay (a smoother's targets and the grey-box's replay of it need the whole
    flight); ``meta.selection`` records ``near_ground: "dropped"``, which
    `sysid.models.base.flight_arrays` honours. A flight without the column is unchanged.

    Parameters
    ----------
    datasets
        Flights as ingest wrote them.
    """
    out = []
    for ds in datasets:
        if not _has(ds):
            out.append(ds)
            continue
        selection = {**ds.meta.selection, "near_ground": "dropped"}
        out.append(FlightDataset(ds.frame, ds.meta.replace(selection=selection)))
    return out


def without_near_ground(
    datasets: Sequence[FlightDataset], min_samples: int = 3
) -> tuple[list[FlightDataset], list[int]]:
    """Each flight cut into its stretches away from the ground, for scoring.

    One-step errors are per sample and open-loop windows must lie inside one stretch, so the
    stretches are scored as flights of their own. Stretches shorter than `min_samples` go.

    Parameters
    ----------
    datasets
        Held-out flights; one without a ``near_ground`` column is kept whole.
    min_samples
        The shortest stretch kept.

    Returns
    -------
    stretches, source
        The stretches, and for each the index of the flight it came from.
    """
    stretches, source = [], []
    for k, ds in enumerate(datasets):
        if not _has(ds):
            stretches.append(ds)
            source.append(k)
            continue
        away = ~ds.frame["near_ground"].to_numpy(dtype=bool)
        for a, b in true_runs(away):
            if b - a >= min_samples:
                part = ds.frame.iloc[a:b].reset_index(drop=True)
                stretches.append(FlightDataset(part, ds.meta))
                source.append(k)
    return stretches, source


def _has(ds: FlightDataset) -> bool:
    return "near_ground" in ds.frame.columns
