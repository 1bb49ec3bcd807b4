"""The rate laws of PX4 and ArduPilot, as one discrete linear system per axis.

Each law is written once, as python-control transfer functions of the autopilot's loop step
(`axis_law`): ``u = C_sp(z) r - C_fb(z) y``, rate setpoint ``r`` and measured rate ``y`` in
rad/s, ``u`` the normalised torque the rate controller hands to the mixer. `sysid tune`
predicts the loop from these transfer functions, and the simulator flies the state-space
realisation of the very same functions (`LawStepper`): one computation in one place.

PX4 (``src/lib/rate_control/rate_control.cpp`` at commit 0155b3a8,
``MulticopterRateControl``; parallel form, ``MC_*RATE_K`` = 1)::

    torque = K (P e + I_k - D d/dt(y_f')) + FF r,   I_{k+1} = I_k + K I e dt,   e = r - y_f

with ``y_f`` the gyro through ``IMU_GYRO_CUTOFF`` and the derivative of that filtered gyro
through ``IMU_DGYRO_CUTOFF`` (``imu_gyro_parameters.c`` at commit 050fa47a: the gyro cutoff
"applies also to the angular acceleration"; both second-order Butterworth filters); the
output uses the integral before this step's update.

ArduPilot (``libraries/AC_PID/AC_PID.cpp`` at commit 4fa7bb14, ``update_all``;
``AC_AttitudeControl_Multi::rate_controller_run`` adds ``get_ff()`` through ``set_roll_ff``)::

    T += a_T (r - T);  E += a_E ((T - y_f) - E);  D += a_D ((E - E_last)/dt - D)
    I += I_gain E dt;  u = P E + I + D_gain D + FF T

with ``a_X = dt / (dt + 1 / (2 pi FLTX))`` (``calc_lowpass_alpha_dt``; 0 Hz is no filter) and
``y_f`` the gyro through ``INS_GYRO_FILTER`` (a ``LowPassFilter2p``). The integral is updated
before the output. Integrator limits (``MC_RR_INT_LIM``, ``ATC_RAT_*_IMAX``), PX4's I-factor and
the saturation flags act only at large errors and are left out: the laws are the small-signal
ones, as a step of a few tens of deg/s about hover flies them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np
from scipy.signal import butter

AUTOPILOTS = ("px4", "ardupilot")
AXES = ("roll", "pitch", "yaw")


@dataclass(frozen=True)
class AxisGains:
    """One axis's rate-controller gains, in the autopilot's own units (normalised torque per
    rad/s, per rad, per rad/s^2).

    Attributes
    ----------
    p, i, d, ff
        Proportional, integral, derivative and feed-forward gains.
    """

    p: float
    i: float
    d: float
    ff: float = 0.0


@dataclass(frozen=True)
class LoopSetup:
    """An autopilot's rate loop apart from its gains: loop rate and filters.

    Attributes
    ----------
    autopilot
        ``px4`` or ``ardupilot``.
    loop_rate_hz
        The rate loop's rate (PX4 ``IMU_GYRO_RATEMAX``, ArduPilot ``SCHED_LOOP_RATE``).
    gyro_cutoff_hz
        Gyro low-pass (PX4 ``IMU_GYRO_CUTOFF``, ArduPilot ``INS_GYRO_FILTER``); 0 for none.
    dterm_cutoff_hz
        Derivative filter per axis (PX4 ``IMU_DGYRO_CUTOFF``, the same on every axis;
        ArduPilot ``ATC_RAT_*_FLTD``).
    target_cutoff_hz, error_cutoff_hz
        ArduPilot's ``ATC_RAT_*_FLTT`` and ``ATC_RAT_*_FLTE`` per axis; zeros for PX4.
    """

    autopilot: str
    loop_rate_hz: float
    gyro_cutoff_hz: float
    dterm_cutoff_hz: tuple[float, float, float]
    target_cutoff_hz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    error_cutoff_hz: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def dt_s(self) -> float:
        """The loop's step (s)."""
        return 1.0 / self.loop_rate_hz


def default_setup(autopilot: str, loop_rate_hz: float = 400.0) -> LoopSetup:
    """The autopilot's default filters at `loop_rate_hz`.

    PX4 (``src/modules/sensors/vehicle_angular_velocity/imu_gyro_parameters.c`` at commit
    050fa47a): ``IMU_GYRO_CUTOFF`` 30 Hz, ``IMU_DGYRO_CUTOFF`` 30 Hz. ArduPilot Copter
    (``AC_AttitudeControl_Multi.h`` at commit e6979d68, ``AP_InertialSensor``):
    ``INS_GYRO_FILTER`` 20 Hz; roll and pitch ``FLTT`` 20, ``FLTE`` 0, ``FLTD`` 20 Hz; yaw
    ``FLTT`` 20, ``FLTE`` 2.5, ``FLTD`` 20 Hz.

    Parameters
    ----------
    autopilot
        ``px4`` or ``ardupilot``.
    loop_rate_hz
        The rate loop's rate (both autopilots default to 400 Hz).
    """
    if autopilot == "px4":
        return LoopSetup("px4", loop_rate_hz, 30.0, (30.0, 30.0, 30.0))
    if autopilot == "ardupilot":
        return LoopSetup(
            "ardupilot", loop_rate_hz, 20.0, (20.0, 20.0, 20.0), (20.0, 20.0, 20.0), (0.0, 0.0, 2.5)
        )
    raise ValueError(f"unknown autopilot {autopilot!r}; use one of {', '.join(AUTOPILOTS)}")


