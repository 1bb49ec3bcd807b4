"""Linear model: the rigid-body model linearised about hover, gains fitted by least squares.

About the hover state ``s0`` (level, still, yaw ``yaw_rad``) and the hover input ``u0`` (the
collective thrust balances the weight, zero moments), with small angles::

    p_dot     = v
    v_dot     = -g (theta cos(yaw0) + phi sin(yaw0), theta sin(yaw0) - phi cos(yaw0), 0)
                - Rz(yaw0) diag(d) Rz(yaw0)^T v + (0, 0, k_T . (u - u0))
    euler_dot = w
    w_dot     = K_M (u - u0)

The thrust row ``k_T`` (m/s^2 per input) with vertical drag, the moment gains ``K_M``
(rad/s^2 per input) and the horizontal drag ``d`` (``drag=True``) are fitted by ordinary least
squares, each row with an intercept from which ``u0`` follows: the least-norm change of the
mean training input that zeroes the vertical and angular accelerations. So
``s_dot = A (s - s0) + B (u - u0)``; `Linear.to_statespace` gives the python-control
`StateSpace` of the deviations, continuous or zero-order-hold discretised, ready for
``control.lqr(sys.A, sys.B, Q, R)``.

For ``attitude_thrust`` controls (``u1``, an attitude setpoint ``qsp_*``, a body-rate setpoint
``wsp_*``) the angular rows are the on-board attitude loop linearised about hover,
``w_dot = kp e - kd w + kff w_sp`` with ``e`` the attitude error (`sysid.models.attitude_loop`,
its partials at hover), the gains and the setpoint lag fitted on the loop's output error; the
vertical row regresses on ``u1`` alone through a fitted thrust lag.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any, Self

import numpy as np

from sysid.dataset import FlightDataset
from sysid.frames import GRAVITY_M_S2
from sysid.models.attitude_loop import (
    attitude_error,
    best_lag,
    euler_quaternion,
    fit_loop_axes,
)
from sysid.models.base import (
    DynamicsModel,
    InputSpec,
    autocorrelation_factor,
    check_sample_count,
    coefficient,
    dataset_hash,
    flight_arrays,
    resolve_inputs,
    stack_rows,
)
from sysid.rigid_body import rigid_body_partials

LINEAR_KINDS = ("motors", "wrench_si", "wrench_normalised", "attitude_thrust")
LOOP_NOTE = (
    "attitude_thrust: the on-board attitude loop linearised about hover, per axis "
    "w_dot = kp e - kd w + kff w_sp with e the attitude error to the lagged setpoint "
    "(sysid.models.attitude_loop, fitted on its output error); d_vz = c + k_T u1 - d_z v_z"
)
STDERR_METHOD = (
    "effective sample size: OLS standard errors with the residual variance inflated by "
    "n/n_eff = 1 + 2 sum_k rho_k, rho the residual autocorrelation within each flight summed "
    "up to its first negative lag"
)


class Linear(DynamicsModel):
    """Hover linearisation with least-squares thrust and moment gains.

    Parameters
    ----------
    drag
        Fit linear drag (horizontal in the yaw frame, and vertical); False leaves it out.
    yaw_rad
        Yaw of the hover point (rad).
    input_lag_s
        Known first-order lag of the control inputs (s), applied before the fit; 0 for none.
    skip_saturated
        Leave out samples flagged ``saturated``.
    use_vbat
        Use ``vbat`` as an input: True requires it, None uses it where every flight has it.
    """

    name = "linear"
    kinds = LINEAR_KINDS

    def __init__(
        self,
        drag: bool = True,
        yaw_rad: float = 0.0,
        input_lag_s: float = 0.0,
        skip_saturated: bool = True,
        use_vbat: bool | None = False,
    ) -> None:
        self.drag = drag
        self.yaw_rad = yaw_rad
        self.input_lag_s = input_lag_s
        self.skip_saturated = skip_saturated
        self.use_vbat = use_vbat

    def fit(self, train: Sequence[FlightDataset], *, val: Sequence[FlightDataset] = ()) -> Self:
        """Fit the gains on `train` (`val` is not needed by least squares).

        Parameters
        ----------
        train
            Training flights with derivative targets, of one supported control kind.
        val
            Accepted for the common interface; unused.

        Raises
        ------
        FitError
            Unsupported or mixed control kinds, too few samples, or non-finite data.
        """
        started = time.perf_counter()
        spec = resolve_inputs(train, family=self.name, kinds=LINEAR_KINDS, use_vbat=self.use_vbat)
        if spec.control_kind == "attitude_thrust":
            return self._fit_loop(train, spec, started)
        m = len(spec.columns)
        n_ctrl = len(spec.control_columns)
        lag = np.zeros(m)
        lag[:n_ctrl] = self.input_lag_s
        flights = flight_arrays(
            train, spec.columns, family=self.name, skip_saturated=self.skip_saturated
        )
        rows = stack_rows(flights, lag if self.input_lag_s > 0 else None)
        n_params = 4 * (m + 1) + (3 if self.drag else 0)
        check_sample_count(self.name, rows.n, n_params, 4)
        s, u, d = rows.states, rows.inputs, rows.targets
        n = rows.n
        ones = np.ones((n, 1))
        se: dict[str, Any] = {}

        # vertical: d_vz = c + k_T u - d_z v_z
        design = np.hstack([ones, u] + ([-s[:, 5:6]] if self.drag else []))
        coef_z, se_z = _ols(design, d[:, 5], rows.flight)
        # angular: d_w = c + K_M u
        design_w = np.hstack([ones, u])
        fits_w = [_ols(design_w, d[:, 9 + i], rows.flight) for i in range(3)]
        drag, drag_se = self._horizontal_drag(s, d, rows.flight)
        if self.drag:
            drag[2], drag_se[2] = coef_z[-1], se_z[-1]

        intercept = np.array([coef_z[0]] + [f[0][0] for f in fits_w])
        gains = np.vstack([coef_z[1 : 1 + m]] + [f[0][1 : 1 + m] for f in fits_w])  # (4, m)
        se["thrust_gain"] = se_z[1 : 1 + m]
        se["moment_gain"] = np.vstack([f[1][1 : 1 + m] for f in fits_w])
        se["drag"] = drag_se
        # hover input: least-norm change of the mean control that zeroes the accelerations
        u_mean = u.mean(axis=0)
        g_ctrl = gains[:, :n_ctrl]
        residual = intercept + gains @ u_mean
        u0 = u_mean.copy()
        u0[:n_ctrl] -= np.linalg.pinv(g_ctrl) @ residual

        s0 = np.zeros(12)
        s0[8] = self.yaw_rad
        a = _hover_state_matrix(s0, drag)
        b = np.zeros((12, m))
        b[5] = gains[0]
        b[9:12] = gains[1:]

        self.control_kind_ = spec.control_kind
        self.input_columns_ = spec.columns
        self.control_normalisation_ = spec.normalisation
        self.input_lag_s_ = lag if self.input_lag_s > 0 else None
        self.A_ = a
        self.B_ = b
        self.state_hover_ = s0
        self.input_hover_ = u0
        self.drag_per_s_ = drag
        self.stderr_ = se
        self.training_data_ = [dataset_hash(ds) for ds in train]
        self.fit_time_s_ = time.perf_counter() - started
        return self

    def _fit_loop(self, train: Sequence[FlightDataset], spec: Any, started: float) -> Self:
        """The attitude-thrust fit: the inner loop linearised about hover (module docstring)."""
        spec = InputSpec(spec.control_kind, spec.control_columns, (), spec.normalisation)
        columns = spec.columns
        m = len(columns)
        has_rates = "wsp_x" in columns
        flights = flight_arrays(
            train, columns, family=self.name, skip_saturated=self.skip_saturated
        )
        rows = stack_rows(flights)
        check_sample_count(self.name, rows.n, 4 + 3 * 4, 4)
        known = self.input_lag_s if self.input_lag_s > 0 else None

        def vertical(lag_s: float) -> tuple[np.ndarray, np.ndarray, float]:
            lagged = stack_rows(flights, [lag_s] + [0.0] * (m - 1) if lag_s > 0 else None)
            design = np.hstack(
                [np.ones((lagged.n, 1)), lagged.inputs[:, :1]]
                + ([-lagged.states[:, 5:6]] if self.drag else [])
            )
            coef, se = _ols(design, lagged.targets[:, 5], lagged.flight)
            r = lagged.targets[:, 5] - design @ coef
            return coef, se, float(r @ r)

        lag_t = known if known is not None else best_lag(lambda tau: vertical(tau)[2])
        coef_z, se_z, _ = vertical(lag_t)
        loop = fit_loop_axes(flights, has_rates, lag_s=known)
        s, d = rows.states, rows.targets
        drag, drag_se = self._horizontal_drag(s, d, rows.flight)
        if self.drag:
            drag[2], drag_se[2] = coef_z[-1], se_z[-1]
        s0 = np.zeros(12)
        s0[8] = self.yaw_rad
        q0 = euler_quaternion(s0[None, 6:9])[0][0]
        _, de_ds, de_dq = attitude_error(s0[None, 6:9], q0[None], partials=True)
        kp, kd, kff = loop.vector("kp"), loop.vector("kd"), loop.vector("kff")
        a = _hover_state_matrix(s0, drag)
        a[9:12, 6:9] = kp[:, None] * de_ds[0]
        a[9:12, 9:12] = -np.diag(kd)
        b = np.zeros((12, m))
        b[5, 0] = coef_z[1]
        b[9:12, 1:5] = kp[:, None] * de_dq[0]
        if has_rates:
            b[9:12, 5:8] = np.diag(kff)
        u0 = np.zeros(m)
        u0[0] = -coef_z[0] / coef_z[1] if coef_z[1] else 0.0
        u0[1:5] = q0
        # the loop's bias: the least-norm setpoint change at hover that cancels it
        u0[1:] -= np.linalg.pinv(b[9:12, 1:]) @ loop.vector("bias")
        self.control_kind_ = spec.control_kind
        self.input_columns_ = columns
        self.control_normalisation_ = spec.normalisation
        self.input_lag_s_ = np.array([lag_t] + [loop.lag_s] * (m - 1))
        self.A_, self.B_ = a, b
        self.state_hover_, self.input_hover_ = s0, u0
        self.drag_per_s_ = drag
        self.stderr_ = {
            "thrust_gain": np.array([se_z[1]] + [0.0] * (m - 1)),
            "moment_gain": np.zeros((3, m)),
            "drag": drag_se,
            # not fitted (a constant body-rate setpoint): 0, and named under not_identified
            **{f"loop_{k}": np.nan_to_num(loop.stderr(k)) for k in ("kp", "kd", "kff", "bias")},
        }
        self.loop_ = {k: loop.vector(k) for k in ("kp", "kd", "kff", "bias")}
        self.identification_ = {"not_identified": loop.not_identified(), "findings": [LOOP_NOTE]}
        self.training_data_ = [dataset_hash(ds) for ds in train]
        self.fit_time_s_ = time.perf_counter() - started
        return self

    def _horizontal_drag(
        self, s: np.ndarray, d: np.ndarray, flight: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Horizontal drag in the hover yaw frame: Rz^T (v_dot - gravity tilt) = -d_xy Rz^T v."""
        cy, sy = np.cos(self.yaw_rad), np.sin(self.yaw_rad)
        rz = np.array([[cy, -sy], [sy, cy]])
        tilt = -GRAVITY_M_S2 * np.stack(
            [s[:, 7] * cy + s[:, 6] * sy, s[:, 7] * sy - s[:, 6] * cy], axis=1
        )
        r_yaw = (d[:, 3:5] - tilt) @ rz
        v_yaw = s[:, 3:5] @ rz
        drag, drag_se = np.zeros(3), np.zeros(3)
        if self.drag:
            for i in range(2):
                c, e = _ols(-v_yaw[:, i : i + 1], r_yaw[:, i], flight)
                drag[i], drag_se[i] = c[0], e[0]
        return drag, drag_se

    def derivative(self, s: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``A (s - s0) + B (u - u0)`` ``(n, 12)``.

        Parameters
        ----------
        s
            States ``(n, 12)`` (`DynamicsModel.derivative`); the full states, not deviations.
        u
            Lagged inputs ``(n, m)`` in the order of `input_columns`.
        """
        s, u = self._check_arrays(s, u)
        return (s - self.state_hover_) @ self.A_.T + (u - self.input_hover_) @ self.B_.T

    def jacobians(self, s: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The constant ``A`` ``(n, 12, 12)`` and ``B`` ``(n, 12, m)``.

        Parameters
        ----------
        s
            States ``(n, 12)``; only their count is used.
        u
            Inputs ``(n, m)``; only checked.
        """
        s, u = self._check_arrays(s, u)
        n = len(s)
        return np.broadcast_to(self.A_, (n, 12, 12)).copy(), np.broadcast_to(
            self.B_, (n, *self.B_.shape)
        ).copy()

    def to_statespace(self, dt_s: float | None = None) -> Any:
        """python-control `StateSpace` of the deviations ``x = s - s0``, ``du = u - u0``.

        Parameters
        ----------
        dt_s
            None for the continuous system; a step (s) for the zero-order-hold discretisation.

        Returns
        -------
        ``control.StateSpace`` with all 12 states as outputs (C = I, D = 0).
        """
        self.check_fitted()
        import control

        sys = control.ss(self.A_, self.B_, np.eye(12), np.zeros(self.B_.shape))
        return sys if dt_s is None else control.c2d(sys, dt_s, method="zoh")

    # -- storage ------------------------------------------------------------------------
    def _to_record(self) -> tuple[dict[str, Any], None]:
        m = len(self.input_columns_)
        coeffs = {
            "thrust_gain": coefficient(
                self.B_[5], self.stderr_["thrust_gain"], "m/s^2 per unit input (d_vz, NED down)"
            ),
            "moment_gain": coefficient(
                self.B_[9:12],
                self.stderr_["moment_gain"],
                "rad/s^2 per unit input, rows roll, pitch, yaw",
            ),
            "drag_per_s": coefficient(self.drag_per_s_, self.stderr_["drag"], "1/s"),
            "input_hover": coefficient(self.input_hover_, None, "input units"),
        }
        state = {
            "A": self.A_,
            "B": self.B_.reshape(12, m),
            "state_hover": self.state_hover_,
            "input_hover": self.input_hover_,
            "drag_per_s": self.drag_per_s_,
            "stderr": self.stderr_,
            "loop": getattr(self, "loop_", None),
        }
        loop = getattr(self, "loop_", None)
        units = {"kp": "1/s^2", "kd": "1/s", "kff": "1/s", "bias": "rad/s^2"}
        for k, unit in units.items():
            if loop is not None:
                coeffs[f"loop_{k}"] = coefficient(
                    loop[k], self.stderr_.get(f"loop_{k}"), f"{unit}, per axis roll, pitch, yaw"
                )
        fields = {"coefficients": coeffs, "stderr_method": STDERR_METHOD, "state": state}
        if loop is not None:
            fields["identification"] = getattr(self, "identification_", None)
        return fields, None

    def _set_record(self, record: dict[str, Any], weights: Any) -> None:
        st = record["state"]
        self.A_ = np.asarray(st["A"], dtype=float)
        self.B_ = np.asarray(st["B"], dtype=float).reshape(12, -1)
        self.state_hover_ = np.asarray(st["state_hover"], dtype=float)
        self.input_hover_ = np.asarray(st["input_hover"], dtype=float)
        self.drag_per_s_ = np.asarray(st["drag_per_s"], dtype=float)
        self.stderr_ = {k: np.asarray(v, dtype=float) for k, v in st["stderr"].items()}
        if st.get("loop") is not None:
            self.loop_ = {k: np.asarray(v, dtype=float) for k, v in st["loop"].items()}
            self.identification_ = record.get("identification")


def _hover_state_matrix(state_hover: np.ndarray, drag_per_s: np.ndarray) -> np.ndarray:
    """``A = df/ds`` ``(12, 12)`` of `sysid.rigid_body` at hover: level, still, thrust = g.

    At hover the partials reduce to the module docstring's gravity tilt (the thrust g turning
    with roll and pitch), the drag ``-Rz diag(d) Rz^T`` and ``euler_dot = w``; the gyroscopic
    term vanishes with ``w = 0``, so the inertia does not matter.
    """
    partials = rigid_body_partials(
        state_hover[None, :],
        np.array([GRAVITY_M_S2]),
        np.zeros((1, 3)),
        inertia_kg_m2=np.ones(3),
        drag_per_s=drag_per_s,
    )
    return partials.df_ds[0]


def _ols(x: np.ndarray, y: np.ndarray, flight: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares coefficients and standard errors corrected for autocorrelation."""
    coef, *_ = np.linalg.lstsq(x, y, rcond=None)
    r = y - x @ coef
    dof = max(len(y) - x.shape[1], 1)
    var = float(r @ r) / dof * autocorrelation_factor(r, flight)
    cov = var * np.linalg.pinv(x.T @ x)
    return coef, np.sqrt(np.clip(np.diag(cov), 0.0, None))
