"""The closed inner loop behind attitude-setpoint controls (control kind ``attitude_thrust``).

A vehicle flown through attitude setpoints (mavros ``setpoint_raw/target_attitude``) closes its
attitude and rate loops on board. The physics families model that loop, per body axis, as a
second-order response to the attitude error, the setpoint reaching it through a first-order
lag (the lag of the inner loop and the motors)::

    e     = 2 p_w p_v,  p = q^-1 (x) q_sp / |q_sp|        (sin of the error angle times its axis,
                                                          body FRD, as the Lee controller's e_R)
    alpha = kp * e - kd * w + kff * w_sp + b              (rad/s^2, per axis)

and the collective thrust reaches the acceleration through a fitted map of ``u1``. This module
holds the attitude error with its analytic partials (`attitude_error`), shared by `Linear`
(which linearises it about hover) and `GreyBox` (which keeps it whole), and the bounded search
of a lag (`best_lag`) that both fit by: for a fixed lag every other coefficient enters
linearly, so each lag is profiled out by least squares.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import minimize_scalar

SETPOINT_QUATERNION = ("qsp_w", "qsp_x", "qsp_y", "qsp_z")
SETPOINT_RATES = ("wsp_x", "wsp_y", "wsp_z")
LAG_SEARCH_S = (0.0, 0.3)
_CONJ = np.array([1.0, -1.0, -1.0, -1.0])


def euler_quaternion(euler: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Quaternions ``(n, 4)`` of ZYX Euler angles ``(n, 3)`` and their partials ``(n, 4, 3)``.

    Parameters
    ----------
    euler
        Roll, pitch, yaw ``(n, 3)`` (rad).
    """
    half = 0.5 * np.asarray(euler, dtype=float)
    c, s = np.cos(half), np.sin(half)
    cr, cp, cy = c.T
    sr, sp, sy = s.T
    q = np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=1,
    )
    # d/droll: cr -> -sr/2, sr -> cr/2; likewise for pitch and yaw
    dq = np.empty((len(q), 4, 3))
    dq[:, :, 0] = 0.5 * np.stack(
        [
            -sr * cp * cy + cr * sp * sy,
            cr * cp * cy + sr * sp * sy,
            -sr * sp * cy + cr * cp * sy,
            -sr * cp * sy - cr * sp * cy,
        ],
        axis=1,
    )
    dq[:, :, 1] = 0.5 * np.stack(
        [
            -cr * sp * cy + sr * cp * sy,
            -sr * sp * cy - cr * cp * sy,
            cr * cp * cy - sr * sp * sy,
            -cr * sp * sy - sr * cp * cy,
        ],
        axis=1,
    )
    dq[:, :, 2] = 0.5 * np.stack(
        [
            -cr * cp * sy + sr * sp * cy,
            -sr * cp * sy - cr * sp * cy,
            -cr * sp * sy + sr * cp * cy,
            cr * cp * cy + sr * sp * sy,
        ],
        axis=1,
    )
    return q, dq


def _left(a: np.ndarray) -> np.ndarray:
    """``L(a)`` ``(n, 4, 4)`` with ``a (x) b = L(a) b``."""
    w, x, y, z = a.T
    return np.stack(
        [
            np.stack([w, -x, -y, -z], axis=1),
            np.stack([x, w, -z, y], axis=1),
            np.stack([y, z, w, -x], axis=1),
            np.stack([z, -y, x, w], axis=1),
        ],
        axis=1,
    )


def _right(b: np.ndarray) -> np.ndarray:
    """``R(b)`` ``(n, 4, 4)`` with ``a (x) b = R(b) a``."""
    w, x, y, z = b.T
    return np.stack(
        [
            np.stack([w, -x, -y, -z], axis=1),
            np.stack([x, w, z, -y], axis=1),
            np.stack([y, -z, w, x], axis=1),
            np.stack([z, y, -x, w], axis=1),
        ],
        axis=1,
    )


