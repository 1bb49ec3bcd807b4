"""An ESC's thrust curve with ArduPilot's semantics (MOT_SPIN_MIN, MOT_SPIN_MAX, MOT_THST_EXPO).

ArduPilot linearises thrust by inverting the curve ``thrust = (1 - e) t + e t^2`` with
``t = (actuator - spin_min) / (spin_max - spin_min)`` clipped to [0, 1] and ``e`` in [-1, 1]
(`Thrust_Linearization::thrust_to_actuator`, `apply_thrust_curve_and_volt_scaling` and its
inverse `actuator_to_thrust`, `remove_thrust_curve_and_volt_scaling`, in
``libraries/AP_Motors/AP_Motors_Thrust_Linearization.cpp`` of ArduPilot/ardupilot at commit
090d76a47a7f, formerly in ``AP_MotorsMulticopter.cpp``). The simulator's motors follow the
curve itself: a motor below ``spin_min`` gives no thrust, one above ``spin_max`` its maximum.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from sysid.errors import VehicleError

SPIN_MAX_DEFAULT = 0.95  # ArduPilot's THRST_LIN_SPIN_MAX_DEFAULT (multicopters)
SPIN_MIN_DEFAULT = 0.15  # THRST_LIN_SPIN_MIN_DEFAULT
EXPO_DEFAULT = 0.65  # THRST_LIN_THST_EXPO_DEFAULT


@dataclass(frozen=True)
class EscCurve:
    """Per-motor thrust of the actuator output normalised to [0, 1] over the command range.

    Attributes
    ----------
    spin_min, spin_max
        Normalised actuator where the thrust starts and where it saturates (0 <= spin_min <
        spin_max <= 1).
    expo
        Curvature ``e`` in [-1, 1]: 0 linear, 1 a pure square, below 0 concave.
    thrust_max_n
        Per-motor thrust at ``t = 1`` (N), at the nominal battery voltage.
    """

    spin_min: float
    spin_max: float
    expo: float
    thrust_max_n: float

    def __post_init__(self) -> None:
        if not 0.0 <= self.spin_min < self.spin_max <= 1.0:
            raise VehicleError(
                f"ESC: need 0 <= spin_min < spin_max <= 1, got spin_min {self.spin_min:g} and "
                f"spin_max {self.spin_max:g} (--spin-min, --spin-max)"
            )
        if not -1.0 <= self.expo <= 1.0:
            raise VehicleError(f"ESC: thrust expo must lie in [-1, 1], got {self.expo:g}")
        if not self.thrust_max_n > 0:
            raise VehicleError(f"ESC: the maximum thrust must be positive ({self.thrust_max_n})")

    def thrust_n(self, actuator: np.ndarray) -> np.ndarray:
        """Per-motor thrust (N) at normalised actuator outputs, any shape.

        Parameters
        ----------
        actuator
            Commands normalised to [0, 1] over the vehicle's command range.
        """
        t = (np.asarray(actuator, dtype=float) - self.spin_min) / (self.spin_max - self.spin_min)
        t = np.clip(t, 0.0, 1.0)
        return self.thrust_max_n * ((1.0 - self.expo) * t + self.expo * t * t)

    def actuator(self, thrust_n: np.ndarray) -> np.ndarray:
        """Normalised actuator giving per-motor `thrust_n` (ArduPilot's `thrust_to_actuator`).

        Parameters
        ----------
        thrust_n
            Per-motor thrusts (N), any shape; clipped to [0, ``thrust_max_n``].
        """
        x = np.clip(np.asarray(thrust_n, dtype=float) / self.thrust_max_n, 0.0, 1.0)
        e = self.expo
        if e == 0.0:
            t = x
        else:
            t = ((e - 1.0) + np.sqrt((1.0 - e) ** 2 + 4.0 * e * x)) / (2.0 * e)
        return self.spin_min + (self.spin_max - self.spin_min) * np.clip(t, 0.0, 1.0)

    def to_dict(self) -> dict[str, Any]:
        return {
            "spin_min": self.spin_min,
            "spin_max": self.spin_max,
            "thrust_expo": self.expo,
            "thrust_max_n": self.thrust_max_n,
            "form": "per-motor thrust N = thrust_max_n ((1 - e) t + e t^2), e = thrust_expo, "
            "t = clip((c - spin_min) / (spin_max - spin_min), 0, 1), c the command normalised "
            "to [0, 1] by [command_min, command_max] (ArduPilot's MOT_SPIN_MIN, MOT_SPIN_MAX, "
            "MOT_THST_EXPO)",
        }

    @classmethod
    def from_dict(cls, raw: dict[str, Any]) -> EscCurve:
        """An ESC curve from `to_dict` output (or a vehicle file's ``[esc]`` table).

        Parameters
        ----------
        raw
            ``spin_min``, ``spin_max``, ``thrust_expo`` and ``thrust_max_n``.
        """
        try:
            return cls(
                spin_min=float(raw["spin_min"]),
                spin_max=float(raw.get("spin_max", SPIN_MAX_DEFAULT)),
                expo=float(raw["thrust_expo"]),
                thrust_max_n=float(raw["thrust_max_n"]),
            )
        except KeyError as err:
            raise VehicleError(
                f"ESC: missing {err.args[0]!r} (an [esc] table needs spin_min, thrust_expo and "
                "thrust_max_n; spin_max defaults to 0.95)"
            ) from None

    def polynomial(self) -> np.ndarray:
        """Coefficients ``(3,)`` (c^0, c^1, c^2) of the curve as a polynomial in the
        normalised command, exact over ``[spin_min, spin_max]`` (where motors fly).

        Returns
        -------
        np.ndarray
            Per-motor thrust in N as ``k0 + k1 c + k2 c^2``.
        """
        s, e = 1.0 / (self.spin_max - self.spin_min), self.expo
        # t = s (c - spin_min): expand (1 - e) t + e t^2 in powers of c
        t = np.polynomial.Polynomial([-s * self.spin_min, s])
        curve = (1.0 - e) * t + e * t * t
        out = np.zeros(3)
        out[: len(curve.coef)] = curve.coef
        return self.thrust_max_n * out
