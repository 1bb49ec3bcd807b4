"""The three export formats: a gz-sim SDF for PX4 SITL, an ArduPilot SITL frame JSON, a YAML.

Each writer takes the `VehicleQuantities` of a fitted grey-box and the ``--set`` values (the
format's own field names, `SET_KEYS`), maps the identified thrust curve onto the simulator's
chain (`sysid.vehicles.formats` states the conventions and their sources) and returns the
file's text with the representation error over the flown band. Every value's source is in the
file: identified (with its standard error), from the vehicle file, given, or assumed (the
simulator's own default, for what the flights cannot tell).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any
from xml.sax.saxutils import escape

import numpy as np
import yaml
from scipy.optimize import least_squares

import sysid
from sysid.frames import GRAVITY_M_S2
from sysid.vehicle_export.quantities import (
    ExportError,
    Quantity,
    VehicleQuantities,
    command_at,
)
from sysid.vehicles.esc import SPIN_MAX_DEFAULT
from sysid.vehicles.formats import (
    ARDUPILOT_YAW_SCALE,
    GZ_PLUGIN,
    PX4_ESC_PARAM_MAX,
    SYSID_NS,
    ardupilot_t_at,
    rotor_link_mass_kg,
)

FORMATS = ("gz-sdf", "ardupilot-json", "yaml")
# defaults of what the flights cannot tell: the simulators' own
GZ_DEFAULTS = {  # MulticopterMotorModel.cc member defaults (gz-sim 93bbf3ed1bd2)
    "maxRotVelocity": 838.0,
    "rotorDragCoefficient": 1.0e-4,
    "rollingMomentCoefficient": 1.0e-6,
}
ARDUPILOT_DEFAULTS = {"slew_max": 150.0, "mdrag_coef": 0.2}  # SIM_Frame.h default_model
COMMON_KEYS = ("mass", "ixx", "iyy", "izz")
SET_KEYS = {
    "gz-sdf": (*COMMON_KEYS, "motorConstant", "momentConstant", "timeConstantUp",
               "timeConstantDown", "maxRotVelocity", "rotorDragCoefficient",
               "rollingMomentCoefficient"),
    "ardupilot-json": ("mass", "diagonal_size", "hoverThrOut", "propExpo", "spin_min",
                       "spin_max", "slew_max", "mdrag_coef", "refVoltage", "maxVoltage",
                       "pwmMin", "pwmMax"),
    "yaml": COMMON_KEYS,
}  # fmt: skip
REPRESENTATION_WARN = 0.03


class _NoAliases(yaml.SafeDumper):
    """A YAML dumper that writes a repeated list again, not as an anchor."""

    def ignore_aliases(self, data: Any) -> bool:
        return True


@dataclass(frozen=True)
class Written:
    """One export's text, the worst relative thrust error over the flown band, and findings."""

    text: str
    representation_error: float
    fields: dict[str, Quantity]
    notes: tuple[str, ...]


def _override(fields: dict[str, Quantity], given: Mapping[str, float], keys: tuple[str, ...]):
    for key in keys:
        if key in given and key not in COMMON_KEYS:
            old = fields.get(key)
            fields[key] = Quantity(float(given[key]), None, old.unit if old else "",
                                   f"given (--set {key})")  # fmt: skip


def _comment_lines(
    q: VehicleQuantities, fields: dict[str, Quantity], extra: list[str]
) -> list[str]:
    lines = [
        f"Exported by sysid {sysid.__version__} from a grey-box fitted on {len(q.flights)} "
        f"flight(s): {', '.join(q.flights) or 'unknown'}.",
        f"Thrust at {q.vbat_v[0]:.3f} V ({q.vbat_v[1]}); flown band of normalised commands "
        f"{q.band[0]:.3f}-{q.band[1]:.3f}" + ("" if q.band[2] else " (assumed)") + ".",
        "Each value: identified (from the flights, +- standard error), from the vehicle file, "
        "given (--mass, --set) or assumed (the simulator's default; the flights cannot tell).",
        q.mass_kg.describe("mass"),
        *(j.describe(k) for k, j in zip(("ixx", "iyy", "izz"), q.inertia_kg_m2, strict=True)),
        *(f.describe(k) for k, f in fields.items()),
        *extra,
        *q.notes,
    ]
    return lines