def attitude_error(
    euler: np.ndarray, q_sp: np.ndarray, partials: bool = False
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Attitude error ``e`` ``(n, 3)`` (body FRD) and, if asked, ``de/deuler`` ``(n, 3, 3)``
    and ``de/dq_sp`` ``(n, 3, 4)``.

    ``e = 2 p_w p_v`` with ``p = q^-1 (x) q_sp / |q_sp|``: the sine of the angle from the
    attitude to the setpoint times its axis, the same for ``q_sp`` and ``-q_sp``, and for a
    setpoint of any norm (a lagged setpoint, an optimiser's decision).

    Parameters
    ----------
    euler
        Attitude ``(n, 3)``: roll, pitch, yaw (rad, ZYX).
    q_sp
        Setpoint quaternions ``(n, 4)``, scalar first, any nonzero norm.
    partials
        Also return the partials.
    """
    q, dq = euler_quaternion(euler)
    q_sp = np.asarray(q_sp, dtype=float)
    norm = np.linalg.norm(q_sp, axis=1, keepdims=True)
    norm = np.where(norm > 1e-9, norm, 1.0)
    r = q_sp / norm
    conj = q * _CONJ
    left = _left(conj)
    p = np.einsum("nij,nj->ni", left, r)
    e = 2.0 * p[:, :1] * p[:, 1:]
    if not partials:
        return e, None, None
    de_dp = np.zeros((len(p), 3, 4))
    de_dp[:, :, 0] = 2.0 * p[:, 1:]
    de_dp[:, [0, 1, 2], [1, 2, 3]] = 2.0 * p[:, :1]
    dr_dqsp = (np.eye(4)[None] - r[:, :, None] * r[:, None, :]) / norm[:, :, None]
    de_dqsp = de_dp @ left @ dr_dqsp
    de_deuler = de_dp @ _right(r) @ (_CONJ[None, :, None] * dq)
    return e, de_deuler, de_dqsp


def best_lag(cost: Callable[[float], float], bounds: tuple[float, float] = LAG_SEARCH_S) -> float:
    """The lag (s) in `bounds` that minimises ``cost(lag)`` (bounded Brent search).

    Parameters
    ----------
    cost
        The residual sum of squares of a fit with the given lag, every other coefficient
        profiled out.
    bounds
        Search interval (s).
    """
    result = minimize_scalar(cost, bounds=bounds, method="bounded", options={"xatol": 2e-4})
    lag = float(result.x)
    # the bounded search never evaluates the ends: a lag of (almost) none is the left one
    return bounds[0] if cost(bounds[0]) <= result.fun else lag


# -- the per-axis response, fitted on its output ----------------------------------------------

# Constant inputs run through the filters before each flight, so that the simulated response
# starts settled on the flight's first setpoint (s).
SETTLE_S = 3.0
AXES = ("roll", "pitch", "yaw")


@dataclass(frozen=True)
class AxisResponse:
    """One axis of the loop, ``x'' = kp (r - x) - kd x' + kff w_sp + b`` with ``r`` the setpoint
    angle through a first-order lag of ``lag_s``; standard errors alongside (``nan``: none)."""

    kp: float
    kd: float
    kff: float
    bias: float
    lag_s: float
    stderr: tuple[float, float, float, float, float]
    rms_rad: float  # RMS of the attitude residual (rad)


class AxisSignals:
    """One flight and one body axis: what the simulated response is compared with.

    The axis's coordinate is the body rate integrated, ``x = int w_i dt``; the setpoint in the
    same coordinate is ``r = x + e_i`` with ``e`` the attitude error to the (lagged) setpoint
    quaternion, so that a heading error couples roll and pitch as the loop sees them.
    """

    def __init__(
        self,
        states: np.ndarray,
        q_sp: np.ndarray,
        w_sp: np.ndarray | None,
        keep: np.ndarray,
        dt_s: float,
        axis: int,
    ) -> None:
        self.euler = states[:, 6:9]
        self.q_sp = q_sp
        self.rate = states[:, 9 + axis]
        self.angle = np.concatenate([[0.0], np.cumsum(self.rate[:-1]) * dt_s])
        self.rate_setpoint = np.zeros(len(states)) if w_sp is None else w_sp[:, axis]
        self.keep = keep
        self.dt_s = dt_s
        self.axis = axis
        self._setpoint: dict[float, tuple[np.ndarray, np.ndarray]] = {}

    def setpoint(self, lag_s: float) -> tuple[np.ndarray, np.ndarray]:
        """The axis's setpoint ``r`` and body-rate setpoint, both through a lag of `lag_s`."""
        hit = self._setpoint.get(lag_s)
        if hit is None:
            q = _lagged(self.q_sp, self.dt_s, lag_s)
            e, _, _ = attitude_error(self.euler, q)
            ws = _lagged(self.rate_setpoint[:, None], self.dt_s, lag_s)[:, 0]
            hit = (self.angle + e[:, self.axis], ws)
            if len(self._setpoint) > 64:
                self._setpoint.clear()
            self._setpoint[lag_s] = hit
        return hit


def _lagged(u: np.ndarray, dt_s: float, lag_s: float) -> np.ndarray:
    """``u`` ``(n, k)`` through a first-order lag started at rest on its first sample."""
    from scipy.signal import lfilter

    if lag_s <= 0:
        return u
    a = np.exp(-dt_s / lag_s)
    return lfilter([1.0 - a], [1.0, -a], u, axis=0, zi=a * u[:1])[0]


def axis_signals(
    states: np.ndarray,
    q_sp: np.ndarray,
    w_sp: np.ndarray | None,
    keep: np.ndarray,
    dt_s: float,
) -> list[AxisSignals]:
    """The three axes' signals of one flight (`AxisSignals`).

    Parameters
    ----------
    states
        Measured states ``(n, 12)``.
    q_sp
        Setpoint quaternions ``(n, 4)``.
    w_sp
        Body-rate setpoints ``(n, 3)`` or None.
    keep
        Rows ``(n,)`` to score.
    dt_s
        Sample step (s).
    """
    return [AxisSignals(states, q_sp, w_sp, keep, dt_s, i) for i in range(3)]


def _simulate(theta: np.ndarray, sig: AxisSignals) -> tuple[np.ndarray, np.ndarray]:
    """Angle and rate ``(n,)`` of one axis (zero-order hold discretisation), settled first."""
    from scipy.signal import cont2discrete

    kp, kd, kff, bias, lag = theta
    r, ws = sig.setpoint(float(lag))
    n_pad = int(round(SETTLE_S / sig.dt_s))
    drive = kp * r + kff * ws + bias
    drive = np.concatenate([np.full(n_pad, drive[0]), drive])
    sys_a = np.array([[0.0, 1.0], [-kp, -kd]])
    sys_b = np.array([[0.0], [1.0]])
    ad, bd, _, _, _ = cont2discrete((sys_a, sys_b, np.eye(2), np.zeros((2, 1))), sig.dt_s)
    out = _state_recursion(ad, bd[:, 0], drive)
    return out[n_pad:, 0], out[n_pad:, 1]


def _state_recursion(ad: np.ndarray, bd: np.ndarray, drive: np.ndarray) -> np.ndarray:
    """States ``(n, 2)`` of ``x[k+1] = Ad x[k] + bd drive[k]`` from the steady state of the
    first drive, through lfilter: the two outputs of one second-order recursion."""
    from scipy.signal import lfilter, lfilter_zi

    (a11, a12), (a21, a22) = ad
    b1, b2 = bd
    den = np.array([1.0, -(a11 + a22), a11 * a22 - a12 * a21])
    out = np.empty((len(drive), 2))
    for j, num in enumerate(
        (np.array([0.0, b1, a12 * b2 - a22 * b1]), np.array([0.0, b2, a21 * b1 - a11 * b2]))
    ):
        out[:, j] = lfilter(num, den, drive, zi=lfilter_zi(num, den) * drive[0])[0]
    return out


def fit_axis_response(
    signals: list[AxisSignals],
    has_rates: bool,
    lag_s: float | None = None,
    start: AxisResponse | None = None,
) -> AxisResponse:
    """Fit one axis on the simulated error of its angle and rate (output error).

    An equation-error fit regresses the angular acceleration on the measured attitude error,
    which on a stiff loop is the size of the attitude noise: the gains come out attenuated
    many times over (errors in variables). Here the response is simulated from the setpoint
    alone and compared with the measured angle and rate, so the measurement noise stays in the
    residuals. Standard errors come from the Jacobian, inflated for autocorrelation.

    Parameters
    ----------
    signals
        The axis's signals of every flight (`axis_signals`).
    has_rates
        Fit the body-rate feedforward gain (where its setpoint varies).
    lag_s
        A fixed setpoint lag (s); None fits it.
    start
        A response to start from (one start); None tries a few.
    """
    from scipy.optimize import least_squares

    from sysid.models.base import autocorrelation_factor

    use_ff = has_rates and any(np.ptp(s.rate_setpoint) > 1e-9 for s in signals)
    # the integrated rate drifts from flight to flight: each flight's own spread
    angle_scale = max(float(np.mean([np.std(s.angle) for s in signals])), 1e-4)
    rate_scale = max(float(np.std(np.concatenate([s.rate for s in signals]))), 1e-3)

    def residuals(theta: np.ndarray) -> np.ndarray:
        lag = theta[-1] if lag_s is None else lag_s
        bias = theta[-2] if lag_s is None else theta[-1]
        full = np.array([theta[0], theta[1], theta[2] if use_ff else 0.0, bias, lag])
        parts = []
        for sig in signals:
            x, v = _simulate(full, sig)
            k = sig.keep
            parts += [(x[k] - sig.angle[k]) / angle_scale, (v[k] - sig.rate[k]) / rate_scale]
        return np.concatenate(parts)

    best = None
    starts = [(150.0, 0.05, None), (400.0, 0.1, None)] if start is None else [(0, 0, start)]
    for kp0, lag0, previous in starts:
        free_lag = lag_s is None
        x0 = [kp0, 2.0 * 0.8 * np.sqrt(kp0)] + ([kp0 / 8.0] if use_ff else []) + [0.0]
        if previous is not None:
            x0 = [previous.kp, previous.kd] + ([previous.kff] if use_ff else []) + [previous.bias]
        lower = [1e-3, 0.0] + ([-np.inf] if use_ff else []) + [-np.inf]
        upper = [1e5, 1e3] + ([np.inf] if use_ff else []) + [np.inf]
        if free_lag:
            x0, lower, upper = x0 + [lag0], lower + [0.0], upper + [LAG_SEARCH_S[1]]
        res = least_squares(residuals, x0, bounds=(lower, upper), x_scale="jac", max_nfev=200)
        if best is None or res.cost < best.cost:
            best = res
    assert best is not None
    theta, r = best.x, best.fun
    flight = np.concatenate([np.full(2 * int(s.keep.sum()), i) for i, s in enumerate(signals)])
    dof = max(len(r) - len(theta), 1)
    var = float(r @ r) / dof * autocorrelation_factor(r, flight)
    cov = var * np.linalg.pinv(best.jac.T @ best.jac)
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    if lag_s is not None:
        theta, se = np.append(theta, lag_s), np.append(se, np.nan)
    if not use_ff:
        theta, se = np.insert(theta, 2, 0.0), np.insert(se, 2, np.nan)
    n_angle = [int(s.keep.sum()) for s in signals]
    angle_res = np.concatenate(
        [r[2 * sum(n_angle[:i]) : 2 * sum(n_angle[:i]) + n] for i, n in enumerate(n_angle)]
    )
    return AxisResponse(
        kp=float(theta[0]),
        kd=float(theta[1]),
        kff=float(theta[2]),
        bias=float(theta[3]),
        lag_s=float(theta[4]),
        stderr=tuple(float(v) for v in se),  # type: ignore[arg-type]
        rms_rad=float(np.sqrt(np.mean(angle_res**2)) * angle_scale),
    )


# A loop gain whose standard error exceeds this fraction of its value is not identified (its
# two-sigma interval reaches half of it or beyond).
LOOP_RSE_MAX = 0.25


@dataclass(frozen=True)
class LoopFit:
    """The three axes' responses at one shared setpoint lag, and which axes the data identify."""

    axes: tuple[AxisResponse, AxisResponse, AxisResponse]
    lag_s: float
    identified: tuple[bool, bool, bool]

    def vector(self, name: str) -> np.ndarray:
        """One coefficient ``(3,)`` of the axes: ``kp``, ``kd``, ``kff`` or ``bias``."""
        return np.array([getattr(a, name) for a in self.axes])

    def stderr(self, name: str) -> np.ndarray:
        """Its standard errors ``(3,)`` (nan: not fitted)."""
        index = ("kp", "kd", "kff", "bias", "lag_s").index(name)
        return np.array([a.stderr[index] for a in self.axes])

    def not_identified(self) -> list[str]:
        """A sentence per axis the data do not determine (relative error over `LOOP_RSE_MAX`)."""
        out = []
        for i, axis in enumerate(AXES):
            if not self.identified[i]:
                a = self.axes[i]
                rse = a.stderr[0] / abs(a.kp) if a.kp else np.inf
                out.append(
                    f"loop_kp[{i}] ({axis}): not identified from these flights (relative "
                    f"standard error {100 * rse:.0f} %: the {axis} setpoint is too weakly "
                    "excited for the noise in these flights)"
                )
        return out


def fit_loop_axes(flights: list[Any], has_rates: bool, lag_s: float | None = None) -> LoopFit:
    """Fit the three axes of the loop on the flights' output error, at one shared lag.

    Each axis is first fitted with a lag of its own; the shared lag is the mean of the
    identified axes' lags weighted by their inverse variances; then each axis is fitted
    again at that lag (the models lag the setpoint quaternion as a whole).

    Parameters
    ----------
    flights
        `sysid.models.base.FlightArrays` of attitude-thrust flights: inputs ``u1``,
        ``qsp_*`` and, with `has_rates`, ``wsp_*`` in that order.
    has_rates
        The inputs carry the body-rate setpoint.
    lag_s
        A known setpoint lag (s); None fits it.
    """
    signals = [
        axis_signals(
            f.states, f.inputs[:, 1:5], f.inputs[:, 5:8] if has_rates else None, f.keep, f.dt_s
        )
        for f in flights
    ]
    per_axis = [[sig[i] for sig in signals] for i in range(3)]

    def identified(a: AxisResponse) -> bool:
        return bool(a.kp > 0 and a.stderr[0] / a.kp <= LOOP_RSE_MAX)

    if lag_s is None:
        free = [fit_axis_response(per_axis[i], has_rates) for i in range(3)]
        chosen = [a for a in free if identified(a) and a.stderr[4] > 0] or free
        weights = np.array([1.0 / max(a.stderr[4], 1e-6) ** 2 for a in chosen])
        lag_s = float(np.sum(weights * [a.lag_s for a in chosen]) / weights.sum())
        axes = tuple(
            fit_axis_response(per_axis[i], has_rates, lag_s=lag_s, start=free[i]) for i in range(3)
        )
    else:
        axes = tuple(fit_axis_response(per_axis[i], has_rates, lag_s=lag_s) for i in range(3))
    return LoopFit(axes, lag_s, tuple(identified(a) for a in axes))  # type: ignore[arg-type]


def json_stderr(values: np.ndarray | None) -> list[float | None] | None:
    """Standard errors as model.json holds them: a coefficient not fitted (nan) as null.

    Parameters
    ----------
    values
        Standard errors, nan where a coefficient was held, or None.
    """
    if values is None:
        return None
    return [None if not np.isfinite(v) else float(v) for v in np.ravel(values)]


def from_json_stderr(values: Any) -> np.ndarray | None:
    """`json_stderr`'s list back to an array (null as nan).

    Parameters
    ----------
    values
        A list of floats and nulls, or None.
    """
    if values is None:
        return None
    return np.array([np.nan if v is None else float(v) for v in values])


def step_response(kp: float, kd: float, lag_s: float, t_s: np.ndarray) -> np.ndarray:
    """The angle's response ``(n,)`` of a fitted axis to a unit setpoint step (small angles):
    ``x'' = kp (r_lag - x) - kd x'``, ``r_lag`` the step through the lag.

    Parameters
    ----------
    kp, kd
        The axis's gains (1/s^2, 1/s).
    lag_s
        The setpoint lag (s).
    t_s
        Times (s) from the step, uniform, starting at 0.
    """
    from scipy.signal import lsim

    if lag_s > 0:
        a = np.array([[0.0, 1.0, 0.0], [-kp, -kd, kp], [0.0, 0.0, -1.0 / lag_s]])
        b = np.array([[0.0], [0.0], [1.0 / lag_s]])
    else:
        a = np.array([[0.0, 1.0], [-kp, -kd]])
        b = np.array([[0.0], [kp]])
    c = np.zeros((1, len(a)))
    c[0, 0] = 1.0
    return lsim((a, b, c, np.zeros((1, 1))), np.ones(len(t_s)), t_s)[1]


__all__ = [
    "LAG_SEARCH_S",
    "LOOP_RSE_MAX",
    "SETPOINT_QUATERNION",
    "SETPOINT_RATES",
    "AxisResponse",
    "AxisSignals",
    "LoopFit",
    "attitude_error",
    "axis_signals",
    "best_lag",
    "euler_quaternion",
    "fit_axis_response",
    "fit_loop_axes",
    "from_json_stderr",
    "json_stderr",
    "step_response",
]
