"""Simulator vehicle files read as sysid vehicles (`sysid.vehicles.formats`), with their
formats' semantics: a hand-written ArduPilot frame in the style of its autotest models, and an
SDF whose ESC mapping has an offset."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sysid.errors import VehicleError
from sysid.frames import GRAVITY_M_S2
from sysid.vehicles import load_vehicle

FRAME = """# a 5 inch quad, keys as ArduPilot's Tools/autotest/models/*.json
{
    # total mass in kg
    "mass" : 0.8,
    "diagonal_size" : 0.25,   # m
    "hoverThrOut" : 0.2,
    "propExpo" : 0.5,
    "spin_min" : 0.1,
    "spin_max" : 0.9,
    "num_motors" : 4
}
"""


def test_an_ardupilot_frame_reads_with_sim_motor_semantics(tmp_path) -> None:
    path = tmp_path / "quad.json"
    path.write_text(FRAME)
    v = load_vehicle(path)
    assert v.mass_kg == 0.8 and v.n_motors == 4
    # SIM_Frame quad X: motor 1 at 45 deg (front right) ccw, at cos/sin(angle) x diagonal_size
    assert v.motor_positions_m[0] == pytest.approx([0.25 / math.sqrt(2), 0.25 / math.sqrt(2), 0])
    assert v.spin.tolist() == [-1.0, -1.0, 1.0, 1.0]
    # the ring inertia SIM_Frame assumes without moment_inertia
    assert v.inertia_kg_m2[0] == pytest.approx(0.8 * 0.25 * 0.125**2)
    # hoverThrOut is the curve's value at hover: (1 - e) t + e t^2 = 0.2 there
    weight = 0.8 * GRAVITY_M_S2 / 4
    t = (v.esc.actuator(weight) - 0.1) / 0.8
    assert 0.5 * t + 0.5 * t * t == pytest.approx(0.2)
    assert v.motor_thrust_n(np.array(0.05)) == 0.0  # below spin_min
    assert v.motor_time_constant_s == 0.0  # SITL motors have no first-order lag


def test_an_sdf_with_an_esc_offset_reads_as_the_square_of_an_affine_speed(tmp_path) -> None:
    rotors, plugins = [], []
    for i, (x, y, turning) in enumerate([(0.2, -0.2, "ccw"), (-0.2, 0.2, "ccw"),
                                         (0.2, 0.2, "cw"), (-0.2, -0.2, "cw")]):  # fmt: skip
        rotors.append(
            f'<link name="rotor_{i}"><pose>{x} {y} 0 0 0 0</pose><inertial><mass>0</mass>'
            "<inertia><ixx>0</ixx><iyy>0</iyy><izz>0</izz></inertia></inertial></link>"
        )
        plugins.append(
            '<plugin filename="gz-sim-multicopter-motor-model-system" '
            'name="gz::sim::systems::MulticopterMotorModel">'
            f"<linkName>rotor_{i}</linkName><turningDirection>{turning}</turningDirection>"
            "<timeConstantUp>0.0125</timeConstantUp><maxRotVelocity>1000</maxRotVelocity>"
            f"<motorConstant>8.54858e-06</motorConstant><momentConstant>0.016</momentConstant>"
            f"<motorNumber>{i}</motorNumber></plugin>"
        )
    sdf = (
        '<?xml version="1.0"?><sdf version="1.9" xmlns:sysid="urn:sysid:vehicle-export:1">'
        '<model name="x"><link name="base_link"><inertial><mass>2.0</mass><inertia>'
        "<ixx>0.02</ixx><iyy>0.02</iyy><izz>0.04</izz></inertia></inertial></link>"
        + "".join(rotors)
        + "".join(plugins)
        + '<sysid:px4_esc ec_min="150" ec_max="1000"/></model></sdf>'
    )
    path = tmp_path / "x.sdf"
    path.write_text(sdf)
    v = load_vehicle(path)
    u = np.array([0.0, 0.5, 1.0])
    assert v.motor_thrust_n(u) == pytest.approx(8.54858e-06 * (150 + 850 * u) ** 2)
    # gz's FLU poses to FRD; ccw (gz +1) is sysid's spin -1
    assert v.motor_positions_m[0] == pytest.approx([0.2, 0.2, 0.0])
    assert v.spin.tolist() == [-1.0, -1.0, 1.0, 1.0]
    assert v.motor_time_constant_s == 0.0125 and v.yaw_torque_per_thrust_m == 0.016


def test_a_file_that_is_not_a_vehicle_says_what_it_needs(tmp_path) -> None:
    path = tmp_path / "bad.sdf"
    path.write_text('<sdf version="1.9"><model name="x"/></sdf>')
    with pytest.raises(VehicleError, match="base_link"):
        load_vehicle(path)