# -- gz-sim SDF for PX4 ----------------------------------------------------------------------


def gz_esc_mapping(
    q: VehicleQuantities, w_max: float, motor_constant: float | None = None
) -> tuple[int, int, float, float]:
    """``(SIM_GZ_EC_MIN, SIM_GZ_EC_MAX, motorConstant, worst relative error)`` putting the
    identified thrust on ``motorConstant (ec_min + (ec_max - ec_min) u)^2`` over the band.

    Parameters
    ----------
    q
        The exported quantities (thrust curve and band).
    w_max
        ``maxRotVelocity`` (rad/s), also ``SIM_GZ_EC_MAX`` (at most 1000).
    motor_constant
        A given ``motorConstant``; None fits it.
    """
    ec_max = int(round(w_max))
    if not 0 < ec_max <= PX4_ESC_PARAM_MAX:
        raise ExportError(
            f"export: maxRotVelocity {w_max:g} becomes SIM_GZ_EC_MAX, an integer in (0, "
            f"{PX4_ESC_PARAM_MAX}] (PX4 gz_bridge); use --set maxRotVelocity=VALUE <= 1000"
        )
    c = q.band_grid()
    thrust = q.thrust_n(c)
    if np.any(thrust <= 0):
        raise ExportError("export: the identified thrust is not positive over the flown band")
    # sqrt(T) is affine in u for gz's chain: its intercept over slope fixes ec_min / ec_max
    slope, intercept = np.polyfit(c, np.sqrt(thrust), 1)
    ratio = intercept / (intercept + slope) if intercept + slope > 0 else 0.0
    ec_min = int(np.clip(round(ratio * ec_max), 0, ec_max - 1))
    w = ec_min + (ec_max - ec_min) * c
    if motor_constant is None:
        # least squares on the relative error: min sum (k w^2 / T - 1)^2
        x = w**2 / thrust
        motor_constant = float(np.sum(x) / np.sum(x**2))
    error = float(np.max(np.abs(motor_constant * w**2 / thrust - 1.0)))
    return ec_min, ec_max, motor_constant, error


