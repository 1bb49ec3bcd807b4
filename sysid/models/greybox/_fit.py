"""The least-squares problem of one grey-box fit: parameter layout, residuals, errors.

`GreyBox.fit` builds a `_Problem` from the training flights and the fit's settings, `solve`
runs a linear start then `scipy.optimize.least_squares` (dogbox, bounds) on the six dynamic
targets scaled by their standard deviations, and `to_params` returns the coefficients and
their standard errors (see `STDERR_METHOD`) as the model's parameter record
(`GreyBoxParams`). The predicted angular accelerations are compared with the targets as each
flight's differentiator saw them (`_Problem._match_differentiator`).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import least_squares

from sysid.errors import FitError
from sysid.models.base import (
    ANGULAR_ACCEL_INDEX,
    DYNAMIC_INDEX,
    FlightArrays,
    apply_input_lag,
    autocorrelation_factor,
)
from sysid.models.greybox._geometry import AXES, GeometryCheck, check_geometry, free_mixer
from sysid.models.greybox._params import (
    LAG_BOUNDS_S,
    THRUST_MAPS,
    FitSettings,
    _Param,
    motor_gains,
    motor_geometry,
)
from sysid.models.greybox._state import GreyBoxParams
from sysid.prep.derivatives import TargetResponse, target_response
from sysid.rigid_body import rigid_body_derivative, rotation_partials
from sysid.vehicles import Vehicle

# A moment gain whose standard error exceeds this fraction of its value is not identified.
GAIN_RSE_MAX = 0.05


class _Problem:
    """Parameter layout, residuals and standard errors of one grey-box fit."""

    stopped_at_budget: str | None = None

    def __init__(
        self,
        settings: FitSettings,
        flights: list[FlightArrays],
        vehicle: Vehicle,
        inertia_kg_m2: np.ndarray,
    ) -> None:
        self.settings = settings
        self.flights = flights
        self.vehicle = vehicle
        self.inertia_kg_m2 = inertia_kg_m2
        self.motors = settings.control_kind == "motors"
        columns = settings.input_columns
        self.n_controls = len(columns) - (1 if "vbat" in columns else 0)
        kept = [f.keep for f in flights]
        self.rows = [np.flatnonzero(k) for k in kept]
        cat = np.concatenate
        s = cat([f.states[k] for f, k in zip(flights, kept, strict=True)])
        self.s = s
        self.targets = cat([f.targets[k] for f, k in zip(flights, kept, strict=True)])[
            :, list(DYNAMIC_INDEX)
        ]
        # the geometry is read from the dataset's targets: a mixer's signs need their low
        # noise more than the rates' unbiased scale
        self.geometry_angular = self.targets[:, 3:6].copy()
        if settings.angular_targets == "rates":
            # The central difference of the logged rates: unbiased to O((w dt)^2), where a
            # smoother's targets of noisy rates are attenuated (issue 11, item 2).
            rates = [
                np.gradient(f.states[:, 9:12], f.dt_s, axis=0)[k]
                for f, k in zip(flights, kept, strict=True)
            ]
            self.targets[:, 3:6] = cat(rates)
        self.flight_index = cat([np.full(len(r), i) for i, r in enumerate(self.rows)])
        self.n_rows = len(s)
        self.vbat = (
            cat([f.inputs[k, columns.index("vbat")] for f, k in zip(flights, kept, strict=True)])
            if "vbat" in columns
            else None
        )
        self.vbat_ref = float(self.vbat.mean()) if self.vbat is not None and len(s) else 1.0
        if self.n_rows:
            self.base = self.base_terms(s)
            self.rot = rotation_partials(s[:, 6:9])[0]
            self.v_body = np.einsum("nji,nj->ni", self.rot, s[:, 3:6])
            scale = self.targets.std(axis=0)
            self.weight = 1.0 / np.where(scale > 1e-9, scale, 1.0)
        self.row_weight = np.broadcast_to(getattr(self, "weight", np.ones(6)), (self.n_rows, 6))
        self.responses: list[TargetResponse | None] | None = None
        if self.n_rows and settings.angular_targets == "dataset":
            self._match_differentiator()
        self.params = self._layout()
        self.n_params = sum(p.size for p in self.params)
        # The thrust polynomial is fitted about the mean command: over the narrow band a motor
        # works in, 1, c and c^2 are nearly collinear and the fit crawls. `solve` returns the
        # coefficients in c itself. A map without the lower powers cannot be shifted.
        powers = THRUST_MAPS[settings.thrust_map] if self.motors else ()
        self.c_ref = 0.0
        if self.motors and self.n_rows and tuple(powers) == tuple(range(len(powers))):
            # inputs arrive normalised to [0, 1] by each flight's declared range
            raw = cat([f.inputs[k, : self.n_controls] for f, k in zip(flights, kept, strict=True)])
            self.c_ref = float(raw.mean())

    def base_terms(self, states: np.ndarray) -> np.ndarray:
        """The thrust-free, drag-free part (n, 6) of `states`' derivatives: gravity and the
        gyroscopic term."""
        return rigid_body_derivative(
            states,
            np.zeros(len(states)),
            np.zeros((len(states), 3)),
            inertia_kg_m2=self.inertia_kg_m2,
        )[:, list(DYNAMIC_INDEX)]

    def _match_differentiator(self) -> None:
        """The angular accelerations are compared with the targets as the flights'
        differentiators see them (`sysid.prep.derivatives.target_response`): a smoother's
        targets are low-passed, and a moment gain fitted to them unmatched comes out low by
        as much (ARCHITECTURE.md, "Grey-box"). Rows where a smoother has not settled are
        left out of the angular fit. The linear accelerations stay unmatched: matched too, a
        flight at constant height leaves the thrust map's slope to its slow collective
        changes alone, and the slope can no longer be told from the moment gains."""
        responses = [
            target_response(f.derivative, ANGULAR_ACCEL_INDEX, len(f.states), f.dt_s)
            for f in self.flights
        ]
        if all(r is None for r in responses):
            return
        self.responses = responses
        columns = self.settings.input_columns
        self.vbat_full = [
            f.inputs[:, columns.index("vbat")] if self.vbat is not None else None
            for f in self.flights
        ]
        # the gyroscopic term does not depend on the parameters: seen once
        gyro = []
        for f, rows, response in zip(self.flights, self.rows, responses, strict=True):
            whole = self.base_terms(f.states)[:, 3:6]
            gyro.append((whole if response is None else response(whole))[rows])
        self.gyro_seen = np.concatenate(gyro)
        weight = np.array(self.row_weight)
        start = 0
        for rows, response in zip(self.rows, responses, strict=True):
            stop = start + len(rows)
            if response is not None:
                weight[start:stop, 3:6] *= response.settled[rows]
            start = stop
        self.row_weight = weight

    # -- layout -------------------------------------------------------------------------
    def _layout(self) -> list[_Param]:
        m, v = self.settings, self.vehicle
        out: list[_Param] = []
        if self.motors:
            for j in THRUST_MAPS[m.thrust_map]:
                out.append(_Param(f"thrust_k{j}", 1, np.zeros(1), self._k_lower(j), np.inf))
            if m.motor_gains:
                # N - 1 free deviations from 1; the last one makes their mean 0
                k = v.n_motors - 1
                out.append(_Param("motor_gain", k, np.zeros(k), -0.5, 0.5))
            if m.vbat_mode == "power" and m.vbat_exponent_fixed is None:
                out.append(_Param("vbat_exponent", 1, np.array([2.0]), -10.0, 10.0))
            elif m.vbat_mode == "offset":
                out.append(_Param("vbat_offset", 1, np.zeros(1), -np.inf, np.inf))
            nominal = np.array(
                [
                    v.mass_kg / v.inertia_kg_m2[0],
                    v.mass_kg / v.inertia_kg_m2[1],
                    v.mass_kg * v.yaw_torque_per_thrust_m / v.inertia_kg_m2[2],
                ]
            )
        else:
            out.append(_Param("collective_gain", 1, np.array([1.0 / v.mass_kg]), 0.0, np.inf))
            nominal = 1.0 / np.asarray(v.inertia_kg_m2)
        out.append(_Param("moment_gain", 3, nominal, -np.inf, np.inf))
        if m.input_lag == "fit":
            tau0 = v.motor_time_constant_s or 0.03
            out.append(
                _Param("input_lag", 1, np.array([np.clip(tau0, *LAG_BOUNDS_S)]), *LAG_BOUNDS_S)
            )
        if m.drag in ("linear", "quadratic"):
            out.append(_Param("drag", 3, np.full(3, 1e-3), 0.0, np.inf))
        if m.drag == "quadratic":
            out.append(_Param("drag_quadratic", 3, np.full(3, 1e-4), 0.0, np.inf))
        if m.thrust_tilt:
            out.append(_Param("thrust_tilt", 2, np.zeros(2), -0.2, 0.2))
        if m.external_force:
            k = len(self.flights)
            out.append(_Param("accel_ext", 3 * k, np.zeros(3 * k), -np.inf, np.inf))
        return out

    def _k_lower(self, power: int) -> float:
        """Lower bound of the thrust coefficient of c^power: k2 >= 0 except for ``signed``."""
        return 0.0 if power == 2 and self.settings.thrust_map != "signed" else -np.inf

    # -- geometry -------------------------------------------------------------------------
    def identify_geometry(self, vehicle_known: bool) -> GeometryCheck:
        """Regress the angular accelerations on each motor's specific thrust (free mixer),
        match it to the vehicle file or build the geometry from it (`_geometry`), and lay
        the parameters out again on the geometry the data show."""
        theta = self.linear_start()
        p = self.unpack(theta)
        tau = p["input_lag"][0] if "input_lag" in p else self.fixed_lag()
        c = self.lagged_controls(tau) - self.c_ref
        a = sum(p[f"thrust_k{j}"][0] * c**j for j in (0, 1, 2) if f"thrust_k{j}" in p)
        ang = self.geometry_angular - self.base[:, 3:6]
        b, t = free_mixer(np.asarray(a), ang, self.flight_index)
        check, vehicle = check_geometry(b, t, self.vehicle if vehicle_known else None)
        self.vehicle = vehicle
        self.params = self._layout()
        self.n_params = sum(q.size for q in self.params)
        return check

    def unpack(self, theta: np.ndarray) -> dict[str, np.ndarray]:
        out, i = {}, 0
        for p in self.params:
            out[p.name] = theta[i : i + p.size]
            i += p.size
        return out

    def fixed_lag(self) -> float:
        if self.settings.input_lag == "nominal":
            return self.vehicle.motor_time_constant_s
        return 0.0

    # -- model ----------------------------------------------------------------------------
    def lagged_full(self, tau: float) -> list[np.ndarray]:
        """Each flight's controls through the lag `tau`, every row."""
        lag = np.full(self.n_controls, tau)
        return [apply_input_lag(f.inputs[:, : self.n_controls], f.dt_s, lag) for f in self.flights]

    def lagged_controls(self, tau: float, full: list[np.ndarray] | None = None) -> np.ndarray:
        full = self.lagged_full(tau) if full is None else full
        return np.concatenate([c[r] for c, r in zip(full, self.rows, strict=True)])

    def predict(
        self,
        p: dict[str, np.ndarray],
        controls: np.ndarray,
        drive: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> np.ndarray:
        """Dynamic derivatives (n, 6) on the kept rows for parameters `p` and lagged
        `controls` (n, n_controls). `drive`: the specific thrust and angular acceleration
        where they are known (the latter as the differentiators see it, in `residuals`)."""
        thrust, alpha = self.drive(p, controls, self.vbat) if drive is None else drive
        q = np.zeros_like(self.v_body)
        if "drag" in p:
            q = q + p["drag"] * self.v_body
        if "drag_quadratic" in p:
            q = q + p["drag_quadratic"] * np.abs(self.v_body) * self.v_body
        out = self.base.copy()
        axis = self.rot[:, :, 2]
        if "thrust_tilt" in p:
            axis = axis + self.rot[:, :, :2] @ p["thrust_tilt"]
        out[:, 0:3] -= thrust[:, None] * axis + np.einsum("nij,nj->ni", self.rot, q)
        if "accel_ext" in p:
            out[:, 0:3] += p["accel_ext"].reshape(-1, 3)[self.flight_index]
        out[:, 3:6] += alpha
        return out

    def drive(
        self, p: dict[str, np.ndarray], controls: np.ndarray, vbat: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Specific thrust (n,) and the angular acceleration of the controls (n, 3)."""
        if not self.motors:
            return p["collective_gain"][0] * controls[:, 0], p["moment_gain"] * controls[:, 1:4]
        c = controls - self.c_ref
        a = np.zeros_like(c)
        for j in (0, 1, 2):
            if f"thrust_k{j}" in p:
                a = a + p[f"thrust_k{j}"][0] * c**j
        if "motor_gain" in p:
            a = a * motor_gains(p["motor_gain"])
        exponent = self.vbat_exponent(p)
        if exponent is not None:
            a = a * ((vbat / self.vbat_ref) ** exponent)[:, None]
        if "vbat_offset" in p:
            a = a + (p["vbat_offset"][0] * (vbat - self.vbat_ref))[:, None]
        return a.sum(axis=1), p["moment_gain"] * (a @ motor_geometry(self.vehicle).T)

    def vbat_exponent(self, p: dict[str, np.ndarray]) -> float | None:
        """The exponent of ``(vbat / vbat_ref)^p``: fitted, the prior held, or None."""
        if "vbat_exponent" in p:
            return float(p["vbat_exponent"][0])
        if self.settings.vbat_mode == "power":
            return self.settings.vbat_exponent_fixed
        return None

    def residuals(self, theta: np.ndarray) -> np.ndarray:
        p = self.unpack(theta)
        tau = p["input_lag"][0] if "input_lag" in p else self.fixed_lag()
        full = self.lagged_full(tau)
        controls = self.lagged_controls(tau, full)
        if self.responses is None:
            predicted = self.predict(p, controls)
        else:
            # every row's drive, for the differentiators; the kept rows' for the rest
            thrust, seen = [], []
            for rows, response, c, vbat in zip(
                self.rows, self.responses, full, self.vbat_full, strict=True
            ):
                a, alpha = self.drive(p, c, vbat)
                thrust.append(a[rows])
                seen.append((alpha if response is None else response(alpha))[rows])
            alpha_seen = np.concatenate(seen)
            predicted = self.predict(p, controls, drive=(np.concatenate(thrust), alpha_seen))
            predicted[:, 3:6] += self.gyro_seen - self.base[:, 3:6]
        return ((predicted - self.targets) * self.row_weight).ravel()

    # -- solving --------------------------------------------------------------------------
    def linear_start(self) -> np.ndarray:
        """Initial thrust and moment gains by linear least squares at the initial lag."""
        theta = np.concatenate([p.init for p in self.params])
        p = self.unpack(theta.copy())
        tau = p["input_lag"][0] if "input_lag" in p else self.fixed_lag()
        controls = self.lagged_controls(tau)
        z_body = self.rot[:, :, 2]
        # specific thrust seen in the data (drag ignored): A = -(v_dot - g e3) . z_body
        observed = -np.einsum("ni,ni->n", self.targets[:, 0:3] - self.base[:, 0:3], z_body)
        if self.motors:
            c = controls - self.c_ref
            powers = THRUST_MAPS[self.settings.thrust_map]
            basis = np.stack([(c**j).sum(axis=1) for j in powers], axis=1)
            if "vbat_offset" in p:
                basis = np.column_stack([basis, c.shape[1] * (self.vbat - self.vbat_ref)])
            k, *_ = np.linalg.lstsq(basis, observed, rcond=None)
            for j, kj in zip(powers, k[: len(powers)], strict=True):
                p[f"thrust_k{j}"][0] = max(kj, self._k_lower(j))
            if "vbat_offset" in p:
                p["vbat_offset"][0] = k[-1]
            a = sum(p[f"thrust_k{j}"][0] * c**j for j in powers)
            drive = a @ motor_geometry(self.vehicle).T
        else:
            gain = observed @ controls[:, 0] / max(controls[:, 0] @ controls[:, 0], 1e-12)
            p["collective_gain"][0] = max(gain, 1e-9)
            drive = controls[:, 1:4]
        ang = self.geometry_angular - self.base[:, 3:6]
        denom = (drive**2).sum(axis=0)
        p["moment_gain"][:] = np.where(
            denom > 1e-12,
            (drive * ang).sum(axis=0) / np.where(denom > 1e-12, denom, 1.0),
            p["moment_gain"],
        )
        return np.concatenate([p[q.name] for q in self.params])

    def solve(self, max_nfev: int | None) -> tuple[np.ndarray, np.ndarray]:
        lower = np.concatenate([np.full(p.size, p.lower) for p in self.params])
        upper = np.concatenate([np.full(p.size, p.upper) for p in self.params])
        x0 = np.clip(self.linear_start(), lower, upper)
        try:
            result = least_squares(
                self.residuals,
                x0,
                bounds=(lower, upper),
                # dogbox: a third of trf's evaluations here (nearly flat directions of the
                # thrust polynomial, the vertical drag at its bound)
                method="dogbox",
                x_scale="jac",
                max_nfev=max_nfev,
            )
        except ValueError as err:
            raise FitError(f"greybox: the least-squares fit failed ({err})") from err
        if result.status < 0:
            raise FitError(f"greybox: the least-squares fit failed: {result.message}")
        # Status 0: the evaluation budget ran out before the tolerances were met. Along the
        # nearly flat directions of the thrust polynomial the cost still creeps down there
        # (the fixtures: the same RMSE to 4 digits after 10x the evaluations), so the iterate
        # is kept, and the fit's findings say so.
        self.stopped_at_budget = (
            f"the least-squares fit stopped at its evaluation budget ({result.nfev} evaluations) "
            "before its tolerances: the cost was still falling slowly along a flat direction"
            if result.status == 0
            else None
        )
        if not np.all(np.isfinite(result.x)):
            raise FitError("greybox: the fit produced non-finite coefficients; check the data")
        self.at_bound = self._at_bound(result.x, lower, upper)
        self.residual = np.asarray(result.fun)  # weighted, for the choice of structure
        shift = self.uncentre()
        return shift @ result.x, self.stderr(result.x, result.jac, result.fun, shift)

    def _at_bound(self, x: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> list[str]:
        """Names (``drag[2]``, ``thrust_k2``) of the coefficients that ended on a bound."""
        out, i = [], 0
        for p in self.params:
            for k in range(p.size):
                v, lo, hi = x[i + k], lower[i + k], upper[i + k]
                tol = 1e-6 * max(1.0, abs(v))
                side = "lower" if np.isfinite(lo) and v - lo <= tol else None
                side = "upper" if np.isfinite(hi) and hi - v <= tol else side
                if side:
                    label = p.name if p.size == 1 else f"{p.name}[{k}]"
                    out.append(f"{label} ({side} bound {lo if side == 'lower' else hi:g})")
            i += p.size
        return out

    def not_identified(self, theta: np.ndarray, stderr: np.ndarray) -> list[str]:
        """The moment gains the data do not determine: relative standard error over
        `GAIN_RSE_MAX` (the flights hardly excite that axis)."""
        p, se = self.unpack(theta), self.unpack(stderr)
        out = []
        for r, axis in enumerate(AXES):
            g, e = float(p["moment_gain"][r]), float(se["moment_gain"][r])
            rse = e / abs(g) if g else np.inf
            if np.isinf(e):
                out.append(
                    f"moment_gain[{r}] ({axis}): not determined: no {axis} residual depends on "
                    "it (every row is within the differentiator's response of a flight's end)"
                )
            elif rse > GAIN_RSE_MAX:
                out.append(
                    f"moment_gain[{r}] ({axis}): not identified from these flights (relative "
                    f"standard error {100 * rse:.0f} %: the {axis} moments are too weakly "
                    "excited for the noise in these flights)"
                )
        return out

    def uncentre(self) -> np.ndarray:
        """Linear map of the parameters from the polynomial in ``c - c_ref`` to one in ``c``."""
        out = np.eye(self.n_params)
        if not self.c_ref:
            return out
        index, i = {}, 0
        for p in self.params:
            index[p.name] = i
            i += p.size
        powers = [j for j in (0, 1, 2) if f"thrust_k{j}" in index]
        for j in powers:
            # coefficient of c^j in sum_k k_k (c - r)^k
            for k in powers:
                if k >= j:
                    out[index[f"thrust_k{j}"], index[f"thrust_k{k}"]] = math.comb(k, j) * (
                        -self.c_ref
                    ) ** (k - j)
        return out

    def stderr(
        self, theta: np.ndarray, jac: np.ndarray, fun: np.ndarray, shift: np.ndarray
    ) -> np.ndarray:
        n, n_ch, n_p = self.n_rows, 6, len(theta)
        j = np.asarray(jac).reshape(n, n_ch, n_p)
        r = fun.reshape(n, n_ch)
        # rows left out of a channel (weight 0) are no residuals of it
        used = (self.row_weight != 0).sum(axis=0)
        hessian = np.einsum("nci,ncj->ij", j, j)
        h_inv = np.linalg.pinv(hessian)
        meat = np.zeros((n_p, n_p))
        for c in range(n_ch):
            var = float(r[:, c] @ r[:, c]) / max(used[c] - n_p / n_ch, 1.0)
            kappa = autocorrelation_factor(r[:, c], self.flight_index)
            meat += var * kappa * (j[:, c].T @ j[:, c])
        cov = shift @ h_inv @ meat @ h_inv @ shift.T
        out = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        # a coefficient no residual depends on (a channel with no settled row) is not
        # determined at all, where pinv would give it a standard error of 0
        undetermined = ~np.any(j != 0.0, axis=(0, 1))
        out[np.any(shift[:, undetermined] != 0.0, axis=1)] = np.inf
        if any(p.name == "motor_gain" for p in self.params):
            # the last gain is minus the sum of the free ones: variance 1' C 1, appended
            i = 0
            for p in self.params:
                if p.name == "motor_gain":
                    block = cov[i : i + p.size, i : i + p.size]
                    self.last_gain_stderr = float(np.sqrt(max(block.sum(), 0.0)))
                i += p.size
        return out

    def to_params(self, theta: np.ndarray, stderr: np.ndarray) -> GreyBoxParams:
        """The parameter record of the solution `theta` and its standard errors `stderr`."""
        p, se = self.unpack(theta), self.unpack(stderr)
        thrust_coef = np.zeros(3)
        for j in (0, 1, 2):
            if f"thrust_k{j}" in p:
                thrust_coef[j] = p[f"thrust_k{j}"][0]
        n_mot = self.vehicle.n_motors if self.motors else 0
        tau = float(p["input_lag"][0]) if "input_lag" in p else self.fixed_lag()
        lag = np.zeros(len(self.settings.input_columns))
        lag[: self.n_controls] = tau
        ext = p["accel_ext"].reshape(-1, 3) if "accel_ext" in p else np.zeros((1, 3))
        errors = {
            k: (float(v[0]) if len(v) == 1 and k not in ("accel_ext", "motor_gain") else v.copy())
            for k, v in se.items()
        }
        if "motor_gain" in errors:
            errors["motor_gain"] = np.append(errors["motor_gain"], self.last_gain_stderr)
        if "accel_ext" in errors:
            errors["accel_ext"] = errors["accel_ext"].reshape(-1, 3)
        return GreyBoxParams(
            vehicle=self.vehicle,
            inertia_kg_m2=self.inertia_kg_m2,
            input_lag_s=lag,
            thrust_coef=thrust_coef,
            collective_gain=float(p["collective_gain"][0]) if "collective_gain" in p else 0.0,
            moment_gain=p["moment_gain"].copy(),
            motor_gain=motor_gains(p["motor_gain"]) if "motor_gain" in p else np.ones(n_mot),
            thrust_tilt=p["thrust_tilt"].copy() if "thrust_tilt" in p else np.zeros(2),
            vbat_mode=self.settings.vbat_mode,
            vbat_exponent=self.vbat_exponent(p) or 0.0,
            vbat_ref_v=self.vbat_ref,
            vbat_offset=float(p["vbat_offset"][0]) if "vbat_offset" in p else 0.0,
            drag_per_s=p["drag"].copy() if "drag" in p else np.zeros(3),
            drag_quadratic_per_m=(
                p["drag_quadratic"].copy() if "drag_quadratic" in p else np.zeros(3)
            ),
            accel_ext_per_flight=ext.copy(),
            accel_ext_m_s2=ext.mean(axis=0),
            stderr=errors,
        )
