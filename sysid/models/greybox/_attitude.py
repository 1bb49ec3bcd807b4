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
autocorrelation, as the linear family's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.optimize import lsq_linear

from sysid.errors import FitError
from sysid.frames import GRAVITY_M_S2
from sysid.input_lag import apply_input_lag
from sysid.models.attitude_loop import (
    attitude_error,
    best_lag,
    fit_loop_axes,
    from_json_stderr,
    json_stderr,
)
from sysid.models.base import FlightArrays, autocorrelation_factor, coefficient
from sysid.models.greybox._params import THRUST_MAPS
from sysid.rigid_body import rigid_body_derivative, rigid_body_partials, rotation_matrix

if TYPE_CHECKING:
    from sysid.models.greybox._model import GreyBox

AXES = ("roll", "pitch", "yaw")
ATTITUDE_KIND = "attitude_thrust"
LOOP_FORM = (
    "attitude_thrust: the on-board attitude loop is modelled per axis as alpha = kp e - kd w "
    "+ kff w_sp + b, e the attitude error (sin of the angle times its axis, body FRD) to the "
    "lagged setpoint; the thrust as A = k0 + k1 u1 + k2 u1^2 through its own lag; no "
    "gyroscopic term (the loop cancels it) and no motor geometry"
)


@dataclass
class AttitudeLoop:
    """The fitted loop: thrust map, per-axis gains, drag and external acceleration."""

    thrust_coef: np.ndarray  # (3,) k0 k1 k2, m/s^2 at u1 in [0, 1]
    kp: np.ndarray  # (3,) 1/s^2
    kd: np.ndarray  # (3,) 1/s
    kff: np.ndarray  # (3,) 1/s (0 without body-rate setpoints)
    bias: np.ndarray  # (3,) rad/s^2
    drag: np.ndarray  # (3,) 1/s, body FRD
    drag_quadratic: np.ndarray  # (3,) 1/m
    accel_ext: np.ndarray  # (3,) m/s^2 NED, the mean over the training flights
    has_rates: bool
    stderr: dict[str, Any] = field(default_factory=dict)

    # -- the model ---------------------------------------------------------------------
    def input_map(
        self, s: np.ndarray, u: np.ndarray, partials: bool
    ) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray] | None]:
        """Specific thrust ``(n,)``, alpha ``(n, 3)`` and, if asked, their partials."""
        u1 = u[:, 0]
        k0, k1, k2 = self.thrust_coef
        thrust = k0 + k1 * u1 + k2 * u1**2
        e, de_ds, de_dq = attitude_error(s[:, 6:9], u[:, 1:5], partials)
        alpha = self.kp * e - self.kd * s[:, 9:12] + self.bias
        if self.has_rates:
            alpha = alpha + self.kff * u[:, 5:8]
        if not partials:
            return thrust, alpha, None
        n, m = u.shape
        d_thrust = np.zeros((n, m))
        d_thrust[:, 0] = k1 + 2.0 * k2 * u1
        dalpha_ds = np.zeros((n, 3, 12))
        dalpha_ds[:, :, 6:9] = self.kp[None, :, None] * de_ds
        dalpha_ds[:, [0, 1, 2], [9, 10, 11]] = -self.kd
        dalpha_du = np.zeros((n, 3, m))
        dalpha_du[:, :, 1:5] = self.kp[None, :, None] * de_dq
        if self.has_rates:
            dalpha_du[:, [0, 1, 2], [5, 6, 7]] = self.kff
        return thrust, alpha, {"thrust": d_thrust, "alpha_s": dalpha_ds, "alpha_u": dalpha_du}

    def _body(self) -> dict[str, Any]:
        return {
            "inertia_kg_m2": np.ones(3),  # isotropic: no gyroscopic term
            "drag_per_s": self.drag,
            "drag_quadratic_per_m": self.drag_quadratic,
            "accel_ext_m_s2": self.accel_ext,
        }

    def derivative(self, s: np.ndarray, u: np.ndarray) -> np.ndarray:
        """State derivative ``(n, 12)`` of states ``(n, 12)`` and lagged inputs ``(n, m)``."""
        thrust, alpha, _ = self.input_map(s, u, partials=False)
        return rigid_body_derivative(s, thrust, alpha, **self._body())

    def jacobians(self, s: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Analytic ``A`` ``(n, 12, 12)`` and ``B`` ``(n, 12, m)``."""
        thrust, alpha, d = self.input_map(s, u, partials=True)
        assert d is not None
        terms = rigid_body_partials(s, thrust, alpha, **self._body())
        a = terms.df_ds + terms.df_dalpha @ d["alpha_s"]
        b = terms.df_dA[:, :, None] * d["thrust"][:, None, :] + terms.df_dalpha @ d["alpha_u"]
        return a, b

    def hover_input(self, m: int) -> np.ndarray:
        """Lagged input ``(m,)`` of a level hover at yaw 0: the thrust that holds the weight."""
        u = np.zeros(m)
        k0, k1, k2 = self.thrust_coef
        target = GRAVITY_M_S2 - self.accel_ext[2]
        if not (k1 or k2):
            raise FitError(
                "greybox: the fitted thrust map of the setpoint's thrust is flat (k1 = k2 = 0), "
                "so no thrust holds a hover; fit on flights whose thrust setpoint varies"
            )
        roots = np.roots([k2, k1, k0 - target]) if k2 else np.array([(target - k0) / k1])
        real = roots[np.isreal(roots)].real
        u[0] = real[real >= 0].min() if (real >= 0).any() else real.max()
        u[1] = 1.0
        return u

    # -- storage -----------------------------------------------------------------------
    def to_state(self) -> dict[str, Any]:
        """The fitted values for model.json's ``state``."""
        return {
            "thrust_coef": self.thrust_coef,
            "kp": self.kp,
            "kd": self.kd,
            "kff": self.kff,
            "bias": self.bias,
            "drag": self.drag,
            "drag_quadratic": self.drag_quadratic,
            "accel_ext": self.accel_ext,
            "has_rates": self.has_rates,
            "stderr": {k: json_stderr(v) for k, v in self.stderr.items()},
        }

    @classmethod
    def from_state(cls, st: dict[str, Any]) -> AttitudeLoop:
        """The loop from `to_state`'s dict (read back from JSON)."""
        vec = {k: np.asarray(st[k], dtype=float) for k in st if k not in ("has_rates", "stderr")}
        stderr = {k: from_json_stderr(v) for k, v in st["stderr"].items()}
        return cls(**vec, has_rates=bool(st["has_rates"]), stderr=stderr)

    def coefficients(self, lags: tuple[float, float]) -> dict[str, Any]:
        """model.json coefficients of the loop, with standard errors."""
        se = self.stderr
        out = {
            f"thrust_k{j}_m_s2": coefficient(
                self.thrust_coef[j],
                None if se.get("thrust_coef") is None else se["thrust_coef"][j],
                f"m/s^2 at collective thrust u1 normalised to [0, 1] (u1^{j})",
            )
            for j in range(3)
        }
        units = {"kp": "1/s^2", "kd": "1/s", "kff": "1/s", "bias": "rad/s^2"}
        for name, unit in units.items():
            out[f"loop_{name}"] = coefficient(
                getattr(self, name), json_stderr(se.get(name)), f"{unit}, per axis roll, pitch, yaw"
            )
        out["thrust_lag_s"] = coefficient(lags[0], None, "s (first-order lag of u1)")
        out["setpoint_lag_s"] = coefficient(lags[1], None, "s (first-order lag of qsp, wsp)")
        out["drag_per_s"] = coefficient(self.drag, se.get("drag"), "1/s, body FRD")
        out["drag_quadratic_per_m"] = coefficient(
            self.drag_quadratic, se.get("drag_quadratic"), "1/m, body FRD"
        )
        out["accel_ext_m_s2"] = coefficient(self.accel_ext, None, "m/s^2 NED, mean of flights")
        return out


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
    model: GreyBox, rows: _Rows, lag_s: float
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], float, list[str]]:
    """Thrust map, drag and external accelerations for a thrust lag: values, errors, RSS."""
    u1 = rows.lagged(slice(0, 1), lag_s)[:, 0]
    z_world = rows.rot[:, :, 2]
    y = (rows.targets[:, 3:6] - np.array([0.0, 0.0, GRAVITY_M_S2])).ravel()
    blocks, names, lower = [], [], []
    for j in THRUST_MAPS[model.thrust_map]:
        blocks.append((-z_world * (u1**j)[:, None]).ravel())
        names.append(("thrust_coef", j))
        lower.append(0.0 if j == 2 else -np.inf)
    drags = {"linear": ("drag",), "quadratic": ("drag", "drag_quadratic")}.get(model.drag, ())
    for name in drags:
        vb = rows.v_body if name == "drag" else np.abs(rows.v_body) * rows.v_body
        for k in range(3):
            blocks.append((-rows.rot[:, :, k] * vb[:, k : k + 1]).ravel())
            names.append((name, k))
            lower.append(0.0)
    n_flights = len(rows.flights)
    if model.external_force:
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


