"""Receding-horizon nonlinear MPC on the fitted model, by real-time iterations of validate's SCP.

Each control step builds a `TrackingProblem` (`sysid.validate.scp.problem`) of ``N`` steps of
``dt`` from the measured state to the flat reference states ahead, with Bryson's weights
(`sysid.control.weights`), and runs `solve_tracking` for a few iterations only (a real-time
iteration scheme), warm-started from the last solution shifted by the time elapsed. The first
command is applied. The model's input lag is carried as the problem's lag state, advanced
with the commands applied.

`adaptive-mpc` is the same MPC on a model whose wind is updated as it flies: before each
solve, `GreyBoxWind.update_wind` corrects the wind by the acceleration measured over the last
control step (the forward difference of the measured velocity) against the model's. The
filter's measurement noise is the variance of those innovations over the first
`NOISE_WINDOW_S` (before it, a default of 1 (m/s^2)^2).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from sysid.control.weights import (
    BRYSON_COMMAND_SCALE,
    BRYSON_STATE_SCALE,
    ControlError,
    ModelCommands,
)
from sysid.frames import GRAVITY_M_S2
from sysid.input_lag import lag_discretisation
from sysid.models.base import DynamicsModel
from sysid.sim.plant import Measurement
from sysid.validate.scp import TrackingProblem, solve_tracking

__all__ = ["MpcController", "MpcSettings"]

NOISE_WINDOW_S = 1.0
MAX_REFERENCE_TILT_RAD = 0.7  # the adaptive reference attitude's limit per axis
DEFAULT_NOISE_M2_S4 = 1.0


@dataclass(frozen=True)
class MpcSettings:
    """Horizon and iterations of the MPC.

    Attributes
    ----------
    horizon_steps
        ``N``, steps of the horizon.
    stride
        Control periods per horizon step (``dt = stride x control period``).
    max_iter
        SCP iterations per control step (the real-time iteration).
    wind_walk_m_s
        Random-walk intensity (m/s per sqrt(s)) of adaptive-mpc's wind; None keeps the
        model's own.
    """

    horizon_steps: int = 10
    stride: int = 2
    max_iter: int = 1
    wind_walk_m_s: float | None = 3.0


class MpcController:
    """Nonlinear MPC, plain or adaptive (module docstring).

    Parameters
    ----------
    model
        A fitted model of motor commands; adaptive needs one with `update_wind`
        (``greybox-wind``). The controller works on its own copy.
    commands
        Its command map on the plant (`ModelCommands.of`).
    reference
        Reference states ``(n, 12)`` at the control steps, at least ``horizon x stride``
        rows beyond the last step flown.
    u_start
        Commands ``(m_c,)`` at the start (hover): the first warm start and lag state.
    control_period_s
        Time between two steps (s).
    adaptive
        Update the model's wind in flight.
    settings
        Horizon and iterations.
    """

    def __init__(
        self,
        model: DynamicsModel,
        commands: ModelCommands,
        reference: np.ndarray,
        u_start: np.ndarray,
        control_period_s: float,
        *,
        adaptive: bool = False,
        settings: MpcSettings | None = None,
    ) -> None:
        self.settings = settings or MpcSettings()
        self.name = "adaptive-mpc" if adaptive else "mpc"
        self.model = copy.deepcopy(model)
        self.adaptive = adaptive
        if adaptive:
            if not hasattr(self.model, "update_wind"):
                raise ControlError(
                    f"adaptive-mpc: the {getattr(model, 'name', 'model')} model has no online "
                    "wind estimate; fit greybox-wind (sysid fit --model greybox-wind)"
                )
            self.model.wind_m_s_ = np.zeros(3)
            self.model.wind_cov_m2_s2_ = None
            if self.settings.wind_walk_m_s is not None:
                self.model.wind_walk_m_s = self.settings.wind_walk_m_s
        self.commands = commands
        self.reference = reference
        self.period_s = control_period_s
        s = self.settings
        self.dt_s = s.stride * control_period_s
        m_c = len(commands.control_index)
        self.plan = np.tile(np.asarray(u_start, dtype=float), (s.horizon_steps, 1))
        lag = getattr(self.model, "input_lag_s_", None)
        tau = np.zeros(m_c) if lag is None else np.asarray(lag, dtype=float)[commands.control_index]
        self.lag_pole = lag_discretisation(control_period_s, tau)
        self.lagged = tau > 0
        self.lag_state = np.asarray(u_start, dtype=float).copy()
        self.last: tuple[np.ndarray, np.ndarray] | None = None  # measured state, lagged inputs
        self.innovations: list[np.ndarray] = []
        self.noise_m2_s4 = np.full(3, DEFAULT_NOISE_M2_S4)

    @property
    def wind_estimate_m_s(self) -> np.ndarray | None:
        """The current wind estimate ``(3,)`` (m/s, NED), None for plain MPC."""
        return np.array(self.model.wind_m_s_, dtype=float) if self.adaptive else None

    def _update_wind(self, j: int, measurement: Measurement) -> None:
        if self.last is None:
            return
        s_prev, u_prev = self.last
        accel = (measurement.state[3:6] - s_prev[3:6]) / self.period_s
        innovation = self.model.update_wind(
            s_prev, u_prev, accel, dt_s=self.period_s, noise_m2_s4=self.noise_m2_s4
        )
        if j * self.period_s < NOISE_WINDOW_S:
            self.innovations.append(innovation)
        elif len(self.innovations) > 10:
            self.noise_m2_s4 = np.maximum(np.var(self.innovations, axis=0), 1e-4)
            self.innovations = []

    def _attitude_under_disturbance(self, reference: np.ndarray, vbat_v: float) -> np.ndarray:
        """Roll and pitch ``(n, 2)`` that point the thrust against the model's own forces
        along `reference` (drag in the estimated wind) plus its acceleration: the flat
        attitude of the reference under the model, not under calm air. At a level attitude
        the thrust is vertical, so the model's horizontal acceleration there is the other
        forces'; vertically, gravity."""
        level = reference.copy()
        level[:, 6:8] = 0.0
        level[:, 9:12] = 0.0
        row = self.commands.inputs(self.model, self.plan[0], vbat_v)
        forces = self.model.derivative(level, np.tile(row, (len(level), 1)))[:, 3:6]
        accel = np.gradient(reference[:, 3:6], self.dt_s, axis=0)
        t = np.column_stack([forces[:, 0:2] - accel[:, 0:2], GRAVITY_M_S2 - accel[:, 2]])
        t /= np.linalg.norm(t, axis=1, keepdims=True)
        cy, sy = np.cos(reference[:, 8]), np.sin(reference[:, 8])
        xh = cy * t[:, 0] + sy * t[:, 1]
        yh = -sy * t[:, 0] + cy * t[:, 1]
        tilt = np.column_stack([np.arcsin(np.clip(-yh, -1.0, 1.0)), np.arctan2(xh, t[:, 2])])
        return np.clip(tilt, -MAX_REFERENCE_TILT_RAD, MAX_REFERENCE_TILT_RAD)

    def step(self, j: int, measurement: Measurement) -> np.ndarray:
        """Commands ``(m_c,)`` (model space) at control step `j` from the measured state.

        Parameters
        ----------
        j
            Control step (the reference's row).
        measurement
            The noisy state and battery voltage.
        """
        if self.adaptive:
            self._update_wind(j, measurement)
        s = self.settings
        n_h, model, cmds = s.horizon_steps, self.model, self.commands
        rows = j + s.stride * np.arange(n_h + 1)
        reference = self.reference[np.minimum(rows, len(self.reference) - 1)].copy()
        x0 = measurement.state.copy()
        # the measured yaw on the reference's branch
        x0[8] = reference[0, 8] + (x0[8] - reference[0, 8] + np.pi) % (2 * np.pi) - np.pi
        if self.adaptive:
            reference[1:, 6:8] = self._attitude_under_disturbance(reference[1:], measurement.vbat_v)
        reference[0] = x0
        row = cmds.inputs(model, self.plan[0], measurement.vbat_v)
        inputs = np.tile(row, (n_h, 1))
        problem = TrackingProblem(
            model=model,
            reference=reference,
            inputs=inputs,
            logged_controls=self.plan,
            dt_s=self.dt_s,
            lower=cmds.lower,
            upper=cmds.upper,
            span=cmds.span,
            state_scale=BRYSON_STATE_SCALE,
            rate_weight=1.0 / BRYSON_COMMAND_SCALE**2,
            lag_state0=self.lag_state if self.lagged.any() else None,
        )
        result = solve_tracking(
            model, problem, initial_controls=self.plan, max_iter=s.max_iter, stall_tol=None
        )
        plan = result.controls if np.all(np.isfinite(result.controls)) else self.plan
        u = np.clip(plan[0], cmds.lower, cmds.upper)
        # warm start: the plan shifted by one control period, the last command held
        times = (np.arange(n_h) + 1.0 / s.stride) * self.dt_s
        grid = np.arange(n_h) * self.dt_s
        self.plan = np.column_stack(
            [np.interp(times, grid, plan[:, k]) for k in range(plan.shape[1])]
        )
        new_lag = np.where(self.lagged, self.lag_pole * self.lag_state + (1 - self.lag_pole) * u, u)
        # the lagged command over the coming step: the mean of its ends
        over_step = np.where(self.lagged, 0.5 * (self.lag_state + new_lag), u)
        self.last = (measurement.state.copy(), cmds.inputs(model, over_step, measurement.vbat_v))
        self.lag_state = new_lag
        return u
