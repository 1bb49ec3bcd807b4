"""Simulator vehicle files read as sysid vehicles: a PX4 gz-sim SDF and an ArduPilot SITL frame.

`sysid export` (`sysid.vehicle_export`) writes them; `load_vehicle` reads them back here, with
each format's own semantics, so that `sysid simulate --vehicle FILE.sdf|FILE.json` flies what
the simulator would. The conventions, taken from the tools' source:

**gz-sim + PX4** (gz-sim ``src/systems/multicopter_motor_model/MulticopterMotorModel.cc`` at
commit 93bbf3ed1bd2, gz-sim 10; PX4-Autopilot ``src/modules/simulation/gz_bridge`` of PX4 v1.14
and later, ``GZMixingInterfaceESC.cpp`` at 05037f97596d, ``module.yaml`` at 030c1511dfaa,
``ROMFS/.../airframes/4001_gz_x500`` at 00d281a512d1). PX4's motor output ``u`` in [0, 1]
(after its thrust curve ``THR_MDL_FAC``) becomes ``SIM_GZ_EC_MIN{i} + (SIM_GZ_EC_MAX{i} -
SIM_GZ_EC_MIN{i}) u`` (integers in [0, 1000]), published to gz as the rotor speed in rad/s; the
plugin clips it at ``maxRotVelocity``, lags the speed by ``timeConstantUp`` (rising) and
``timeConstantDown`` (falling), and applies ``thrust = motorConstant w^2`` and the reaction
torque ``-turningDirection momentConstant thrust`` (``ccw`` = +1, about the rotor's z up).
The ESC mapping is no part of the SDF: the export stores it in the custom element
``<sysid:px4_esc ec_min= ec_max=/>`` (namespace `SYSID_NS`) and names the parameters in a
comment. Read back, the thrust is the exact quadratic of the normalised command (the mean
``motorConstant`` of the rotors), the lag ``timeConstantUp`` (sysid's motors have one
symmetric lag, on the thrust) and, in ``Vehicle.extra["drag_per_s"]``, the rotor drag as the
body drag it gives at hover, ``n rotorDragCoefficient w_hover / mass`` in x and y, and
the battery voltage the thrust holds at (``<sysid:thrust vbat_v=/>``, gz has no battery) in
``extra["vbat_v"]``.

**ArduPilot SITL** (``libraries/SITL/SIM_Frame.cpp`` ``Frame::load_frame_params`` and
``Frame::init``, ``SIM_Frame.h`` ``default_model``, ``SIM_Motor.cpp`` ``pwm_to_command``,
``calc_thrust`` and ``calculate_forces``, as in ArduPilot master's SITL with JSON frames (read
from copies of those files; the upstream commit read for the frame files' layout is
``Tools/autotest/models/freestyle.json`` at 0957e06bbcbc). The per-motor thrust at the
voltage ``maxVoltage`` is ``T_max ((1 - e) t + e t^2)``,
``e = propExpo``, ``t = clip((pwm - pwm_lo) / (pwm_hi - pwm_lo), 0, 1)`` with ``pwm_lo,hi =
pwmMin + spin_min,spin_max (pwmMax - pwmMin)`` and ``T_max = mass g / (num_motors
hoverThrOut)``: ``hoverThrOut`` is the curve's value at hover (CTUN.ThO, a thrust fraction),
not a command. The yaw torque of motor ``i`` is ``motor{i}_yaw 0.05 diagonal_size t T`` (FRD z);
read back as a torque per thrust at the hover ``t``. Motor positions are FRD; ``moment_inertia``
defaults to SIM_Frame's ring (``mass 0.25 (d/2)^2``, ``mass 0.5 (d/2)^2``). The SITL motor has
no first-order lag (``slew_max`` limits the rate of ``t``), so the read-back has none.
The frame files carry ``#`` comments, which ArduPilot's JSON loader skips; so does this one.
"""

