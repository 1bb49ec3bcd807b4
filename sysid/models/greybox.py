"""Grey-box model: the rigid-body model of ARCHITECTURE.md with fitted coefficients.

For ``motors`` controls each motor's thrust over the vehicle mass (its specific thrust, m/s^2) is
a map of its command ``c`` normalised to [0, 1] by the vehicle's command range::

    a_i = g_i (k0 + k1 c_i + k2 c_i^2)      (thrust_map: "quadratic" k2 only, "affine" k0 + k1,
                                              "polynomial" all three)
    a_i *= (vbat / vbat_ref)^p              (vbat_scaling="power")
    a_i += k_v (vbat - vbat_ref)            (vbat_scaling="offset", the default with a vbat column)

with ``vbat_ref`` the training mean and per-motor efficiencies ``g_i`` of mean 1
(``motor_gains=True``: worn motors and propellers differ; a Crazyflie's hover commands differ by
10 %). A real motor works over a narrow band of commands (a Crazyflie near 0.8-0.95 of full PWM),
where k c^2 through the origin has the wrong slope; "polynomial" is the default. The battery
changes the thrust of a command by far more than its band-wise linearisation of (c vbat)^2
predicts (the logged voltage sags with load), so the default adds a fitted thrust per volt.
The thrust axis may be tilted in the body frame, ``-A R (t_x, t_y, 1)`` (``thrust_tilt=True``): a
motion-capture body frame is set by marker placement, and a Crazyflie hovers at a mean pitch of
about -0.01 rad in the NanoBench frames, which untilted physics reads as 0.1 m/s^2 forward.

The collective specific thrust is ``A = sum_i a_i`` and the angular acceleration from the
moments ``alpha = G * (M a)`` with the vehicle geometry ``M`` (rows ``-y_i``, ``x_i``,
``-spin_i``) and per-axis moment gains ``G``: ``m / J_x``, ``m / J_y`` (1/m^2) and
``m k_yaw / J_z`` (1/m), k_yaw the yaw torque per unit thrust. Commands pass through a
first-order motor lag of fitted time constant (the model's ``input_lag_s_``) before the map.

For ``wrench_si`` / ``wrench_normalised`` controls ``A = k_T u1`` (``k_T = 1 / m`` for SI)
and ``alpha = G * (u2, u3, u4)`` (``G = 1 / J``), with one lag shared by the four inputs.

Drag is body-frame linear ``d`` (1/s) and optionally quadratic ``d2`` (1/m); an optional
constant external acceleration per training flight absorbs wind or a thrust-map offset (a new
flight gets the mean of the fitted ones). The gyroscopic term uses the vehicle file's inertia.

Coefficients are fitted by `scipy.optimize.least_squares` (dogbox, bounds)
on the six dynamic targets ``d_vx .. d_vz, d_wx .. d_wz``, each scaled by its standard
deviation, after a linear least-squares start. Standard errors are corrected for
autocorrelated residuals by an effective sample size per residual channel (see
`STDERR_METHOD`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Self

import numpy as np
from scipy.optimize import least_squares

from sysid.dataset import FlightDataset
from sysid.errors import FitError
from sysid.frames import GRAVITY_M_S2
from sysid.models._rigid import rigid_body_row, rigid_body_terms, rotation_partials
from sysid.models.base import (
    DYNAMIC_INDEX,
    DynamicsModel,
    FlightArrays,
    InputSpec,
    ModelInputError,
    apply_input_lag,
    autocorrelation_factor,
    check_sample_count,
    coefficient,
    dataset_hash,
    flight_arrays,
    resolve_inputs,
)
from sysid.vehicles import Vehicle, load_vehicle, parse_vehicle

THRUST_MAPS = {"quadratic": (2,), "affine": (0, 1), "polynomial": (0, 1, 2)}
DRAG_MODELS = ("none", "linear", "quadratic")
INPUT_LAGS = ("fit", "nominal", "none")
VBAT_MODES = ("auto", "none", "power", "offset")
KINDS = ("motors", "wrench_si", "wrench_normalised")
STDERR_METHOD = (
    "effective sample size: sandwich covariance (J'J)^-1 J' diag(s_c^2 n/n_eff_c) J (J'J)^-1, "
    "n_eff_c = n / (1 + 2 sum_k rho_c,k) per residual channel c, rho the residual "
    "autocorrelation within each flight summed up to its first negative lag"
)
LAG_BOUNDS_S = (1e-3, 0.5)


@dataclass(frozen=True)
class _Param:
    name: str
    size: int
    init: np.ndarray
    lower: float
    upper: float


class GreyBox(DynamicsModel):
    """Rigid-body model with fitted thrust, moment, lag and drag coefficients.

    Parameters
    ----------
    vehicle
        Vehicle name or TOML path for the geometry; None takes ``meta["vehicle"]`` of the
        training flights.
    thrust_map
        ``"quadratic"`` (k c^2), ``"affine"`` (k0 + k1 c) or ``"polynomial"`` (both);
        motor controls only.
    vbat_scaling
        ``"power"`` (or True): scale each motor's thrust by ``(vbat / vbat_ref)^p`` with a
        fitted exponent ``p`` (2 for a motor whose speed follows the voltage); ``"offset"``:
        add ``k_v (vbat - vbat_ref)`` per motor; False: ignore ``vbat``; None: ``"offset"``
        where every flight has a ``vbat`` column and the controls are motors, else False.
    motor_gains
        Fit a thrust efficiency per motor (mean 1); motor controls only.
    thrust_tilt
        Fit a constant tilt of the thrust axis in the body frame (two small angles, rad).
    input_lag
        ``"fit"`` the first-order lag time constant, take the vehicle's ``"nominal"`` one, or
        ``"none"``.
    drag
        ``"none"``, ``"linear"`` or ``"quadratic"`` (linear plus quadratic) body-frame drag.
    external_force
        Fit a constant external acceleration per training flight.
    skip_saturated
        Leave out samples flagged ``saturated`` from the fit.
    max_nfev
        Limit on residual evaluations of the nonlinear fit (None: scipy's default).
    """

    name = "greybox"
    kinds = KINDS

    def __init__(
        self,
        vehicle: str | None = None,
        thrust_map: str = "polynomial",
        vbat_scaling: bool | str | None = None,
        motor_gains: bool = False,
        thrust_tilt: bool = False,
        input_lag: str = "fit",
        drag: str = "linear",
        external_force: bool = False,
        skip_saturated: bool = True,
        max_nfev: int | None = None,
    ) -> None:
        self.vehicle = vehicle
        self.thrust_map = thrust_map
        self.vbat_scaling = vbat_scaling
        self.motor_gains = motor_gains
        self.thrust_tilt = thrust_tilt
        self.input_lag = input_lag
        self.drag = drag
        self.external_force = external_force
        self.skip_saturated = skip_saturated
        self.max_nfev = max_nfev

    # -- construction from known parameters ---------------------------------------------
    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> GreyBox:
        """A fitted grey-box model from known parameters (the simulator's params sidecar).

        Parameters
        ----------
        params
            ``vehicle``: a built-in name, a TOML path, or a dict as `Vehicle.to_dict` writes;
            optional overrides ``mass_kg``, ``inertia_kg_m2`` (3,), ``thrust_coefficients``
            (per-motor thrust in N as a polynomial c0 + c1 c + c2 c^2 of the raw command),
            ``yaw_torque_per_thrust_m``, ``motor_time_constant_s``, ``drag_per_s`` (3,),
            ``drag_quadratic_per_m`` (3,), ``accel_ext_m_s2`` (3,), ``controls`` (a kind, or
            ``{"kind": ..., "columns": [...]}``; default ``motors`` with m1 .. mN) and
            ``vbat_nominal_v`` (thrust scales as (vbat / vbat_nominal_v)^2, adding a ``vbat``
            input; None for no scaling). Keys may also sit under ``vehicle``. The sidecar of
            `sysid.sim` is read as written: its ``thrust_map`` table (``coefficients``,
            ``yaw_torque_per_thrust_m``, ``v_nominal_v``, None without a battery) and
            ``battery.enabled``. A wind (drag on the air velocity) is not representable and
            is left out.
        """
        params = dict(params)
        vdef = params.get("vehicle")
        if isinstance(vdef, Mapping):
            vdict = dict(vdef)
            merged = {**vdict, **{k: v for k, v in params.items() if k != "vehicle"}}
            vehicle = _vehicle_from_dict(vdict)
        elif vdef is not None:
            vehicle = load_vehicle(str(vdef))
            merged = dict(params)
        else:
            raise FitError("GreyBox.from_params: params need a 'vehicle' (name, path or dict)")
        table = merged.get("thrust_map")
        if isinstance(table, Mapping):
            for key, name in (
                ("coefficients", "thrust_coefficients"),
                ("yaw_torque_per_thrust_m", "yaw_torque_per_thrust_m"),
            ):
                if key in table:
                    merged[name] = table[key]
            battery = merged.get("battery")
            enabled = not isinstance(battery, Mapping) or battery.get("enabled", True)
            if table.get("v_nominal_v") and enabled:
                merged.setdefault("vbat_nominal_v", table["v_nominal_v"])
        controls = merged.get("controls", "motors")
        kind = controls.get("kind", "motors") if isinstance(controls, Mapping) else str(controls)
        if kind not in KINDS:
            raise FitError(f"GreyBox.from_params: control kind {kind!r}; use one of {KINDS}")
        mass = float(merged.get("mass_kg", vehicle.mass_kg))
        inertia = np.asarray(merged.get("inertia_kg_m2", vehicle.inertia_kg_m2), dtype=float)
        model = cls(vehicle=vehicle.name, thrust_map="polynomial", drag="quadratic")
        model.vehicle_ = vehicle
        model.control_kind_ = kind
        model.inertia_kg_m2_ = inertia
        tau = float(merged.get("motor_time_constant_s", vehicle.motor_time_constant_s))
        if kind == "motors":
            columns = tuple(f"m{i}" for i in range(1, vehicle.n_motors + 1))
            coeffs = merged.get("thrust_coefficients", vehicle.thrust_coefficients)
            raw = np.zeros(3)
            raw[: len(coeffs)] = np.asarray(coeffs, dtype=float)[:3]
            model.thrust_coef_ = _raw_to_normalised(raw, vehicle) / mass
            kyaw = float(merged.get("yaw_torque_per_thrust_m", vehicle.yaw_torque_per_thrust_m))
            model.moment_gain_ = np.array(
                [mass / inertia[0], mass / inertia[1], mass * kyaw / inertia[2]]
            )
            model.collective_gain_ = 0.0
        else:
            columns = ("u1", "u2", "u3", "u4")
            model.thrust_coef_ = np.zeros(3)
            model.collective_gain_ = 1.0 / mass
            model.moment_gain_ = 1.0 / inertia
        if isinstance(controls, Mapping) and controls.get("columns"):
            columns = tuple(controls["columns"])
        vbat_nominal = merged.get("vbat_nominal_v")
        model.vbat_exponent_ = 0.0
        model.vbat_ref_v_ = 1.0
        model.vbat_mode_ = "none"
        model.vbat_offset_ = 0.0
        model.motor_gain_ = np.ones(vehicle.n_motors if kind == "motors" else 0)
        model.thrust_tilt_ = np.zeros(2)
        model.vbat_scaling = False
        model.motor_gains = False
        model.thrust_tilt = False
        if vbat_nominal and kind == "motors":
            model.vbat_scaling = "power"
            model.vbat_mode_ = "power"
            model.vbat_exponent_ = 2.0
            model.vbat_ref_v_ = float(vbat_nominal)
            columns = (*columns, "vbat")
        model.input_columns_ = columns
        model.input_lag_s_ = np.array([0.0 if c == "vbat" else tau for c in columns])
        model.drag_per_s_ = np.asarray(merged.get("drag_per_s", np.zeros(3)), dtype=float)
        model.drag_quadratic_per_m_ = np.asarray(
            merged.get("drag_quadratic_per_m", np.zeros(3)), dtype=float
        )
        ext = np.asarray(merged.get("accel_ext_m_s2", np.zeros(3)), dtype=float)
        model.accel_ext_m_s2_ = ext
        model.accel_ext_per_flight_ = ext[None, :]
        model.stderr_ = {}
        model.stderr_method_ = None
        model.fit_time_s_ = None
        model.training_data_ = []
        return model

    # -- fitting ------------------------------------------------------------------------
    def _validate_hyperparameters(self) -> None:
        if self.thrust_map not in THRUST_MAPS:
            raise FitError(
                f"greybox: thrust_map {self.thrust_map!r}; use one of {', '.join(THRUST_MAPS)}"
            )
        if self.drag not in DRAG_MODELS:
            raise FitError(f"greybox: drag {self.drag!r}; use one of {', '.join(DRAG_MODELS)}")
        if _vbat_mode(self.vbat_scaling) not in VBAT_MODES:
            raise FitError(
                f"greybox: vbat_scaling {self.vbat_scaling!r}; use None, False, True, "
                f"{', '.join(repr(m) for m in VBAT_MODES if m != 'auto')}"
            )
        if self.input_lag not in INPUT_LAGS:
            raise FitError(
                f"greybox: input_lag {self.input_lag!r}; use one of {', '.join(INPUT_LAGS)}"
            )

    def _resolve_vehicle(self, train: Sequence[FlightDataset]) -> Vehicle:
        if self.vehicle is not None:
            return load_vehicle(self.vehicle)
        names = {str(ds.meta.get("vehicle")) for ds in train}
        if len(names) != 1 or "None" in names:
            raise FitError(
                f"greybox: training flights name vehicle(s) {sorted(names)} in their metadata; "
                "give one with GreyBox(vehicle=NAME_OR_TOML)"
            )
        vdef = train[0].meta["vehicle"]
        return _vehicle_from_dict(vdef) if isinstance(vdef, dict) else load_vehicle(vdef)

    def fit(self, train: Sequence[FlightDataset], *, val: Sequence[FlightDataset] = ()) -> Self:
        """Fit the coefficients on `train` (`val` is not needed by a least-squares fit).

        Raises
        ------
        FitError
            Unsupported or mixed control kinds, motors that do not match the vehicle, too few
            samples, non-finite data, or a fit that does not converge.
        """
        started = time.perf_counter()
        self._validate_hyperparameters()
        mode = _vbat_mode(self.vbat_scaling)
        spec = resolve_inputs(
            train,
            family=self.name,
            kinds=KINDS,
            use_vbat=None if mode == "auto" else mode != "none",
        )
        if mode in ("power", "offset") and spec.control_kind != "motors":
            raise FitError("greybox: vbat_scaling applies to motor commands only")
        if mode == "auto":
            usable = "vbat" in spec.columns and spec.control_kind == "motors"
            mode = "offset" if usable else "none"
        if mode == "none" and spec.exogenous_columns:
            spec = InputSpec(spec.control_kind, spec.control_columns, ())
        self.vbat_mode_ = mode
        vehicle = self._resolve_vehicle(train)
        if spec.control_kind == "motors" and len(spec.control_columns) != vehicle.n_motors:
            raise FitError(
                f"greybox: flights have {len(spec.control_columns)} motors, vehicle "
                f"{vehicle.name!r} has {vehicle.n_motors}; pass the right vehicle"
            )
        flights = flight_arrays(
            train, spec.columns, family=self.name, skip_saturated=self.skip_saturated
        )
        self.vehicle_ = vehicle
        self.control_kind_ = spec.control_kind
        self.input_columns_ = spec.columns
        self.inertia_kg_m2_ = np.asarray(vehicle.inertia_kg_m2, dtype=float)
        problem = _Problem(self, flights)
        check_sample_count(self.name, problem.n_rows, problem.n_params, 6)
        theta, stderr = problem.solve(self.max_nfev)
        problem.assign(theta, stderr)
        self.stderr_method_ = STDERR_METHOD
        self.training_data_ = [dataset_hash(ds) for ds in train]
        self.fit_time_s_ = time.perf_counter() - started
        return self

    # -- evaluation ---------------------------------------------------------------------
    def _input_map(
        self, u: np.ndarray, partials: bool
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]:
        """Specific thrust A (n,), alpha (n, 3) and their partials (n, m), (n, 3, m)."""
        n, m = u.shape
        if self.control_kind_ == "motors":
            vehicle = self.vehicle_
            n_mot = vehicle.n_motors
            span = vehicle.command_max - vehicle.command_min
            c = (u[:, :n_mot] - vehicle.command_min) / span
            k0, k1, k2 = self.thrust_coef_
            gain = self.motor_gain_
            base = gain * (k0 + k1 * c + k2 * c**2)
            scale = np.ones(n)
            offset = np.zeros(n)
            has_vbat = "vbat" in self.input_columns_
            if has_vbat:
                vbat = u[:, self.input_columns_.index("vbat")]
                if self.vbat_mode_ == "power":
                    scale = (vbat / self.vbat_ref_v_) ** self.vbat_exponent_
                elif self.vbat_mode_ == "offset":
                    offset = self.vbat_offset_ * (vbat - self.vbat_ref_v_)
            a = base * scale[:, None] + offset[:, None]
            geometry = _geometry(vehicle)
            thrust = a.sum(axis=1)
            alpha = self.moment_gain_ * (a @ geometry.T)
            if not partials:
                return thrust, alpha, None, None
            da_dc = gain * (k1 + 2.0 * k2 * c) * scale[:, None] / span  # (n, N)
            d_thrust = np.zeros((n, m))
            d_thrust[:, :n_mot] = da_dc
            d_alpha = np.zeros((n, 3, m))
            d_alpha[:, :, :n_mot] = self.moment_gain_[None, :, None] * (
                geometry[None, :, :] * da_dc[:, None, :]
            )
            if has_vbat:
                j = self.input_columns_.index("vbat")
                d_scale = (
                    self.vbat_exponent_ * scale / vbat
                    if self.vbat_mode_ == "power"
                    else np.zeros(n)
                )
                da_dv = base * d_scale[:, None]
                if self.vbat_mode_ == "offset":
                    da_dv = da_dv + self.vbat_offset_
                d_thrust[:, j] = da_dv.sum(axis=1)
                d_alpha[:, :, j] = self.moment_gain_ * (da_dv @ geometry.T)
            return thrust, alpha, d_thrust, d_alpha
        thrust = self.collective_gain_ * u[:, 0]
        alpha = self.moment_gain_ * u[:, 1:4]
        if not partials:
            return thrust, alpha, None, None
        d_thrust = np.zeros((n, m))
        d_thrust[:, 0] = self.collective_gain_
        d_alpha = np.zeros((n, 3, m))
        d_alpha[:, [0, 1, 2], [1, 2, 3]] = self.moment_gain_
        return thrust, alpha, d_thrust, d_alpha

    def _terms(self, s: np.ndarray, u: np.ndarray, partials: bool) -> Any:
        thrust, alpha, d_thrust, d_alpha = self._input_map(u, partials)
        terms = rigid_body_terms(
            s,
            thrust,
            alpha,
            inertia_kg_m2=self.inertia_kg_m2_,
            drag_per_s=self.drag_per_s_,
            drag_quadratic_per_m=self.drag_quadratic_per_m_,
            accel_ext_m_s2=self.accel_ext_m_s2_,
            partials=partials,
        )
        tilt = np.array([*self.thrust_tilt_, 0.0])
        if np.any(tilt):
            # thrust along -R (t_x, t_y, 1): add -A R t and its partials
            rot, d_rot = rotation_partials(s[:, 6:9])
            rt = rot @ tilt
            terms.f[:, 3:6] -= thrust[:, None] * rt
            if partials:
                terms.df_dA[:, 3:6] -= rt
                for k in range(3):
                    terms.df_ds[:, 3:6, 6 + k] -= thrust[:, None] * (d_rot[:, k] @ tilt)
        return terms, d_thrust, d_alpha

    def derivative(self, s: np.ndarray, u: np.ndarray) -> np.ndarray:
        """State derivative ``(n, 12)`` (SI units) from states ``(n, 12)`` and lagged inputs."""
        s, u = self._check_arrays(s, u)
        terms, _, _ = self._terms(s, u, partials=False)
        return terms.f

    def derivative_one(self, s: np.ndarray, u: np.ndarray) -> np.ndarray:
        """`derivative` of one state ``(12,)`` and input ``(m,)`` in Python floats."""
        self.check_fitted()
        s_row = np.asarray(s, dtype=float).reshape(-1).tolist()
        u_row = np.asarray(u, dtype=float).reshape(-1).tolist()
        if len(s_row) != 12 or len(u_row) != len(self.input_columns_):
            self._check_arrays(np.reshape(s, (1, -1)), np.reshape(u, (1, -1)))  # raises
        try:
            thrust, alpha = self._input_map_one(u_row)
            tx, ty = self.thrust_tilt_.tolist()
            f = rigid_body_row(
                s_row,
                thrust,
                alpha,
                inertia_kg_m2=self.inertia_kg_m2_.tolist(),
                drag_per_s=self.drag_per_s_.tolist(),
                drag_quadratic_per_m=self.drag_quadratic_per_m_.tolist(),
                accel_ext_m_s2=self.accel_ext_m_s2_.tolist(),
                thrust_axis=(tx, ty, 1.0),
            )
        except (ValueError, OverflowError, ZeroDivisionError):
            # Non-finite or out-of-domain values (inf angles, a negative battery voltage
            # under a power law): numpy's inf/nan semantics.
            with np.errstate(all="ignore"):
                return self.derivative(np.reshape(s, (1, -1)), np.reshape(u, (1, -1)))[0]
        return np.array(f)

    def _input_map_one(self, u_row: list[float]) -> tuple[float, list[float]]:
        """`_input_map` of one input row: specific thrust and alpha ``(3,)``."""
        moment_gain = self.moment_gain_.tolist()
        if self.control_kind_ != "motors":
            thrust = self.collective_gain_ * u_row[0]
            return thrust, [g * x for g, x in zip(moment_gain, u_row[1:4], strict=True)]
        vehicle = self.vehicle_
        span = vehicle.command_max - vehicle.command_min
        k0, k1, k2 = self.thrust_coef_.tolist()
        scale, offset = 1.0, 0.0
        if "vbat" in self.input_columns_:
            vbat = u_row[self.input_columns_.index("vbat")]
            if self.vbat_mode_ == "power":
                scale = math.pow(vbat / self.vbat_ref_v_, self.vbat_exponent_)
            elif self.vbat_mode_ == "offset":
                offset = self.vbat_offset_ * (vbat - self.vbat_ref_v_)
        a = []
        for gain, command in zip(self.motor_gain_.tolist(), u_row[: vehicle.n_motors], strict=True):
            c = (command - vehicle.command_min) / span
            a.append(gain * (k0 + k1 * c + k2 * c * c) * scale + offset)
        arms = _geometry(vehicle).tolist()
        alpha = [g * sum(r * x for r, x in zip(row, a, strict=True))
                 for g, row in zip(moment_gain, arms, strict=True)]  # fmt: skip
        return sum(a), alpha

    def jacobians(self, s: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Analytic ``A`` ``(n, 12, 12)`` and ``B`` ``(n, 12, m)``."""
        s, u = self._check_arrays(s, u)
        terms, d_thrust, d_alpha = self._terms(s, u, partials=True)
        b = terms.df_dA[:, :, None] * d_thrust[:, None, :] + terms.df_dalpha @ d_alpha
        return terms.df_ds, b

    def hover_input(self) -> np.ndarray:
        """Lagged input ``(m,)`` that holds the vehicle level and still (zero moments).

        For motors: the commands of equal thrusts (zero moments) whose sum balances gravity,
        each from its motor's efficiency; ``vbat`` at its reference value. A thrust tilt
        (`thrust_tilt`) is ignored: level holding then needs the attitude that cancels it.
        """
        self.check_fitted()
        m = len(self.input_columns_)
        u = np.zeros(m)
        if self.control_kind_ != "motors":
            u[0] = (GRAVITY_M_S2 - self.accel_ext_m_s2_[2]) / self.collective_gain_
            return u
        if "vbat" in self.input_columns_:
            u[self.input_columns_.index("vbat")] = self.vbat_ref_v_
        vehicle = self.vehicle_
        n_mot = vehicle.n_motors
        span = vehicle.command_max - vehicle.command_min
        # equal thrusts: zero moments; each motor's command from its own efficiency
        target = (GRAVITY_M_S2 - self.accel_ext_m_s2_[2]) / n_mot
        for i, g in enumerate(self.motor_gain_):
            k0, k1, k2 = g * self.thrust_coef_
            roots = np.roots([k2, k1, k0 - target]) if k2 else np.array([(target - k0) / k1])
            real = roots[np.isreal(roots)].real
            c = real[real >= 0].min() if (real >= 0).any() else real.max()
            u[i] = vehicle.command_min + c * span
        return u

    # -- storage ------------------------------------------------------------------------
    def _to_record(self) -> tuple[dict[str, Any], None]:
        se = self.stderr_
        coeffs: dict[str, Any] = {}
        if self.control_kind_ == "motors":
            for j in range(3):
                coeffs[f"thrust_k{j}_m_s2"] = coefficient(
                    self.thrust_coef_[j],
                    se.get(f"thrust_k{j}"),
                    f"m/s^2 per motor at command c normalised to [0, 1] (c^{j})",
                )
            coeffs["vbat_exponent"] = coefficient(
                self.vbat_exponent_,
                se.get("vbat_exponent"),
                "1 (thrust scales as (vbat / vbat_ref)^p; 0 without vbat_scaling)",
            )
            coeffs["vbat_ref_v"] = coefficient(self.vbat_ref_v_, None, "V")
            coeffs["vbat_offset_m_s2_per_v"] = coefficient(
                self.vbat_offset_,
                se.get("vbat_offset"),
                "m/s^2 per V per motor (vbat_scaling='offset'; 0 otherwise)",
            )
            coeffs["motor_gain"] = coefficient(
                self.motor_gain_, se.get("motor_gain"), "1, per motor, mean 1"
            )
            kyaw_scale = self.inertia_kg_m2_[2] / self.vehicle_.mass_kg
            se_yaw = se.get("moment_gain")
            coeffs["yaw_torque_per_thrust_m"] = coefficient(
                self.moment_gain_[2] * kyaw_scale,
                None if se_yaw is None else se_yaw[2] * kyaw_scale,
                "m (derived from moment_gain[2] with the vehicle file's J_z / mass)",
            )
            unit = "roll, pitch: m/J (1/m^2); yaw: m k_yaw / J_z (1/m)"
        else:
            coeffs["collective_gain"] = coefficient(
                self.collective_gain_, se.get("collective_gain"), "m/s^2 per unit of u1"
            )
            unit = "rad/s^2 per unit of u2, u3, u4"
        coeffs["moment_gain"] = coefficient(self.moment_gain_, se.get("moment_gain"), unit)
        coeffs["input_lag_s"] = coefficient(
            float(self.input_lag_s_[0]) if len(self.input_lag_s_) else 0.0,
            se.get("input_lag"),
            "s (first-order lag of the commands)",
        )
        coeffs["drag_per_s"] = coefficient(self.drag_per_s_, se.get("drag"), "1/s, body FRD")
        coeffs["thrust_tilt_rad"] = coefficient(
            self.thrust_tilt_, se.get("thrust_tilt"), "rad, thrust axis -(t_x, t_y, 1) body FRD"
        )
        coeffs["drag_quadratic_per_m"] = coefficient(
            self.drag_quadratic_per_m_, se.get("drag_quadratic"), "1/m, body FRD"
        )
        coeffs["accel_ext_m_s2"] = coefficient(
            self.accel_ext_per_flight_,
            se.get("accel_ext"),
            "m/s^2 NED, per training flight (predictions use their mean)",
        )
        state = {
            "vehicle": self.vehicle_.to_dict(),
            "inertia_kg_m2": self.inertia_kg_m2_,
            "thrust_coef": self.thrust_coef_,
            "collective_gain": self.collective_gain_,
            "moment_gain": self.moment_gain_,
            "vbat_exponent": self.vbat_exponent_,
            "vbat_ref_v": self.vbat_ref_v_,
            "vbat_mode": self.vbat_mode_,
            "vbat_offset": self.vbat_offset_,
            "motor_gain": self.motor_gain_,
            "thrust_tilt": self.thrust_tilt_,
            "drag_per_s": self.drag_per_s_,
            "drag_quadratic_per_m": self.drag_quadratic_per_m_,
            "accel_ext_m_s2": self.accel_ext_m_s2_,
            "accel_ext_per_flight": self.accel_ext_per_flight_,
            "stderr": self.stderr_,
        }
        return {"coefficients": coeffs, "stderr_method": self.stderr_method_, "state": state}, None

    def _set_record(self, record: dict[str, Any], weights: Any) -> None:
        st = record["state"]
        self.vehicle_ = _vehicle_from_dict(st["vehicle"])
        for key in (
            "inertia_kg_m2",
            "thrust_coef",
            "moment_gain",
            "drag_per_s",
            "drag_quadratic_per_m",
            "accel_ext_m_s2",
            "accel_ext_per_flight",
        ):
            setattr(self, f"{key}_", np.asarray(st[key], dtype=float))
        self.collective_gain_ = float(st["collective_gain"])
        self.vbat_exponent_ = float(st["vbat_exponent"])
        self.vbat_ref_v_ = float(st["vbat_ref_v"])
        # model folders written before these coefficients existed lack them
        legacy = "power" if "vbat" in self.input_columns_ else "none"
        self.vbat_mode_ = str(st.get("vbat_mode", legacy))
        self.vbat_offset_ = float(st.get("vbat_offset", 0.0))
        n_mot = self.vehicle_.n_motors if self.control_kind_ == "motors" else 0
        self.motor_gain_ = np.asarray(st.get("motor_gain", np.ones(n_mot)), dtype=float)
        self.thrust_tilt_ = np.asarray(st.get("thrust_tilt", np.zeros(2)), dtype=float)
        self.stderr_ = {
            k: (np.asarray(v) if isinstance(v, list) else v) for k, v in st["stderr"].items()
        }
        self.stderr_method_ = record.get("stderr_method")


# -- the least-squares problem --------------------------------------------------------------


class _Problem:
    """Parameter layout, residuals and standard errors of one grey-box fit."""

    def __init__(self, model: GreyBox, flights: list[FlightArrays]) -> None:
        self.model = model
        self.flights = flights
        self.vehicle = model.vehicle_
        self.motors = model.control_kind_ == "motors"
        columns = model.input_columns_
        self.n_controls = len(columns) - (1 if "vbat" in columns else 0)
        kept = [f.keep for f in flights]
        self.rows = [np.flatnonzero(k) for k in kept]
        cat = np.concatenate
        s = cat([f.states[k] for f, k in zip(flights, kept, strict=True)])
        self.s = s
        self.targets = cat([f.targets[k] for f, k in zip(flights, kept, strict=True)])[
            :, list(DYNAMIC_INDEX)
        ]
        self.flight_index = cat([np.full(len(r), i) for i, r in enumerate(self.rows)])
        self.n_rows = len(s)
        self.vbat = (
            cat([f.inputs[k, columns.index("vbat")] for f, k in zip(flights, kept, strict=True)])
            if "vbat" in columns
            else None
        )
        self.vbat_ref = float(self.vbat.mean()) if self.vbat is not None and len(s) else 1.0
        if self.n_rows:
            terms = rigid_body_terms(
                s,
                np.zeros(self.n_rows),
                np.zeros((self.n_rows, 3)),
                inertia_kg_m2=model.inertia_kg_m2_,
                drag_per_s=np.zeros(3),
                drag_quadratic_per_m=np.zeros(3),
                accel_ext_m_s2=np.zeros(3),
                partials=False,
            )
            # Thrust-free, drag-free part: gravity and the gyroscopic term.
            self.base = terms.f[:, list(DYNAMIC_INDEX)]
            from sysid.models._rigid import rotation_partials

            self.rot = rotation_partials(s[:, 6:9])[0]
            self.v_body = np.einsum("nji,nj->ni", self.rot, s[:, 3:6])
            scale = self.targets.std(axis=0)
            self.weight = 1.0 / np.where(scale > 1e-9, scale, 1.0)
        self.params = self._layout()
        self.n_params = sum(p.size for p in self.params)
        # The thrust polynomial is fitted about the mean command: over the narrow band a motor
        # works in, 1, c and c^2 are nearly collinear and the fit crawls. `solve` returns the
        # coefficients in c itself. A map without the lower powers cannot be shifted.
        powers = THRUST_MAPS[model.thrust_map] if self.motors else ()
        self.c_ref = 0.0
        if self.motors and self.n_rows and tuple(powers) == tuple(range(len(powers))):
            span = self.vehicle.command_max - self.vehicle.command_min
            raw = cat([f.inputs[k, : self.n_controls] for f, k in zip(flights, kept, strict=True)])
            self.c_ref = float(((raw - self.vehicle.command_min) / span).mean())

    # -- layout -------------------------------------------------------------------------
    def _layout(self) -> list[_Param]:
        m, v = self.model, self.vehicle
        out: list[_Param] = []
        if self.motors:
            for j in THRUST_MAPS[m.thrust_map]:
                out.append(
                    _Param(f"thrust_k{j}", 1, np.zeros(1), 0.0 if j == 2 else -np.inf, np.inf)
                )
            if m.motor_gains:
                # N - 1 free deviations from 1; the last one makes their mean 0
                k = v.n_motors - 1
                out.append(_Param("motor_gain", k, np.zeros(k), -0.5, 0.5))
            if m.vbat_mode_ == "power":
                out.append(_Param("vbat_exponent", 1, np.array([2.0]), -10.0, 10.0))
            elif m.vbat_mode_ == "offset":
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

    def unpack(self, theta: np.ndarray) -> dict[str, np.ndarray]:
        out, i = {}, 0
        for p in self.params:
            out[p.name] = theta[i : i + p.size]
            i += p.size
        return out

    def fixed_lag(self) -> float:
        if self.model.input_lag == "nominal":
            return self.vehicle.motor_time_constant_s
        return 0.0

    # -- model ----------------------------------------------------------------------------
    def lagged_controls(self, tau: float) -> np.ndarray:
        lag = np.full(self.n_controls, tau)
        parts = [
            apply_input_lag(f.inputs[:, : self.n_controls], f.dt_s, lag)[r]
            for f, r in zip(self.flights, self.rows, strict=True)
        ]
        return np.concatenate(parts)

    def predict(self, p: dict[str, np.ndarray], controls: np.ndarray) -> np.ndarray:
        """Dynamic derivatives (n, 6) for parameters `p` and lagged `controls` (n, n_controls)."""
        if self.motors:
            span = self.vehicle.command_max - self.vehicle.command_min
            c = (controls - self.vehicle.command_min) / span - self.c_ref
            a = np.zeros_like(c)
            for j in (0, 1, 2):
                if f"thrust_k{j}" in p:
                    a = a + p[f"thrust_k{j}"][0] * c**j
            if "motor_gain" in p:
                a = a * motor_gains(p["motor_gain"])
            if "vbat_exponent" in p:
                a = a * ((self.vbat / self.vbat_ref) ** p["vbat_exponent"][0])[:, None]
            if "vbat_offset" in p:
                a = a + (p["vbat_offset"][0] * (self.vbat - self.vbat_ref))[:, None]
            thrust = a.sum(axis=1)
            alpha = p["moment_gain"] * (a @ _geometry(self.vehicle).T)
        else:
            thrust = p["collective_gain"][0] * controls[:, 0]
            alpha = p["moment_gain"] * controls[:, 1:4]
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

    def residuals(self, theta: np.ndarray) -> np.ndarray:
        p = self.unpack(theta)
        tau = p["input_lag"][0] if "input_lag" in p else self.fixed_lag()
        controls = self.lagged_controls(tau)
        return ((self.predict(p, controls) - self.targets) * self.weight).ravel()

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
            span = self.vehicle.command_max - self.vehicle.command_min
            c = (controls - self.vehicle.command_min) / span - self.c_ref
            powers = THRUST_MAPS[self.model.thrust_map]
            basis = np.stack([(c**j).sum(axis=1) for j in powers], axis=1)
            if "vbat_offset" in p:
                basis = np.column_stack([basis, c.shape[1] * (self.vbat - self.vbat_ref)])
            k, *_ = np.linalg.lstsq(basis, observed, rcond=None)
            for j, kj in zip(powers, k[: len(powers)], strict=True):
                p[f"thrust_k{j}"][0] = max(kj, 0.0) if j == 2 else kj
            if "vbat_offset" in p:
                p["vbat_offset"][0] = k[-1]
            a = sum(p[f"thrust_k{j}"][0] * c**j for j in powers)
            drive = a @ _geometry(self.vehicle).T
        else:
            gain = observed @ controls[:, 0] / max(controls[:, 0] @ controls[:, 0], 1e-12)
            p["collective_gain"][0] = max(gain, 1e-9)
            drive = controls[:, 1:4]
        ang = self.targets[:, 3:6] - self.base[:, 3:6]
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
        if result.status <= 0 and max_nfev is None:
            raise FitError(f"greybox: the least-squares fit did not converge: {result.message}")
        if not np.all(np.isfinite(result.x)):
            raise FitError("greybox: the fit produced non-finite coefficients; check the data")
        shift = self.uncentre()
        return shift @ result.x, self.stderr(result.x, result.jac, result.fun, shift)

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
        dof = max(n * n_ch - n_p, 1)
        hessian = np.einsum("nci,ncj->ij", j, j)
        h_inv = np.linalg.pinv(hessian)
        meat = np.zeros((n_p, n_p))
        for c in range(n_ch):
            var = float(r[:, c] @ r[:, c]) / dof * n_ch
            kappa = autocorrelation_factor(r[:, c], self.flight_index)
            meat += var * kappa * (j[:, c].T @ j[:, c])
        cov = shift @ h_inv @ meat @ h_inv @ shift.T
        out = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        if any(p.name == "motor_gain" for p in self.params):
            # the last gain is minus the sum of the free ones: variance 1' C 1, appended
            i = 0
            for p in self.params:
                if p.name == "motor_gain":
                    block = cov[i : i + p.size, i : i + p.size]
                    self.last_gain_stderr = float(np.sqrt(max(block.sum(), 0.0)))
                i += p.size
        return out

    def assign(self, theta: np.ndarray, stderr: np.ndarray) -> None:
        m, p, se = self.model, self.unpack(theta), self.unpack(stderr)
        n_in = len(m.input_columns_)
        m.thrust_coef_ = np.zeros(3)
        m.collective_gain_ = 0.0
        m.vbat_exponent_ = 0.0
        m.vbat_ref_v_ = self.vbat_ref
        for j in (0, 1, 2):
            if f"thrust_k{j}" in p:
                m.thrust_coef_[j] = p[f"thrust_k{j}"][0]
        if "vbat_exponent" in p:
            m.vbat_exponent_ = float(p["vbat_exponent"][0])
        m.vbat_offset_ = float(p["vbat_offset"][0]) if "vbat_offset" in p else 0.0
        n_mot = self.vehicle.n_motors if self.motors else 0
        m.motor_gain_ = motor_gains(p["motor_gain"]) if "motor_gain" in p else np.ones(n_mot)
        m.thrust_tilt_ = p["thrust_tilt"].copy() if "thrust_tilt" in p else np.zeros(2)
        if "collective_gain" in p:
            m.collective_gain_ = float(p["collective_gain"][0])
        m.moment_gain_ = p["moment_gain"].copy()
        tau = float(p["input_lag"][0]) if "input_lag" in p else self.fixed_lag()
        lag = np.zeros(n_in)
        lag[: self.n_controls] = tau
        m.input_lag_s_ = lag
        m.drag_per_s_ = p["drag"].copy() if "drag" in p else np.zeros(3)
        m.drag_quadratic_per_m_ = (
            p["drag_quadratic"].copy() if "drag_quadratic" in p else np.zeros(3)
        )
        ext = p["accel_ext"].reshape(-1, 3) if "accel_ext" in p else np.zeros((1, 3))
        m.accel_ext_per_flight_ = ext.copy()
        m.accel_ext_m_s2_ = ext.mean(axis=0)
        m.stderr_ = {
            k: (float(v[0]) if len(v) == 1 and k not in ("accel_ext", "motor_gain") else v.copy())
            for k, v in se.items()
        }
        if "motor_gain" in m.stderr_:
            m.stderr_["motor_gain"] = np.append(m.stderr_["motor_gain"], self.last_gain_stderr)
        if "accel_ext" in m.stderr_:
            m.stderr_["accel_ext"] = m.stderr_["accel_ext"].reshape(-1, 3)


def _geometry(vehicle: Vehicle) -> np.ndarray:
    """(3, N) rows -y, x, -spin: per unit thrust, roll and pitch moment arms, yaw sign."""
    x, y = vehicle.motor_positions_m[:, 0], vehicle.motor_positions_m[:, 1]
    return np.vstack([-y, x, -vehicle.spin])


def _raw_to_normalised(raw: np.ndarray, vehicle: Vehicle) -> np.ndarray:
    """Coefficients of a polynomial in the raw command as one in the normalised command."""
    poly = np.polynomial.Polynomial(raw)
    span = vehicle.command_max - vehicle.command_min
    composed = poly(np.polynomial.Polynomial([vehicle.command_min, span]))
    out = np.zeros(3)
    out[: len(composed.coef)] = composed.coef[:3]
    return out


def _vehicle_from_dict(raw: Mapping[str, Any]) -> Vehicle:
    """A vehicle from `Vehicle.to_dict` output (or a bare name under ``name``)."""
    if "motor_positions_m" not in raw:
        if "name" in raw:
            return load_vehicle(str(raw["name"]))
        raise ModelInputError("a vehicle dict needs motor_positions_m and spin, or a name")
    motors = [
        {"position_m": list(p), "spin": "cw" if s > 0 else "ccw"}
        for p, s in zip(raw["motor_positions_m"], raw["spin"], strict=True)
    ]
    toml_like = {
        "name": raw.get("name", "vehicle"),
        "mass_kg": raw["mass_kg"],
        "inertia_kg_m2": raw["inertia_kg_m2"],
        "motors": motors,
        "command": {
            "unit": raw.get("command_unit", "normalised"),
            "min": raw.get("command_min", 0.0),
            "max": raw.get("command_max", 1.0),
        },
        "thrust_map": {
            "coefficients": raw.get("thrust_coefficients", []),
            "yaw_torque_per_thrust_m": raw.get("yaw_torque_per_thrust_m", 0.0),
            "motor_time_constant_s": raw.get("motor_time_constant_s", 0.0),
        },
    }
    return parse_vehicle(toml_like, source=str(raw.get("source", "")))


def _vbat_mode(value: bool | str | None) -> str:
    """The vbat model of a `GreyBox.vbat_scaling` value: auto, none, power or offset."""
    if value is None:
        return "auto"
    if value is True:
        return "power"
    if value is False:
        return "none"
    return str(value)


def motor_gains(deviations: np.ndarray) -> np.ndarray:
    """Per-motor efficiencies ``(N,)`` of mean 1 from ``N - 1`` free deviations."""
    d = np.asarray(deviations, dtype=float)
    return 1.0 + np.append(d, -d.sum())