def write_gz_sdf(q: VehicleQuantities, given: Mapping[str, float]) -> Written:
    """The gz-sim model of `q`: ``<inertial>``, rotor links and joints, one
    ``MulticopterMotorModel`` per rotor and the PX4 ESC mapping (`sysid.vehicles.formats`).

    Parameters
    ----------
    q
        The exported quantities.
    given
        ``--set`` values by gz field name (`SET_KEYS`).
    """
    w_max = float(given.get("maxRotVelocity", GZ_DEFAULTS["maxRotVelocity"]))
    ec_min, ec_max, k_f, error = gz_esc_mapping(q, w_max, given.get("motorConstant"))
    fields: dict[str, Quantity] = {
        "motorConstant": Quantity(
            k_f, None, "N s^2/rad^2",
            "identified (thrust curve; the speed scale is maxRotVelocity's)",
            f"representation error {100 * error:.2f} % over the band; its standard error is "
            "that of the thrust coefficients (the YAML export), correlated, not combined here",
        ),  # fmt: skip
        "momentConstant": q.yaw_torque_per_thrust_m,
        "timeConstantUp": q.lag_s,
        "timeConstantDown": Quantity(q.lag_s.value, q.lag_s.stderr, "s",
                                     "identified (the grey-box fits one lag for both "
                                     "directions; gz's own default is 0.025 s)"),
        "maxRotVelocity": Quantity(w_max, None, "rad/s",
                                   "assumed (gz's default; only motorConstant w^2 is "
                                   "identified)"),
        "rotorDragCoefficient": Quantity(GZ_DEFAULTS["rotorDragCoefficient"], None, "N s/m",
                                         "assumed (gz's default)"),
        "rollingMomentCoefficient": Quantity(GZ_DEFAULTS["rollingMomentCoefficient"], None,
                                             "N s", "assumed (gz's default)"),
    }  # fmt: skip
    drag = q.drag_per_s
    if drag is not None and drag[0].value > 0 and drag[1].value > 0:
        # gz's rotor drag -|w| lambda v_perp per rotor, at hover, is the body drag m d (x, y)
        d = 0.5 * (drag[0].value + drag[1].value)
        d_se = drag[0].stderr
        weight_n = q.mass_kg.value * GRAVITY_M_S2 / q.n_motors
        hover_u = command_at(q.thrust_poly_n, weight_n, near=0.5 * (q.band[0] + q.band[1]))
        w_hover = ec_min + (ec_max - ec_min) * hover_u
        scale = q.mass_kg.value / (n_motors := q.n_motors) / w_hover
        fields["rotorDragCoefficient"] = Quantity(
            d * scale, None if d_se is None else d_se * scale, "N s/m",
            f"identified (body drag {d:.3g} 1/s in x, y at the hover speed {w_hover:.0f} rad/s)",
            f"the drag along z ({drag[2].value:.3g} 1/s) has no gz counterpart; {n_motors} rotors",
        )  # fmt: skip
    if "maxRotVelocity" in given:
        fields["maxRotVelocity"] = Quantity(w_max, None, "rad/s", "given (--set maxRotVelocity)")
    _override(fields, given, SET_KEYS["gz-sdf"])
    if "motorConstant" in given:
        fields["motorConstant"] = Quantity(
            k_f, None, "N s^2/rad^2", "given (--set motorConstant)",
            f"representation error {100 * error:.2f} %",
        )  # fmt: skip
    n = q.n_motors
    params = [
        f"param set SIM_GZ_EC_{k}{i + 1} {v}"
        for i in range(n)
        for k, v in (("FUNC", 101 + i), ("MIN", ec_min), ("MAX", ec_max))
    ]
    extra = [
        "PX4 (v1.14+, gz_bridge): rotor speed = SIM_GZ_EC_MIN + (SIM_GZ_EC_MAX - SIM_GZ_EC_MIN) "
        "u rad/s, u the motor output in [0, 1] after THR_MDL_FAC; the identified curve is in u "
        "= the logged command normalised by its declared range, so keep the vehicle's "
        "THR_MDL_FAC and set:",
        *params,
        f"thrust per rotor = motorConstant (SIM_GZ_EC_MIN + (SIM_GZ_EC_MAX - SIM_GZ_EC_MIN) u)^2;"
        f" worst relative error against the identified curve over the band: {100 * error:.2f} %",
        "gz lags the rotor speed (sysid lagged the thrust): the same at small steps.",
    ]
    m_r = rotor_link_mass_kg()
    mass = q.mass_kg.value
    j = np.array([x.value for x in q.inertia_kg_m2])
    pos_flu = q.positions_m * np.array([1.0, -1.0, -1.0])
    rotor_j = 1e-7
    base_j = j - n * rotor_j - m_r * np.array([
        np.sum(q.positions_m[:, 1] ** 2 + q.positions_m[:, 2] ** 2),
        np.sum(q.positions_m[:, 0] ** 2 + q.positions_m[:, 2] ** 2),
        np.sum(q.positions_m[:, 0] ** 2 + q.positions_m[:, 1] ** 2),
    ])  # fmt: skip
    comments = "\n".join(f"  {escape(line).replace('--', '- -')}"
                         for line in _comment_lines(q, fields, extra))  # fmt: skip

    def inertial(m: float, d: np.ndarray) -> str:
        return (
            f"<inertial><mass>{m:.6g}</mass><inertia><ixx>{d[0]:.6g}</ixx><ixy>0</ixy>"
            f"<ixz>0</ixz><iyy>{d[1]:.6g}</iyy><iyz>0</iyz><izz>{d[2]:.6g}</izz></inertia>"
            "</inertial>"
        )

    out = [
        '<?xml version="1.0"?>',
        f"<!--\n{comments}\n-->",
        f'<sdf version="1.9" xmlns:sysid="{SYSID_NS}">',
        f'  <model name="{escape(q.name)}">',
        '    <link name="base_link">',
        f"      {inertial(mass - n * m_r, base_j)}",
        "    </link>",
    ]
    for i in range(n):
        x, y, z = pos_flu[i] + 0.0  # + 0.0: no "-0" in the file
        out += [
            f'    <link name="rotor_{i}">',
            f"      <pose>{x:.6g} {y:.6g} {z:.6g} 0 0 0</pose>",
            f"      {inertial(m_r, np.full(3, rotor_j))}",
            "    </link>",
            f'    <joint name="rotor_{i}_joint" type="revolute">',
            f"      <child>rotor_{i}</child><parent>base_link</parent>",
            "      <axis><xyz>0 0 1</xyz><limit><lower>-1e16</lower><upper>1e16</upper></limit>"
            "</axis>",
            "    </joint>",
        ]
    for i in range(n):
        turning = "cw" if q.spins[i] > 0 else "ccw"
        value = {k: f.value for k, f in fields.items()}
        out += [
            f'    <plugin filename="gz-sim-multicopter-motor-model-system" name="{GZ_PLUGIN}">',
            f"      <jointName>rotor_{i}_joint</jointName>",
            f"      <linkName>rotor_{i}</linkName>",
            f"      <turningDirection>{turning}</turningDirection>",
            f"      <timeConstantUp>{value['timeConstantUp']:.6g}</timeConstantUp>",
            f"      <timeConstantDown>{value['timeConstantDown']:.6g}</timeConstantDown>",
            f"      <maxRotVelocity>{value['maxRotVelocity']:.6g}</maxRotVelocity>",
            f"      <motorConstant>{value['motorConstant'] * q.motor_gain[i]:.8g}</motorConstant>",
            f"      <momentConstant>{value['momentConstant']:.6g}</momentConstant>",
            "      <commandSubTopic>command/motor_speed</commandSubTopic>",
            f"      <motorNumber>{i}</motorNumber>",
            f"      <rotorDragCoefficient>{value['rotorDragCoefficient']:.6g}"
            "</rotorDragCoefficient>",
            f"      <rollingMomentCoefficient>{value['rollingMomentCoefficient']:.6g}"
            "</rollingMomentCoefficient>",
            "      <rotorVelocitySlowdownSim>10</rotorVelocitySlowdownSim>",
            "      <motorType>velocity</motorType>",
            "    </plugin>",
        ]
    out += [
        f'    <sysid:px4_esc ec_min="{ec_min}" ec_max="{ec_max}" px4_version="v1.14+"/>',
        *(
            [f'    <sysid:thrust vbat_v="{q.vbat_v[0]:.4f}"/>']
            if math.isfinite(q.vbat_v[0])
            else []
        ),
        "  </model>",
        "</sdf>",
        "",
    ]
    return Written("\n".join(out), error, fields, q.notes)