from __future__ import annotations

import json
import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np

from sysid.errors import VehicleError
from sysid.frames import GRAVITY_M_S2

SYSID_NS = "urn:sysid:vehicle-export:1"
PX4_ESC_PARAM_MAX = 1000  # SIM_GZ_EC_MIN/MAX are integers in [0, 1000] (gz_bridge module.yaml)
GZ_PLUGIN = "gz::sim::systems::MulticopterMotorModel"
# ArduPilot SITL: the yaw torque scale of SIM_Motor::calculate_forces, and the frame keys read
ARDUPILOT_YAW_SCALE = 0.05
ARDUPILOT_X_ANGLES_DEG = (45.0, -135.0, -45.0, 135.0)  # SIM_Frame quad_x_motors, motors 1..4
ARDUPILOT_X_YAW = (1.0, 1.0, -1.0, -1.0)  # AP_MOTORS_MATRIX_YAW_FACTOR_CCW = 1, CW = -1


def rotor_link_mass_kg() -> float:
    """Mass given to each rotor link of an exported SDF (kg), taken off the base link."""
    return 1e-3


def ardupilot_t_at(curve_value: float, expo: float) -> float:
    """The normalised ``t`` where ``(1 - e) t + e t^2`` equals `curve_value` (in [0, 1]).

    Parameters
    ----------
    curve_value
        The thrust fraction, e.g. ``hoverThrOut``.
    expo
        ``propExpo`` in [-1, 1].
    """
    x = min(max(float(curve_value), 0.0), 1.0)
    if abs(expo) < 1e-12:
        return x
    return ((expo - 1.0) + math.sqrt((1.0 - expo) ** 2 + 4.0 * expo * x)) / (2.0 * expo)


def _float(element: ET.Element | None, where: str, name: str) -> float:
    if element is None or element.text is None:
        raise VehicleError(f"{where}: missing <{name}>")
    try:
        return float(element.text.strip())
    except ValueError:
        raise VehicleError(f"{where}: <{name}> is not a number ({element.text!r})") from None


def _inertial(link: ET.Element, where: str) -> tuple[float, np.ndarray]:
    inertial = link.find("inertial")
    if inertial is None:
        raise VehicleError(f"{where}: link {link.get('name')!r} has no <inertial>")
    mass = _float(inertial.find("mass"), where, "mass")
    inertia = inertial.find("inertia")
    if inertia is None:
        raise VehicleError(f"{where}: link {link.get('name')!r} has no <inertia>")
    diag = np.array([_float(inertia.find(k), where, k) for k in ("ixx", "iyy", "izz")])
    return mass, diag


def _pose(link: ET.Element) -> np.ndarray:
    pose = link.find("pose")
    if pose is None or not (pose.text or "").strip():
        return np.zeros(3)
    return np.array([float(v) for v in pose.text.split()[:3]])


