"""Vehicle files (TOML): mass, inertia, motor geometry, command range and a known thrust map."""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from sysid.errors import VehicleError
from sysid.tomlfile import read_toml
from sysid.vehicles.esc import SPIN_MAX_DEFAULT, EscCurve

VEHICLE_DIR = Path(__file__).parent
SPIN_SIGN = {"cw": 1.0, "ccw": -1.0}  # about FRD z (down): clockwise seen from above is +


@dataclass(frozen=True)
class Vehicle:
    """A multirotor's geometry and nominal parameters.

    ``motor_positions_m`` is ``(n_motors, 3)`` in FRD; ``spin`` is +1 for a rotor turning
    clockwise seen from above (positive about FRD z), -1 otherwise. Its reaction torque on the
    body is ``-spin * yaw_torque_per_thrust_m * thrust``. ``esc``, where set, replaces the
    thrust polynomial by an ESC's curve of the normalised command (`EscCurve`).
    """

    name: str
    mass_kg: float
    inertia_kg_m2: tuple[float, float, float]
    motor_positions_m: np.ndarray
    spin: np.ndarray
    command_unit: str
    command_min: float
    command_max: float
    thrust_coefficients: tuple[float, ...] = ()
    yaw_torque_per_thrust_m: float = 0.0
    motor_time_constant_s: float = 0.0
    description: str = ""
    source: str = ""
    extra: dict[str, Any] = field(default_factory=dict)
    esc: EscCurve | None = None

    @property
    def n_motors(self) -> int:
        return len(self.spin)

    def mixer(self) -> np.ndarray:
        """Matrix ``(4, n_motors)`` mapping per-motor thrusts (N) to (u1, u2, u3, u4).

        u1 is collective thrust along -z body (N); u2..u4 the roll, pitch, yaw moments (N m,
        FRD). A rotor at (x, y) lifting along -z gives roll moment -y T and pitch moment x T.
        """
        x, y = self.motor_positions_m[:, 0], self.motor_positions_m[:, 1]
        return np.vstack([np.ones_like(x), -y, x, -self.spin * self.yaw_torque_per_thrust_m])

    def motor_thrust_n(self, command: np.ndarray) -> np.ndarray:
        """Per-motor thrust (N) from commands through the nominal map (the ESC's curve where
        the vehicle has one, else its polynomial).

        Parameters
        ----------
        command
            Motor commands, any shape, in the vehicle's command units.
        """
        if self.esc is not None:
            c = np.asarray(command, float)
            return self.esc.thrust_n((c - self.command_min) / (self.command_max - self.command_min))
        if not self.thrust_coefficients:
            raise VehicleError(f"vehicle {self.name!r} has no [thrust_map] coefficients")
        return np.polynomial.polynomial.polyval(
            np.asarray(command, float), self.thrust_coefficients
        )

    def with_esc(self, spin_min: float, expo: float, spin_max: float | None = None) -> Vehicle:
        """This vehicle with an ESC curve that keeps its maximum thrust (at ``command_max``).

        Parameters
        ----------
        spin_min, expo
            ArduPilot's MOT_SPIN_MIN and MOT_THST_EXPO.
        spin_max
            MOT_SPIN_MAX; None for the vehicle's own (its file's ``[esc]``, else 0.95).
        """
        if spin_max is None:
            spin_max = self.esc.spin_max if self.esc is not None else SPIN_MAX_DEFAULT
        thrust_max_n = (
            self.esc.thrust_max_n
            if self.esc is not None
            else float(np.polynomial.polynomial.polyval(self.command_max, self.thrust_coefficients))
        )
        return replace(self, esc=EscCurve(spin_min, spin_max, expo, thrust_max_n))

    def to_dict(self) -> dict[str, Any]:
        # an ESC only where set: a vehicle without one writes the dict it always did
        esc = {"esc": self.esc.to_dict()} if self.esc is not None else {}
        return {
            "name": self.name,
            "mass_kg": self.mass_kg,
            "inertia_kg_m2": list(self.inertia_kg_m2),
            "motor_positions_m": self.motor_positions_m.tolist(),
            "spin": self.spin.tolist(),
            "command_unit": self.command_unit,
            "command_min": self.command_min,
            "command_max": self.command_max,
            "thrust_coefficients": list(self.thrust_coefficients),
            "yaw_torque_per_thrust_m": self.yaw_torque_per_thrust_m,
            "motor_time_constant_s": self.motor_time_constant_s,
            "source": self.source,
            **esc,
        }