# -- ArduPilot SITL frame --------------------------------------------------------------------


def ardupilot_curve(
    q: VehicleQuantities,
    spin_max: float,
    spin_min: float | None = None,
    expo: float | None = None,
) -> tuple[float, float, float, float]:
    """``(spin_min, propExpo, thrust_max_n, worst relative error)``: ArduPilot's motor curve
    ``T_max ((1 - e) t + e t^2)``, ``t = (c - spin_min) / (spin_max - spin_min)``, fitted to
    the identified thrust over the band (relative least squares; spin_max fixed: the curve
    has three free values to the polynomial's three).

    Parameters
    ----------
    q
        The exported quantities.
    spin_max
        MOT_SPIN_MAX.
    spin_min, expo
        Given MOT_SPIN_MIN and MOT_THST_EXPO (``--set``), held; None fits them.
    """
    c = q.band_grid()
    thrust = q.thrust_n(c)

    def curve(x: np.ndarray) -> np.ndarray:
        s0, e, t_max = x
        t = np.clip((c - s0) / (spin_max - s0), 0.0, 1.0)
        return t_max * ((1.0 - e) * t + e * t * t)

    guess = [0.0, 0.65, float(q.thrust_n(spin_max))]
    lower_s0 = 0.0
    upper_s0 = max(min(float(c.min()), spin_max) - 1e-3, 1e-3)
    lower, upper = [lower_s0, -1.0, 1e-6], [upper_s0, 1.0, np.inf]
    start = [min(guess[0], upper_s0 / 2), guess[1], max(guess[2], 1e-3)]
    for i, held in ((0, spin_min), (1, expo)):
        if held is not None:  # a given value: held by a bound of zero width (nearly)
            lower[i], upper[i], start[i] = float(held), float(held) + 1e-12, float(held)
    fit = least_squares(lambda x: curve(x) / thrust - 1.0, start, bounds=(lower, upper))
    s0, e, t_max = (float(v) for v in fit.x)
    return s0, e, t_max, float(np.max(np.abs(curve(fit.x) / thrust - 1.0)))