def read_gz_sdf(path: str | Path) -> dict[str, Any]:
    """The vehicle of an SDF that `sysid export --format gz-sdf` wrote, as `parse_vehicle` input.

    Parameters
    ----------
    path
        The ``.sdf`` file: one ``<model>`` with a ``base_link`` (``<inertial>``), rotor links
        named by the plugins' ``<linkName>``, one ``MulticopterMotorModel`` plugin per rotor
        and the ``<sysid:px4_esc>`` mapping (absent: ``ec_min`` 0, ``ec_max`` the
        ``maxRotVelocity``).
    """
    where = str(path)
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as err:
        raise VehicleError(f"{where}: not a readable SDF ({err})") from None
    model = root.find("model")
    if model is None:
        raise VehicleError(f"{where}: no <model> in the SDF")
    links = {link.get("name"): link for link in model.findall("link")}
    plugins = [p for p in model.findall("plugin") if p.get("name") == GZ_PLUGIN]
    if not plugins or "base_link" not in links:
        raise VehicleError(
            f"{where}: need a base_link and one {GZ_PLUGIN} plugin per rotor (as `sysid export "
            "--format gz-sdf` writes)"
        )
    plugins.sort(key=lambda p: int(_float(p.find("motorNumber"), where, "motorNumber")))
    mass, inertia = _inertial(links["base_link"], where)
    positions, spins, k_f, k_m, tau, w_max, drag = [], [], [], [], [], [], []
    for plugin in plugins:
        name = (plugin.findtext("linkName") or "").strip()
        if name not in links:
            raise VehicleError(f"{where}: plugin names link {name!r}, which the model lacks")
        m_r, j_r = _inertial(links[name], where)
        flu = _pose(links[name])
        frd = np.array([flu[0], -flu[1], -flu[2]])
        mass += m_r
        # the rotor links' inertia about the centre (parallel axes, diagonal)
        inertia = inertia + j_r + m_r * np.array([frd[1] ** 2 + frd[2] ** 2,
                                                  frd[0] ** 2 + frd[2] ** 2,
                                                  frd[0] ** 2 + frd[1] ** 2])  # fmt: skip
        positions.append(frd.tolist())
        direction = (plugin.findtext("turningDirection") or "").strip()
        if direction not in ("cw", "ccw"):
            raise VehicleError(f"{where}: turningDirection {direction!r}; use cw or ccw")
        spins.append(direction)
        k_f.append(_float(plugin.find("motorConstant"), where, "motorConstant"))
        k_m.append(_float(plugin.find("momentConstant"), where, "momentConstant"))
        tau.append(_float(plugin.find("timeConstantUp"), where, "timeConstantUp"))
        w_max.append(_float(plugin.find("maxRotVelocity"), where, "maxRotVelocity"))
        drag.append(float(plugin.findtext("rotorDragCoefficient") or 1.0e-4))
    esc = model.find(f"{{{SYSID_NS}}}px4_esc")
    thrust = model.find(f"{{{SYSID_NS}}}thrust")
    ec_min = float(esc.get("ec_min", 0.0)) if esc is not None else 0.0
    ec_max = float(esc.get("ec_max", w_max[0])) if esc is not None else w_max[0]
    if min(w_max) < ec_max:
        raise VehicleError(
            f"{where}: maxRotVelocity {min(w_max):g} is below SIM_GZ_EC_MAX {ec_max:g}: the "
            "plugin would clip the thrust; this reader takes the rotor speed unclipped"
        )
    span = ec_max - ec_min
    kf = float(np.mean(k_f))
    # rotor drag -|w| lambda v_perp per rotor, at the hover speed: a body drag in x and y
    w_hover = math.sqrt(mass * GRAVITY_M_S2 / (len(plugins) * kf))
    drag_xy = len(plugins) * float(np.mean(drag)) * w_hover / mass
    return {
        "name": model.get("name", "gz_model"),
        "description": f"read from the gz-sim SDF {Path(path).name}",
        "mass_kg": mass,
        "inertia_kg_m2": inertia.tolist(),
        "command": {"unit": "normalised", "min": 0.0, "max": 1.0},
        "motors": [{"position_m": p, "spin": s} for p, s in zip(positions, spins, strict=True)],
        "thrust_map": {
            # kF (ec_min + span u)^2 expanded in powers of u
            "coefficients": [kf * ec_min**2, 2.0 * kf * ec_min * span, kf * span**2],
            "yaw_torque_per_thrust_m": float(np.mean(k_m)),
            "motor_time_constant_s": float(np.mean(tau)),
        },
        # what the simulator's vehicle cannot hold: the rotor drag as a body drag at hover
        # (x, y; none along z), for whoever evaluates the file's physics
        "extra": {
            "drag_per_s": [drag_xy, drag_xy, 0.0],
            "sim_gz_ec": [ec_min, ec_max],
            **({"vbat_v": float(thrust.get("vbat_v"))} if thrust is not None else {}),
        },
    }


