"""Grey-box model class: the rigid-body model of `sysid.rigid_body` with fitted coefficients.

For ``motors`` controls each motor's thrust over the vehicle mass (its specific thrust, m/s^2) is
a map of its command ``c`` normalised to [0, 1] by the vehicle's command range::

    a_i = g_i (k0 + k1 c_i + k2 c_i^2)      (thrust_map: "quadratic" k2 only, "affine" k0 + k1,
                                              "polynomial" all three with k2 >= 0, "signed"
                                              all three, k2 of either sign; "auto" chooses)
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

With ``objective="output"`` (the default) the fit then adds ``alpha += b - D w``: a constant
angular acceleration ``b`` per axis and a rate damping ``D >= 0`` on roll and pitch, fitted
on the error of simulated windows of the training flights
(`sysid.models.greybox._output_error`), the equation-error coefficients held.

The fitted values are one frozen record, `GreyBoxParams` (`sysid.models.greybox._state`), that
the fits return and the model holds as ``params_``; its other concerns live beside it: which
vehicle a fit starts from (`_vehicle`), the predictions of a record (`_predict`) and model.json
(`_record`).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any, ClassVar, Self

import numpy as np

import sysid.models.greybox._predict as _predict
from sysid.dataset import FlightDataset
from sysid.errors import FitError
from sysid.models.base import (
    DynamicsModel,
    FlightArrays,
    InputSpec,
    check_sample_count,
    dataset_hash,
    flight_arrays,
    resolve_inputs,
)
from sysid.models.controlspace import known_record
from sysid.models.greybox._attitude import fit_loop
from sysid.models.greybox._fit import _Problem
from sysid.models.greybox._geometry import GeometryCheck, placeholder_vehicle
from sysid.models.greybox._loop import ATTITUDE_KIND
from sysid.models.greybox._output_error import OBJECTIVES, OUTPUT_WINDOW_S, refine_output_error
from sysid.models.greybox._params import (
    ANGULAR_TARGETS,
    AUTO_THRUST_MAP,
    DRAG_MODELS,
    INPUT_LAGS,
    KINDS,
    STDERR_METHOD,
    STDERR_METHOD_LOOP,
    THRUST_MAPS,
    VBAT_MODES,
    FitSettings,
    vbat_mode,
)
from sysid.models.greybox._record import params_from_record, record_fields
from sysid.models.greybox._select import (
    CANDIDATES,
    VBAT_PRIOR_EXPONENT,
    candidate,
    choose,
    drop_resting_rows,
    vbat_check,
)
from sysid.models.greybox._state import GreyBoxParams
from sysid.models.greybox._vehicle import as_vehicle, default_columns, resolve_vehicle
from sysid.vehicles import Vehicle


def command_band(flights: Sequence[FlightArrays], n_motors: int) -> dict[str, Any]:
    """The motor commands the fit saw (normalised, rows kept): 5th, 50th and 95th percentile,
    what an export states its representation error over.

    Parameters
    ----------
    flights
        The fitted flights' arrays (commands normalised to the control space).
    n_motors
        Number of motor columns, first among the inputs.
    """
    u = np.concatenate([f.inputs[f.keep, :n_motors].ravel() for f in flights])
    p5, p50, p95 = (float(v) for v in np.percentile(u, [5, 50, 95]))
    return {"p5": p5, "p50": p50, "p95": p95, "rule": "normalised motor commands, rows fitted"}


def _fitted(name: str, doc: str) -> property:
    """A read-only view of the parameter record's field `name` (AttributeError unfitted)."""

    def get(self: GreyBox) -> Any:
        if self.params_ is None:
            raise AttributeError(f"an unfitted GreyBox has no {name}_; fit or load it first")
        return getattr(self.params_, name)

    return property(get, doc=doc)