def write_ardupilot_json(
    q: VehicleQuantities, given: Mapping[str, float], pwm_range: tuple[float, float]
) -> Written:
    """ArduPilot's SITL frame file of `q` (keys and semantics: `sysid.vehicles.formats`).

    Parameters
    ----------
    q
        The exported quantities.
    given
        ``--set`` values by frame key (`SET_KEYS`).
    pwm_range
        The command range the model normalised by (``pwmMin``, ``pwmMax``).
    """
    n = q.n_motors
    spin_max = float(given.get("spin_max", SPIN_MAX_DEFAULT))
    s0, e, t_max, error = ardupilot_curve(q, spin_max, given.get("spin_min"), given.get("propExpo"))
    hover_n = q.mass_kg.value * GRAVITY_M_S2 / n
    hover = hover_n / t_max if "hoverThrOut" not in given else float(given["hoverThrOut"])
    t_hover = ardupilot_t_at(hover, e)
    hover_command = s0 + (spin_max - s0) * t_hover
    radius = float(np.mean(np.linalg.norm(q.positions_m[:, :2], axis=1)))
    diagonal = float(given.get("diagonal_size", 2.0 * radius))
    yaw_factor = q.yaw_torque_per_thrust_m.value / (ARDUPILOT_YAW_SCALE * diagonal * t_hover)
    v_ref = q.vbat_v[0] if math.isfinite(q.vbat_v[0]) else None
    band = f"{100 * error:.2f} % over the band"
    fields: dict[str, Quantity] = {
        "hoverThrOut": Quantity(hover, None, "1", "identified (mass g / n over the curve's "
                                "T_max: a thrust fraction, CTUN.ThO)",
                                f"the hover command it implies is {hover_command:.4f}"),
        "propExpo": Quantity(e, None, "1", "identified (curve fitted to the thrust)", band),
        "spin_min": Quantity(s0, None, "1", "identified (curve fitted to the thrust)", band),
        "spin_max": Quantity(spin_max, None, "1", "assumed (ArduPilot's MOT_SPIN_MAX default; "
                             "the curve's other three values absorb it)"),
        "diagonal_size": Quantity(diagonal, None, "m", "vehicle file (twice the mean arm)"),
        "slew_max": Quantity(ARDUPILOT_DEFAULTS["slew_max"], None, "1/s",
                             "assumed (SIM_Frame's default)"),
        "mdrag_coef": Quantity(ARDUPILOT_DEFAULTS["mdrag_coef"], None, "1",
                               "assumed (SIM_Frame's default)"),
    }  # fmt: skip
    if v_ref is not None:
        for key in ("refVoltage", "maxVoltage"):
            fields[key] = Quantity(v_ref, None, "V", f"the thrust's voltage ({q.vbat_v[1]}); "
                                   "SIM_Motor scales thrust by (V / maxVoltage)^2")  # fmt: skip
    fields["pwmMin"] = Quantity(pwm_range[0], None, "us", "the model's declared command range")
    fields["pwmMax"] = Quantity(pwm_range[1], None, "us", "the model's declared command range")
    _override(fields, given, SET_KEYS["ardupilot-json"])
    values: dict[str, Any] = {
        "mass": q.mass_kg.value,
        "diagonal_size": fields["diagonal_size"].value,
        "moment_inertia": [x.value for x in q.inertia_kg_m2],
        **{k: fields[k].value for k in ("hoverThrOut", "propExpo", "spin_min", "spin_max",
                                        "slew_max", "mdrag_coef", "pwmMin", "pwmMax")},
        **({k: fields[k].value for k in ("refVoltage", "maxVoltage")} if v_ref else {}),
        "num_motors": n,
    }  # fmt: skip
    for i in range(n):
        values[f"motor{i + 1}_position"] = [float(v) for v in q.positions_m[i]]
        # CCW (spin -1) turns the body clockwise: +yaw_factor (AP_MOTORS_MATRIX_YAW_FACTOR_CCW)
        values[f"motor{i + 1}_yaw"] = float(-q.spins[i] * yaw_factor)
    extra = [
        f"motor<i>_yaw = momentConstant {q.yaw_torque_per_thrust_m.value:.4g} m / (0.05 "
        f"diagonal_size t_hover {t_hover:.4f}): SIM_Motor's yaw torque 0.05 d t T, matched at "
        "hover",
        f"ArduPilot's motor has no first-order lag: the identified {q.lag_s.value:.4f} s "
        "(+- " + (f"{q.lag_s.stderr:.2g}" if q.lag_s.stderr is not None else "?") + ") is not "
        "representable (slew_max limits the rate only)",
        "Use as the SITL model x:FILE.json (quad X motor order 1..4 = the log's RCOU C1..C4).",
        "Keys not written (refSpd, refAngle, refCurrent, refAlt, disc_area, ...) take "
        "SIM_Frame's defaults: the flights do not tell them.",
    ]
    comments = ["# " + line for line in _comment_lines(q, fields, extra)]
    body = json.dumps(values, indent=4)
    return Written("\n".join([*comments, body, ""]), error, fields, q.notes)


