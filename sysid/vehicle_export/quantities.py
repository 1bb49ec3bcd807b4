"""What an export states about the vehicle: each value, its standard error, unit and source.

`vehicle_quantities` turns a fitted grey-box (`GreyBoxParams` and its ``identification``) into
SI quantities: mass, inertia, rotor positions and spins, the per-motor thrust curve in N at
one battery voltage, the motor lag and the yaw torque per thrust. A value comes from the
flights (``identified``), the vehicle file the fit used (``vehicle file``), ``--mass`` or
``--set`` (``given``). The flights tell only specific thrust (thrust over mass) and moment
gains (``m / J`` per unit arm, ``m k_yaw / J_z``); so thrust in N needs a mass, and the roll and
pitch inertia follow from the mass and the arms (``J = m arm / G``), the yaw torque per thrust
from ``J_z``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sysid.errors import SysidError
from sysid.frames import GRAVITY_M_S2
from sysid.models.greybox import GreyBoxParams
from sysid.vehicles import Vehicle


class ExportError(SysidError, ValueError):
    """A model that cannot be exported as asked; the message names the fix."""


@dataclass(frozen=True)
class Quantity:
    """One exported value: value, standard error (None where none), unit and source."""

    value: float
    stderr: float | None
    unit: str
    source: str
    note: str = ""

    def __post_init__(self) -> None:
        # plain floats: numpy scalars do not serialise to YAML
        object.__setattr__(self, "value", float(self.value))
        if self.stderr is not None:
            object.__setattr__(self, "stderr", float(self.stderr))

    def describe(self, name: str) -> str:
        """One line for a file's comments: name, value, standard error, unit and source.

        Parameters
        ----------
        name
            The field's name in the file.
        """
        se = f" +- {self.stderr:.3g}" if self.stderr is not None else ""
        note = f"; {self.note}" if self.note else ""
        return f"{name} = {self.value:.6g}{se} {self.unit} ({self.source}{note})"


@dataclass(frozen=True)
class VehicleQuantities:
    """The vehicle an export writes, in SI units, each quantity with its source.

    Attributes
    ----------
    name
        The model's vehicle name.
    mass_kg, inertia_kg_m2
        Mass and the diagonal inertia (``Quantity`` each, inertia three).
    positions_m, spins
        Rotor positions ``(n, 3)`` (FRD, m) and spins (+1 cw seen from above), the model's
        motor order; from the vehicle file.
    thrust_poly_n
        Per-motor thrust (N) as ``k0 + k1 c + k2 c^2`` of the command normalised to [0, 1],
        at `vbat_v`, the motors' mean efficiency.
    thrust_stderr_n
        Standard errors of the three coefficients (N).
    motor_gain
        Per-motor efficiencies (mean 1).
    band
        The flown band of normalised commands ``(p5, p95)``, and whether it was recorded.
    vbat_v
        The battery voltage at which the thrust holds (V), and where it came from.
    lag_s
        The motor time constant (``Quantity``).
    yaw_torque_per_thrust_m
        The yaw torque per thrust (``Quantity``, m).
    flights
        The training flights' names.
    notes
        Findings worth repeating in the file (geometry, unidentified coefficients).
    drag_per_s
        The identified linear body drag (1/s, FRD), or None where none was fitted.
    """

    name: str
    mass_kg: Quantity
    inertia_kg_m2: tuple[Quantity, Quantity, Quantity]
    positions_m: np.ndarray
    spins: np.ndarray
    thrust_poly_n: np.ndarray
    thrust_stderr_n: np.ndarray
    motor_gain: np.ndarray
    band: tuple[float, float, bool]
    vbat_v: tuple[float, str]
    lag_s: Quantity
    yaw_torque_per_thrust_m: Quantity
    flights: tuple[str, ...]
    notes: tuple[str, ...] = field(default_factory=tuple)
    drag_per_s: tuple[Quantity, Quantity, Quantity] | None = None

    @property
    def n_motors(self) -> int:
        return len(self.spins)

    def thrust_n(self, command: np.ndarray) -> np.ndarray:
        """Per-motor thrust (N) of normalised commands through the identified curve.

        Parameters
        ----------
        command
            Normalised commands, any shape.
        """
        return np.polynomial.polynomial.polyval(np.asarray(command, float), self.thrust_poly_n)

    def band_grid(self, n: int = 41) -> np.ndarray:
        """`n` commands across the flown band (where the representation error is judged).

        Parameters
        ----------
        n
            Number of points.
        """
        return np.linspace(self.band[0], self.band[1], n)


def _se(stderr: Mapping[str, Any], key: str, index: int | None = None) -> float | None:
    value = stderr.get(key)
    if value is None:
        return None
    arr = np.atleast_1d(np.asarray(value, dtype=float))
    v = float(arr[index] if index is not None else arr[0])
    return v if np.isfinite(v) else None


def vehicle_quantities(
    params: GreyBoxParams,
    identification: Mapping[str, Any] | None,
    flights: tuple[str, ...],
    *,
    mass_kg: float | None = None,
    given: Mapping[str, float] | None = None,
    vbat_v: float | None = None,
    geometry: Vehicle | None = None,
) -> VehicleQuantities:
    """The SI quantities of a fitted motor grey-box (module docstring).

    Parameters
    ----------
    params
        The grey-box's parameter record (``model.params_``).
    identification
        Its ``identification_`` (geometry, command band, what was not identified).
    flights
        The training flights' names.
    mass_kg
        ``--mass``: overrides the vehicle file's mass; needed where the fit had none.
    given
        ``--set`` values of ``mass``, ``ixx``, ``iyy``, ``izz`` (kg, kg m^2).
    vbat_v
        The battery voltage at which to state the thrust (V); None for the flights' mean.
    geometry
        ``--vehicle``: mass, inertia and rotor positions for a model fitted without a vehicle
        file (its motors in the model's order); ignored where the fit had one.

    Raises
    ------
    ExportError
        The model has no motor thrust map, or no mass is known or given.
    """
    given = dict(given or {})
    vehicle = params.vehicle
    ident = dict(identification or {})
    if params.loop is not None or len(params.motor_gain) == 0:
        raise ExportError(
            "export: the model's controls are not motor commands (an attitude-thrust or wrench "
            "grey-box has no per-rotor thrust map); fit a grey-box on motor commands"
        )
    notes: list[str] = []
    arm_scale = np.ones(2)  # the fit's arms are metres: its positions are the file's
    if vehicle.source == "data":
        if geometry is None:
            raise ExportError(
                "export: the model was fitted without a vehicle file (vehicle unknown): the "
                "flights identified only mass- and inertia-normalised quantities and the rotor "
                "geometry in arm units, so the export needs the mass, inertia and rotor "
                "positions: pass --vehicle FILE (a vehicle TOML), or ingest with --vehicle FILE "
                "and fit again"
            )
        if geometry.n_motors != vehicle.n_motors or np.any(geometry.spin != vehicle.spin):
            raise ExportError(
                f"export: --vehicle {geometry.name}: its motors' spins {geometry.spin.tolist()} "
                f"differ from those the flights show, {vehicle.spin.tolist()} (same order "
                "assumed); give a vehicle file in the log's motor order"
            )
        # the data's positions are in arm units (mean |y|, mean |x| of 1): G = m arm / J
        arm_scale = np.abs(geometry.motor_positions_m[:, [0, 1]]).mean(axis=0)
        notes.append(
            f"geometry, mass and J_z from --vehicle {geometry.name} (the fit had no vehicle "
            "file; motor order assumed the same)"
        )
        vehicle = geometry
        source_name = f"--vehicle {geometry.name}"
    else:
        source_name = f"vehicle file {vehicle.name}"
        if geometry is not None:
            notes.append(
                f"--vehicle {geometry.name} not used: the fit had a vehicle file ({vehicle.name})"
            )
    if "mass" in given:
        mass = Quantity(given["mass"], None, "kg", "given (--set mass)")
    elif mass_kg is not None:
        mass = Quantity(mass_kg, None, "kg", "given (--mass)")
    else:
        mass = Quantity(vehicle.mass_kg, None, "kg", source_name)
    if not mass.value > 0:
        raise ExportError(f"export: mass must be positive, got {mass.value:g}; use --mass KG")
    m = mass.value
    se = params.stderr
    gain = params.moment_gain
    inertia = []
    # roll's gain rests on the y arms, pitch's on the x arms
    for axis, (key, arm_m) in enumerate((("ixx", arm_scale[1]), ("iyy", arm_scale[0]))):
        if key in given:
            inertia.append(Quantity(given[key], None, "kg m^2", f"given (--set {key})"))
            continue
        # alpha = G (M a): G = m arm / J with the model's arms in arm units, so J = m arm / G
        g, g_se = float(gain[axis]), _se(se, "moment_gain", axis)
        inertia.append(
            Quantity(m * arm_m / g, None if g_se is None else m * arm_m * g_se / g**2, "kg m^2",
                     "identified (mass / moment gain)",
                     f"{source_name} says {vehicle.inertia_kg_m2[axis]:.4g}")
        )  # fmt: skip
    jz_source = "given (--set izz)" if "izz" in given else source_name
    jz = Quantity(given.get("izz", float(vehicle.inertia_kg_m2[2])), None, "kg m^2", jz_source)
    inertia.append(jz)
    k_yaw = float(gain[2]) * jz.value / m
    k_se = _se(se, "moment_gain", 2)
    # the nonlinear fit's own verdict: a gain with a relative standard error above 5 % is not
    # identified (`sysid.models.greybox._fit.GAIN_RSE_MAX`)
    yaw_identified = k_se is not None and k_se <= 0.05 * abs(float(gain[2]))
    yaw = Quantity(
        k_yaw,
        None if k_se is None else k_se * jz.value / m,
        "m",
        "identified (moment gain x J_z / mass)" if yaw_identified else "not identified",
        "" if yaw_identified else "the flights hardly excite yaw; the fit's value is kept",
    )
    if not yaw_identified:
        notes.append("yaw moments barely excited by the flights: momentConstant not identified")
    lag = float(params.input_lag_s[0]) if len(params.input_lag_s) else 0.0
    lag_q = Quantity(lag, _se(se, "input_lag"), "s", "identified (first-order motor lag)")
    ref_v, how = (
        (float(vbat_v), "given (--vbat-v)")
        if vbat_v is not None
        else (float(params.vbat_ref_v), "the training flights' mean battery voltage")
    )
    coef = np.asarray(params.thrust_coef, dtype=float).copy()
    if params.vbat_mode == "offset":
        # k_v (V - V_ref) is fitted near hover; a voltage scales a motor's whole curve, so the
        # offset's share of the hover thrust becomes a scale (the same at hover)
        c_hover = command_at(coef, GRAVITY_M_S2 / vehicle.n_motors)
        hover = np.polynomial.polynomial.polyval(c_hover, coef)
        coef = coef * (1.0 + params.vbat_offset * (ref_v - params.vbat_ref_v) / hover)
    elif params.vbat_mode == "power" and params.vbat_ref_v > 0:
        coef = coef * (ref_v / params.vbat_ref_v) ** params.vbat_exponent
    if params.vbat_mode == "none":
        ref_v, how = float("nan"), "unknown (the fit used no battery voltage)"
    thrust_se = np.array([_se(se, f"thrust_k{j}") or 0.0 for j in range(3)]) * m
    band = ident.get("command_band")
    if band:
        band_t = (float(band["p5"]), float(band["p95"]), True)
    else:
        band_t = (0.2, 0.9, False)
        notes.append("the model records no flown band (fitted before sysid kept it): 0.2-0.9")
    damping = np.asarray(params.rate_damping_per_s, dtype=float)
    if np.any(damping) or np.any(params.moment_offset):
        # effective terms of the half-second prediction (ARCHITECTURE.md, "Grey-box: output
        # error"); no format here has a rate damping or a constant moment
        notes.append(
            "not written: the output-error fit's rate damping "
            f"({', '.join(f'{d:.3g}' for d in damping)} /s) and moment offset "
            f"({', '.join(f'{o:.3g}' for o in params.moment_offset)} rad/s^2)"
        )
    for item in ident.get("not_identified", []) or []:
        notes.append(f"not identified: {item}")
    return VehicleQuantities(
        name=vehicle.name,
        mass_kg=mass,
        inertia_kg_m2=(inertia[0], inertia[1], inertia[2]),
        positions_m=np.asarray(vehicle.motor_positions_m, dtype=float),  # metres
        spins=np.asarray(vehicle.spin, dtype=float),
        thrust_poly_n=coef * m,
        thrust_stderr_n=thrust_se,
        motor_gain=np.asarray(params.motor_gain, dtype=float),
        band=band_t,
        vbat_v=(ref_v, how),
        lag_s=lag_q,
        yaw_torque_per_thrust_m=yaw,
        flights=flights,
        notes=tuple(notes),
        drag_per_s=_drag(params),
    )


def command_at(coef: np.ndarray, target: float, near: float = 0.5) -> float:
    """The normalised command where the polynomial `coef` ``(k0, k1, k2)`` equals `target`
    (the root in [0, 1.5] nearest `near`; `near` where there is none).

    Parameters
    ----------
    coef
        ``(k0, k1, k2)`` of the command.
    target
        The value sought (a motor's share of the weight, in the polynomial's units).
    near
        Which root to take where two lie in range, and the answer where none does.
    """
    k0, k1, k2 = (float(v) for v in coef)
    if abs(k2) < 1e-12:
        return (target - k0) / k1 if k1 else near
    roots = np.roots([k2, k1, k0 - target])
    real = [float(r.real) for r in roots if abs(r.imag) < 1e-9 and 0.0 <= r.real <= 1.5]
    return min(real, key=lambda r: abs(r - near)) if real else near


def _drag(params: GreyBoxParams) -> tuple[Quantity, Quantity, Quantity] | None:
    """The fitted linear drag per axis, None where the fit had none."""
    d = np.asarray(params.drag_per_s, dtype=float)
    if not np.any(d):
        return None
    se = params.stderr.get("drag")
    se_arr = np.full(3, np.nan) if se is None else np.asarray(se, dtype=float)
    return tuple(  # type: ignore[return-value]
        Quantity(float(d[i]), float(se_arr[i]) if np.isfinite(se_arr[i]) else None, "1/s",
                 "identified (linear body drag)")
        for i in range(3)
    )  # fmt: skip
