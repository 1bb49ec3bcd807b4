"""Grey-box model class: the rigid-body model of `sysid.rigid_body` with fitted coefficients.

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

For ``attitude_thrust`` controls (an attitude setpoint and a collective thrust) the vehicle's
own attitude loop is closed on board: the model is that loop (`sysid.models.greybox._attitude`),
``alpha = kp e - kd w + kff w_sp + b`` per axis with ``e`` the error to the lagged setpoint, and
``A = k0 + k1 u1 + k2 u1^2`` through a lag of its own; no motor geometry, no gyroscopic term.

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
from typing import Any, Self

import numpy as np

from sysid.dataset import FlightDataset
from sysid.errors import FitError
from sysid.frames import GRAVITY_M_S2
from sysid.models.base import (
    DynamicsModel,
    InputSpec,
    check_sample_count,
    coefficient,
    dataset_hash,
    flight_arrays,
    resolve_inputs,
)
from sysid.models.controlspace import known_record
from sysid.models.greybox._attitude import ATTITUDE_KIND, AttitudeLoop, fit_loop, loop_lags
from sysid.models.greybox._fit import _Problem
from sysid.models.greybox._geometry import placeholder_vehicle
from sysid.models.greybox._params import (
    ANGULAR_TARGETS,
    DRAG_MODELS,
    INPUT_LAGS,
    KINDS,
    STDERR_METHOD,
    STDERR_METHOD_LOOP,
    THRUST_MAPS,
    VBAT_MODES,
    motor_geometry,
    vbat_mode,
)
from sysid.rigid_body import (
    RigidBodyPartials,
    rigid_body_derivative,
    rigid_body_partials,
    rigid_body_row,
)
from sysid.vehicles import Vehicle, load_vehicle, vehicle_from_dict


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
    angular_targets
        What the angular accelerations are fitted to (motor and wrench controls):
        ``"dataset"``, the dataset's ``d_wx .. d_wz``, against the predictions passed through
        the flight's own differentiator (`sysid.prep.derivatives.target_response`: a
        smoother's targets are attenuated, and unmatched the gains came out 1-16 % low);
        ``"rates"``, the central difference of the logged body rates, unbiased too, with
        standard errors several times too large (ARCHITECTURE.md, "Grey-box").
    """

    name = "greybox"
    kinds = (*KINDS, ATTITUDE_KIND)  # attitude setpoints: `sysid.models.greybox._attitude`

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
        angular_targets: str = "dataset",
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
        self.angular_targets = angular_targets

    # -- construction from known parameters ---------------------------------------------
    @classmethod
    def from_params(
        cls,
        vehicle: str | Vehicle | Mapping[str, Any],
        *,
        moment_gain: Sequence[float],
        control_kind: str = "motors",
        input_columns: Sequence[str] | None = None,
        thrust_coef_m_s2: Sequence[float] = (0.0, 0.0, 0.0),
        collective_gain: float = 0.0,
        inertia_kg_m2: Sequence[float] | None = None,
        input_lag_s: float = 0.0,
        drag_per_s: Sequence[float] = (0.0, 0.0, 0.0),
        drag_quadratic_per_m: Sequence[float] = (0.0, 0.0, 0.0),
        accel_ext_m_s2: Sequence[float] = (0.0, 0.0, 0.0),
        vbat_ref_v: float | None = None,
        vbat_exponent: float = 2.0,
    ) -> GreyBox:
        """A fitted grey-box model from known coefficients, in the model's own terms.

        The model of the module docstring with the given coefficients (no motor gains, no
        thrust tilt). `sysid.sim.truth.greybox_parameters` translates a simulator sidecar
        into these keywords: ``GreyBox.from_params(**greybox_parameters(sidecar))``.

        Parameters
        ----------
        vehicle
            Geometry (motor positions, spin, command range): a built-in name, a TOML path, a
            `Vehicle` or a dict as `Vehicle.to_dict` writes.
        moment_gain
            ``G`` ``(3,)``: motors, ``m / J_x``, ``m / J_y`` (1/m^2) and ``m k_yaw / J_z`` (1/m);
            wrench controls, rad/s^2 per unit of ``u2, u3, u4``.
        control_kind
            One of `KINDS`.
        input_columns
            Control columns in order; default ``m1 .. mN`` (motors) or ``u1 .. u4``, with
            ``vbat`` appended when ``vbat_ref_v`` is given.
        thrust_coef_m_s2
            ``(k0, k1, k2)``: specific thrust per motor (m/s^2) as a polynomial of the command
            normalised to [0, 1] by the vehicle's command range (motors only).
        collective_gain
            ``k_T``: m/s^2 per unit of ``u1`` (wrench controls only; ``1 / m`` for SI).
        inertia_kg_m2
            Diagonal inertia ``(3,)`` for the gyroscopic term; default the vehicle's.
        input_lag_s
            First-order lag time constant of the control columns (s); ``vbat`` has none.
        drag_per_s, drag_quadratic_per_m
            Body-frame linear (1/s) and quadratic (1/m) drag ``(3,)``, FRD.
        accel_ext_m_s2
            Constant external acceleration ``(3,)`` (m/s^2, NED).
        vbat_ref_v, vbat_exponent
            Motor thrust scales as ``(vbat / vbat_ref_v)^vbat_exponent``, adding a ``vbat``
            input (motors only); None for no battery scaling.
        """
        if control_kind not in KINDS:
            raise FitError(
                f"GreyBox.from_params: control kind {control_kind!r}; use one of {KINDS}"
            )
        veh = _as_vehicle(vehicle)
        motors = control_kind == "motors"
        use_vbat = bool(vbat_ref_v) and motors
        model = cls(vehicle=veh.name, thrust_map="polynomial", drag="quadratic")
        model.vbat_scaling, model.motor_gains, model.thrust_tilt = False, False, False
        model.vehicle_ = veh
        model.control_kind_ = control_kind
        # the truth's thrust map is in the command normalised to [0, 1] by its range
        model.command_offset_, model.command_span_ = 0.0, 1.0
        model.inertia_kg_m2_ = np.asarray(
            veh.inertia_kg_m2 if inertia_kg_m2 is None else inertia_kg_m2, dtype=float
        )
        model.thrust_coef_ = np.asarray(thrust_coef_m_s2, dtype=float) if motors else np.zeros(3)
        model.collective_gain_ = 0.0 if motors else float(collective_gain)
        model.moment_gain_ = np.asarray(moment_gain, dtype=float)
        model.motor_gain_ = np.ones(veh.n_motors if motors else 0)
        model.thrust_tilt_ = np.zeros(2)
        model._set_known_inputs(input_columns, input_lag_s, vbat_ref_v if use_vbat else None)
        model.vbat_exponent_ = float(vbat_exponent) if use_vbat else 0.0
        model.drag_per_s_ = np.asarray(drag_per_s, dtype=float)
        model.drag_quadratic_per_m_ = np.asarray(drag_quadratic_per_m, dtype=float)
        model.accel_ext_m_s2_ = np.asarray(accel_ext_m_s2, dtype=float)
        model.accel_ext_per_flight_ = model.accel_ext_m_s2_[None, :]
        model.stderr_, model.stderr_method_ = {}, None
        model.fit_time_s_, model.training_data_ = None, []
        return model

    def _set_known_inputs(
        self, columns: Sequence[str] | None, lag_s: float, vbat_ref_v: float | None
    ) -> None:
        """`from_params`' input columns, their lags and the battery scaling (None: none)."""
        self.vbat_mode_ = "none" if vbat_ref_v is None else "power"
        self.vbat_scaling = False if vbat_ref_v is None else "power"
        self.vbat_ref_v_ = 1.0 if vbat_ref_v is None else float(vbat_ref_v)
        self.vbat_offset_ = 0.0
        columns = tuple(columns or _default_columns(self.vehicle_, self.control_kind_))
        self.input_columns_ = columns if vbat_ref_v is None else (*columns, "vbat")
        self.input_lag_s_ = np.array(
            [0.0 if c == "vbat" else float(lag_s) for c in self.input_columns_]
        )
        self.control_normalisation_ = known_record(self.control_kind_, columns)

    # -- fitting ------------------------------------------------------------------------
    def _validate_hyperparameters(self) -> None:
        if self.thrust_map not in THRUST_MAPS:
            raise FitError(
                f"greybox: thrust_map {self.thrust_map!r}; use one of {', '.join(THRUST_MAPS)}"
            )
        if self.drag not in DRAG_MODELS:
            raise FitError(f"greybox: drag {self.drag!r}; use one of {', '.join(DRAG_MODELS)}")
        if vbat_mode(self.vbat_scaling) not in VBAT_MODES:
            raise FitError(
                f"greybox: vbat_scaling {self.vbat_scaling!r}; use None, False, True, "
                f"{', '.join(repr(m) for m in VBAT_MODES if m != 'auto')}"
            )
        if self.angular_targets not in ANGULAR_TARGETS:
            raise FitError(
                f"greybox: angular_targets {self.angular_targets!r}; use one of "
                f"{', '.join(ANGULAR_TARGETS)}"
            )
        if self.input_lag not in INPUT_LAGS:
            raise FitError(
                f"greybox: input_lag {self.input_lag!r}; use one of {', '.join(INPUT_LAGS)}"
            )

    def _resolve_vehicle(self, train: Sequence[FlightDataset]) -> Vehicle | None:
        """The vehicle file's vehicle, or None when the flights say ``vehicle unknown``."""
        if self.vehicle is not None:
            return load_vehicle(self.vehicle)
        names = {ds.meta.vehicle for ds in train}
        if names == {"unknown"}:
            return None
        names = {str(ds.meta.get("vehicle")) for ds in train}
        if len(names) != 1 or "None" in names:
            raise FitError(
                f"greybox: training flights name vehicle(s) {sorted(names)} in their metadata; "
                "give one with GreyBox(vehicle=NAME_OR_TOML)"
            )
        vdef = train[0].meta["vehicle"]
        return vehicle_from_dict(vdef) if isinstance(vdef, dict) else load_vehicle(vdef)

    def fit(self, train: Sequence[FlightDataset], *, val: Sequence[FlightDataset] = ()) -> Self:
        """Fit the coefficients on `train` (`val` is not needed by a least-squares fit).

        Parameters
        ----------
        train
            Training flights with derivative targets, of one supported control kind.
        val
            Accepted for the common interface; unused.

        Raises
        ------
        FitError
            Unsupported or mixed control kinds, motors that do not match the vehicle, too few
            samples, non-finite data, or a fit that does not converge.
        """
        started = time.perf_counter()
        self._validate_hyperparameters()
        mode = vbat_mode(self.vbat_scaling)
        spec = resolve_inputs(
            train,
            family=self.name,
            kinds=self.kinds,
            use_vbat=None if mode == "auto" else mode != "none",
        )
        if mode in ("power", "offset") and spec.control_kind != "motors":
            raise FitError("greybox: vbat_scaling applies to motor commands only")
        if mode == "auto":
            usable = "vbat" in spec.columns and spec.control_kind == "motors"
            mode = "offset" if usable else "none"
        if mode == "none" and spec.exogenous_columns:
            spec = InputSpec(spec.control_kind, spec.control_columns, (), spec.normalisation)
        self.vbat_mode_ = mode
        known = self._resolve_vehicle(train)
        vehicle = known or placeholder_vehicle(len(spec.control_columns), spec.control_kind)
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
        self.control_normalisation_ = spec.normalisation
        self.command_offset_, self.command_span_ = 0.0, 1.0  # commands arrive in [0, 1]
        self.inertia_kg_m2_ = np.asarray(vehicle.inertia_kg_m2, dtype=float)
        if spec.control_kind == ATTITUDE_KIND:
            return self._fit_loop(train, flights, known, started)
        problem = _Problem(self, flights)
        check_sample_count(self.name, problem.n_rows, problem.n_params, 6)
        geometry = problem.identify_geometry(known is not None) if problem.motors else None
        theta, stderr = problem.solve(self.max_nfev)
        problem.assign(theta, stderr)
        self.identification_ = {
            "geometry": geometry.to_dict() if geometry else None,
            "vehicle": "unknown" if known is None else known.name,
            "at_bound": problem.at_bound,
            "not_identified": problem.not_identified(theta, stderr),
            "findings": list(geometry.findings) if geometry else [],
        }
        if problem.stopped_at_budget:
            self.identification_["findings"].append(problem.stopped_at_budget)
        if known is None and not problem.motors:
            self.identification_["findings"].append(
                "vehicle unknown: the inertia is unknown, so the gyroscopic term is left out"
            )
        self.stderr_method_ = STDERR_METHOD
        self.training_data_ = [dataset_hash(ds) for ds in train]
        self.fit_time_s_ = time.perf_counter() - started
        return self

    def _fit_loop(
        self,
        train: Sequence[FlightDataset],
        flights: list[Any],
        known: Vehicle | None,
        started: float,
    ) -> Self:
        """The attitude-thrust fit (`sysid.models.greybox._attitude`)."""
        n_rows = sum(int(f.keep.sum()) for f in flights)
        check_sample_count(self.name, n_rows, 26, 6)
        self.inertia_kg_m2_ = np.ones(3)
        self.thrust_tilt_, self.motor_gain_ = np.zeros(2), np.zeros(0)
        self.collective_gain_ = self.vbat_exponent_ = self.vbat_offset_ = 0.0
        self.vbat_ref_v_ = 1.0
        record = fit_loop(self, flights)
        self.identification_ = {
            "geometry": None,
            "vehicle": "unknown" if known is None else known.name,
            **record,
        }
        self.stderr_method_ = STDERR_METHOD_LOOP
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
            span = self.command_span_
            c = (u[:, :n_mot] - self.command_offset_) / span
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
            geometry = motor_geometry(vehicle)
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

    def _rigid_body_kwargs(self) -> dict[str, Any]:
        """The fitted coefficients as keywords of `sysid.rigid_body` (vectorised forms)."""
        tilted = bool(np.any(self.thrust_tilt_))
        return {
            "inertia_kg_m2": self.inertia_kg_m2_,
            "drag_per_s": self.drag_per_s_,
            "drag_quadratic_per_m": self.drag_quadratic_per_m_,
            "accel_ext_m_s2": self.accel_ext_m_s2_,
            # thrust along -R (t_x, t_y, 1); None keeps the cheaper e3 column
            "thrust_axis": np.array([*self.thrust_tilt_, 1.0]) if tilted else None,
        }

    def derivative(self, s: np.ndarray, u: np.ndarray) -> np.ndarray:
        """State derivative ``(n, 12)`` (SI units) from states ``(n, 12)`` and lagged inputs.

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
        if self.control_kind_ == ATTITUDE_KIND:
            return self.loop_.derivative(s, u)
        thrust, alpha, _, _ = self._input_map(u, partials=False)
        return rigid_body_derivative(s, thrust, alpha, **self._rigid_body_kwargs())

    def derivative_one(self, s: np.ndarray, u: np.ndarray) -> np.ndarray:
        """`derivative` of one state ``(12,)`` and input ``(m,)`` in Python floats.

        Parameters
        ----------
        s
            One state ``(12,)``, as a row of the states of `derivative`.
        u
            One lagged input ``(m,)``, as a row of the inputs of `derivative`.
        """
        self.check_fitted()
        s_row = np.asarray(s, dtype=float).reshape(-1).tolist()
        u_row = np.asarray(u, dtype=float).reshape(-1).tolist()
        if len(s_row) != 12 or len(u_row) != len(self.input_columns_):
            self._check_arrays(np.reshape(s, (1, -1)), np.reshape(u, (1, -1)))  # raises
        if self.control_kind_ == ATTITUDE_KIND:
            return self.derivative(np.reshape(s, (1, -1)), np.reshape(u, (1, -1)))[0]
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
        span, lo = self.command_span_, self.command_offset_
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
            c = (command - lo) / span
            a.append(gain * (k0 + k1 * c + k2 * c * c) * scale + offset)
        arms = motor_geometry(vehicle).tolist()
        alpha = [g * sum(r * x for r, x in zip(row, a, strict=True))
                 for g, row in zip(moment_gain, arms, strict=True)]  # fmt: skip
        return sum(a), alpha

    def jacobians(self, s: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Analytic ``A`` ``(n, 12, 12)`` and ``B`` ``(n, 12, m)``.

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
        if self.control_kind_ == ATTITUDE_KIND:
            return self.loop_.jacobians(s, u)
        thrust, alpha, d_thrust, d_alpha = self._input_map(u, partials=True)
        terms: RigidBodyPartials = rigid_body_partials(
            s, thrust, alpha, **self._rigid_body_kwargs()
        )
        # chain rule through the input map: df/du = df/dA dA/du + df/dalpha dalpha/du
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
        if self.control_kind_ == ATTITUDE_KIND:
            return self.loop_.hover_input(m)
        u = np.zeros(m)
        if self.control_kind_ != "motors":
            u[0] = (GRAVITY_M_S2 - self.accel_ext_m_s2_[2]) / self.collective_gain_
            return u
        if "vbat" in self.input_columns_:
            u[self.input_columns_.index("vbat")] = self.vbat_ref_v_
        vehicle = self.vehicle_
        n_mot = vehicle.n_motors
        # equal thrusts: zero moments; each motor's command from its own efficiency
        target = (GRAVITY_M_S2 - self.accel_ext_m_s2_[2]) / n_mot
        for i, g in enumerate(self.motor_gain_):
            k0, k1, k2 = g * self.thrust_coef_
            roots = np.roots([k2, k1, k0 - target]) if k2 else np.array([(target - k0) / k1])
            real = roots[np.isreal(roots)].real
            c = real[real >= 0].min() if (real >= 0).any() else real.max()
            u[i] = self.command_offset_ + c * self.command_span_
        return u

    # -- storage ------------------------------------------------------------------------
    def _to_record(self) -> tuple[dict[str, Any], None]:
        if self.control_kind_ == ATTITUDE_KIND:
            coeffs = self.loop_.coefficients(loop_lags(self))
        else:
            coeffs = self._input_map_coefficients()
            coeffs.update(self._body_coefficients())
        record = {
            "coefficients": coeffs,
            "stderr_method": self.stderr_method_,
            "identification": getattr(self, "identification_", None),
        }
        return {**record, "state": self._state_record()}, None

    def _input_map_coefficients(self) -> dict[str, Any]:
        """model.json coefficients of the thrust and moment map, with standard errors."""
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
            unit = "roll, pitch: m/J (1/m^2); yaw: m k_yaw / J_z (1/m)"
            if self.vehicle_.source == "data":
                # no mass or inertia: gains per unit of the data's arm, no k_yaw to derive
                unit = "rad/s^2 per m/s^2 of one motor's specific thrust, per unit arm"
            else:
                kyaw_scale = self.inertia_kg_m2_[2] / self.vehicle_.mass_kg
                se_yaw = se.get("moment_gain")
                coeffs["yaw_torque_per_thrust_m"] = coefficient(
                    self.moment_gain_[2] * kyaw_scale,
                    None if se_yaw is None else se_yaw[2] * kyaw_scale,
                    "m (derived from moment_gain[2] with the vehicle file's J_z / mass)",
                )
        else:
            coeffs["collective_gain"] = coefficient(
                self.collective_gain_, se.get("collective_gain"), "m/s^2 per unit of u1"
            )
            unit = "rad/s^2 per unit of u2, u3, u4"
        coeffs["moment_gain"] = coefficient(self.moment_gain_, se.get("moment_gain"), unit)
        return coeffs

    def _body_coefficients(self) -> dict[str, Any]:
        """model.json coefficients of the lag, drag, tilt and external acceleration."""
        se = self.stderr_
        coeffs: dict[str, Any] = {}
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
        return coeffs

    def _state_record(self) -> dict[str, Any]:
        """Everything `_set_record` needs to rebuild the fitted model."""
        return {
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
            "attitude_loop": self.loop_.to_state() if self.control_kind_ == ATTITUDE_KIND else None,
        }

    def _set_record(self, record: dict[str, Any], weights: Any) -> None:
        st = record["state"]
        self.vehicle_ = vehicle_from_dict(st["vehicle"])
        if self.control_normalisation_ is None:
            # a legacy model: raw commands, normalised inside by the vehicle's range
            lo, hi = self.vehicle_.command_min, self.vehicle_.command_max
            self.command_offset_, self.command_span_ = lo, hi - lo
        else:
            self.command_offset_, self.command_span_ = 0.0, 1.0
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
        self.identification_ = record.get("identification")
        if st.get("attitude_loop") is not None:
            self.loop_ = AttitudeLoop.from_state(st["attitude_loop"])


def _as_vehicle(vehicle: str | Vehicle | Mapping[str, Any]) -> Vehicle:
    """A `Vehicle` from a name, a TOML path, a `Vehicle.to_dict` dict or a `Vehicle`."""
    if isinstance(vehicle, Vehicle):
        return vehicle
    if isinstance(vehicle, Mapping):
        return vehicle_from_dict(vehicle)
    return load_vehicle(str(vehicle))


def _default_columns(vehicle: Vehicle, control_kind: str) -> tuple[str, ...]:
    """``m1 .. mN`` for motor commands, ``u1 .. u4`` for a wrench."""
    if control_kind == "motors":
        return tuple(f"m{i}" for i in range(1, vehicle.n_motors + 1))
    return ("u1", "u2", "u3", "u4")