# -- YAML --------------------------------------------------------------------------------------


def write_yaml(
    q: VehicleQuantities, coefficients: Mapping[str, Any], model: Mapping[str, Any]
) -> Written:
    """Every fitted coefficient with its standard error, unit and flights, and the SI vehicle
    (after PX4 data-driven-dynamics' ``model_results/*.yaml``).

    Parameters
    ----------
    q
        The exported quantities.
    coefficients
        model.json's ``coefficients`` (value, stderr, unit per name).
    model
        model.json's ``family``, ``sysid_version``, ``stderr_method``, ``training_data``.
    """
    flights = list(q.flights)
    fitted = {
        name: {**{k: v for k, v in c.items()}, "source": "identified", "flights": flights}
        for name, c in coefficients.items()
    }

    def entry(x: Quantity) -> dict[str, Any]:
        return {"value": x.value, "stderr": x.stderr, "unit": x.unit, "source": x.source}

    doc = {
        "model": {
            "family": model.get("family"),
            "sysid_version": model.get("sysid_version"),
            "stderr_method": model.get("stderr_method"),
            "exported_by": f"sysid {sysid.__version__}",
        },
        "flights": [dict(d) for d in model.get("training_data", [])],
        "coefficients": fitted,
        "vehicle": {
            "mass_kg": entry(q.mass_kg),
            **{
                f"{k}_kg_m2": entry(j)
                for k, j in zip(("ixx", "iyy", "izz"), q.inertia_kg_m2, strict=True)
            },
            "motor_time_constant_s": entry(q.lag_s),
            "yaw_torque_per_thrust_m": entry(q.yaw_torque_per_thrust_m),
            "thrust_per_motor_n": {
                "coefficients": q.thrust_poly_n.tolist(),
                "stderr": q.thrust_stderr_n.tolist(),
                "form": "k0 + k1 c + k2 c^2, c the command normalised to [0, 1] by the "
                "declared range, at the stated battery voltage, mean motor efficiency",
                "battery_v": q.vbat_v[0] if math.isfinite(q.vbat_v[0]) else None,
                "battery_v_source": q.vbat_v[1],
                "flown_band": [q.band[0], q.band[1]],
                "source": "identified (specific thrust x mass)",
            },
            "motor_positions_m_frd": q.positions_m.tolist(),
            "spin_cw": [bool(s > 0) for s in q.spins],
            "geometry_source": "vehicle file",
        },
        "notes": list(q.notes),
    }
    text = "# sysid grey-box export: identified coefficients with standard errors\n"
    text += yaml.dump(doc, Dumper=_NoAliases, sort_keys=False, default_flow_style=None, width=100)
    return Written(text, 0.0, {}, q.notes)
