"""What every controller shares: the weights (one rule), the reference states, the model's
commands and its hover trim.

**The weights: Bryson's rule.** Each state and command gets a scale, the largest deviation
one would accept, and its weight is one over the scale squared: ``Q = diag(1 / s_i^2)``,
``R = diag(1 / u_j^2)``. The scales (`BRYSON_STATE_SCALE`, `BRYSON_COMMAND_SCALE`,
`BRYSON_INTEGRAL_SCALE`) are set once here, in the units of the states (m, m/s, rad, rad/s)
and of the model's commands (`sysid.models.controlspace`: motors in [0, 1], so a fraction of
the command range). LQR uses ``Q`` (with the position integrals) and ``R`` on the command's
deviation from hover; the MPC's cost (`sysid.trajopt.problem`, ``1/N sum |W e|^2 +
rho/N sum |du / span|^2``) uses the same ``Q`` (``W = 1 / state scale``) and the same command
scale on the step-to-step change of the command (``rho = 1 / u^2``, its only command term).
Neither controller's weights are tuned against the other's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from sysid.errors import SysidError
from sysid.frames import GRAVITY_M_S2
from sysid.models.base import EXOGENOUS_COLUMNS, DynamicsModel
from sysid.models.controlspace import NORMALISED_KINDS
from sysid.sim.trajectories import Reference
from sysid.vehicles import Vehicle

__all__ = [
    "BRYSON_COMMAND_SCALE",
    "BRYSON_INTEGRAL_SCALE",
    "BRYSON_STATE_SCALE",
    "ControlError",
    "ModelCommands",
    "bryson_weights",
    "reference_states",
]

# m, m/s, rad (roll, pitch, yaw), rad/s: the deviations one accepts in flight.
BRYSON_STATE_SCALE = np.array([0.05] * 3 + [0.5] * 3 + [0.3, 0.3, 0.3] + [2.0] * 3)
BRYSON_INTEGRAL_SCALE = 0.05  # m s, the position integrals of LQR
BRYSON_COMMAND_SCALE = 0.2  # model command units (a fifth of the motor range)


class ControlError(SysidError, ValueError):
    """A model or setting that a controller cannot fly."""


def bryson_weights(n_controls: int, *, integral: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """``Q`` ``(12 [+ 3], 12 [+ 3])`` and ``R`` ``(m_c, m_c)`` by Bryson's rule (module docstring).

    Parameters
    ----------
    n_controls
        Number of commands ``m_c``.
    integral
        Append the three position integrals to ``Q``.
    """
    scales = BRYSON_STATE_SCALE
    if integral:
        scales = np.concatenate([scales, np.full(3, BRYSON_INTEGRAL_SCALE)])
    q = np.diag(1.0 / scales**2)
    r = np.eye(n_controls) / BRYSON_COMMAND_SCALE**2
    return q, r


def reference_states(ref: Reference) -> np.ndarray:
    """The 12 reference states ``(n, 12)`` of a position reference, by differential flatness.

    Position and velocity as given; roll and pitch those that point the thrust along
    ``g e3 - a`` (NED) at the reference heading; yaw unwrapped; body rates zero but yaw's.

    Parameters
    ----------
    ref
        Sampled reference (`sysid.sim.trajectories.Reference`).
    """
    n = len(ref.t_s)
    out = np.zeros((n, 12))
    out[:, 0:3] = ref.pos_m
    out[:, 3:6] = ref.vel_m_s
    yaw = np.unwrap(ref.yaw_rad)
    # thrust direction (world): -R e3 is along (a - g e3); R e3 = (g e3 - a) / |g e3 - a|
    t = np.column_stack(
        [-ref.acc_m_s2[:, 0], -ref.acc_m_s2[:, 1], GRAVITY_M_S2 - ref.acc_m_s2[:, 2]]
    )
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    cy, sy = np.cos(yaw), np.sin(yaw)
    # rotate into the heading frame: R e3 = Rz(yaw) (cr sp, -sr, cr cp)
    xh = cy * t[:, 0] + sy * t[:, 1]
    yh = -sy * t[:, 0] + cy * t[:, 1]
    out[:, 6] = np.arcsin(np.clip(-yh, -1.0, 1.0))
    out[:, 7] = np.arctan2(xh, t[:, 2])
    out[:, 8] = yaw
    out[:, 11] = ref.yaw_rate_rad_s
    return out


@dataclass(frozen=True)
class ModelCommands:
    """The model's commands: which inputs are decisions, their bounds, and the raw map.

    The controllers work in the model's control space (`sysid.models.controlspace`); the
    plant takes raw motor commands in its vehicle's range. A model that records the
    declared-range rule sees motors in [0, 1]: raw = lo + u (hi - lo) with the plant
    vehicle's declared range. A legacy model (no record) sees raw commands.

    Attributes
    ----------
    control_index
        Positions of the commands in ``model.input_columns`` (exogenous ``vbat`` left out).
    lower, upper, span
        Bounds and range ``(m_c,)`` in the model's command units.
    offset, scale
        ``raw = offset + scale u`` per command.
    """

    control_index: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    span: np.ndarray
    offset: np.ndarray
    scale: np.ndarray

    @classmethod
    def of(cls, model: DynamicsModel, vehicle: Vehicle) -> ModelCommands:
        """The command map of `model` flying `vehicle`.

        Parameters
        ----------
        model
            A fitted model of control kind ``motors`` (the simulator's commands).
        vehicle
            The plant's vehicle: its motor count and command range.

        Raises
        ------
        ControlError
            The model's control kind is not ``motors``, or its motor count is not the vehicle's.
        """
        kind = getattr(model, "control_kind_", "motors")
        columns = model.input_columns
        index = np.array([i for i, c in enumerate(columns) if c not in EXOGENOUS_COLUMNS])
        if kind != "motors" or len(index) != vehicle.n_motors:
            raise ControlError(
                f"sysid control: the model commands {kind} {[columns[i] for i in index]}, the "
                f"simulator's {vehicle.name} takes {vehicle.n_motors} motor commands; fit the "
                "model on motor commands of this vehicle (--vehicle)"
            )
        m = len(index)
        lo, hi = float(vehicle.command_min), float(vehicle.command_max)
        normalised = getattr(model, "control_normalisation_", None) is not None
        if normalised and kind in NORMALISED_KINDS:
            offset, scale = np.full(m, lo), np.full(m, hi - lo)
        else:
            offset, scale = np.zeros(m), np.ones(m)
        lower, upper = (np.full(m, lo) - offset) / scale, (np.full(m, hi) - offset) / scale
        return cls(index, lower, upper, upper - lower, offset, scale)

    def raw(self, u: np.ndarray) -> np.ndarray:
        """Raw plant commands ``(m_c,)`` of model commands `u`, within the bounds.

        Parameters
        ----------
        u
            ``(m_c,)`` commands in the model's control space.
        """
        return self.offset + self.scale * np.clip(u, self.lower, self.upper)

    def inputs(self, model: DynamicsModel, u: np.ndarray, vbat_v: float) -> np.ndarray:
        """The model's full input row ``(m,)``: commands `u` and the measured ``vbat``.

        Parameters
        ----------
        model
            The model (its `input_columns`).
        u
            ``(m_c,)`` commands.
        vbat_v
            Measured battery voltage (V), for a model that takes ``vbat``.
        """
        row = np.zeros(len(model.input_columns))
        row[self.control_index] = u
        for i, name in enumerate(model.input_columns):
            if name == "vbat":
                row[i] = vbat_v
        return row

    def hover(self, model: DynamicsModel, state: np.ndarray, vbat_v: float) -> np.ndarray:
        """Commands ``(m_c,)`` that hold `state` still: linear and angular accelerations zero.

        Parameters
        ----------
        model
            The fitted model.
        state
            A level state at rest ``(12,)``.
        vbat_v
            Battery voltage (V) the model sees.

        Raises
        ------
        ControlError
            No commands within the bounds balance the model's gravity.
        """
        s = np.asarray(state, dtype=float)[None, :]

        def residual(u: np.ndarray) -> np.ndarray:
            f = model.derivative(s, self.inputs(model, u, vbat_v)[None, :])[0]
            return np.concatenate([f[5:6], f[9:12]])  # d_vz and the angular accelerations

        u0 = 0.5 * (self.lower + self.upper)
        sol = least_squares(residual, u0, bounds=(self.lower, self.upper))
        if not np.all(np.abs(sol.fun) < 1e-3 * GRAVITY_M_S2):
            raise ControlError(
                f"sysid control: the model cannot hover within its command range (residual "
                f"{np.abs(sol.fun).max():.3g} m/s^2 at {sol.x}); check the model's thrust map"
            )
        return sol.x