def builtin_vehicles() -> list[str]:
    return sorted(p.stem for p in VEHICLE_DIR.glob("*.toml"))


def load_vehicle(name_or_path: str | os.PathLike[str]) -> Vehicle:
    """Load a vehicle by built-in name (``crazyflie21``) or from a file: a vehicle TOML, or a
    simulator's vehicle file that `sysid export` writes (``.sdf``: gz-sim, ``.json``:
    ArduPilot SITL; `sysid.vehicles.formats`), read with that format's semantics.

    Parameters
    ----------
    name_or_path
        A built-in name or a file path.
    """
    path = Path(name_or_path)
    if path.suffix in (".sdf", ".json") and path.is_file():
        from sysid.vehicles.formats import read_ardupilot_json, read_gz_sdf

        reader = read_gz_sdf if path.suffix == ".sdf" else read_ardupilot_json
        return parse_vehicle(reader(path), source=str(path))
    if not path.suffix and not path.exists():
        path = VEHICLE_DIR / f"{name_or_path}.toml"
        if not path.exists():
            raise VehicleError(
                f"unknown vehicle {str(name_or_path)!r}; built-in vehicles are "
                f"{', '.join(builtin_vehicles())}, or pass a TOML file with --vehicle FILE"
            )
    return parse_vehicle(read_toml(path, VehicleError, "vehicle file"), source=str(path))


def parse_vehicle(raw: dict[str, Any], *, source: str = "") -> Vehicle:
    where = source or "vehicle"
    try:
        motors = raw["motors"]
        positions = np.array([m["position_m"] for m in motors], dtype=float)
        spin = np.array([SPIN_SIGN[m["spin"]] for m in motors])
        inertia = tuple(float(v) for v in raw["inertia_kg_m2"])
        command = raw.get("command", {})
        thrust = raw.get("thrust_map", {})
        vehicle = Vehicle(
            name=str(raw["name"]),
            mass_kg=float(raw["mass_kg"]),
            inertia_kg_m2=inertia,  # type: ignore[arg-type]
            motor_positions_m=positions,
            spin=spin,
            command_unit=str(command.get("unit", "normalised")),
            command_min=float(command.get("min", 0.0)),
            command_max=float(command.get("max", 1.0)),
            thrust_coefficients=tuple(float(c) for c in thrust.get("coefficients", ())),
            yaw_torque_per_thrust_m=float(thrust.get("yaw_torque_per_thrust_m", 0.0)),
            motor_time_constant_s=float(thrust.get("motor_time_constant_s", 0.0)),
            description=str(raw.get("description", "")),
            source=source,
            esc=EscCurve.from_dict(raw["esc"]) if "esc" in raw else None,
            extra=dict(raw.get("extra", {})),
        )
    except KeyError as err:
        raise VehicleError(
            f"{where}: missing key {err.args[0]!r} (a vehicle needs name, mass_kg, "
            "inertia_kg_m2 and [[motors]] with position_m and spin = 'cw' or 'ccw')"
        ) from None
    except (TypeError, ValueError) as err:
        raise VehicleError(f"{where}: malformed value ({err})") from err
    if positions.shape != (len(motors), 3) or len(inertia) != 3 or vehicle.mass_kg <= 0:
        raise VehicleError(
            f"{where}: each motor needs a 3-vector position_m, inertia_kg_m2 three values, "
            "mass_kg a positive number"
        )
    if vehicle.command_max <= vehicle.command_min:
        raise VehicleError(f"{where}: [command] max must exceed min")
    return vehicle


def vehicle_from_dict(raw: Mapping[str, Any]) -> Vehicle:
    """A vehicle from `Vehicle.to_dict` output (or a bare name under ``name``)."""
    if "motor_positions_m" not in raw:
        if "name" in raw:
            return load_vehicle(str(raw["name"]))
        raise VehicleError("a vehicle dict needs motor_positions_m and spin, or a name")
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
        **({"esc": raw["esc"]} if raw.get("esc") else {}),
    }
    return parse_vehicle(toml_like, source=str(raw.get("source", "")))
