"""Output-error refinement of a grey-box fit: the rotation over the next half second.

The equation-error fit (`sysid.models.greybox._fit`) matches each sample's accelerations; an
open-loop rollout integrates their errors twice, and on real flights the rotational states
drift from the logged motor commands within a fraction of a second (ARCHITECTURE.md,
"Grey-box: output error"). `refine_output_error` starts from the equation-error record and
fits, by `scipy.optimize.least_squares` (trf, bounds), the error of simulated windows of
``window_s`` on the training flights: disjoint windows (at most `MAX_WINDOWS`, spread
evenly over all windows in flight order, all simulated in one batch), each from the logged
state at its first row, the logged commands through the model's lag, RK4 (`sysid validate
--integrator rk4`, as `bench/accuracy.py` scores; validate's default is Euler), with the
model's own `sysid.models.greybox._predict.derivative`, and the translational states
following the log. Fitted: a constant angular acceleration per axis
(``moment_offset``, rad/s^2) and a rate damping on roll and pitch (``rate_damping_per_s``,
>= 0; yaw's held at 0, `_rotation_blocks` says why); the
moment gains and the motor lag are held (`_rotation_blocks` says why). Residuals: the Euler
angles (yaw wrapped) and the body rates at every step, each channel scaled by its root mean
square at the start so that every channel weighs alike there. Standard errors of the two
come from the output-error Jacobian's sandwich over the windows' scores, correlated within a
flight and never across flights (`window_score_covariance`, `OUTPUT_ERROR_STDERR`): nearby
windows by a Bartlett (Newey-West) weighting whose bandwidth follows the scores'
autocorrelation (a slow disturbance, a sagging battery), whole flights where their score
sums scatter more than their windows say (a trim that differs from flight to flight); the
other coefficients keep the equation-error ones. A term within
`SIGNIFICANCE` standard errors of zero is held at zero and the rest refitted (the record's
``held_at_zero`` names them).

A translational stage (thrust scale and offset, drag, tilt by the position and velocity
error, the rotation following the log) was tried: on NanoBench it moved no coefficient by
more than 1 % and cost a third of the fit's time, so it is not part of the fit.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from sysid.models.base import FlightArrays, apply_input_lag, rk4_step
from sysid.models.greybox import _predict
from sysid.models.greybox._state import GreyBoxParams

OBJECTIVES = ("equation", "output")
OUTPUT_WINDOW_S = 0.5  # NanoBench's longest horizon (50 steps at 100 Hz)
OUTPUT_ERROR_STDERR = (
    "output error (moment_offset, rate_damping): sandwich covariance "
    "n/(n-p) (J'J)^-1 S (J'J)^-1 of the simulated windows' scaled residuals, S the covariance "
    "of the window scores' sum (g_w = J_w' r_w), correlated within a flight and never "
    "across flights: the Bartlett (Newey-West) sum over windows of the same flight in time "
    "order, its bandwidth by Andrews' (1991) AR(1) rule, raised where the flights' score sums "
    "scatter more than that (a trim that differs from flight to flight); the other "
    "coefficients keep their equation-error standard errors"
)
MAX_NFEV_PER_STAGE = 40
# A compute budget, as the networks' rollout stage has: five terms from 1024 windows of 50
# steps are 300 000 residuals, and the fit's time stays flat in the data. The NanoBench
# training sets of `bench/accuracy.py` have 713-952 windows, all of them used.
MAX_WINDOWS = 1024
SIGNIFICANCE = 2.0  # standard errors a refined term must exceed to be kept
_TRANSLATION, _ROTATION = slice(0, 6), slice(6, 12)


@dataclass(frozen=True)
class _Block:
    """One block of a stage's parameter vector: name, start, bounds and how it sets the
    record (``apply(params, values) -> params``)."""

    name: str
    init: np.ndarray
    lower: float
    upper: float
    apply: Callable[[GreyBoxParams, np.ndarray], GreyBoxParams]


@dataclass(frozen=True)
class _Windows:
    """Every window of every training flight, stacked so that one integration runs them all
    (a call per flight left the derivative's per-call overhead to dominate)."""

    logged: np.ndarray  # (n_steps + 1, n_windows, 12): the logged states along each window
    inputs: list[np.ndarray]  # per flight (n, m), normalised, before the lag
    rows: list[np.ndarray]  # per flight (n_steps + 1, its windows): the rows of its windows
    dt_s: float
    n_available: int  # windows the flights hold, before the budget

    @property
    def flight(self) -> np.ndarray:
        """Each window's flight ``(n_windows,)``: the index of its training stretch (a flight
        or a segment of one), windows in time order within it."""
        return np.repeat(np.arange(len(self.rows)), [r.shape[1] for r in self.rows])

    @classmethod
    def of(cls, flights: Sequence[FlightArrays], n_steps: int, max_windows: int) -> _Windows | None:
        per_flight = [window_starts(f.keep, n_steps) for f in flights]
        n_total = sum(len(starts) for starts in per_flight)
        if n_total > max_windows:  # spread evenly over all windows, in flight order
            chosen = np.unique(np.linspace(0, n_total - 1, max_windows).round().astype(int))
            first = np.cumsum([0, *(len(starts) for starts in per_flight)])
            per_flight = [
                starts[chosen[(chosen >= a) & (chosen < b)] - a]
                for starts, a, b in zip(per_flight, first[:-1], first[1:], strict=True)
            ]
        inputs, rows, logged = [], [], []
        for f, starts in zip(flights, per_flight, strict=True):
            if len(starts):
                r = starts[None, :] + np.arange(n_steps + 1)[:, None]
                inputs.append(f.inputs)
                rows.append(r)
                logged.append(f.states[r])
        if not rows:
            return None
        return cls(np.concatenate(logged, axis=1), inputs, rows, flights[0].dt_s, n_total)

    @property
    def n_windows(self) -> int:
        return self.logged.shape[1]


def window_starts(keep: np.ndarray, n_steps: int) -> np.ndarray:
    """Starts of disjoint windows of `n_steps` steps whose rows (start to end) are all kept.

    Parameters
    ----------
    keep
        Rows kept for fitting ``(n,)``.
    n_steps
        Steps per window; a window spans ``n_steps + 1`` rows.
    """
    starts, k, n = [], 0, len(keep)
    while k + n_steps < n:
        if keep[k : k + n_steps + 1].all():
            starts.append(k)
            k += n_steps
        else:
            k += 1
    return np.asarray(starts, dtype=int)


def window_score_covariance(
    scores: np.ndarray, flight: np.ndarray, bandwidth: float | None = None
) -> tuple[np.ndarray, dict[str, Any]]:
    """The covariance of the window scores' sum, and how it was made.

    ``S = H + (C - H)_+``: `within_flight_hac` ``H`` (the correlation of nearby windows of
    a flight, a short-lived disturbance or the negative correlation of neighbours that share
    a boundary), raised to the flights' scatter ``C = K/(K-1) sum_f G_f G_f'`` (``G_f`` a
    flight's score sum, ``K`` flights) in the directions where ``C`` is the larger, the
    positive part taken over the eigenvalues of ``C - H``. ``C`` sees a correlation that
    spans the whole flight (a trim that differs from flight to flight: a battery placed
    otherwise, a payload), which no bandwidth of a few windows takes; alone it would be
    poor: with one flight it is 0 (the scores sum to about zero at the optimum), with two it
    has one direction, and a sum over few flights is noisy. So ``S`` is at least either in
    every direction: ``H`` where the flights agree as their windows say, never below it.
    Every product is of two windows of the same flight.

    Parameters
    ----------
    scores
        Window scores ``(n_windows, p)``, ``g_w = J_w' r_w``.
    flight
        Each window's flight ``(n_windows,)`` (any labels); within a flight, the windows in
        time order.
    bandwidth
        The Bartlett bandwidth of ``H`` in windows; None: `andrews_bandwidth`.
    """
    g = np.asarray(scores, dtype=float)
    g = g[:, None] if g.ndim == 1 else g
    labels = np.asarray(flight)
    within, b = within_flight_hac(g, labels, bandwidth)
    names = np.unique(labels)
    info: dict[str, Any] = {"bandwidth_windows": b, "flights": len(names), "between": False}
    if len(names) < 2:
        return within, info
    sums = np.array([g[labels == f].sum(axis=0) for f in names])
    scatter = len(names) / (len(names) - 1) * sums.T @ sums
    values, vectors = np.linalg.eigh(scatter - within)
    raise_by = (vectors * np.clip(values, 0.0, None)) @ vectors.T
    info["between"] = bool(np.trace(raise_by) > 1e-9 * np.trace(within))
    return within + raise_by, info


def within_flight_hac(
    scores: np.ndarray, flight: np.ndarray, bandwidth: float | None = None
) -> tuple[np.ndarray, float]:
    """The Newey-West long-run covariance of the window scores within each flight, and its
    bandwidth (windows).

    ``H = sum_f sum_{s,t in f} k(|s - t| / B) g_s g_t'`` with the Bartlett kernel
    ``k(x) = max(0, 1 - x)``, lags counted in windows: windows of one flight that share a
    slowly varying disturbance count together, and two flights are never crossed. With
    ``B <= 1`` it is the sum over windows, each window one cluster.

    Parameters
    ----------
    scores
        Window scores ``(n_windows, p)``.
    flight
        Each window's flight ``(n_windows,)`` (any labels); within a flight, the windows in
        time order.
    bandwidth
        Bartlett bandwidth ``B`` in windows; None: `andrews_bandwidth` of the scores. At most
        the longest flight's window count (no lag beyond it exists).
    """
    g = np.asarray(scores, dtype=float)
    g = g[:, None] if g.ndim == 1 else g
    labels = np.asarray(flight)
    groups = [g[labels == f] for f in np.unique(labels)]
    b = andrews_bandwidth(groups) if bandwidth is None else float(bandwidth)
    b = min(b, float(max(len(x) for x in groups)))
    meat = sum(x.T @ x for x in groups)
    for lag in range(1, int(np.ceil(b))):
        cross = sum(x[lag:].T @ x[:-lag] for x in groups if len(x) > lag)
        meat = meat + (1.0 - lag / b) * (cross + cross.T)
    return np.asarray(meat), b


def andrews_bandwidth(groups: Sequence[np.ndarray]) -> float:
    """Andrews' (1991, Econometrica 59(3), eq. 6.4) AR(1) plug-in bandwidth for the Bartlett
    kernel, ``1.1447 (alpha n)^(1/3)`` (as R's ``sandwich::bwAndrews``), from an AR(1) fit of
    each score component over consecutive windows of the same flight.

    The bandwidth follows the scores' own autocorrelation (a fixed rule of ``n`` alone, as
    Newey-West's ``4 (n/100)^(2/9)``, keeps 3-6 lags whatever the correlation, too few for a
    slow disturbance). ``n`` is all windows: each flight gives its own estimate of the same
    lags, so the estimator's variance falls with the windows of all flights. The components weigh
    alike whatever their units (Andrews' weights ``w_a = ((1 - rho_a) / sigma_a)^4``):
    ``alpha = mean_a 4 rho_a^2 / ((1 - rho_a)^2 (1 + rho_a)^2)``.

    Parameters
    ----------
    groups
        Each flight's scores ``(its windows, p)`` in time order.
    """
    now = np.concatenate([x[1:] for x in groups])
    before = np.concatenate([x[:-1] for x in groups])
    n = sum(len(x) for x in groups)
    if len(now) < 2:
        return 1.0
    den = np.sum(before**2, axis=0)
    live = den > 0
    if not live.any():
        return 1.0
    rho = np.clip(np.sum(now * before, axis=0)[live] / den[live], -0.99, 0.99)
    alpha = float(np.mean(4.0 * rho**2 / ((1.0 - rho) ** 2 * (1.0 + rho) ** 2)))
    return max(1.0, 1.1447 * (alpha * n) ** (1.0 / 3.0))


def rates_explain_attitude(flights: Sequence[FlightArrays]) -> float:
    """How much of the Euler angles' change the body rates explain: ``1 - |dE/dt - E(e) w|^2 /
    |dE/dt|^2`` over the kept rows (yaw wrapped). Above 0 on flown trajectories; below 0 where
    attitude and rates are independent signals (`sysid.sim.synthetic`), whose windows no
    integration of the rates can follow, so an output-error fit of them means nothing.

    Parameters
    ----------
    flights
        The training flights' arrays.
    """
    from sysid.frames import euler_rate_matrix

    num = den = 0.0
    for f in flights:
        e, w = f.states[:, 6:9], f.states[:, 9:12]
        de = np.diff(e, axis=0)
        de[:, 2] = (de[:, 2] + np.pi) % (2.0 * np.pi) - np.pi
        de /= f.dt_s
        mid = 0.5 * (e[1:] + e[:-1])
        wm = 0.5 * (w[1:] + w[:-1])
        kin = np.einsum("nij,nj->ni", euler_rate_matrix(mid[:, 0], mid[:, 1]), wm)
        rows = f.keep[1:] & f.keep[:-1]
        num += float(np.sum((de - kin)[rows] ** 2))
        den += float(np.sum(de[rows] ** 2))
    return 1.0 - num / den if den > 0 else -np.inf


def simulate(
    params: GreyBoxParams,
    control_kind: str,
    columns: Sequence[str],
    windows: _Windows,
    follow: slice | None,
) -> np.ndarray:
    """The predicted states ``(n_steps, n_windows, 12)`` of every window, by RK4 from its
    logged first row; states in `follow` are reset to the log after every step."""
    u = np.concatenate(
        [
            apply_input_lag(inputs, windows.dt_s, params.input_lag_s)[rows]
            for inputs, rows in zip(windows.inputs, windows.rows, strict=True)
        ],
        axis=1,
    )  # (n_steps + 1, n_windows, m)
    n_steps, dt = len(u) - 1, windows.dt_s
    s = windows.logged[0].copy()
    pred = np.empty((n_steps, windows.n_windows, 12))

    def d(x: np.ndarray, v: np.ndarray) -> np.ndarray:
        return _predict.derivative(params, control_kind, columns, x, v)

    with np.errstate(all="ignore"):
        for h in range(n_steps):
            s = rk4_step(d, s, u[h], u[h + 1], dt)
            if follow is not None:
                s[:, follow] = windows.logged[h + 1][:, follow]
            pred[h] = s
    return pred


def _errors(pred: np.ndarray, windows: _Windows, block: slice) -> np.ndarray:
    """Prediction minus log ``(n_windows, n_steps, 6)`` of the state `block` (yaw wrapped)."""
    e = pred[:, :, block] - windows.logged[1:, :, block]
    if block == _ROTATION:
        e[:, :, 2] = (e[:, :, 2] + np.pi) % (2.0 * np.pi) - np.pi
    e = np.transpose(e, (1, 0, 2))
    return np.where(np.isfinite(e), e, 1e3)  # a diverged window: large, finite


def _rotation_blocks() -> list[_Block]:
    # The moment gains and the motor lag stay the equation-error fit's (unbiased there: the
    # differentiator is matched). Fitted by output error on NanoBench, the gains shrank to
    # zero (or the lag grew to its 0.5 s bound) and the damping to 12-17/s: a rollout's best
    # guess where the commands' moments are poorly known, not the vehicle's inertia or its
    # motors, which `sysid tune`, `sysid export` and the translation read from them.
    inf = np.inf
    blocks = [
        _Block("moment_offset", np.zeros(3), -inf, inf, lambda q, x: q.replace(moment_offset=x)),
        # Roll and pitch only, which tilt the thrust: started off its bound (a solver started
        # on a bound may not leave it). On the simulator's barely excited yaw, whose drive is
        # the rotors' drag torque, the damping ran to 70-200/s (significant on one format's
        # flight) and the one-step yaw accelerations with it; yaw moves no position.
        _Block(
            "rate_damping", np.full(2, 0.1), 0.0, inf,
            lambda q, x: q.replace(rate_damping_per_s=np.append(x, 0.0)),
        ),
    ]  # fmt: skip
    return blocks


def _stage(
    p: GreyBoxParams,
    blocks: list[_Block],
    run: Callable[[GreyBoxParams], np.ndarray],
    flight: np.ndarray,
    max_nfev: int,
    free: np.ndarray | None = None,
) -> tuple[GreyBoxParams, dict[str, Any], dict[str, Any]]:
    """Fit `blocks` on the residuals of `run` (errors ``(n_windows, n_steps, 6)``, each
    window's flight in `flight`): the new record, the standard errors by block (in the
    block's own terms; 0 where held) and the stage's record. `free` marks the entries
    fitted; the others are held at 0 (the value that leaves a term out)."""
    sizes = [len(b.init) for b in blocks]
    cuts = np.cumsum(sizes)[:-1]
    full0 = np.concatenate([b.init for b in blocks])
    free = np.ones(len(full0), dtype=bool) if free is None else np.asarray(free, dtype=bool)

    def with_x(x_free: np.ndarray) -> GreyBoxParams:
        x = np.zeros(len(full0))
        x[free] = x_free
        q = p
        for b, part in zip(blocks, np.split(x, cuts), strict=True):
            q = b.apply(q, part)
        return q

    x0 = full0[free]
    start = run(with_x(x0))
    scale = np.sqrt(np.mean(start**2, axis=(0, 1)))
    scale = np.where(scale > 1e-12, scale, 1.0)
    n_win = start.shape[0]

    def residuals(x: np.ndarray) -> np.ndarray:
        return (run(with_x(x)) / scale).ravel()

    lower = np.concatenate([np.full(n, b.lower) for b, n in zip(blocks, sizes, strict=True)])[free]
    upper = np.concatenate([np.full(n, b.upper) for b, n in zip(blocks, sizes, strict=True)])[free]
    sol = least_squares(residuals, x0, bounds=(lower, upper), x_scale="jac", max_nfev=max_nfev)
    # standard errors: the sandwich over the window scores, correlated within each flight
    jac = np.asarray(sol.jac).reshape(n_win, -1, len(x0))
    r = np.asarray(sol.fun).reshape(n_win, -1)
    h_inv = np.linalg.pinv(np.einsum("wki,wkj->ij", jac, jac))
    g = np.einsum("wki,wk->wi", jac, r)
    meat, how = window_score_covariance(g, flight)
    small_sample = n_win / max(n_win - len(x0), 1)  # as HC1, or Stata's newey
    cov = small_sample * h_inv @ meat @ h_inv
    se = np.zeros(len(full0))
    se[free] = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    x_full = np.zeros(len(full0))
    x_full[free] = sol.x
    final = run(with_x(sol.x))
    record = {
        "parameters": [b.name for b in blocks],
        "windows": int(n_win),
        "evaluations": int(sol.nfev),
        "converged": bool(sol.status > 0),
        "stderr_bandwidth_windows": float(how["bandwidth_windows"]),
        "stderr_flights": int(how["flights"]),
        "stderr_between_flights": how["between"],
        "rms_start": [float(v) for v in np.sqrt(np.mean(start**2, axis=(0, 1)))],
        "rms_end": [float(v) for v in np.sqrt(np.mean(final**2, axis=(0, 1)))],
    }
    errors = dict(zip([b.name for b in blocks], np.split(se, cuts), strict=True))
    return with_x(sol.x), {"errors": errors, "x": x_full, "se": se}, record


def refine_output_error(
    params: GreyBoxParams,
    control_kind: str,
    columns: Sequence[str],
    flights: Sequence[FlightArrays],
    window_s: float = OUTPUT_WINDOW_S,
    max_nfev: int | None = None,
) -> tuple[GreyBoxParams, dict[str, Any]]:
    """The record refined by output error (module docstring), and what the refinement did.

    Parameters
    ----------
    params
        The equation-error fit's record (motor or wrench controls).
    control_kind
        ``motors``, ``wrench_si`` or ``wrench_normalised``.
    columns
        The model's input columns, in order.
    flights
        The training flights' arrays (inputs normalised, before the lag; rows to keep).
    window_s
        Length of each simulated window (s).
    max_nfev
        Residual evaluations per stage (None: `MAX_NFEV_PER_STAGE`).
    """
    dt_s = flights[0].dt_s
    n_steps = max(1, round(window_s / dt_s))
    windows = _Windows.of(flights, n_steps, MAX_WINDOWS)
    explained = rates_explain_attitude(flights)
    if explained <= 0.0:
        return params, {
            "objective": "equation error",
            "why": f"the body rates explain none of the attitude's change (R^2 {explained:.2f}):"
            " the flights are no trajectories to simulate; output-error refinement skipped",
        }
    if windows is None:
        return params, {
            "objective": "equation error",
            "why": f"no training stretch of {window_s:g} s without a left-out row: output-error "
            "refinement skipped",
        }
    budget = max_nfev or MAX_NFEV_PER_STAGE

    def run_rotation(q: GreyBoxParams) -> np.ndarray:
        pred = simulate(q, control_kind, columns, windows, _TRANSLATION)
        return _errors(pred, windows, _ROTATION)

    blocks = _rotation_blocks()
    refined, fit, record = _stage(params, blocks, run_rotation, windows.flight, budget)
    # A term the windows do not determine (|value| < 2 standard errors: on a barely excited
    # axis the damping runs away, 70-120/s on the simulator's yaw with errors as large) is
    # held at zero, and the others refitted without it.
    labels = [f"{b.name}[{k}]" for b in blocks for k in range(len(b.init))]
    first_x, first_se = fit["x"], fit["se"]
    held = np.abs(first_x) < SIGNIFICANCE * first_se
    if held.all():  # nothing the windows determine: the equation-error fit as it was
        record = {**record, "parameters": [], "rms_end": record["rms_start"]}
        refined = params
        fit = {"errors": {b.name: np.zeros(len(b.init)) for b in blocks}}
    elif held.any():
        refined, fit, record = _stage(
            params, blocks, run_rotation, windows.flight, budget, free=~held
        )
    record["windows_available"] = windows.n_available
    record["held_at_zero"] = [
        f"{label} (fitted {x:.3g} +- {e:.3g}: under {SIGNIFICANCE:g} standard errors)"
        for label, x, e, h in zip(labels, first_x, first_se, held, strict=True)
        if h
    ]
    # a term held at zero keeps the standard error it was found within, not a perfect 0 +- 0
    cuts = np.cumsum([len(b.init) for b in blocks])[:-1]
    held_parts = np.split(np.where(held, first_se, 0.0), cuts)
    held_se = dict(zip([b.name for b in blocks], held_parts, strict=True))
    stderr = dict(params.stderr)
    stderr["moment_offset"] = fit["errors"]["moment_offset"] + held_se["moment_offset"]
    stderr["rate_damping"] = np.append(fit["errors"]["rate_damping"] + held_se["rate_damping"], 0.0)
    refined = refined.replace(stderr=stderr)
    return refined, {
        "objective": "output error",
        "window_s": n_steps * dt_s,
        "rates_explain_attitude": explained,
        "fitted": record,
        "residuals": "roll, pitch, yaw (rad), wx, wy, wz (rad/s): root mean square over every "
        "step of every window, the translational states following the log",
        "stderr_method": OUTPUT_ERROR_STDERR
        + ("; terms held at zero keep the first stage's" if held.any() else ""),
    }
