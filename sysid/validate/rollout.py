"""Open-loop multi-step rollouts of a model from logged states, with logged inputs.

`rollout_errors` starts a window at many samples of each flight, integrates the model from the
logged state there with the logged inputs, and compares the prediction with the log at every
step ``h = 1 .. H`` of the horizon (``H = round(horizon_s / dt)``). The result is a curve per
state group, not one number:

- ``pos_err_m[h]``: mean over windows of the 3-D position error norm ``|p_pred - p_log|`` (m),
  world NED, ``h`` steps ahead;
- ``vel_err_m_s[h]``: likewise for the velocity (m/s, world NED);
- ``att_err_rad[h]``: the angle of the rotation between the predicted and the logged attitude
  (rad, in [0, pi]), each built from its ZYX Euler angles; not a difference of Euler angles,
  so yaw wrapping at +-pi and the roll/yaw mix near the pitch singularity cost nothing;
- ``rate_err_rad_s[h]``: the 3-D body-rate error norm (rad/s, FRD).

Windows
    A window starts at sample ``k`` of a flight when ``k + H`` is still in the flight. Starts are
    ``0, stride, 2 stride, ...``; by default ``stride = max(1, ceil(N / 200))`` for a flight with
    ``N`` possible starts, so a flight gets between 100 and 200 windows (all ``N`` when
    ``N < 200``). ``max_starts`` caps the windows per flight, spread evenly over the starts.
    Windows of all flights advance together as one batch ``(n_windows, 12)`` per step.

Inputs
    The model's inputs come from `sysid.models.base.model_inputs`: the logged inputs of the
    whole flight through the model's first-order input lag (``input_lag_s_``), filtered once
    from the flight's first sample and then sliced at each window. The lag filter is linear and
    time-invariant, so this is exactly the filter state that a rollout carrying the lag as
    extra states would have at ``k`` had it run from the start of the flight with the logged
    inputs: the lag state at each start is consistent with the log by construction.

Integrators
    ``euler``: ``s[n+1] = s[n] + f(s[n], u[n]) dt`` at the data's step (eq. 11 of the seed
    paper); its global error is O(dt). ``rk4``: the classical fourth-order Runge-Kutta step at
    the data's step, with the (lagged) input interpolated linearly between ``u[n]`` and
    ``u[n+1]`` (``u[n]`` at the first stage, the mean at the two middle stages, ``u[n+1]`` at
    the last); its error is dominated by how far that interpolation is from the real input.

Online force
    With ``online_force_s > 0`` each window's rollout adds to the model's linear acceleration
    the mean of what the model missed over that long before the window's start, held through
    the window (`missed_acceleration`: the logged position's second differences less the
    model's own acceleration, reading no position after the start). It is the
    disturbance state of offset-free MPC, or the wind of a wind-aware model, for any model: a
    thrust map a little off, a battery sagging, a wind. `choose_online_force_s` picks its
    length on the training flights, among `ONLINE_FORCE_CANDIDATES_S`; ``sysid fit`` records
    that choice in model.json (`online_force_record`), and ``sysid validate`` scores each
    model with its own length unless told otherwise (`model_online_force_s`).

Divergence
    At each step a window is diverged when its predicted state is not finite, or its position
    error exceeds `DIVERGENCE_POS_M` (100 m), its velocity error `DIVERGENCE_VEL_M_S`
    (100 m/s), its body-rate error `DIVERGENCE_RATE_RAD_S` (100 rad/s), or any predicted Euler
    angle exceeds `DIVERGENCE_ANGLE_RAD` (100 rad) in magnitude. A window that diverges at
    step ``h`` counts in the means of steps ``1 .. h-1`` only, and in ``diverged`` (the number
    of windows that diverged within the horizon); ``alive[h]`` is the number of windows in the
    mean at step ``h``. A step where no window is left reports the bounds themselves
    (100 m, 100 m/s, pi rad, 100 rad/s), so the outputs are always finite. A diverged window's
    state is replaced by the logged one so that the model never sees a non-finite state.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from sysid.dataset import FlightDataset
from sysid.errors import SysidError
from sysid.frames import euler_to_quat
from sysid.models.base import model_inputs, rk4_step
from sysid.validate.results import RolloutCurve

INTEGRATORS = ("euler", "rk4")
STARTS_PER_FLIGHT = 200  # the default stride aims at between half of this and this many
DIVERGENCE_POS_M = 100.0
DIVERGENCE_VEL_M_S = 100.0
DIVERGENCE_RATE_RAD_S = 100.0
DIVERGENCE_ANGLE_RAD = 100.0
DT_TOLERANCE = 1e-6  # relative, between the steps of the flights of one rollout

_POS, _VEL, _ATT, _RATE = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12)


class ValidationError(SysidError, ValueError):
    """Data or models cannot be validated together (no windows, mixed steps, bad options)."""


@dataclass(frozen=True)
class RolloutResult:
    """Rollout error curves of one model over the windows of some flights.

    Attributes
    ----------
    model
        Name of the model (its ``name`` attribute).
    integrator
        ``"euler"`` or ``"rk4"``.
    dt_s
        Step of the data and of the integration (s).
    steps_s
        ``(H,)`` horizon of each entry: ``h dt`` for ``h = 1 .. H`` (s).
    pos_err_m, vel_err_m_s, att_err_rad, rate_err_rad_s
        ``(H,)`` mean errors over the windows still alive at each step (see the module notes).
    alive
        ``(H,)`` number of windows in each mean.
    starts
        Number of windows (start points) over all flights.
    diverged
        Number of windows that diverged within the horizon.
    """

    model: str
    integrator: str
    dt_s: float
    steps_s: np.ndarray
    pos_err_m: np.ndarray
    vel_err_m_s: np.ndarray
    att_err_rad: np.ndarray
    rate_err_rad_s: np.ndarray
    alive: np.ndarray
    starts: int
    diverged: int

    @property
    def horizon_s(self) -> float:
        return float(self.steps_s[-1])

    def to_dict(self) -> dict[str, Any]:
        """The ``rollout`` entry of the metrics file (plain lists and numbers)."""
        return {
            "horizon_s": self.horizon_s,
            "steps": [float(v) for v in self.steps_s],
            "pos_err_m": [float(v) for v in self.pos_err_m],
            "vel_err_m_s": [float(v) for v in self.vel_err_m_s],
            "att_err_rad": [float(v) for v in self.att_err_rad],
            "rate_err_rad_s": [float(v) for v in self.rate_err_rad_s],
            "alive": [int(v) for v in self.alive],
            "diverged": int(self.diverged),
            "starts": int(self.starts),
        }

    def curve(self) -> RolloutCurve:
        """The typed ``rollout`` entry of the metrics file."""
        return RolloutCurve.from_json(self.to_dict())


class NaiveCV:
    """Constant-velocity predictor: ``p_dot = v``, every other derivative 0, no inputs.

    Rolled out, the position advances with the logged velocity at the start of the window and
    everything else stays at its start value (exactly, with either integrator). It has the
    `sysid.models.base.DynamicsModel` interface used by validation (no fitting, no storage).
    """

    name: ClassVar[str] = "naive-cv"
    input_columns: tuple[str, ...] = ()
    input_lag_s_ = None
    fit_time_s_ = None

    def derivative(self, s: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``(n, 12)`` derivative from states ``(n, 12)``; the inputs ``(n, 0)`` are unused.

        Parameters
        ----------
        s
            States ``(n, 12)``; only vx vy vz (m/s, world NED) are used.
        u
            Inputs ``(n, 0)``; unused.
        """
        s = np.atleast_2d(np.asarray(s, dtype=float))
        out = np.zeros_like(s)
        out[:, _POS] = s[:, _VEL]
        return out

    def jacobians(self, s: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``A`` ``(n, 12, 12)`` (identity block dp_dot/dv) and ``B`` ``(n, 12, 0)``.

        Parameters
        ----------
        s
            States ``(n, 12)``; only their count is used.
        u
            Inputs ``(n, 0)``; unused.
        """
        n = np.atleast_2d(s).shape[0]
        a = np.zeros((n, 12, 12))
        a[:, 0:3, 3:6] = np.eye(3)
        return a, np.zeros((n, 12, 0))

    def __repr__(self) -> str:
        return "NaiveCV()"


naive_cv = NaiveCV()


# -- attitude --------------------------------------------------------------------------------


def attitude_error_rad(rpy_a: np.ndarray, rpy_b: np.ndarray) -> np.ndarray:
    """Angle (rad, in [0, pi]) of the rotation between two attitudes given as Euler angles.

    Parameters
    ----------
    rpy_a, rpy_b
        ``(n, 3)`` ZYX Euler angles (roll, pitch, yaw) of body FRD relative to NED (rad).

    Returns
    -------
    ``(n,)`` the angle of ``R_a^T R_b``.
    """
    # The dataset's convention (ZYX, R = Rz Ry Rx, scalar first), from the one conversion in
    # sysid.frames; the sign of each quaternion does not matter, |q_a . q_b| is taken below.
    qa, qb = euler_to_quat(rpy_a), euler_to_quat(rpy_b)
    # q_a^* q_b: its scalar part is the dot product, its vector norm the rest.
    dot = np.abs(np.sum(qa * qb, axis=1))
    vec = np.sqrt(np.maximum(np.sum(qa * qa, axis=1) * np.sum(qb * qb, axis=1) - dot**2, 0.0))
    return 2.0 * np.arctan2(vec, dot)


# -- windows ---------------------------------------------------------------------------------


def default_stride(n_possible: int) -> int:
    """Stride giving between ``STARTS_PER_FLIGHT / 2`` and ``STARTS_PER_FLIGHT`` windows."""
    return max(1, math.ceil(n_possible / STARTS_PER_FLIGHT))


def common_dt(datasets: Sequence[FlightDataset]) -> float:
    """The sample step shared by `datasets` (s); raises `ValidationError` if they differ."""
    if not datasets:
        raise ValidationError("no dataset given; pass at least one flight with derivatives")
    dts = [ds.dt_s for ds in datasets]
    ref = dts[0]
    for ds, dt in zip(datasets, dts, strict=True):
        if abs(dt - ref) > DT_TOLERANCE * ref:
            raise ValidationError(
                f"flights have different time steps: {datasets[0].name} {ref:.6g} s, "
                f"{ds.name} {dt:.6g} s; resample them to one rate (sysid ingest --rate-hz HZ)"
            )
    return float(ref)


def window_starts(
    n_samples: int, horizon_steps: int, *, stride: int | None = None, max_starts: int | None = None
) -> np.ndarray:
    """Start indices of the windows of one flight of `n_samples` (see the module notes)."""
    n_possible = n_samples - horizon_steps
    if n_possible <= 0:
        return np.zeros(0, dtype=int)
    step = default_stride(n_possible) if stride is None else int(stride)
    if step < 1:
        raise ValidationError(f"stride must be a positive number of samples, got {stride}")
    starts = np.arange(0, n_possible, step)
    if max_starts is not None:
        if max_starts < 1:
            raise ValidationError(f"max_starts must be positive, got {max_starts}")
        if len(starts) > max_starts:
            starts = starts[np.linspace(0, len(starts) - 1, max_starts).round().astype(int)]
    return starts


def horizon_steps(horizon_s: float, dt_s: float) -> int:
    """``H = round(horizon_s / dt_s)``, at least 1."""
    if not (horizon_s > 0 and math.isfinite(horizon_s)):
        raise ValidationError(f"horizon must be a positive number of seconds, got {horizon_s}")
    return max(1, round(horizon_s / dt_s))


# -- rollouts --------------------------------------------------------------------------------


def rollout_errors(
    model: Any,
    datasets: Sequence[FlightDataset],
    *,
    horizon_s: float = 1.0,
    integrator: str = "euler",
    stride: int | None = None,
    max_starts: int | None = None,
    divergence: dict[str, float] | None = None,
    online_force_s: float = 0.0,
) -> RolloutResult:
    """Roll `model` out from logged states of `datasets` and measure the error at each step.

    Parameters
    ----------
    model
        Anything with ``name``, ``input_columns`` and ``derivative(s, u)`` ``(n, 12), (n, m)
        -> (n, 12)``, and optionally ``input_lag_s_``: a `DynamicsModel`, or `naive_cv`.
    datasets
        Flights sharing one time step; each needs the model's input columns.
    horizon_s
        Length of each window (s); ``H = round(horizon_s / dt)`` steps.
    integrator
        ``"euler"`` (seed eq. 11) or ``"rk4"`` (inputs interpolated linearly over the step).
    stride
        Samples between window starts; default per flight as in the module notes.
    max_starts
        At most this many windows per flight, spread evenly; default no cap.
    divergence
        Overrides of the bounds, keys ``pos_m``, ``vel_m_s``, ``rate_rad_s``, ``angle_rad``.
    online_force_s
        Length (s) of the online force estimate added to each window (module notes); 0 for
        the model alone.

    Returns
    -------
    RolloutResult

    Raises
    ------
    ValidationError
        Unknown integrator, bad horizon or stride, flights with different steps, or no flight
        long enough for one window.
    """
    if integrator not in INTEGRATORS:
        raise ValidationError(
            f"unknown integrator {integrator!r}; use one of {', '.join(INTEGRATORS)}"
        )
    bounds = {
        "pos_m": DIVERGENCE_POS_M,
        "vel_m_s": DIVERGENCE_VEL_M_S,
        "rate_rad_s": DIVERGENCE_RATE_RAD_S,
        "angle_rad": DIVERGENCE_ANGLE_RAD,
    }
    unknown = set(divergence or {}) - set(bounds)
    if unknown:
        raise ValidationError(
            f"unknown divergence bound(s) {sorted(unknown)}; use {', '.join(bounds)}"
        )
    bounds.update(divergence or {})
    datasets = list(datasets)
    dt = common_dt(datasets)
    n_h = horizon_steps(horizon_s, dt)

    # All flights stacked end to end; windows are global start indices into the stack and
    # never cross a flight boundary since each ends at least H samples before its flight.
    states, inputs, starts, firsts = [], [], [], []
    offset = 0
    for ds in datasets:
        states.append(ds.states())
        inputs.append(np.asarray(model_inputs(model, ds), dtype=float))
        starts.append(
            offset + window_starts(ds.n_samples, n_h, stride=stride, max_starts=max_starts)
        )
        firsts.append(np.full(len(starts[-1]), offset))
        offset += ds.n_samples
    starts_all = np.concatenate(starts)
    if len(starts_all) == 0:
        longest = max(ds.duration_s for ds in datasets)
        raise ValidationError(
            f"no rollout window: the horizon {horizon_s:g} s ({n_h} steps) is longer than every "
            f"flight (longest {longest:.3g} s); shorten --horizon"
        )
    log_s = np.concatenate(states)
    log_u = np.concatenate(inputs)

    force = np.zeros((len(starts_all), 12))
    if online_force_s > 0:
        # flight by flight: a second difference across two flights' rows means nothing
        missed = np.concatenate(
            [
                missed_acceleration(st, _linear_accel(model, st, u), dt)
                for st, u in zip(states, inputs, strict=True)
            ]
        )
        force[:, _VEL] = _mean_before(
            missed,
            starts_all,
            np.concatenate(firsts),
            max(1, round(online_force_s / dt)),
        )

    def derivative(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return _derivative(model, x, u) + force

    n_w = len(starts_all)
    sums = np.zeros((n_h, 4))
    alive_count = np.zeros(n_h, dtype=int)
    alive = np.ones(n_w, dtype=bool)
    s = log_s[starts_all].copy()
    with np.errstate(all="ignore"):
        for h in range(1, n_h + 1):
            idx = starts_all + h - 1
            u0 = log_u[idx]
            if integrator == "euler":
                s = s + dt * derivative(s, u0)
            else:
                s = rk4_step(derivative, s, u0, log_u[idx + 1], dt)
            ref = log_s[idx + 1]
            errors = np.stack(
                [
                    np.linalg.norm(s[:, _POS] - ref[:, _POS], axis=1),
                    np.linalg.norm(s[:, _VEL] - ref[:, _VEL], axis=1),
                    attitude_error_rad(s[:, _ATT], ref[:, _ATT]),
                    np.linalg.norm(s[:, _RATE] - ref[:, _RATE], axis=1),
                ],
                axis=1,
            )
            bad = (
                ~np.isfinite(s).all(axis=1)
                | ~np.isfinite(errors).all(axis=1)
                | (errors[:, 0] > bounds["pos_m"])
                | (errors[:, 1] > bounds["vel_m_s"])
                | (errors[:, 3] > bounds["rate_rad_s"])
                | (np.abs(s[:, _ATT]).max(axis=1) > bounds["angle_rad"])
            )
            alive &= ~bad
            sums[h - 1] = errors[alive].sum(axis=0)
            alive_count[h - 1] = int(alive.sum())
            # Diverged windows ride along on the log: finite, and never counted again.
            s[~alive] = ref[~alive]

    empty = np.array([bounds["pos_m"], bounds["vel_m_s"], math.pi, bounds["rate_rad_s"]])
    means = np.where(
        alive_count[:, None] > 0, sums / np.maximum(alive_count, 1)[:, None], empty[None, :]
    )
    return RolloutResult(
        model=str(getattr(model, "name", type(model).__name__)),
        integrator=integrator,
        dt_s=dt,
        steps_s=np.round(dt * np.arange(1, n_h + 1), 9),  # 0.3, not 0.30000000000000004
        pos_err_m=means[:, 0],
        vel_err_m_s=means[:, 1],
        att_err_rad=means[:, 2],
        rate_err_rad_s=means[:, 3],
        alive=alive_count,
        starts=n_w,
        diverged=int(n_w - alive.sum()),
    )


def _derivative(model: Any, s: np.ndarray, u: np.ndarray) -> np.ndarray:
    return np.asarray(model.derivative(s, u), dtype=float)


# Lengths of the online force estimate tried on the training flights (s): from a few samples
# to a second, about a factor of two apart; 0 is the model alone.
ONLINE_FORCE_CANDIDATES_S = (0.0, 0.03, 0.05, 0.1, 0.2, 0.5, 1.0)


def missed_acceleration(states: np.ndarray, predicted_m_s2: np.ndarray, dt_s: float) -> np.ndarray:
    """Per row ``n`` of a log, the linear acceleration the model missed there: the logged
    position's second difference ``(p[n+1] - 2 p[n] + p[n-1]) / dt^2`` less the model's
    ``f(s[n], u[n])`` (m/s^2, world NED, ``(n, 3)``; NaN at the first and last rows).

    Positions, not velocities: a log's velocity may be a centred derivative of its positions
    (NanoBench's is, over +-4 samples), and its differences would carry positions after the
    row. Row ``n`` reads positions ``n - 1 .. n + 1`` only, so an estimate for a start ``k``
    from rows ``< k`` reads no position after ``k``. Summed over a stretch the second
    differences telescope to a difference of two velocities by position differences, so the
    noise of a mean over ``N`` rows falls as ``1 / N``.

    Parameters
    ----------
    states
        The logged states ``(n, 12)``.
    predicted_m_s2
        The model's linear accelerations at every row ``(n, 3)``.
    dt_s
        Step of the log (s).
    """
    missed = np.full((len(states), 3), np.nan)
    if len(states) < 3:
        return missed
    p = states[:, _POS]
    missed[1:-1] = (p[2:] - 2.0 * p[1:-1] + p[:-2]) / dt_s**2 - predicted_m_s2[1:-1]
    return missed


def online_force_at(
    model: Any,
    dataset: FlightDataset,
    rows: np.ndarray,
    online_force_s: float,
    predicted_m_s2: np.ndarray | None = None,
) -> np.ndarray:
    """The online force estimate ``(len(rows), 3)`` (m/s^2, world NED) at `rows` of one flight:
    the mean of `missed_acceleration` over the ``online_force_s`` before each row (module
    notes; 0 at the first row).

    Parameters
    ----------
    model
        Anything with ``derivative(s, u)`` and the input columns `model_inputs` reads.
    dataset
        The flight.
    rows
        Rows of the flight.
    online_force_s
        Length of the estimate (s).
    predicted_m_s2
        The model's linear accelerations at every row ``(n, 3)`` where the caller has them
        (one-step scoring); None computes them.
    """
    rows = np.asarray(rows, dtype=int)
    states = dataset.states()
    if predicted_m_s2 is None:
        inputs = np.asarray(model_inputs(model, dataset), dtype=float)
        predicted_m_s2 = _linear_accel(model, states, inputs)
    missed = missed_acceleration(states, predicted_m_s2, dataset.dt_s)
    n_rows = max(1, round(online_force_s / dataset.dt_s))
    return _mean_before(missed, rows, np.zeros(len(rows), dtype=int), n_rows)


def _linear_accel(model: Any, states: np.ndarray, inputs: np.ndarray) -> np.ndarray:
    with np.errstate(all="ignore"):
        return _derivative(model, states, inputs)[:, _VEL]


def _mean_before(
    values: np.ndarray, starts: np.ndarray, firsts: np.ndarray, n_rows: int
) -> np.ndarray:
    """Per start, the mean of `values` over the `n_rows` rows before it (fewer after its
    flight's first row `firsts`; 0 where there is none)."""
    ok = np.isfinite(values).all(axis=1)  # a row the model gives no finite value counts not
    zero = np.zeros((1, values.shape[1]))
    total = np.vstack([zero, np.cumsum(np.where(ok[:, None], values, 0.0), axis=0)])
    rows = np.concatenate([[0], np.cumsum(ok)])
    lo = np.maximum(starts - n_rows, firsts)
    count = (rows[starts] - rows[lo])[:, None]
    return np.where(count > 0, (total[starts] - total[lo]) / np.maximum(count, 1), 0.0)


def choose_online_force_s(
    model: Any,
    datasets: Sequence[FlightDataset],
    *,
    horizon_s: float,
    integrator: str = "euler",
    max_starts: int | None = 50,
    candidates: Sequence[float] = ONLINE_FORCE_CANDIDATES_S,
) -> tuple[float, dict[float, float]]:
    """The length of the online force estimate whose rollouts on `datasets` (the training
    flights: the choice is made on data the model was fitted on, never on the flights it is
    scored on) have the lowest mean position error at the horizon; and that error for each
    candidate. Flights of different time steps are rolled out a step at a time and their
    windows pooled.

    Parameters
    ----------
    model
        As for `rollout_errors`.
    datasets
        The flights to choose on.
    horizon_s, integrator, max_starts
        Rollout settings, as for `rollout_errors`.
    candidates
        Lengths to try (s); 0 is the model alone.
    """
    by_step: dict[float, list[FlightDataset]] = {}  # flights of one step, as common_dt judges
    for ds in datasets:
        if ds.n_samples <= horizon_steps(horizon_s, ds.dt_s):
            continue  # no window in it (`window_starts`)
        step = next((s for s in by_step if abs(ds.dt_s - s) <= DT_TOLERANCE * s), ds.dt_s)
        by_step.setdefault(step, []).append(ds)
    if not by_step:
        raise ValidationError(
            f"no flight is as long as the {horizon_s:g} s horizon; the online force length "
            "cannot be chosen"
        )
    errors, diverged = {}, {}
    for c in candidates:
        total_m = alive = lost = 0
        for flights in by_step.values():
            result = rollout_errors(
                model, flights, horizon_s=horizon_s, integrator=integrator,
                max_starts=max_starts, online_force_s=float(c),
            )  # fmt: skip
            total_m += float(result.pos_err_m[-1]) * int(result.alive[-1])
            alive, lost = alive + int(result.alive[-1]), lost + result.diverged
        errors[float(c)] = total_m / alive if alive else math.inf
        diverged[float(c)] = lost
    # fewest diverged windows first: a mean over the windows left would favour losing some
    best = min(errors, key=lambda c: (diverged[c], errors[c]))
    return best, errors


# The horizon the length is chosen at: NanoBench's longest (50 steps at 100 Hz), the one
# `bench/accuracy.py` scores.
ONLINE_FORCE_HORIZON_S = 0.5


def online_force_record(
    model: Any,
    datasets: Sequence[FlightDataset],
    *,
    chosen_on: str = "training flights",
    horizon_s: float = ONLINE_FORCE_HORIZON_S,
) -> dict[str, Any]:
    """model.json's ``online_force``: the length `choose_online_force_s` picks on `datasets`
    with RK4 rollouts, and the position error at the horizon of each candidate (m; None where
    every window diverged); a length of 0 with the reason where the flights hold no window
    that long.

    Parameters
    ----------
    model
        A fitted model.
    datasets
        Flights it may be chosen on, never those it is scored on: its validation flights, or
        the ones it was fitted on.
    chosen_on
        Which those are, for the record (``"validation flights"``, ``"training flights"``).
    horizon_s
        Horizon of the rollouts that choose (s).
    """
    record: dict[str, Any] = {"chosen_on": chosen_on, "horizon_s": float(horizon_s)}
    record["integrator"] = "rk4"
    try:
        length_s, errors = choose_online_force_s(
            model, datasets, horizon_s=horizon_s, integrator="rk4"
        )
    except ValidationError:  # no window that long: the model alone, and the record says why
        reason = f"no {chosen_on[:-1]} holds a {horizon_s:g} s window"
        return {**record, "length_s": 0.0, "pos_err_m": {}, "not_chosen": reason}
    # None where every window diverged (model.json holds no infinity)
    finite = {f"{c:g}": (e if math.isfinite(e) else None) for c, e in errors.items()}
    return {**record, "length_s": length_s, "pos_err_m": finite}


def model_online_force_s(model: Any) -> float:
    """The online force length (s) a model's fit chose (`online_force_record`), 0 for a model
    without one (an object built from parameters, a folder written before the record).

    Parameters
    ----------
    model
        A model, fitted or built.
    """
    record = getattr(model, "online_force_", None)
    if not isinstance(record, dict):
        return 0.0
    length_s = record.get("length_s")
    if not (isinstance(length_s, int | float) and math.isfinite(length_s) and length_s >= 0):
        raise ValidationError(
            f"{getattr(model, 'name', 'model')}: model.json's online_force.length_s is "
            f"{length_s!r}, not 0 or a positive number of seconds; fit the model again"
        )
    return float(length_s)
