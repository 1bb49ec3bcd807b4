"""The grey-box of attitude-setpoint controls (``attitude_thrust``): the closed inner loop.

The vehicle's own attitude and rate loops are closed on board, so the model is of that loop
(`sysid.models.attitude_loop`), not of the motors:

- translation: the rigid body of `sysid.rigid_body` with the specific thrust a fitted
  polynomial of the lagged collective thrust, ``A = k0 + k1 u1 + k2 u1^2`` (m/s^2, ``u1`` in
  [0, 1] by its declared range), body-frame drag and, optionally, a constant external
  acceleration per training flight;
- rotation: per body axis, ``alpha = kp e - kd w + kff w_sp + b`` (rad/s^2) with ``e`` the
  attitude error to the lagged setpoint; the on-board loop cancels the gyroscopic term, so
  the model has none.

Two first-order lags: one for the thrust, one shared by the setpoint's quaternion and body
rates (the inner loop and the motors). The translation is fitted on the acceleration targets:
for a fixed thrust lag every coefficient enters linearly, so `fit_loop` profiles them out by
(bounded) linear least squares and searches the lag on their residuals
(`sysid.models.attitude_loop.best_lag`). The rotation is fitted on its output error
(`sysid.models.attitude_loop.fit_loop_axes`): the response to the setpoint simulated per axis
against the measured angles and rates, since the attitude error a stiff loop leaves is the size
of the attitude noise and an equation-error fit on it comes out attenuated many times over.
Standard errors are the least-squares ones with the residual variance inflated for
autocorrelation, as the linear family's. The loop itself is `AttitudeLoop`
(`sysid.models.greybox._loop`); `fit_loop` returns it inside the grey-box's parameter record.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import lsq_linear

from sysid.frames import GRAVITY_M_S2
from sysid.input_lag import apply_input_lag
from sysid.models.attitude_loop import best_lag, fit_loop_axes
from sysid.models.base import FlightArrays, autocorrelation_factor
from sysid.models.greybox._loop import AttitudeLoop
from sysid.models.greybox._params import THRUST_MAPS, FitSettings
from sysid.models.greybox._state import GreyBoxParams
from sysid.rigid_body import rotation_matrix
from sysid.vehicles import Vehicle

AXES = ("roll", "pitch", "yaw")
LOOP_FORM = (
    "attitude_thrust: the on-board attitude loop is modelled per axis as alpha = kp e - kd w "
    "+ kff w_sp + b, e the attitude error (sin of the angle times its axis, body FRD) to the "
    "lagged setpoint; the thrust as A = k0 + k1 u1 + k2 u1^2 through its own lag; no "
    "gyroscopic term (the loop cancels it) and no motor geometry"
)


# -- fitting ---------------------------------------------------------------------------------


@dataclass
class _Rows:
    """The kept rows of every flight, with what the fit needs of them."""

    flights: list[FlightArrays]
    states: np.ndarray
    targets: np.ndarray
    flight: np.ndarray
    rot: np.ndarray
    v_body: np.ndarray

    @classmethod
    def of(cls, flights: list[FlightArrays]) -> _Rows:
        s = np.concatenate([f.states[f.keep] for f in flights])
        d = np.concatenate([f.targets[f.keep] for f in flights])
        which = np.concatenate([np.full(int(f.keep.sum()), i) for i, f in enumerate(flights)])
        rot = rotation_matrix(s[:, 6:9])
        v_body = np.einsum("nji,nj->ni", rot, s[:, 3:6])
        return cls(flights, s, d, which, rot, v_body)

    def lagged(self, columns: slice, lag_s: float) -> np.ndarray:
        """The inputs `columns` of every flight through a lag of `lag_s`, kept rows."""
        parts = []
        for f in self.flights:
            u = f.inputs[:, columns]
            lag = np.full(u.shape[1], lag_s)
            parts.append(apply_input_lag(u, f.dt_s, lag if lag_s > 0 else None)[f.keep])
        return np.concatenate(parts)


def _solve(
    x: np.ndarray, y: np.ndarray, lower: np.ndarray, flight: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float, list[int]]:
    """Bounded least squares: coefficients, standard errors, residual sum of squares and the
    indices of the coefficients on their bound."""
    scale = np.sqrt((x**2).mean(axis=0))
    scale = np.where(scale > 1e-12, scale, 1.0)
    free = np.isinf(lower)
    if free.all():
        coef = np.linalg.lstsq(x / scale, y, rcond=None)[0] / scale
    else:
        res = lsq_linear(x / scale, y, bounds=(lower * scale, np.inf), method="bvls")
        coef = res.x / scale
    r = y - x @ coef
    rss = float(r @ r)
    dof = max(len(y) - x.shape[1], 1)
    var = rss / dof * autocorrelation_factor(r, flight)
    cov = var * np.linalg.pinv(x.T @ x)
    at_bound = [j for j in np.flatnonzero(~free) if coef[j] - lower[j] <= 1e-9]
    return coef, np.sqrt(np.clip(np.diag(cov), 0.0, None)), rss, at_bound


def _translation(
    settings: FitSettings, rows: _Rows, lag_s: float
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], float, list[str]]:
    """Thrust map, drag and external accelerations for a thrust lag: values, errors, RSS."""
    u1 = rows.lagged(slice(0, 1), lag_s)[:, 0]
    z_world = rows.rot[:, :, 2]
    y = (rows.targets[:, 3:6] - np.array([0.0, 0.0, GRAVITY_M_S2])).ravel()
    blocks, names, lower = [], [], []
    for j in THRUST_MAPS[settings.thrust_map]:
        blocks.append((-z_world * (u1**j)[:, None]).ravel())
        names.append(("thrust_coef", j))
        lower.append(0.0 if j == 2 and settings.thrust_map != "signed" else -np.inf)
    drags = {"linear": ("drag",), "quadratic": ("drag", "drag_quadratic")}.get(settings.drag, ())
    for name in drags:
        vb = rows.v_body if name == "drag" else np.abs(rows.v_body) * rows.v_body
        for k in range(3):
            blocks.append((-rows.rot[:, :, k] * vb[:, k : k + 1]).ravel())
            names.append((name, k))
            lower.append(0.0)
    n_flights = len(rows.flights)
    if settings.external_force:
        for i in range(n_flights):
            for k in range(3):
                col = np.zeros((len(u1), 3))
                col[rows.flight == i, k] = 1.0
                blocks.append(col.ravel())
                names.append(("accel_ext", 3 * i + k))
                lower.append(-np.inf)
    x = np.stack(blocks, axis=1)
    coef, se, rss, bound = _solve(x, y, np.array(lower), np.repeat(rows.flight, 3))
    values = {
        "thrust_coef": np.zeros(3),
        "drag": np.zeros(3),
        "drag_quadratic": np.zeros(3),
        "accel_ext": np.zeros(3 * n_flights),
    }
    errors = {k: np.zeros_like(v) for k, v in values.items()}
    for (name, k), c, e in zip(names, coef, se, strict=True):
        values[name][k], errors[name][k] = c, e
    labels = [f"{names[j][0]}[{names[j][1]}]" for j in bound]
    return values, errors, rss, labels


def fit_loop(
    settings: FitSettings, flights: list[FlightArrays], vehicle: Vehicle
) -> tuple[GreyBoxParams, dict[str, Any]]:
    """Fit the loop on `flights` (inputs in the control space): the model's parameter record
    and the identification record (``at_bound``, ``not_identified``, ``findings``).

    Parameters
    ----------
    settings
        The fit's settings (`GreyBox` hyperparameters, input columns).
    flights
        Training flights' arrays (`sysid.models.base.flight_arrays`).
    vehicle
        The vehicle (its motor time constant is the ``nominal`` lag); no geometry is used.
    """
    rows = _Rows.of(flights)
    columns = settings.input_columns
    has_rates = "wsp_x" in columns
    lag_mode = settings.input_lag
    # no motor model here: "nominal" is the vehicle's motor time constant for both lags
    nominal = vehicle.motor_time_constant_s if lag_mode == "nominal" else 0.0
    if lag_mode == "fit":
        lag_t = best_lag(lambda tau: _translation(settings, rows, tau)[2])
        axes = fit_loop_axes(flights, has_rates)
    else:
        lag_t = float(nominal)
        axes = fit_loop_axes(flights, has_rates, lag_s=float(nominal))
    lag_a = axes.lag_s
    trans, trans_se, _, at_bound = _translation(settings, rows, lag_t)
    rot = {k: axes.vector(k) for k in ("kp", "kd", "kff", "bias")}
    rot_se = {k: axes.stderr(k) for k in rot}
    ext = trans["accel_ext"].reshape(-1, 3)
    loop = AttitudeLoop(
        thrust_coef=trans["thrust_coef"],
        kp=rot["kp"],
        kd=rot["kd"],
        kff=rot["kff"],
        bias=rot["bias"],
        drag=trans["drag"],
        drag_quadratic=trans["drag_quadratic"],
        accel_ext=ext.mean(axis=0),
        has_rates=has_rates,
        stderr={
            "thrust_coef": trans_se["thrust_coef"],
            "drag": trans_se["drag"],
            "drag_quadratic": trans_se["drag_quadratic"],
            **rot_se,
        },
    )
    # the rigid-body view of the loop, for the readers of a grey-box's coefficients; no
    # motors, no gyroscopic term (isotropic inertia), no battery
    params = GreyBoxParams(
        vehicle=vehicle,
        inertia_kg_m2=np.ones(3),
        input_lag_s=np.array([lag_t if c == "u1" else lag_a for c in columns], dtype=float),
        thrust_coef=loop.thrust_coef.copy(),
        collective_gain=0.0,
        moment_gain=loop.kp.copy(),
        motor_gain=np.zeros(0),
        thrust_tilt=np.zeros(2),
        vbat_mode=settings.vbat_mode,
        vbat_exponent=0.0,
        vbat_ref_v=1.0,
        vbat_offset=0.0,
        drag_per_s=loop.drag.copy(),
        drag_quadratic_per_m=loop.drag_quadratic.copy(),
        accel_ext_per_flight=ext,
        accel_ext_m_s2=loop.accel_ext.copy(),
        stderr={
            "thrust_coef": loop.stderr["thrust_coef"],
            "moment_gain": loop.stderr["kp"],
            "drag": loop.stderr["drag"],
        },
        loop=loop,
    )
    not_identified = axes.not_identified()
    for i, axis in enumerate(AXES):
        if has_rates and not rot_se["kff"][i] >= 0:
            not_identified.append(
                f"loop_kff[{i}] ({axis}): not identified (the {axis} body-rate setpoint is "
                "constant in these flights), left at 0"
            )
    findings = [LOOP_FORM, f"fitted lags: thrust {lag_t:.3f} s, setpoint {lag_a:.3f} s"]
    return params, {"at_bound": at_bound, "not_identified": not_identified, "findings": findings}
