"""Wind-aware grey-box: drag and thrust on the air-relative velocity, a wind per flight.

The angular accelerations are those of a fitted `GreyBox`; the linear ones are::

    v_air = R^T (v - w)                                  body FRD, w the wind (world NED)
    kappa = g_h sqrt(v_air,x^2 + v_air,y^2) + g_a v_air,z  thrust's air-speed dependence
    v_dot = g e3 - A(u) (1 + k_A + kappa) R e3 - R diag(d) v_air + c

with ``A(u)`` the grey-box's collective specific thrust (its thrust map, motor lag and battery
terms), ``k_A`` a thrust scale correction, ``d`` linear body drag (1/s), ``c = (0, 0, c_z)`` a
constant vertical acceleration shared by all flights (a thrust-map offset) and ``g_h``,
``g_a`` (s/m) the gains of the simulator's ``--airspeed-thrust`` (translational lift; axial inflow).

Fit: the `GreyBox` first (with a constant external acceleration per flight, so that a windy
training flight does not bias its thrust map), then ``d, g_h, g_a, k_A, c`` and one wind ``w_k``
per training flight by nonlinear least squares on ``d_vx, d_vy, d_vz``.

Adaptation (from data before a time only, ARCHITECTURE.md "models"):

- `GreyBoxWind.adapt`: the wind of a new flight by least squares of its residual acceleration
  on the wind terms over the samples with ``t < until_s``, its covariance from the Jacobian,
  inflated for autocorrelated residuals;
- `GreyBoxWind.predict_online`: an extended Kalman filter with a random-walk wind, measured by
  the forward difference of the logged velocity, so that the prediction at sample ``n`` uses
  only samples ``< n`` (a smoothed ``d_v`` target would look ahead).

Without adaptation a flight is taken as calm (``w = 0``).
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Sequence
from typing import Any, Self

import numpy as np
from scipy.optimize import least_squares

from sysid.dataset import FlightDataset
from sysid.errors import FitError
from sysid.frames import GRAVITY_M_S2
from sysid.input_lag import apply_input_lag
from sysid.models.adaptive import OnlinePrediction, WindEstimate
from sysid.models.base import (
    DynamicsModel,
    autocorrelation_factor,
    coefficient,
    dataset_hash,
    flight_arrays,
    model_inputs,
)
from sysid.models.capabilities import OnlinePredictor, OnlineWind
from sysid.models.greybox import KINDS, GreyBox
from sysid.rigid_body import (
    rigid_body_derivative,
    rigid_body_partials,
    rigid_body_row,
    rotation_matrix,
)

_EPS_M_S = 0.1  # smooths |v_air,xy| at 0 so the Jacobian exists
# Prior standard deviation of each wind component (m/s, NED): weak horizontally; tight
# vertically, where a mean wind is rare and would trade off against the thrust map.
_PRIOR_WIND_M_S = np.array([20.0, 20.0, 0.5])
_N_SHARED = 9  # d (3), g_h, g_a, k_A, c (3)
_FD_STEP = 1e-6


class GreyBoxWind(DynamicsModel, OnlineWind, OnlinePredictor):
    """Grey-box with drag and thrust on the air-relative velocity and a per-flight wind.

    Parameters
    ----------
    vehicle, thrust_map, vbat_scaling, input_lag, skip_saturated, max_nfev
        As for `GreyBox` (its fit gives the thrust map and the angular dynamics).
    airspeed_thrust
        Fit the thrust's dependence on the air-relative speed (``g_h``, ``g_a``).
    wind_walk_m_s
        Random-walk intensity of the online filter's wind (m/s per sqrt(s)).
    """

    name = "greybox-wind"
    kinds = KINDS

    def __init__(
        self,
        vehicle: str | None = None,
        thrust_map: str = "polynomial",
        vbat_scaling: bool | str | None = None,
        input_lag: str = "fit",
        airspeed_thrust: bool = True,
        wind_walk_m_s: float = 1.0,
        skip_saturated: bool = True,
        max_nfev: int | None = None,
    ) -> None:
        self.vehicle = vehicle
        self.thrust_map = thrust_map
        self.vbat_scaling = vbat_scaling
        self.input_lag = input_lag
        self.airspeed_thrust = airspeed_thrust
        self.wind_walk_m_s = wind_walk_m_s
        self.skip_saturated = skip_saturated
        self.max_nfev = max_nfev

    # -- fitting ------------------------------------------------------------------------
    def fit(self, train: Sequence[FlightDataset], *, val: Sequence[FlightDataset] = ()) -> Self:
        """Fit the grey-box, then the air-relative terms and one wind per training flight.

        Parameters
        ----------
        train
            Training flights, with derivative targets (``d_<state>`` columns) and one control kind.
        val
            Validation flights for the grey-box's fit; may be empty.
        """
        start = time.perf_counter()
        base = GreyBox(
            vehicle=self.vehicle,
            thrust_map=self.thrust_map,
            vbat_scaling=self.vbat_scaling,
            input_lag=self.input_lag,
            drag="linear",
            external_force=False,
            skip_saturated=self.skip_saturated,
            max_nfev=self.max_nfev,
        ).fit(train, val=val)
        self._adopt_base(base)
        rows = [self._rows(ds) for ds in train]
        k = len(rows)
        x0 = np.concatenate([np.full(3, 0.3), np.zeros(6), np.zeros(3 * k)])
        free = np.ones(len(x0), dtype=bool)
        free[3:5] = bool(self.airspeed_thrust)
        free[6:8] = False  # a horizontal offset is a wind's drag: only c_z is free

        def residuals(x_free: np.ndarray) -> np.ndarray:
            x = x0.copy()
            x[free] = x_free
            parts = []
            for i, (s, a, target) in enumerate(rows):
                w = x[_N_SHARED + 3 * i : _N_SHARED + 3 * i + 3]
                pred = _accel(s, a, x[:_N_SHARED], np.broadcast_to(w, (len(s), 3)))
                parts.append((pred - target).ravel())
                parts.append(w / _PRIOR_WIND_M_S)
            return np.concatenate(parts)

        sol = least_squares(residuals, x0[free], method="trf", x_scale="jac")
        x = x0.copy()
        x[free] = sol.x
        cov = _covariance(sol.jac, sol.fun, len(sol.x))
        se = np.zeros(len(x))
        se[free] = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        self.shared_ = x[:_N_SHARED]
        self.shared_stderr_ = se[:_N_SHARED]
        self.wind_per_flight_ = x[_N_SHARED:].reshape(k, 3)
        self.wind_per_flight_stderr_ = se[_N_SHARED:].reshape(k, 3)
        self.wind_m_s_ = np.zeros(3)
        self.wind_estimate_: WindEstimate | None = None
        self.training_data_ = [dataset_hash(ds) for ds in train]
        self.fit_time_s_ = time.perf_counter() - start
        return self

    def _adopt_base(self, base: GreyBox) -> None:
        self.base_ = base
        self.input_columns_ = base.input_columns_
        self.control_kind_ = base.control_kind_
        self.input_lag_s_ = base.input_lag_s_
        # The grey-box's control space is this model's: each dataset's commands normalised by
        # its own declared range (ARCHITECTURE.md, "One control space").
        self.control_normalisation_ = base.control_normalisation_

    def _rows(
        self, ds: FlightDataset, until_s: float | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """States ``(n, 12)``, specific thrust ``(n,)`` and ``d_v`` targets ``(n, 3)`` to fit.

        With `until_s`, only samples before it; the input lag runs over those samples only.
        """
        if until_s is not None:
            ds = _before(ds, until_s)
        (f,) = flight_arrays(
            [ds], self.input_columns_, family=self.name, skip_saturated=self.skip_saturated
        )
        u = apply_input_lag(f.inputs, f.dt_s, self.input_lag_s_)
        return f.states[f.keep], self._thrust(u[f.keep]), f.targets[f.keep][:, 3:6]

    def _thrust(self, u: np.ndarray) -> np.ndarray:
        """The grey-box's collective specific thrust ``A(u)`` ``(n,)`` (m/s^2).

        Read from its derivative at a level state at rest, where ``d_vz = g - A + a_ext,z``.
        """
        level = np.zeros((len(u), 12))
        d_vz = self.base_.derivative(level, u)[:, 5]
        return GRAVITY_M_S2 + float(self.base_.accel_ext_m_s2_[2]) - d_vz

    # -- prediction ---------------------------------------------------------------------
    def derivative(self, s: np.ndarray, u: np.ndarray) -> np.ndarray:
        """State derivative ``(n, 12)`` (SI units) at the current wind (`wind_m_s_`).

        Parameters
        ----------
        s
            States ``(n, 12)``: x y z (m, world NED), vx vy vz (m/s, world NED), roll pitch yaw
            (rad, ZYX Euler of body FRD in NED), wx wy wz (rad/s, body FRD).
        u
            Inputs ``(n, m)`` in the order of `input_columns` (controls, then exogenous signals
            such as ``vbat`` in V), already through the model's input lag (`model_inputs`).
        """
        s, u = self._check_arrays(s, u)
        return self._derivative_at(s, u, np.broadcast_to(self.wind_m_s_, (len(s), 3)))

    def _derivative_at(self, s: np.ndarray, u: np.ndarray, wind: np.ndarray) -> np.ndarray:
        out = np.array(self.base_.derivative(s, u), dtype=float)
        out[:, 3:6] = _accel(s, self._thrust(u), self.shared_, wind)
        return out

    def derivative_one(self, s: np.ndarray, u: np.ndarray) -> np.ndarray:
        """`derivative` of one state ``(12,)`` and input ``(m,)`` in Python floats (the hot
        path of sequential rollouts: closed-loop MPC).

        Parameters
        ----------
        s
            One state ``(12,)``, as a row of the states of `derivative`.
        u
            One lagged input ``(m,)``, as a row of the inputs of `derivative`.
        """
        out = self.base_.derivative_one(s, u)
        if np.any(self.base_.thrust_tilt_):
            level = self.base_.derivative_one(np.zeros(12), u)
            thrust = GRAVITY_M_S2 + float(self.base_.accel_ext_m_s2_[2]) - float(level[5])
        else:  # `_thrust`: at a level state the collective thrust is all of d_vz's
            thrust, _ = self.base_._input_map_one(np.asarray(u, dtype=float).reshape(-1).tolist())
        d, gains, k_a, c = _unpack(self.shared_)
        row = np.asarray(s, dtype=float).reshape(-1).tolist()
        w = np.asarray(self.wind_m_s_, dtype=float).tolist()
        cr, sr, cp, sp = math.cos(row[6]), math.sin(row[6]), math.cos(row[7]), math.sin(row[7])
        cy, sy = math.cos(row[8]), math.sin(row[8])
        dv = (row[3] - w[0], row[4] - w[1], row[5] - w[2])
        # v_air = R^T (v - w), R = Rz Ry Rx: as `_kappa`, one row
        bx = cp * cy * dv[0] + cp * sy * dv[1] - sp * dv[2]
        by = (sr * sp * cy - cr * sy) * dv[0] + (sr * sp * sy + cr * cy) * dv[1] + sr * cp * dv[2]
        bz = (cr * sp * cy + sr * sy) * dv[0] + (cr * sp * sy - sr * cy) * dv[1] + cr * cp * dv[2]
        kappa = float(gains[0]) * math.sqrt(bx * bx + by * by + _EPS_M_S**2) + float(gains[1]) * bz
        f = rigid_body_row(
            row,
            thrust * (1.0 + k_a + kappa),
            (0.0, 0.0, 0.0),
            inertia_kg_m2=(1.0, 1.0, 1.0),
            drag_per_s=d.tolist(),
            accel_ext_m_s2=c.tolist(),
            wind_m_s=w,
        )
        out = np.array(out, dtype=float)
        out[3:6] = f[3:6]
        return out

    def jacobians(self, s: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``A`` ``(n, 12, 12)`` and ``B`` ``(n, 12, m)``: the rigid body's analytic partials;
        the small air-speed thrust factor ``kappa`` by central differences.

        Parameters
        ----------
        s
            States ``(n, 12)``: x y z (m, world NED), vx vy vz (m/s, world NED), roll pitch yaw
            (rad, ZYX Euler of body FRD in NED), wx wy wz (rad/s, body FRD).
        u
            Inputs ``(n, m)`` in the order of `input_columns` (controls, then exogenous signals
            such as ``vbat`` in V), already through the model's input lag (`model_inputs`).
        """
        s, u = self._check_arrays(s, u)
        n = len(s)
        a_mat, b_mat = self.base_.jacobians(s, u)
        a_mat, b_mat = np.array(a_mat), np.array(b_mat)
        wind = np.broadcast_to(self.wind_m_s_, (n, 3))
        d, gains, k_a, c = _unpack(self.shared_)
        thrust = self._thrust(u)
        kappa = _kappa(s, wind, gains)
        terms = rigid_body_partials(
            s,
            thrust * (1.0 + k_a + kappa),
            np.zeros((n, 3)),
            inertia_kg_m2=np.ones(3),
            drag_per_s=d,
            accel_ext_m_s2=c,
            wind_m_s=wind,
        )
        d_kappa = np.zeros((n, 12))
        for j in range(3, 9):  # kappa depends on v and the attitude only
            hi, lo = s.copy(), s.copy()
            hi[:, j] += _FD_STEP
            lo[:, j] -= _FD_STEP
            d_kappa[:, j] = (_kappa(hi, wind, gains) - _kappa(lo, wind, gains)) / (2 * _FD_STEP)
        df_da = terms.df_dA[:, 3:6]
        a_mat[:, 3:6, :] = (
            terms.df_ds[:, 3:6, :] + (df_da * thrust[:, None])[:, :, None] * (d_kappa[:, None, :])
        )
        # dA/du from the grey-box's Jacobian at a level state at rest: d(d_vz)/du = -dA/du
        _, b_level = self.base_.jacobians(np.zeros((n, 12)), u)
        d_thrust = -np.asarray(b_level)[:, 5, :]
        scale = (1.0 + k_a + kappa)[:, None, None]
        b_mat[:, 3:6, :] = scale * df_da[:, :, None] * d_thrust[:, None, :]
        return a_mat, b_mat

    # -- adaptation ---------------------------------------------------------------------
    def adapt(self, data: FlightDataset, *, until_s: float) -> Self:
        """Estimate this flight's wind from its samples with ``t < until_s`` (never after).

        Least squares of the residual linear acceleration on the wind, the other
        coefficients held; sets `wind_m_s_` and `wind_estimate_` (with standard errors from
        the covariance, inflated by the residuals' autocorrelation). Returns the model.

        Parameters
        ----------
        data
            One flight with ``d_*`` targets and the model's input columns.
        until_s
            Time (s, the flight's clock): samples at or after it are not read.

        Raises
        ------
        FitError
            Fewer than 20 usable samples before `until_s`.
        """
        self.check_fitted()
        s, a, target = self._rows(data, until_s)
        if len(s) < 20:
            raise FitError(
                f"{self.name}: {data.name} has {len(s)} usable sample(s) before t = "
                f"{until_s:g} s; adapt on a longer window (--adapt-s)"
            )

        def residuals(w: np.ndarray) -> np.ndarray:
            pred = _accel(s, a, self.shared_, np.broadcast_to(w, (len(s), 3)))
            return np.concatenate([(pred - target).ravel(), w / _PRIOR_WIND_M_S])

        sol = least_squares(residuals, np.zeros(3), method="lm")
        r = sol.fun[:-3].reshape(-1, 3)
        flight = np.zeros(len(r), dtype=int)
        inflation = max(autocorrelation_factor(r[:, j], flight) for j in range(3))
        cov = _covariance(sol.jac, sol.fun, 3) * inflation
        self.wind_m_s_ = sol.x
        self.wind_cov_m2_s2_ = cov
        self.wind_estimate_ = WindEstimate(
            wind_m_s=sol.x.copy(),
            stderr_m_s=np.sqrt(np.clip(np.diag(cov), 0.0, None)),
            until_s=float(until_s),
            n_samples=len(s),
            method="window least squares",
        )
        return self

    def predict_online(self, data: FlightDataset, *, from_s: float) -> OnlinePrediction:
        """One-step predictions with the wind tracked by an extended Kalman filter.

        Rows before `from_s` use the current wind (`adapt` first); from there the wind is a
        random walk of intensity `wind_walk_m_s`, measured at sample ``k`` by the forward
        difference ``(v[k+1] - v[k]) / dt`` against the model, so that the prediction at
        sample ``n`` has seen only samples ``< n``. The measurement noise per axis is the
        variance of that residual before `from_s`. The model's own wind is left unchanged.

        Parameters
        ----------
        data
            One flight with the model's input columns.
        from_s
            Time (s, the flight's clock) at which online adaptation starts.
        """
        self.check_fitted()
        s = data.states()
        u = model_inputs(self, data)  # the control space of `sysid.models.controlspace`
        thrust = self._thrust(u)
        dt = data.dt_s
        t = data.frame["t"].to_numpy()
        n = len(s)
        meas = np.full((n, 3), np.nan)
        meas[:-1] = np.diff(s[:, 3:6], axis=0) / dt
        w = np.array(self.wind_m_s_, dtype=float)
        cov = np.array(getattr(self, "wind_cov_m2_s2_", np.eye(3) * _PRIOR_WIND_M_S**2))
        first = int(np.searchsorted(t, from_s))
        m0 = max(first - 1, 0)  # measurements wholly before from_s: the window's residual
        r0 = meas[:m0] - _accel(s[:m0], thrust[:m0], self.shared_, np.tile(w, (m0, 1)))
        noise = np.nanvar(r0, axis=0) if m0 > 10 else np.ones(3)
        meas_cov = np.diag(np.maximum(noise, 1e-4))
        walk = self.wind_walk_m_s**2 * dt * np.eye(3)
        winds = np.tile(w, (n, 1))
        stds = np.tile(np.sqrt(np.clip(np.diag(cov), 0.0, None)), (n, 1))
        for i in range(first, n):
            j = i - 2  # meas[j] = (v[j + 1] - v[j]) / dt: samples up to i - 1 only
            if j >= 0 and t[j + 1] >= from_s:
                h_mat, pred = _wind_sensitivity(s[j], thrust[j], self.shared_, w)
                cov = cov + walk
                gain = cov @ h_mat.T @ np.linalg.inv(h_mat @ cov @ h_mat.T + meas_cov)
                w = w + gain @ (meas[j] - pred)
                cov = (np.eye(3) - gain @ h_mat) @ cov
            winds[i] = w
            stds[i] = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        out = self._derivative_at(s, u, winds)
        return OnlinePrediction(out, winds, stds, float(from_s))

    def update_wind(
        self,
        state: np.ndarray,
        inputs: np.ndarray,
        accel_m_s2: np.ndarray,
        *,
        dt_s: float,
        noise_m2_s4: np.ndarray,
    ) -> np.ndarray:
        """One step of `predict_online`'s filter on one measured acceleration, in flight.

        The wind (`wind_m_s_`, with its covariance) walks for `dt_s`, then is corrected by
        the acceleration measured over the last step against the model's at `state`.
        Returns the innovation ``(3,)`` (m/s^2).

        Parameters
        ----------
        state
            The state ``(12,)`` at the start of the step (measured).
        inputs
            The lagged model inputs ``(m,)`` over the step.
        accel_m_s2
            The measured linear acceleration ``(3,)`` over the step (m/s^2, NED), e.g. the
            forward difference of the measured velocity.
        dt_s
            The step (s): the random walk's time.
        noise_m2_s4
            Variance ``(3,)`` of the measured acceleration per axis.
        """
        self.check_fitted()
        thrust = float(self._thrust(np.asarray(inputs, dtype=float)[None, :])[0])
        w = np.asarray(self.wind_m_s_, dtype=float)
        cov = getattr(self, "wind_cov_m2_s2_", None)
        cov = np.diag(_PRIOR_WIND_M_S**2) if cov is None else cov
        h_mat, pred = _wind_sensitivity(np.asarray(state, dtype=float), thrust, self.shared_, w)
        cov = cov + self.wind_walk_m_s**2 * dt_s * np.eye(3)
        innovation = np.asarray(accel_m_s2, dtype=float) - pred
        gain = cov @ h_mat.T @ np.linalg.inv(h_mat @ cov @ h_mat.T + np.diag(noise_m2_s4))
        self.wind_m_s_ = w + gain @ innovation
        self.wind_cov_m2_s2_ = (np.eye(3) - gain @ h_mat) @ cov
        return innovation

    # -- storage ------------------------------------------------------------------------
    def _to_record(self) -> tuple[dict[str, Any], None]:
        fields, _ = self.base_._to_record()
        se = self.shared_stderr_
        coeffs = dict(fields["coefficients"])
        d, gains, k_a, c = _unpack(self.shared_)
        coeffs["drag_per_s"] = coefficient(d, se[0:3], "1/s, body FRD, on v - wind")
        coeffs["airspeed_thrust_gain_s_m"] = coefficient(
            gains, se[3:5], "s/m: thrust x (1 + k_A + g_h |v_air,xy| + g_a v_air,z), body FRD"
        )
        coeffs["thrust_scale_correction"] = coefficient(k_a, se[5], "1 (k_A)")
        coeffs["accel_offset_m_s2"] = coefficient(c, se[6:9], "m/s^2 NED, all flights")
        coeffs["wind_per_flight_m_s"] = coefficient(
            self.wind_per_flight_, self.wind_per_flight_stderr_, "m/s NED, per training flight"
        )
        base_record = {
            "hyperparameters": self.base_.get_params(),
            "input_columns": list(self.base_.input_columns_),
            "control_kind": self.base_.control_kind_,
            "input_lag_s": None if self.input_lag_s_ is None else list(self.input_lag_s_),
            **fields,
        }
        state = {
            "base": base_record,
            "shared": self.shared_,
            "shared_stderr": se,
            "wind_per_flight": self.wind_per_flight_,
            "wind_per_flight_stderr": self.wind_per_flight_stderr_,
            "wind_m_s": self.wind_m_s_,
        }
        return {
            "coefficients": coeffs,
            "stderr_method": fields.get("stderr_method"),
            "state": state,
        }, None

    def _set_record(self, record: dict[str, Any], weights: Any) -> None:
        st = record["state"]
        rec = st["base"]
        # the grey-box shares this model's control space (normalised or, legacy, raw)
        self._adopt_base(GreyBox.from_record(rec, record.get("control_normalisation")))
        self.shared_ = np.asarray(st["shared"], dtype=float)
        self.shared_stderr_ = np.asarray(st["shared_stderr"], dtype=float)
        self.wind_per_flight_ = np.asarray(st["wind_per_flight"], dtype=float).reshape(-1, 3)
        self.wind_per_flight_stderr_ = np.asarray(
            st["wind_per_flight_stderr"], dtype=float
        ).reshape(-1, 3)
        self.wind_m_s_ = np.asarray(st["wind_m_s"], dtype=float)
        self.wind_estimate_ = None

    def __deepcopy__(self, memo: dict[int, Any]) -> GreyBoxWind:
        # The fitted grey-box is shared read-only; only the wind changes on adaptation.
        new = copy.copy(self)
        new.wind_m_s_ = np.array(self.wind_m_s_, dtype=float)
        return new