class GreyBox(DynamicsModel):
    """Rigid-body model with fitted thrust, moment, lag and drag coefficients.

    Parameters
    ----------
    vehicle
        Vehicle name or TOML path for the geometry; None takes the training flights' own
        (``meta.vehicle_params``, else the built-in ``meta.vehicle``; `_vehicle`).
    thrust_map
        ``"quadratic"`` (k c^2), ``"affine"`` (k0 + k1 c), ``"polynomial"`` (both, k2 >= 0:
        convex), ``"signed"`` (both, k2 of either sign: an ESC's curve, concave for
        ArduPilot's MOT_THST_EXPO < 0) or ``"auto"`` (the default): affine and
        polynomial fitted (``quadratic`` only on request), signed too where polynomial's k2
        ends on its bound, and the one with the lowest information criterion on the
        effective sample size kept among those with no thrust coefficient on a bound
        (`sysid.models.greybox._select`; the choice and the criteria go to
        ``identification_["thrust_structure"]``). Motor controls only; ``attitude_thrust``
        fits resolve ``auto`` to ``polynomial``.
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
        Limit on residual evaluations of the nonlinear fit and of each output-error stage
        (None: scipy's default for the first, 40 for the second).
    angular_targets
        What the angular accelerations are fitted to (motor and wrench controls):
        ``"dataset"``, the dataset's ``d_wx .. d_wz``, against the predictions passed through
        the flight's own differentiator (`sysid.prep.derivatives.target_response`: a
        smoother's targets are attenuated, and unmatched the gains came out 1-16 % low);
        ``"rates"``, the central difference of the logged body rates, unbiased too, with
        standard errors several times too large (ARCHITECTURE.md, "Grey-box").
    skip_resting
        Motor and attitude-setpoint controls: leave out the rows where the vehicle rests on
        the ground, found from the data alone (`sysid.models.greybox._select.resting_rows`;
        a finding names them).
    objective
        Motor and wrench controls: ``"output"`` (the default) refines the equation-error fit
        by the error of simulated windows of ``output_window_s`` on the training flights,
        adding a moment offset per axis and a rate damping on roll and pitch
        (`sysid.models.greybox._output_error`; ``identification_["objective"]`` records it);
        ``"equation"`` keeps the equation-error fit alone.
    output_window_s
        Length of the simulated windows of the output-error fit (s).
    """

    legacy_hyperparameters: ClassVar[dict[str, Any]] = {"objective": "equation"}  # before issue 21

    name = "greybox"
    kinds = (*KINDS, ATTITUDE_KIND)  # attitude setpoints: `sysid.models.greybox._attitude`

    def __init__(
        self,
        vehicle: str | None = None,
        thrust_map: str = AUTO_THRUST_MAP,
        vbat_scaling: bool | str | None = None,
        motor_gains: bool = False,
        thrust_tilt: bool = False,
        input_lag: str = "fit",
        drag: str = "linear",
        external_force: bool = False,
        skip_saturated: bool = True,
        max_nfev: int | None = None,
        angular_targets: str = "dataset",
        skip_resting: bool = True,
        objective: str = "output",
        output_window_s: float = OUTPUT_WINDOW_S,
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
        self.skip_resting = skip_resting
        self.objective = objective
        self.output_window_s = output_window_s

    # The fitted values: one frozen record (`GreyBoxParams`), set by `fit`, `from_params` and
    # `load`; the attributes below are read-only views of its fields.
    params_: GreyBoxParams | None = None
    vehicle_ = _fitted("vehicle", "The geometry the model uses (`GreyBoxParams.vehicle`).")
    inertia_kg_m2_ = _fitted("inertia_kg_m2", "Diagonal inertia (3,), kg m^2.")
    thrust_coef_ = _fitted("thrust_coef", "(k0, k1, k2), m/s^2 per motor (or of u1).")
    collective_gain_ = _fitted("collective_gain", "k_T, m/s^2 per unit of u1 (wrench).")
    moment_gain_ = _fitted("moment_gain", "G (3,) of the module docstring.")
    moment_offset_ = _fitted("moment_offset", "Constant angular acceleration (3,), rad/s^2.")
    rate_damping_per_s_ = _fitted("rate_damping_per_s", "Rate damping D (3,), 1/s.")
    motor_gain_ = _fitted("motor_gain", "Per-motor efficiency (N,), mean 1.")
    thrust_tilt_ = _fitted("thrust_tilt", "Thrust axis tilt (2,), rad.")
    vbat_mode_ = _fitted("vbat_mode", "none, power or offset.")
    vbat_exponent_ = _fitted("vbat_exponent", "p of (vbat / vbat_ref)^p.")
    vbat_ref_v_ = _fitted("vbat_ref_v", "The reference voltage, V.")
    vbat_offset_ = _fitted("vbat_offset", "k_v, m/s^2 per V per motor.")
    drag_per_s_ = _fitted("drag_per_s", "Linear body-frame drag (3,), 1/s.")
    drag_quadratic_per_m_ = _fitted("drag_quadratic_per_m", "Quadratic drag (3,), 1/m.")
    accel_ext_per_flight_ = _fitted("accel_ext_per_flight", "Per training flight (k, 3).")
    accel_ext_m_s2_ = _fitted("accel_ext_m_s2", "The external acceleration used (3,).")
    stderr_ = _fitted("stderr", "Standard errors by parameter block.")
    command_offset_ = _fitted("command_offset", "Raw command offset (legacy models).")
    command_span_ = _fitted("command_span", "Raw command span (legacy models).")
    loop_ = _fitted("loop", "The attitude loop (attitude_thrust), else None.")
    # Fit provenance, beside the record: how the errors were computed, what the fit found.
    stderr_method_: str | None = None
    identification_: dict[str, Any] | None = None

    @property
    def input_lag_s_(self) -> np.ndarray | None:  # type: ignore[override]
        """First-order lag per input column (s); None unfitted (the contract's default)."""
        return None if self.params_ is None else self.params_.input_lag_s

    def _set_input_lag(self, lag: np.ndarray | None) -> None:
        # `_set_record` reads the lag into the record from model.json itself
        pass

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
        veh = as_vehicle(vehicle)
        motors = control_kind == "motors"
        use_vbat = bool(vbat_ref_v) and motors
        model = cls(
            vehicle=veh.name,
            thrust_map="polynomial",
            vbat_scaling="power" if use_vbat else False,
            motor_gains=False,
            thrust_tilt=False,
            drag="quadratic",
        )
        columns = tuple(input_columns or default_columns(veh, control_kind))
        model.input_columns_ = (*columns, "vbat") if use_vbat else columns
        model.control_kind_ = control_kind
        model.control_normalisation_ = known_record(control_kind, columns)
        accel_ext = np.asarray(accel_ext_m_s2, dtype=float)
        model.params_ = GreyBoxParams(
            vehicle=veh,
            inertia_kg_m2=np.asarray(
                veh.inertia_kg_m2 if inertia_kg_m2 is None else inertia_kg_m2, dtype=float
            ),
            input_lag_s=np.array(
                [0.0 if c == "vbat" else float(input_lag_s) for c in model.input_columns_]
            ),
            thrust_coef=np.asarray(thrust_coef_m_s2, dtype=float) if motors else np.zeros(3),
            collective_gain=0.0 if motors else float(collective_gain),
            moment_gain=np.asarray(moment_gain, dtype=float),
            motor_gain=np.ones(veh.n_motors if motors else 0),
            thrust_tilt=np.zeros(2),
            vbat_mode="power" if use_vbat else "none",
            vbat_exponent=float(vbat_exponent) if use_vbat else 0.0,
            vbat_ref_v=float(vbat_ref_v) if use_vbat and vbat_ref_v else 1.0,
            vbat_offset=0.0,
            drag_per_s=np.asarray(drag_per_s, dtype=float),
            drag_quadratic_per_m=np.asarray(drag_quadratic_per_m, dtype=float),
            accel_ext_per_flight=accel_ext[None, :],
            accel_ext_m_s2=accel_ext,
            stderr={},
            # the truth's thrust map is in the command normalised to [0, 1] by its range
            command_offset=0.0,
            command_span=1.0,
        )
        model.stderr_method_ = None
        model.fit_time_s_, model.training_data_ = None, []
        return model

    # -- fitting ------------------------------------------------------------------------
    def _validate_hyperparameters(self) -> None:
        if self.thrust_map not in (*THRUST_MAPS, AUTO_THRUST_MAP):
            raise FitError(
                f"greybox: thrust_map {self.thrust_map!r}; use one of "
                f"{', '.join(THRUST_MAPS)} or {AUTO_THRUST_MAP}"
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
        if self.objective not in OBJECTIVES:
            raise FitError(
                f"greybox: objective {self.objective!r}; use one of {', '.join(OBJECTIVES)}"
            )
        if self.input_lag not in INPUT_LAGS:
            raise FitError(
                f"greybox: input_lag {self.input_lag!r}; use one of {', '.join(INPUT_LAGS)}"
            )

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
        vbat_default = mode == "auto"
        if mode == "auto":
            usable = "vbat" in spec.columns and spec.control_kind == "motors"
            mode = "offset" if usable else "none"
        if mode == "none" and spec.exogenous_columns:
            spec = InputSpec(spec.control_kind, spec.control_columns, (), spec.normalisation)
        known = resolve_vehicle(self.vehicle, train)
        vehicle = known or placeholder_vehicle(len(spec.control_columns), spec.control_kind)
        if spec.control_kind == "motors" and len(spec.control_columns) != vehicle.n_motors:
            raise FitError(
                f"greybox: flights have {len(spec.control_columns)} motors, vehicle "
                f"{vehicle.name!r} has {vehicle.n_motors}; pass the right vehicle"
            )
        flights = flight_arrays(
            train, spec.columns, family=self.name, skip_saturated=self.skip_saturated
        )
        settings = self._settings(spec.control_kind, spec.columns, mode)
        self.control_kind_ = spec.control_kind
        self.input_columns_ = spec.columns
        self.control_normalisation_ = spec.normalisation
        rest_findings: list[str] = []
        if spec.control_kind in ("motors", ATTITUDE_KIND) and self.skip_resting:
            # the collective: the motors' mean command, or the setpoint's thrust (u1, first)
            n_collective = vehicle.n_motors if spec.control_kind == "motors" else 1
            flights, rest_findings = drop_resting_rows(flights, n_collective)
        if spec.control_kind == ATTITUDE_KIND:
            return self._fit_loop(train, flights, settings, vehicle, known, started, rest_findings)
        fitted = self._fit_structures(settings, flights, vehicle, known is not None)
        vbat_record = None
        if vbat_default and settings.vbat_mode == "offset":
            fitted, vbat_record = self._vbat_or_prior(settings, flights, vehicle, known, fitted)
        problem, geometry, theta, stderr, structure = fitted
        self.params_ = problem.to_params(theta, stderr)
        self.identification_ = {
            "geometry": geometry.to_dict() if geometry else None,
            "vehicle": "unknown" if known is None else known.name,
            "at_bound": problem.at_bound,
            "not_identified": problem.not_identified(theta, stderr),
            "findings": [*rest_findings, *(geometry.findings if geometry else [])],
        }
        if problem.motors:
            self.identification_["command_band"] = command_band(flights, vehicle.n_motors)
        if vbat_record is not None:
            self.identification_["vbat"] = vbat_record
            self.identification_["findings"].append(vbat_record["why"])
        if structure is not None:
            self.identification_["thrust_structure"] = structure
            self.identification_["findings"].append(structure["why"])
        if problem.stopped_at_budget:
            self.identification_["findings"].append(problem.stopped_at_budget)
        if known is None and not problem.motors:
            self.identification_["findings"].append(
                "vehicle unknown: the inertia is unknown, so the gyroscopic term is left out"
            )
        self.stderr_method_ = STDERR_METHOD
        if self.objective == "output":
            self.params_, record = refine_output_error(
                self.params_, spec.control_kind, spec.columns, flights,
                self.output_window_s, self.max_nfev,
            )  # fmt: skip
            self.identification_["objective"] = record
            if "stderr_method" in record:
                self.stderr_method_ = f"{STDERR_METHOD}; {record['stderr_method']}"
        else:
            self.identification_["objective"] = {"objective": "equation error"}
        self.training_data_ = [dataset_hash(ds) for ds in train]
        self.fit_time_s_ = time.perf_counter() - started
        return self

    def _vbat_or_prior(
        self,
        settings: FitSettings,
        flights: list[FlightArrays],
        vehicle: Vehicle,
        known: Vehicle | None,
        fitted: tuple[Any, ...],
    ) -> tuple[tuple[Any, ...], dict[str, Any]]:
        """The default fit's battery term: the fitted offset where the flights identify it
        (`sysid.models.greybox._select.vbat_check`), else refitted with the prior
        ``(vbat / vbat_ref)^2`` held; the fit to keep and the record of the decision."""
        problem, stderr = fitted[0], fitted[3]
        check = vbat_check(problem.unpack(stderr)["vbat_offset"][0], problem.vbat, vehicle.n_motors)
        numbers = (
            f"standard error {check['offset_stderr']:.3g} m/s^2/V, "
            f"{100 * check['relative_stderr']:.0f} % of the prior's slope "
            f"{check['prior_slope']:.3g}; the pack moved {check['excursion_v']:.3g} V"
        )
        if check["identified"]:
            why = f"battery: thrust per volt fitted ({numbers})"
            return fitted, {**check, "mode": "offset", "why": why}
        held = replace(settings, vbat_mode="power", vbat_exponent_fixed=VBAT_PRIOR_EXPONENT)
        refit = self._fit_structures(held, flights, vehicle, known is not None)
        why = (
            f"battery: thrust per volt not identified from these flights ({numbers}); held "
            f"to the prior thrust ~ (vbat / {check['mean_v']:.4g} V)^{VBAT_PRIOR_EXPONENT:g} "
            "(an ESC's motor speed follows the voltage, thrust its square), not fitted"
        )
        return refit, {**check, "mode": "power (prior)", "why": why}

    def _fit_structures(
        self,
        settings: FitSettings,
        flights: list[FlightArrays],
        vehicle: Vehicle,
        vehicle_known: bool,
    ) -> tuple[_Problem, GeometryCheck | None, np.ndarray, np.ndarray, dict[str, Any] | None]:
        """The least-squares fit, of each candidate thrust structure where ``auto``
        (`sysid.models.greybox._select`): the winner's problem, geometry, coefficients,
        errors, and the record of the choice (None for a structure given)."""

        def one(structure: str) -> tuple[_Problem, GeometryCheck | None, np.ndarray, np.ndarray]:
            s = replace(settings, thrust_map=structure)
            # commands arrive in [0, 1]: the record's default command offset and span
            problem = _Problem(s, flights, vehicle, np.asarray(vehicle.inertia_kg_m2, float))
            check_sample_count(self.name, problem.n_rows, problem.n_params, 6)
            geometry = problem.identify_geometry(vehicle_known) if problem.motors else None
            theta, stderr = problem.solve(self.max_nfev)
            return problem, geometry, theta, stderr

        if settings.thrust_map != AUTO_THRUST_MAP:
            return (*one(settings.thrust_map), None)
        fits, scored = {}, []
        for structure in CANDIDATES:
            fits[structure] = one(structure)
            problem = fits[structure][0]
            scored.append(
                candidate(structure, problem.residual, problem.flight_index, problem.at_bound)
            )
        if scored[-1].thrust_at_bound:  # the convex polynomial wants k2 < 0: an ESC's curve
            fits["signed"] = one("signed")
            problem = fits["signed"][0]
            scored.append(
                candidate("signed", problem.residual, problem.flight_index, problem.at_bound)
            )
        best, why = choose(scored)
        record = {
            "chosen": best.structure,
            "why": why,
            "criterion": "n_eff ln(RSS / n) + k ln(n_eff), weighted residuals, n_eff per "
            "channel from the residual autocorrelation within flights",
            "candidates": [c.to_dict() for c in scored],
        }
        return (*fits[best.structure], record)

    def _settings(self, control_kind: str, columns: tuple[str, ...], mode: str) -> FitSettings:
        """The hyperparameters of this fit, resolved against the flights."""
        return FitSettings(
            control_kind=control_kind,
            input_columns=columns,
            vbat_mode=mode,
            # auto chooses among motor fits; the attitude loop keeps the convex polynomial
            thrust_map="polynomial"
            if self.thrust_map == AUTO_THRUST_MAP and control_kind != "motors"
            else self.thrust_map,
            drag=self.drag,
            input_lag=self.input_lag,
            motor_gains=self.motor_gains,
            thrust_tilt=self.thrust_tilt,
            external_force=self.external_force,
            angular_targets=self.angular_targets,
        )

    def _fit_loop(
        self,
        train: Sequence[FlightDataset],
        flights: list[Any],
        settings: FitSettings,
        vehicle: Vehicle,
        known: Vehicle | None,
        started: float,
        rest_findings: list[str],
    ) -> Self:
        """The attitude-thrust fit (`sysid.models.greybox._attitude`); `rest_findings` say
        which resting rows were left out."""
        n_rows = sum(int(f.keep.sum()) for f in flights)
        check_sample_count(self.name, n_rows, 26, 6)
        self.params_, record = fit_loop(settings, flights, vehicle)
        self.identification_ = {
            "geometry": None,
            "vehicle": "unknown" if known is None else known.name,
            **record,
        }
        self.identification_["findings"] = [*rest_findings, *record.get("findings", [])]
        self.stderr_method_ = STDERR_METHOD_LOOP
        self.training_data_ = [dataset_hash(ds) for ds in train]
        self.fit_time_s_ = time.perf_counter() - started
        return self

    # -- evaluation (`sysid.models.greybox._predict`) ---------------------------------------
    def _fitted_params(self) -> GreyBoxParams:
        self.check_fitted()
        assert self.params_ is not None  # a fitted grey-box always has its record
        return self.params_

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
        return _predict.derivative(
            self._fitted_params(), self.control_kind_, self.input_columns_, s, u
        )

    def derivative_one(self, s: np.ndarray, u: np.ndarray) -> np.ndarray:
        """`derivative` of one state ``(12,)`` and input ``(m,)`` in Python floats.

        Parameters
        ----------
        s
            One state ``(12,)``, as a row of the states of `derivative`.
        u
            One lagged input ``(m,)``, as a row of the inputs of `derivative`.
        """
        p = self._fitted_params()
        s_row = np.asarray(s, dtype=float).reshape(-1).tolist()
        u_row = np.asarray(u, dtype=float).reshape(-1).tolist()
        if len(s_row) != 12 or len(u_row) != len(self.input_columns_):
            self._check_arrays(np.reshape(s, (1, -1)), np.reshape(u, (1, -1)))  # raises
        if self.control_kind_ == ATTITUDE_KIND:
            return self.derivative(np.reshape(s, (1, -1)), np.reshape(u, (1, -1)))[0]
        try:
            f = _predict.derivative_row(p, self.control_kind_, self.input_columns_, s_row, u_row)
        except (ValueError, OverflowError, ZeroDivisionError):
            # Non-finite or out-of-domain values (inf angles, a negative battery voltage
            # under a power law): numpy's inf/nan semantics.
            with np.errstate(all="ignore"):
                return self.derivative(np.reshape(s, (1, -1)), np.reshape(u, (1, -1)))[0]
        return np.array(f)

    def _input_map_one(self, u_row: list[float]) -> tuple[float, list[float]]:
        """Specific thrust and alpha ``(3,)`` of one input row (`_predict.input_map_one`)."""
        p = self._fitted_params()
        return _predict.input_map_one(p, self.control_kind_, self.input_columns_, u_row)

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
        return _predict.jacobians(
            self._fitted_params(), self.control_kind_, self.input_columns_, s, u
        )

    def hover_input(self) -> np.ndarray:
        """Lagged input ``(m,)`` that holds the vehicle level and still (zero moments).

        For motors: the commands whose thrusts balance gravity and whose moments cancel the
        output-error fit's moment offset (equal thrusts without one), each from its motor's
        efficiency; ``vbat`` at its reference value. For wrenches: the collective that
        balances gravity and the moment commands that cancel the offset. A thrust tilt
        (`thrust_tilt`) is ignored: level holding then needs the attitude that cancels it.
        """
        p = self._fitted_params()
        return _predict.hover_input(p, self.control_kind_, self.input_columns_)

    # -- storage (`sysid.models.greybox._record`) ----------------------------------------
    def _to_record(self) -> tuple[dict[str, Any], None]:
        fields = record_fields(
            self._fitted_params(),
            self.control_kind_,
            self.input_columns_,
            self.stderr_method_,
            self.identification_,
        )
        return fields, None

    def _set_record(self, record: dict[str, Any], weights: Any) -> None:
        self.params_ = params_from_record(
            record, self.input_columns_, self.control_kind_, self.control_normalisation_
        )
        self.stderr_method_ = record.get("stderr_method")
        self.identification_ = record.get("identification")

    @classmethod
    def from_record(
        cls, record: Mapping[str, Any], control_normalisation: Mapping[str, Any] | None
    ) -> GreyBox:
        """The fitted grey-box of a record nested in another family's model.json.

        Parameters
        ----------
        record
            The nested record: ``hyperparameters``, ``input_columns``, ``control_kind``,
            ``input_lag_s`` and the grey-box's own fields (``state``...).
        control_normalisation
            The outer model's control normalisation record (the grey-box shares its control
            space); None for a legacy model on raw commands.
        """
        model = cls(**record["hyperparameters"])
        model.input_columns_ = tuple(record["input_columns"])
        model.control_kind_ = record["control_kind"]
        model.control_normalisation_ = (
            None if control_normalisation is None else dict(control_normalisation)
        )
        model._set_record(dict(record), None)
        return model