def _butter2(cutoff_hz: float, dt_s: float) -> control.TransferFunction:
    """A second-order Butterworth low-pass by the bilinear transform (``LowPassFilter2p``)."""
    if cutoff_hz <= 0 or cutoff_hz >= 0.5 / dt_s:
        return control.tf([1.0], [1.0], dt_s)
    b, a = butter(2, cutoff_hz, fs=1.0 / dt_s)
    return control.tf(b, a, dt_s)


def _lowpass1(cutoff_hz: float, dt_s: float) -> control.TransferFunction:
    """ArduPilot's first-order filter ``y += a (x - y)``, ``a = dt / (dt + 1/(2 pi f))``."""
    if cutoff_hz <= 0:
        return control.tf([1.0], [1.0], dt_s)
    a = dt_s / (dt_s + 1.0 / (2.0 * math.pi * cutoff_hz))
    return control.tf([a, 0.0], [1.0, a - 1.0], dt_s)


def axis_law(
    setup: LoopSetup, axis: int, gains: AxisGains
) -> tuple[control.TransferFunction, control.TransferFunction]:
    """The rate law of one axis: ``u = C_sp r - C_fb y`` at the loop's step.

    Parameters
    ----------
    setup
        Autopilot, loop rate and filters.
    axis
        0 roll, 1 pitch, 2 yaw.
    gains
        The axis's gains.

    Returns
    -------
    C_sp, C_fb
        Discrete transfer functions (step ``setup.dt_s``) from the rate setpoint and from the
        measured rate (rad/s) to the normalised torque.
    """
    dt = setup.dt_s
    z = control.tf([1.0, 0.0], [1.0], dt)
    diff = (z - 1) / (dt * z)
    gyro = _butter2(setup.gyro_cutoff_hz, dt)
    if setup.autopilot == "px4":
        pi = gains.p + gains.i * dt / (z - 1)  # the integral enters the output a step late
        c_sp = pi + gains.ff
        c_fb = (pi + gains.d * _butter2(setup.dterm_cutoff_hz[axis], dt) * diff) * gyro
        return _clean(c_sp), _clean(c_fb)
    if setup.autopilot == "ardupilot":
        target = _lowpass1(setup.target_cutoff_hz[axis], dt)
        error = _lowpass1(setup.error_cutoff_hz[axis], dt)
        pid = (
            gains.p
            + gains.i * dt * z / (z - 1)
            + gains.d * _lowpass1(setup.dterm_cutoff_hz[axis], dt) * diff
        )
        return _clean(pid * error * target + gains.ff * target), _clean(pid * error * gyro)
    raise ValueError(f"unknown autopilot {setup.autopilot!r}; use one of {', '.join(AUTOPILOTS)}")


def _clean(tf: control.TransferFunction) -> control.TransferFunction:
    """The transfer function with its cancelling pole-zero pairs removed."""
    return control.minreal(tf, tol=1e-9, verbose=False)


class LawStepper:
    """The rate law of one axis stepped in time: the state space of `axis_law`'s functions.

    Parameters
    ----------
    setup
        Autopilot, loop rate and filters.
    axis
        0 roll, 1 pitch, 2 yaw.
    gains
        The axis's gains.
    """

    def __init__(self, setup: LoopSetup, axis: int, gains: AxisGains) -> None:
        c_sp, c_fb = axis_law(setup, axis, gains)
        parts = [control.ss(c_sp), control.ss(-c_fb)]
        n = [p.nstates for p in parts]
        a = np.zeros((sum(n), sum(n)))
        b = np.zeros((sum(n), 2))
        a[: n[0], : n[0]], a[n[0] :, n[0] :] = parts[0].A, parts[1].A
        b[: n[0], 0:1], b[n[0] :, 1:2] = parts[0].B, parts[1].B
        self._a, self._b = a, b
        self._c = np.hstack([parts[0].C, parts[1].C]).ravel()
        self._d = np.array([parts[0].D[0, 0], parts[1].D[0, 0]])
        self._x = np.zeros(sum(n))

    def reset(self) -> None:
        """Back to rest: every filter and the integral at zero."""
        self._x = np.zeros_like(self._x)

    def step(self, setpoint_rad_s: float, rate_rad_s: float) -> float:
        """One loop step: the normalised torque, then the law's state advanced.

        Parameters
        ----------
        setpoint_rad_s
            Rate setpoint (rad/s, FRD).
        rate_rad_s
            Measured rate (rad/s, FRD).
        """
        v = np.array([setpoint_rad_s, rate_rad_s])
        out = float(self._c @ self._x + self._d @ v)
        self._x = self._a @ self._x + self._b @ v
        return out
