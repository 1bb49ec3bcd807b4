"""LQR about hover with position integral action, from the model's linearisation.

For a `Linear` model, ``A`` and ``B`` come from `Linear.to_statespace` (the deviations about
its hover point); for any other model, from ``model.jacobians`` at hover (the commands that
hold the reference's first point still, `ModelCommands.hover`). Three integrals of the
position error are appended; python-control's ``lqr`` gives the gain with Bryson's weights
(`sysid.control.weights`). The law: ``u = u_hover - K [s - s_ref; z]`` with ``z`` the
integrated position error (clipped, against wind-up), ``s_ref`` the flat reference states.
"""

from __future__ import annotations

import numpy as np

from sysid.control.weights import ControlError, ModelCommands, bryson_weights
from sysid.models.base import DynamicsModel
from sysid.sim.plant import Measurement

__all__ = ["LqrController"]

INTEGRAL_LIMIT_M_S = 2.0  # anti-wind-up: the largest integrated position error (m s)


class LqrController:
    """LQR with position integrals about the model's hover (module docstring).

    Parameters
    ----------
    model
        A fitted model of motor commands.
    commands
        Its command map on the plant (`ModelCommands.of`).
    reference
        Reference states ``(n, 12)`` at the control steps (`reference_states`).
    hover_state
        The level state at rest ``(12,)`` to linearise about.
    vbat_v
        Battery voltage (V) the model sees at hover.
    control_period_s
        Time between two steps (s).
    """

    name = "lqr"

    def __init__(
        self,
        model: DynamicsModel,
        commands: ModelCommands,
        reference: np.ndarray,
        hover_state: np.ndarray,
        vbat_v: float,
        control_period_s: float,
    ) -> None:
        import control

        self.commands = commands
        self.reference = reference
        self.dt_s = control_period_s
        self.u_hover = commands.hover(model, hover_state, vbat_v)
        a_mat, b_mat = _hover_linearisation(model, commands, hover_state, self.u_hover, vbat_v)
        n_c = len(commands.control_index)
        a_aug = np.zeros((15, 15))
        a_aug[:12, :12] = a_mat
        a_aug[12:, 0:3] = np.eye(3)  # z_dot = p - p_ref
        b_aug = np.vstack([b_mat, np.zeros((3, n_c))])
        q, r = bryson_weights(n_c, integral=True)
        try:
            gain, _, _ = control.lqr(a_aug, b_aug, q, r)
        except Exception as exc:  # python-control raises several types for no solution
            raise ControlError(
                f"lqr: no stabilising gain for the model's hover linearisation ({exc}); the "
                "model may not be controllable about hover"
            ) from exc
        self.gain = np.asarray(gain)
        self.integral = np.zeros(3)

    def step(self, j: int, measurement: Measurement) -> np.ndarray:
        """Commands ``(m_c,)`` (model space) at control step `j` from the measured state.

        Parameters
        ----------
        j
            Control step (the reference's row).
        measurement
            The noisy state and battery voltage.
        """
        ref = self.reference[j]
        s = measurement.state
        err = s - ref
        err[8] = (err[8] + np.pi) % (2 * np.pi) - np.pi
        self.integral = np.clip(
            self.integral + err[0:3] * self.dt_s, -INTEGRAL_LIMIT_M_S, INTEGRAL_LIMIT_M_S
        )
        u = self.u_hover - self.gain @ np.concatenate([err, self.integral])
        return np.clip(u, self.commands.lower, self.commands.upper)


def _hover_linearisation(
    model: DynamicsModel,
    commands: ModelCommands,
    hover_state: np.ndarray,
    u_hover: np.ndarray,
    vbat_v: float,
) -> tuple[np.ndarray, np.ndarray]:
    """``A`` ``(12, 12)`` and ``B`` ``(12, m_c)`` of the model about hover."""
    to_statespace = getattr(model, "to_statespace", None)
    if to_statespace is not None:
        sys = to_statespace()
        return np.asarray(sys.A), np.asarray(sys.B)[:, commands.control_index]
    u_row = commands.inputs(model, u_hover, vbat_v)
    a_mat, b_mat = model.jacobians(hover_state[None, :], u_row[None, :])
    return np.asarray(a_mat[0]), np.asarray(b_mat[0])[:, commands.control_index]