_COMMENT = re.compile(r"#.*$")


def read_ardupilot_json(path: str | Path) -> dict[str, Any]:
    """The vehicle of an ArduPilot SITL frame JSON, as `parse_vehicle` input (module docstring).

    Parameters
    ----------
    path
        The frame file; ``#`` comments are skipped as ArduPilot's loader does. Needs ``mass``,
        ``hoverThrOut`` and the motors' positions (``motor{i}_position``) or a
        ``diagonal_size`` (quad X); the other keys take SIM_Frame's defaults.
    """
    where = str(path)
    try:
        text = Path(path).read_text()
    except OSError as err:
        raise VehicleError(f"{where}: cannot read ({err})") from None
    stripped = "\n".join(_COMMENT.sub("", line) for line in text.splitlines())
    try:
        raw = json.loads(stripped)
    except json.JSONDecodeError as err:
        raise VehicleError(f"{where}: not a frame JSON ({err})") from None
    get = raw.get
    try:
        mass = float(raw["mass"])
        hover = float(raw["hoverThrOut"])
    except KeyError as err:
        raise VehicleError(f"{where}: missing {err.args[0]!r}") from None
    n = int(get("num_motors", 4))
    diagonal = float(get("diagonal_size", 0.35))
    expo, spin_min, spin_max = (
        float(get("propExpo", 0.65)),
        float(get("spin_min", 0.15)),
        float(get("spin_max", 0.95)),
    )
    positions, yaws = [], []
    for i in range(n):
        pos = get(f"motor{i + 1}_position")
        if pos is None:
            if n != 4:
                raise VehicleError(f"{where}: motor{i + 1}_position missing (only a quad X has "
                                   "default positions here)")  # fmt: skip
            angle = math.radians(ARDUPILOT_X_ANGLES_DEG[i])
            pos = [math.cos(angle) * diagonal, math.sin(angle) * diagonal, 0.0]
        positions.append([float(v) for v in pos])
        yaw = get(f"motor{i + 1}_yaw")
        yaws.append(float(yaw) if yaw is not None else ARDUPILOT_X_YAW[i] if n == 4 else 0.0)
    if any(y == 0.0 for y in yaws):
        raise VehicleError(f"{where}: each motor needs a motor<i>_yaw (+1 ccw, -1 cw)")
    inertia = get("moment_inertia") or [0.0, 0.0, 0.0]
    if any(float(v) == 0.0 for v in inertia):
        ring = mass * 0.25 * (diagonal * 0.5) ** 2
        inertia = [ring, ring, mass * 0.5 * (diagonal * 0.5) ** 2]
    t_hover = ardupilot_t_at(hover, expo)
    k_yaw = ARDUPILOT_YAW_SCALE * diagonal * t_hover * float(np.mean(np.abs(yaws)))
    return {
        "name": Path(path).stem,
        "description": f"read from the ArduPilot SITL frame {Path(path).name}",
        "mass_kg": mass,
        "inertia_kg_m2": [float(v) for v in inertia],
        # commands as ArduPilot's PWM normalised by [pwmMin, pwmMax]
        "command": {"unit": "normalised", "min": 0.0, "max": 1.0},
        "motors": [
            {"position_m": p, "spin": "ccw" if y > 0 else "cw"}
            for p, y in zip(positions, yaws, strict=True)
        ],
        "thrust_map": {"yaw_torque_per_thrust_m": k_yaw, "motor_time_constant_s": 0.0},
        "esc": {
            "spin_min": spin_min,
            "spin_max": spin_max,
            "thrust_expo": expo,
            "thrust_max_n": mass * GRAVITY_M_S2 / (n * hover),
        },
        # SIM_Motor's thrust holds at maxVoltage (voltage_scale = V / maxVoltage)
        "extra": {"vbat_v": float(get("maxVoltage", 4.2 * 3))},
    }
