"""What sits between an autopilot's rate controller and its motors: mixer and thrust curve.

Both stages map a normalised collective thrust and the rate controller's normalised torques to
motor outputs in [0, 1] of the output range (the vehicle's command range). `sysid tune`
pushes a small torque through them and the model to find the moment per unit command, and the
simulator flies the same functions.

PX4 (control allocator, commit 0950bb81:
``ControlAllocationPseudoInverse::updateControlAllocationMatrixScale`` and
``normalizeControlAllocationMatrix``; ``ActuatorEffectivenessRotors``; the motors' thrust
curve in ``src/lib/mixer_module/functions/FunctionMotors.hpp``): the effectiveness matrix of
the rotors' geometry is pseudo-inverted; its roll and pitch columns are divided by
``sqrt(max(|col_roll|^2, |col_pitch|^2) / (n / 2))``, the yaw column by its largest entry and
the thrust columns by the rotors' mean thrust norm; outputs of 0.001 or less of a unit are
zeroed. ``THR_MDL_FAC`` f then linearises: a motor's relative thrust is modelled as
``f x^2 + (1 - f) x`` of its output x, and the output for a thrust t is that curve's inverse.

ArduPilot (``libraries/AP_Motors/AP_MotorsMatrix.cpp`` at commit 7c86187b,
``normalise_rpy_factors`` and
``output_armed_stabilizing``; ``AP_Motors_Thrust_Linearization.cpp`` at commit 090d76a4,
``thrust_to_actuator``): roll, pitch and yaw factors per motor scaled so the largest is 0.5;
a motor's thrust is ``throttle + roll f_r + pitch f_p + yaw f_y`` (the compensation gain 1:
no ``MOT_BAT_V_MAX``, sea-level air); its output is ``spin_min + (spin_max - spin_min) x`` with
x the inverse of the thrust curve ``(1 - e) x + e x^2`` (``MOT_THST_EXPO`` e).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["ArduPilotOutput", "OutputStage", "Px4Output", "px4_mix"]


def px4_mix(mixer: np.ndarray) -> np.ndarray:
    """PX4's normalised allocation matrix ``(n_motors, 6)`` for a rotor geometry.

    Parameters
    ----------
    mixer
        ``(4, n_motors)`` per-motor thrust to (collective, roll, pitch, yaw) moments, the
        vehicle's `sysid.vehicles.Vehicle.mixer`: the effectiveness up to PX4's ``CT`` scale,
        which the normalisation removes.
    """
    n = mixer.shape[1]
    eff = np.zeros((6, n))
    eff[0:3] = mixer[1:4]
    eff[5] = -mixer[0]  # thrust along -z body
    mix = np.linalg.pinv(eff)
    scale = np.ones(6)
    # each column over the rotors that take part in it (num_non_zero_roll/pitch_torque)
    in_column = np.maximum((np.abs(mix[:, 0:2]) > 1e-3).sum(axis=0), 1)
    scale[0] = scale[1] = math.sqrt(
        max(np.sum(mix[:, k] ** 2) / (in_column[k] / 2.0) for k in (0, 1))
    )
    scale[2] = float(mix[:, 2].max())
    norms = np.linalg.norm(mix[:, 3:6], axis=1)
    scale[3:6] = norms[norms > np.finfo(np.float32).eps].mean()
    mix = mix / np.where(scale > np.finfo(np.float32).eps, scale, 1.0)
    mix[np.abs(mix) < 1e-3] = 0.0
    return mix


@dataclass(frozen=True)
class Px4Output:
    """PX4's allocation and ``THR_MDL_FAC`` linearisation.

    Attributes
    ----------
    mix
        `px4_mix` of the vehicle.
    thr_mdl_fac
        ``THR_MDL_FAC`` in [0, 1].
    """

    mix: np.ndarray
    thr_mdl_fac: float

    def commands(self, collective: float, torque: Sequence[float]) -> np.ndarray:
        """Motor outputs ``(n,)`` in [0, 1] for a normalised collective thrust and torques.

        Parameters
        ----------
        collective
            Normalised collective thrust in [0, 1].
        torque
            Normalised roll, pitch, yaw torques (the rate controller's output).
        """
        control = np.array([*torque, 0.0, 0.0, -collective])
        thrust = self.mix @ control
        f = self.thr_mdl_fac
        if f <= 0:
            return np.clip(thrust, 0.0, 1.0)
        b = 1.0 - f
        out = -b / (2 * f) + np.sqrt(b * b / (4 * f * f) + np.maximum(thrust, 0.0) / f)
        return np.clip(np.where(thrust > 0, out, 0.0), 0.0, 1.0)

    def thrust(self, output: float) -> float:
        """The normalised thrust PX4 assumes a motor gives at `output`: ``f x^2 + (1 - f) x``.

        Parameters
        ----------
        output
            Motor output in [0, 1].
        """
        f = self.thr_mdl_fac
        return f * output * output + (1.0 - f) * output


@dataclass(frozen=True)
class ArduPilotOutput:
    """ArduPilot's motor factors and thrust linearisation.

    Attributes
    ----------
    factors
        ``(n, 3)`` roll, pitch, yaw factors (largest 0.5 each).
    expo
        ``MOT_THST_EXPO`` in [-1, 1].
    spin_min, spin_max
        ``MOT_SPIN_MIN``, ``MOT_SPIN_MAX``: the outputs where thrust starts and saturates.
    """

    factors: np.ndarray
    expo: float
    spin_min: float
    spin_max: float

    @classmethod
    def for_mixer(
        cls, mixer: np.ndarray, expo: float, spin_min: float, spin_max: float
    ) -> ArduPilotOutput:
        """The factors of a rotor geometry, as ``normalise_rpy_factors`` scales them.

        Parameters
        ----------
        mixer
            ``(4, n_motors)`` of `sysid.vehicles.Vehicle.mixer`: a factor is its motor's roll,
            pitch or yaw moment per thrust, then scaled.
        expo, spin_min, spin_max
            ``MOT_THST_EXPO``, ``MOT_SPIN_MIN``, ``MOT_SPIN_MAX``.
        """
        raw = np.asarray(mixer[1:4], dtype=float).T.copy()
        # yaw factors are +-1 by spin (AP_MOTORS_MATRIX_YAW_FACTOR_CW/CCW)
        raw[:, 2] = np.sign(raw[:, 2])
        peak = np.abs(raw).max(axis=0)
        return cls(0.5 * raw / np.where(peak > 0, peak, 1.0), expo, spin_min, spin_max)

    def commands(self, collective: float, torque: Sequence[float]) -> np.ndarray:
        """Motor outputs ``(n,)`` in [0, 1] for a normalised collective thrust and torques.

        Parameters
        ----------
        collective
            Normalised throttle thrust in [0, 1].
        torque
            Normalised roll, pitch, yaw (the rate controllers' outputs plus feed-forward).
        """
        thrust = np.clip(collective + self.factors @ np.asarray(torque, dtype=float), 0.0, 1.0)
        e = min(max(self.expo, -1.0), 1.0)
        if e == 0:
            ratio = thrust
        else:
            root = np.sqrt(np.maximum((1 - e) ** 2 + 4 * e * thrust, 0.0))
            ratio = np.clip(((e - 1) + root) / (2 * e), 0.0, 1.0)
        return self.spin_min + (self.spin_max - self.spin_min) * ratio

    def thrust(self, output: float) -> float:
        """The normalised thrust ArduPilot assumes at `output` (``actuator_to_thrust``).

        Parameters
        ----------
        output
            Motor output in [0, 1].
        """
        x = (output - self.spin_min) / (self.spin_max - self.spin_min)
        e = self.expo
        return float(min(max((1 - e) * x + e * x * x, 0.0), 1.0))


OutputStage = Px4Output | ArduPilotOutput
