"""Which rows a motor fit keeps, and which thrust structure it uses (``thrust_map="auto"``).

Rows where the vehicle rests on the ground: the ground holds it, so its acceleration says
nothing about the thrust; kept, they pull the thrust map towards gravity at idle commands and
flatten it (issue 22). Ingest trims the rests it recognises (`sysid.prep.flights`, from the
commands' own rest level); rows it keeps (``--keep-ground``, or a rest it missed) the fit finds
from the data alone (`resting_rows`), for motor and attitude-setpoint controls.

The battery term (`vbat_check`): the default fit estimates a thrust per volt only where its
standard error is small against the physical prior's slope; otherwise the prior (thrust ~ V^2)
is held and the record says so.

The thrust structure is chosen by an information criterion on the weighted residuals with
the effective sample size (rows are autocorrelated; `autocorrelation_factor` per channel):
``IC = n_eff ln(RSS / n) + k ln(n_eff)`` with ``k`` the thrust map's coefficients; a
candidate with a thrust coefficient on a bound is set aside, and is the reason to try the
next structure (a convex polynomial with k2 on its bound 0 calls for ``signed``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from sysid.frames import GRAVITY_M_S2
from sysid.models.base import FlightArrays, autocorrelation_factor
from sysid.models.greybox._params import THRUST_MAPS

# The battery's effect is estimated only where the flights determine it: an effect the size
# the physics predicts must stand out at two standard errors, so the fitted thrust per volt's
# standard error is at most half the prior's slope. Else the prior: at a fixed command an ESC
# drives its motor at a speed that follows the pack voltage, and thrust follows the speed
# squared, so thrust ~ V^2.
VBAT_RSE_MAX = 0.5
VBAT_PRIOR_EXPONENT = 2.0
REST_SPEED_M_S = 0.25  # as ingest's stillness floor (`sysid.prep.flights.STILL_MIN_M_S`)
REST_HEIGHT_M = 0.05  # within this of the flight's lowest point
REST_COMMAND_FRACTION = 0.5  # of the way from the lowest collective command up to hover
HOVER_PERCENTILE = 75.0  # of the collective command: flight dominates it
# Candidates in the order tried; ``signed`` only where ``polynomial`` ends on its bound.
# (``quadratic`` is nested in both and, chosen, trades its slope off with the moment gains.)
CANDIDATES = ("affine", "polynomial")


def resting_rows(flight: FlightArrays, n_motors: int) -> np.ndarray:
    """Rows ``(n,)`` bool where the vehicle rests on the ground, by the data alone.

    Still (speed below `REST_SPEED_M_S`), at its lowest height (within `REST_HEIGHT_M`),
    and with a collective command below `REST_COMMAND_FRACTION` of the way from the flight's
    lowest collective command to its hover (`HOVER_PERCENTILE`), judged in the commands'
    own span rather than against the declared range.

    Parameters
    ----------
    flight
        One flight's arrays (inputs normalised, motors first).
    n_motors
        Motor columns at the front of ``flight.inputs``.
    """
    collective = flight.inputs[:, :n_motors].mean(axis=1)
    if len(collective) < 2:
        return np.zeros(len(collective), dtype=bool)
    low, hover = float(collective.min()), float(np.percentile(collective, HOVER_PERCENTILE))
    speed = np.linalg.norm(flight.states[:, 3:6], axis=1)
    z = flight.states[:, 2]  # NED: the lowest point is the largest z
    return (
        (collective < low + REST_COMMAND_FRACTION * (hover - low))
        & (speed < REST_SPEED_M_S)
        & (z > z.max() - REST_HEIGHT_M)
    )


def drop_resting_rows(
    flights: list[FlightArrays], n_motors: int
) -> tuple[list[FlightArrays], list[str]]:
    """The flights with their resting rows (`resting_rows`) no longer kept, and findings.

    Parameters
    ----------
    flights
        The training flights' arrays.
    n_motors
        Motor columns at the front of each flight's inputs.
    """
    out, findings = [], []
    for f in flights:
        rest = resting_rows(f, n_motors) & f.keep
        if rest.any():
            findings.append(
                f"{f.name}: {int(rest.sum())} rows ({rest.sum() * f.dt_s:.1f} s) where the vehicle "
                "rests on the ground (still, at its lowest height, collective command in the "
                "lower half from its lowest to hover) were left out of the fit: the ground, not "
                "the thrust, holds it there"
            )
            f = replace(f, keep=f.keep & ~rest)
        out.append(f)
    return out, findings


def vbat_check(offset_stderr: float, vbat: np.ndarray, n_motors: int) -> dict[str, float | bool]:
    """Whether the fitted thrust per volt is identified, and the numbers that say so.

    The prior's slope per motor at the mean voltage ``V`` is ``2 (g / n) / V`` (hover thrust
    shared by ``n`` motors, thrust ~ V^2); the fitted offset is identified when its standard
    error is at most `VBAT_RSE_MAX` of that slope. Over short flights the pack hardly moves
    and what it moves is mostly sag, which follows the commands: the thrust curve explains
    the same rows, and the standard error says so.

    Parameters
    ----------
    offset_stderr
        Standard error of the fitted ``vbat_offset`` (m/s^2 per V per motor).
    vbat
        The fitted rows' battery voltage (V).
    n_motors
        Motors sharing the hover thrust.
    """
    v_mean = float(np.mean(vbat))
    prior_slope = VBAT_PRIOR_EXPONENT * GRAVITY_M_S2 / n_motors / v_mean
    rse = float(offset_stderr) / prior_slope
    return {
        "identified": bool(rse <= VBAT_RSE_MAX),
        "offset_stderr": float(offset_stderr),
        "prior_slope": prior_slope,
        "relative_stderr": rse,
        "excursion_v": float(np.ptp(vbat)),
        "mean_v": v_mean,
    }


@dataclass(frozen=True)
class Candidate:
    """One thrust structure's fit: its criterion and what ended on a bound."""

    structure: str
    n_coefficients: int
    rss: float
    n: int
    n_eff: float
    criterion: float
    thrust_at_bound: tuple[str, ...]

    def to_dict(self) -> dict[str, object]:
        return {
            "structure": self.structure,
            "coefficients": self.n_coefficients,
            "weighted_rss": self.rss,
            "n": self.n,
            "n_eff": self.n_eff,
            "criterion": self.criterion,
            "thrust_at_bound": list(self.thrust_at_bound),
        }


