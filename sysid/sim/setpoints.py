"""The attitude setpoint and collective thrust the simulator's controller commands.

An autopilot flown through attitude setpoints (mavros ``/mavros/setpoint_raw/target_attitude``,
mavlink ``ATTITUDE_TARGET``) logs what its inner loop was asked to do: a normalised collective
thrust, an attitude quaternion and a body-rate feedforward. The simulator's cascade
(`sysid.sim.controller`) computes the same three at every controller step; this module turns
them into dataset columns (`SETPOINT_COLUMNS`), each output sample holding the last setpoint
the controller produced:

- ``thrust_sp``: the requested collective thrust over the most all motors can give together
  at nominal voltage, ``T / (N T_max)`` in [0, 1] (the voltage compensation of the controller
  keeps the thrust per unit of it nominal);
- ``qsp_w .. qsp_z``: the desired attitude (body FRD in NED), sign-continuous in time;
- ``wsp_x wsp_y wsp_z``: the body-rate feedforward (the heading rate in body axes, rad/s).

On the ground, or before the controller takes over, the setpoint is zero thrust and the
current attitude. `attitude_thrust_dataset` makes a dataset whose controls are these columns
(control kind ``attitude_thrust``, as ingest of the mavros topic gives), and
`attitude_loop_truth` the closed inner loop the controller implements, for comparison with a
fitted model.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from sysid.dataset import ATTITUDE_THRUST_COLUMNS, BODY_RATE_SETPOINT_COLUMNS, FlightDataset
from sysid.dataset_meta import ControlsMeta
from sysid.frames import euler_to_quat
from sysid.sim.controller import ControllerGains, ThrustMap
from sysid.vehicles import Vehicle

SETPOINT_COLUMNS = (
    "thrust_sp",
    "qsp_w",
    "qsp_x",
    "qsp_y",
    "qsp_z",
    "wsp_x",
    "wsp_y",
    "wsp_z",
)
# Declared ranges of the attitude-thrust controls, as the mavros profile declares them.
ATTITUDE_THRUST_RANGE = [[0.0, 1.0]] + [[-1.0, 1.0]] * 4 + [[-35.0, 35.0]] * 3


def max_collective_thrust_n(vehicle: Vehicle) -> float:
    """The most thrust (N) all motors give together at nominal voltage: ``thrust_sp = 1``.

    Parameters
    ----------
    vehicle
        The simulated vehicle (its thrust map at the top of its command range).
    """
    return vehicle.n_motors * ThrustMap(vehicle).thrust_max_n


def setpoint_columns(
    setpoints: Sequence[tuple[Any, ...] | None], states: np.ndarray, vehicle: Vehicle
) -> dict[str, np.ndarray]:
    """`SETPOINT_COLUMNS` ``(n,)`` each from the controller's setpoint at each output sample.

    Parameters
    ----------
    setpoints
        Per output sample, `CascadedController.last_setpoint`: ``(thrust_n, d1, d2, d3, ff)``
        (desired body axes in NED, body-rate feedforward FRD), or None where the controller
        did not fly (on the ground).
    states
        The states ``(n, 12)`` at the same samples; where there is no setpoint, the current
        attitude stands in for it.
    vehicle
        The simulated vehicle (`max_collective_thrust_n`).
    """
    n = len(states)
    thrust = np.zeros(n)
    ff = np.zeros((n, 3))
    q = euler_to_quat(np.asarray(states, dtype=float)[:, 6:9])
    flying = [k for k, sp in enumerate(setpoints) if sp is not None]
    if flying:
        rows = [setpoints[k] for k in flying]
        # columns of R_d are the desired body axes d1, d2, d3
        r_d = np.array([np.column_stack(sp[1:4]) for sp in rows])  # type: ignore[index]
        q[flying] = Rotation.from_matrix(r_d).as_quat(scalar_first=True)
        thrust[flying] = [float(sp[0]) for sp in rows]  # type: ignore[index]
        ff[flying] = [list(sp[4]) for sp in rows]  # type: ignore[index]
    # q and -q are one attitude: keep the sign continuous for filters on the components
    flips = np.einsum("ij,ij->i", q[1:], q[:-1]) < 0
    sign = np.concatenate([[1.0], np.where(np.cumsum(flips) % 2 == 1, -1.0, 1.0)])
    q *= sign[:, None]
    if q[0, 0] < 0:
        q = -q
    out = {"thrust_sp": thrust / max_collective_thrust_n(vehicle)}
    for i, name in enumerate(SETPOINT_COLUMNS[1:5]):
        out[name] = q[:, i]
    for i, name in enumerate(SETPOINT_COLUMNS[5:]):
        out[name] = ff[:, i]
    return out


def attitude_thrust_dataset(dataset: FlightDataset, *, rates: bool = True) -> FlightDataset:
    """The flight with its logged attitude setpoint and thrust as its controls.

    The controls become ``u1`` (``thrust_sp``), ``qsp_*`` and, with `rates`, ``wsp_*``
    (control kind ``attitude_thrust``, ranges as the mavros profile declares them); every
    other column stays.

    Parameters
    ----------
    dataset
        A simulated flight holding `SETPOINT_COLUMNS` (`sysid.sim.simulate` logs them).
    rates
        Keep the body-rate feedforward ``wsp_*`` as controls.

    Raises
    ------
    KeyError
        The dataset has no setpoint columns.
    """
    missing = [c for c in SETPOINT_COLUMNS if c not in dataset.frame.columns]
    if missing:
        raise KeyError(f"{dataset.name}: no setpoint column(s) {missing}; simulate it again")
    frame = dataset.frame.drop(columns=["u1"], errors="ignore").rename(columns={"thrust_sp": "u1"})
    columns = list(ATTITUDE_THRUST_COLUMNS) + (list(BODY_RATE_SETPOINT_COLUMNS) if rates else [])
    controls = ControlsMeta(
        kind="attitude_thrust",
        columns=tuple(columns),
        unit="1",
        range=ATTITUDE_THRUST_RANGE[: len(columns)],
    )
    return FlightDataset(frame, dataset.meta.replace(controls=controls))


def attitude_loop_truth(sidecar: Mapping[str, Any]) -> dict[str, Any]:
    """The inner loop the simulator's controller closes, in the terms of a fitted response.

    From attitude error ``e`` (rad, body) to angular acceleration: ``alpha = kp e - kd w +
    kff w_ff + (rate integral)``, with ``kp = rate_p att_p``, ``kd = kff = rate_p``, then
    through the motors' first-order lag; the thrust ``A = k_T thrust_sp`` (m/s^2), ``k_T`` the
    maximum collective thrust over the mass.

    Parameters
    ----------
    sidecar
        A simulated log's sidecar (`SimResult.params`).

    Returns
    -------
    dict
        ``thrust_gain_m_s2``, ``kp_per_s2`` (3,), ``kd_per_s`` (3,), ``kff_per_s`` (3,),
        ``ki_per_s2`` (3,), ``motor_time_constant_s``.
    """
    gains = sidecar["controller"]["gains"]
    rate_p = np.asarray(gains["rate_p_per_s"], dtype=float)
    att_p = np.asarray(gains["att_p_per_s"], dtype=float)
    table = sidecar.get("attitude_setpoint", {})
    return {
        "thrust_gain_m_s2": float(table["thrust_max_n"]) / float(sidecar["mass_kg"]),
        "kp_per_s2": (rate_p * att_p).tolist(),
        "kd_per_s": rate_p.tolist(),
        "kff_per_s": rate_p.tolist(),
        "ki_per_s2": list(gains["rate_i_per_s2"]),
        "motor_time_constant_s": float(sidecar.get("motor_time_constant_s", 0.0)),
    }


def setpoint_sidecar(vehicle: Vehicle, gains: ControllerGains) -> dict[str, Any]:
    """The sidecar table ``attitude_setpoint``: how the logged setpoint columns are scaled.

    Parameters
    ----------
    vehicle
        The simulated vehicle.
    gains
        The controller's gains (the inner loop behind the setpoint).
    """
    return {
        "thrust_max_n": max_collective_thrust_n(vehicle),
        "thrust_form": "thrust_sp = requested collective thrust / (n_motors x the per-motor "
        "thrust at command_max, nominal voltage)",
        "attitude_form": "qsp: desired attitude, body FRD in NED; wsp: body-rate feedforward",
        "loop": "alpha = rate_p (att_p e_R + wsp - w) + rate integral, then the motor lag",
        "att_p_per_s": list(gains.att_p_per_s),
        "rate_p_per_s": list(gains.rate_p_per_s),
    }


def loop_step_response(truth: Mapping[str, Any], axis: int, t_s: np.ndarray) -> np.ndarray:
    """The angle's response ``(n,)`` of the simulator's inner loop to a unit attitude step.

    Small angles, one axis: ``rate_sp = att_p (r - x)``, ``alpha_cmd = rate_p (rate_sp - w) +
    I`` with ``I' = rate_i (rate_sp - w)``, the motors' lag ``alpha' = (alpha_cmd - alpha) /
    tau``; the loop `attitude_loop_truth` describes.

    Parameters
    ----------
    truth
        `attitude_loop_truth` of the sidecar.
    axis
        0 roll, 1 pitch, 2 yaw.
    t_s
        Times (s) from the step, uniform, starting at 0.
    """
    from scipy.signal import lsim

    kd = truth["kd_per_s"][axis]  # rate_p
    att_p = truth["kp_per_s2"][axis] / kd
    ki = truth["ki_per_s2"][axis]
    tau = truth["motor_time_constant_s"]
    # states x, w, I, alpha (alpha = alpha_cmd without a lag)
    if tau > 0:
        a = np.array(
            [
                [0.0, 1.0, 0.0, 0.0],
                [0.0, 0.0, 0.0, 1.0],
                [-ki * att_p, -ki, 0.0, 0.0],
                [-kd * att_p / tau, -kd / tau, 1.0 / tau, -1.0 / tau],
            ]
        )
        b = np.array([[0.0], [0.0], [ki * att_p], [kd * att_p / tau]])
    else:
        a = np.array([[0.0, 1.0, 0.0], [-kd * att_p, -kd, 1.0], [-ki * att_p, -ki, 0.0]])
        b = np.array([[0.0], [kd * att_p], [ki * att_p]])
    c = np.zeros((1, len(a)))
    c[0, 0] = 1.0
    return lsim((a, b, c, np.zeros((1, 1))), np.ones(len(t_s)), t_s)[1]