def fit_loop(model: GreyBox, flights: list[FlightArrays]) -> dict[str, Any]:
    """Fit the loop on `flights` (inputs in the control space), set it on `model`, and
    return the identification record (``at_bound``, ``not_identified``, ``findings``).

    Parameters
    ----------
    model
        The grey-box being fitted: hyperparameters, ``input_columns_`` set.
    flights
        Training flights' arrays (`sysid.models.base.flight_arrays`).
    """
    rows = _Rows.of(flights)
    columns = model.input_columns_
    has_rates = "wsp_x" in columns
    lag_mode = model.input_lag
    # no motor model here: "nominal" is the vehicle's motor time constant for both lags
    nominal = model.vehicle_.motor_time_constant_s if lag_mode == "nominal" else 0.0
    if lag_mode == "fit":
        lag_t = best_lag(lambda tau: _translation(model, rows, tau)[2])
        axes = fit_loop_axes(flights, has_rates)
    else:
        lag_t = float(nominal)
        axes = fit_loop_axes(flights, has_rates, lag_s=float(nominal))
    lag_a = axes.lag_s
    trans, trans_se, _, at_bound = _translation(model, rows, lag_t)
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
    model.loop_ = loop
    model.input_lag_s_ = np.array([lag_t if c == "u1" else lag_a for c in columns], dtype=float)
    model.thrust_coef_ = loop.thrust_coef.copy()
    model.moment_gain_ = loop.kp.copy()
    model.drag_per_s_ = loop.drag.copy()
    model.drag_quadratic_per_m_ = loop.drag_quadratic.copy()
    model.accel_ext_per_flight_ = ext
    model.accel_ext_m_s2_ = loop.accel_ext.copy()
    model.stderr_ = {
        "thrust_coef": loop.stderr["thrust_coef"],
        "moment_gain": loop.stderr["kp"],
        "drag": loop.stderr["drag"],
    }
    not_identified = axes.not_identified()
    for i, axis in enumerate(AXES):
        if has_rates and not rot_se["kff"][i] >= 0:
            not_identified.append(
                f"loop_kff[{i}] ({axis}): not identified (the {axis} body-rate setpoint is "
                "constant in these flights), left at 0"
            )
    findings = [LOOP_FORM, f"fitted lags: thrust {lag_t:.3f} s, setpoint {lag_a:.3f} s"]
    return {"at_bound": at_bound, "not_identified": not_identified, "findings": findings}


def loop_lags(model: GreyBox) -> tuple[float, float]:
    """The (thrust, setpoint) lags (s) of a fitted attitude-thrust grey-box."""
    lags = np.asarray(model.input_lag_s_, dtype=float)
    columns = list(model.input_columns_)
    lag_t = float(lags[columns.index("u1")])
    lag_a = float(lags[columns.index("qsp_w")])
    return lag_t, lag_a