# -- the linear-acceleration model ---------------------------------------------------------


def _unpack(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """Drag ``(3,)`` (1/s), air-speed gains ``(2,)`` (s/m), k_A, offset ``(3,)`` (m/s^2)."""
    return x[0:3], x[3:5], float(x[5]), x[6:9]


def _kappa(s: np.ndarray, wind: np.ndarray, gains: np.ndarray) -> np.ndarray:
    """Air-speed thrust factor ``(n,)``: ``g_h |v_air,xy| + g_a v_air,z``, body FRD."""
    rot = rotation_matrix(s[:, 6:9])
    vb = np.einsum("nji,nj->ni", rot, s[:, 3:6] - wind)
    horizontal = np.sqrt(vb[:, 0] ** 2 + vb[:, 1] ** 2 + _EPS_M_S**2)
    return gains[0] * horizontal + gains[1] * vb[:, 2]


def _accel(s: np.ndarray, thrust: np.ndarray, x: np.ndarray, wind: np.ndarray) -> np.ndarray:
    """Linear acceleration ``(n, 3)`` (m/s^2, NED) of the module docstring's model."""
    d, gains, k_a, c = _unpack(x)
    kappa = _kappa(s, wind, gains)
    f = rigid_body_derivative(
        s,
        thrust * (1.0 + k_a + kappa),
        np.zeros((len(s), 3)),
        inertia_kg_m2=np.ones(3),
        drag_per_s=d,
        accel_ext_m_s2=c,
        wind_m_s=np.asarray(wind, dtype=float),
    )
    return f[:, 3:6]


def _wind_sensitivity(
    s: np.ndarray, thrust: float, x: np.ndarray, w: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``d accel / d wind`` ``(3, 3)`` by central differences, and the acceleration ``(3,)``."""
    step = 1e-4
    winds = np.vstack([w, w + step * np.eye(3), w - step * np.eye(3)])
    acc = _accel(np.tile(s, (7, 1)), np.full(7, thrust), x, winds)
    return (acc[1:4] - acc[4:7]).T / (2 * step), acc[0]


def _covariance(jac: Any, fun: np.ndarray, n_params: int) -> np.ndarray:
    """``s^2 (J'J)^-1`` of a least-squares solution (pseudo-inverse where singular)."""
    j = np.asarray(jac.toarray() if hasattr(jac, "toarray") else jac, dtype=float)
    dof = max(len(fun) - n_params, 1)
    return float(fun @ fun) / dof * np.linalg.pinv(j.T @ j)


def _before(ds: FlightDataset, until_s: float) -> FlightDataset:
    """The rows of `ds` with ``t < until_s``, as a dataset (the metadata kept)."""
    frame = ds.frame
    keep = frame["t"].to_numpy() < until_s
    return FlightDataset(frame.loc[keep].reset_index(drop=True), ds.meta)


__all__ = ["GreyBoxWind"]