def candidate(
    structure: str, residual: np.ndarray, flight_index: np.ndarray, at_bound: list[str]
) -> Candidate:
    """The criterion of one fitted structure (module docstring).

    Parameters
    ----------
    structure
        A `THRUST_MAPS` name.
    residual
        The fit's weighted residuals ``(n_rows * 6,)``, row-major.
    flight_index
        ``(n_rows,)`` flight of each row, for the autocorrelation within flights.
    at_bound
        The fit's coefficients on a bound (`_Problem.at_bound`).
    """
    r = residual.reshape(len(flight_index), -1)
    used = r != 0.0  # rows left out of a channel carry weight 0
    n = int(used.sum())
    n_eff = float(
        sum(
            used[:, c].sum() / autocorrelation_factor(r[used[:, c], c], flight_index[used[:, c]])
            for c in range(r.shape[1])
            if used[:, c].any()
        )
    )
    rss = float((r**2).sum())
    k = len(THRUST_MAPS[structure])
    ic = n_eff * math.log(max(rss, 1e-300) / max(n, 1)) + k * math.log(max(n_eff, 1.0))
    thrust = tuple(b for b in at_bound if b.startswith("thrust_k"))
    return Candidate(structure, k, rss, n, n_eff, ic, thrust)


def choose(candidates: list[Candidate]) -> tuple[Candidate, str]:
    """The winner and why: the lowest criterion among the fits with no thrust coefficient on
    a bound (all of them when every one has one).

    Parameters
    ----------
    candidates
        The fitted structures.
    """
    free = [c for c in candidates if not c.thrust_at_bound] or candidates
    best = min(free, key=lambda c: c.criterion)
    others = ", ".join(
        f"{c.structure} {c.criterion:.1f}" + (" (on a bound)" if c.thrust_at_bound else "")
        for c in candidates
        if c is not best
    )
    why = (
        f"thrust structure {best.structure!r} chosen by an information criterion with the "
        f"effective sample size (n_eff ln(RSS/n) + k ln(n_eff); n {best.n}, n_eff "
        f"{best.n_eff:.0f}): {best.criterion:.1f}, against {others or 'no other'}"
    )
    return best, why
