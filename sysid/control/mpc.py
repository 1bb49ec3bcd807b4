"""Receding-horizon nonlinear MPC on the fitted model, by real-time iterations of validate's SCP.

Each control step builds a `TrackingProblem` (`sysid.trajopt.problem`) of ``N`` steps of
``dt`` from the measured state to the flat reference states ahead, with Bryson's weights
(`sysid.control.weights`), and runs `solve_tracking` for a few iterations only (a real-time
iteration scheme), warm-started from the last solution shifted by the time elapsed. The first
command is applied. The model's input lag is carried as the problem's lag state, advanced
with the commands applied.

`adaptive-mpc` is the same MPC with a disturbance estimated in flight, before each solve:

- ``acceleration`` (the default, any family): a Kalman filter on the velocity and an external
  acceleration added to the model's (`sysid.control.disturbed`, which forwards the model's
  capabilities; a random walk of `MpcSettings.accel_walk_m_s2`): the velocity is predicted
  over the last control step by the model plus the estimate, and corrected by the measured
  velocity;
- ``wind`` (an `sysid.models.capabilities.OnlineWind`, ``greybox-wind``): the model's own
  wind filter, corrected by the forward difference of the measured velocity against the
  model's.

Each filter's measurement noise is the variance of its innovations over the first
`NOISE_WINDOW_S` (before it, a default). The reference attitude then points the thrust
against the model's forces with the estimate (`MAX_REFERENCE_TILT_RAD` at most), so that the
MPC does not trade position against a calm-air attitude.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from sysid.control.disturbed import disturbed
from sysid.control.weights import (
    BRYSON_COMMAND_SCALE,
    BRYSON_STATE_SCALE,
    ControlError,
    ModelCommands,
)
from sysid.frames import GRAVITY_M_S2
from sysid.input_lag import lag_discretisation
from sysid.models.base import DynamicsModel
from sysid.models.capabilities import OnlineWind
from sysid.sim.plant import Measurement
from sysid.trajopt import TrackingProblem, solve_tracking
from sysid.trajopt.solver import DEFAULT_SOLVER

__all__ = ["MpcController", "MpcSettings"]

NOISE_WINDOW_S = 1.0
PRIOR_ACCEL_M_S2 = 5.0  # prior standard deviation of the external acceleration
MODEL_ACCEL_NOISE_M_S2 = 0.1  # the model's acceleration error beyond the estimate, per step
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
    radius
        The solver's first trust region (fraction of the command range): a real-time
        iteration takes the whole Gauss-Newton step within the bounds.
    wind_walk_m_s
        Random-walk intensity (m/s per sqrt(s)) of adaptive-mpc's wind, one or per axis
        (NED); None keeps the model's own.
    disturbance
        What adaptive-mpc estimates: ``wind`` (the model's own, `update_wind`; a model
        without one falls back to the next), or ``acceleration`` (an external acceleration
        added to the model's, for any family).
    accel_walk_m_s2
        Random-walk intensity (m/s^2 per sqrt(s)) of the external acceleration.
    solver
        The SCP subproblem solver (`sysid.trajopt.solver.SOLVERS`): ``qp`` or ``slsqp``.
    max_trials
        Trial steps per SCP iteration (`solve_tracking`'s ``max_trials``): a step whose
        trial is rejected this often keeps the best plan seen (the warm start's, or a
        trial's rollout) instead of shrinking the trust region further within the period.
    """

    horizon_steps: int = 15
    stride: int = 2
    max_iter: int = 1
    wind_walk_m_s: float | tuple[float, float, float] | None = 1.0
    radius: float = 1.0
    disturbance: str = "acceleration"
    accel_walk_m_s2: float = 3.0
    solver: str = DEFAULT_SOLVER
    max_trials: int | None = 2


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
        self.planning = disturbed(self.model)
        if self.settings.disturbance not in ("wind", "acceleration"):
            raise ControlError(
                f"adaptive-mpc: disturbance {self.settings.disturbance!r}; use wind or acceleration"
            )
        self.estimate_wind = adaptive and isinstance(self.model, OnlineWind)
        self.estimate_wind &= self.settings.disturbance == "wind"
        self.accel_cov = np.diag([0.1**2] * 3 + [PRIOR_ACCEL_M_S2**2] * 3)  # velocity, accel
        if self.estimate_wind:
            self.model.wind_m_s_ = np.zeros(3)
            self.model.wind_cov_m2_s2_ = None
            if self.settings.wind_walk_m_s is not None:
                self.model.wind_walk_m_s = np.asarray(self.settings.wind_walk_m_s, dtype=float)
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
        # measurement noise: of the acceleration ((m/s^2)^2) for the wind filter, of the
        # velocity ((m/s)^2) for the external acceleration's
        self.noise_var = np.full(3, DEFAULT_NOISE_M2_S4 if self.estimate_wind else 0.02**2)
        self.v_hat: np.ndarray | None = None

    @property
    def wind_estimate_m_s(self) -> np.ndarray | None:
        """The current wind estimate ``(3,)`` (m/s, NED); None where none is estimated."""
        return np.array(self.model.wind_m_s_, dtype=float) if self.estimate_wind else None

    def implied_wind_m_s(self) -> np.ndarray | None:
        """The horizontal wind ``(3,)`` (m/s, NED; z NaN) that would cause the estimated
        external acceleration under the model's drag (for the record, outside the control
        step), or the estimated wind itself; None where neither exists."""
        if self.estimate_wind:
            return self.wind_estimate_m_s
        if not self.adaptive or self.last is None or not isinstance(self.model, OnlineWind):
            return None
        s, u = self.last
        base = np.array(self.model.wind_m_s_, dtype=float)
        sens = np.zeros((3, 3))
        f0 = self.model.derivative_one(s, u)[3:6]
        for k in range(3):
            self.model.wind_m_s_ = base + 0.1 * np.eye(3)[k]
            sens[:, k] = (self.model.derivative_one(s, u)[3:6] - f0) / 0.1
        self.model.wind_m_s_ = base
        out = np.full(3, np.nan)
        # least squares: a model without horizontal drag implies no wind (a singular block)
        step, *_ = np.linalg.lstsq(sens[0:2, 0:2], self.planning.accel_m_s2[0:2], rcond=1e-9)
        out[0:2] = base[0:2] + step
        return out

    @property
    def accel_estimate_m_s2(self) -> np.ndarray | None:
        """The current external acceleration estimate ``(3,)`` (m/s^2, NED), or None."""
        return self.planning.accel_m_s2.copy() if self.adaptive and not self.estimate_wind else None

    def _update_accel(self, s: np.ndarray, u: np.ndarray, v_meas: np.ndarray) -> np.ndarray:
        """One step of the Kalman filter on velocity and external acceleration: the velocity
        predicted by the model plus the estimate over the last step, corrected by the measured
        velocity. Returns the innovation (m/s)."""
        T = self.period_s
        if self.v_hat is None:
            self.v_hat = s[3:6].copy()
        state = s.copy()
        state[3:6] = self.v_hat
        v_pred = self.v_hat + T * self.planning.derivative_one(state, u)[3:6]
        eye = np.eye(3)
        f_mat = np.block([[eye, T * eye], [np.zeros((3, 3)), eye]])
        q = np.diag(
            [(MODEL_ACCEL_NOISE_M_S2 * T) ** 2] * 3 + [self.settings.accel_walk_m_s2**2 * T] * 3
        )
        cov = f_mat @ self.accel_cov @ f_mat.T + q
        innovation = v_meas - v_pred
        gain = cov[:, :3] @ np.linalg.inv(cov[:3, :3] + np.diag(self.noise_var))
        x = np.concatenate([v_pred, self.planning.accel_m_s2]) + gain @ innovation
        self.v_hat, self.planning.accel_m_s2 = x[:3], x[3:]
        self.accel_cov = cov - gain @ cov[:3, :]
        return innovation

    def _update_wind(self, j: int, measurement: Measurement) -> None:
        if self.last is None:
            return
        s_prev, u_prev = self.last
        if self.estimate_wind:
            accel = (measurement.state[3:6] - s_prev[3:6]) / self.period_s
            innovation = self.model.update_wind(
                s_prev, u_prev, accel, dt_s=self.period_s, noise_m2_s4=self.noise_var
            )
        else:
            innovation = self._update_accel(s_prev, u_prev, measurement.state[3:6])
        if j * self.period_s < NOISE_WINDOW_S:
            self.innovations.append(innovation)
        elif len(self.innovations) > 10:
            floor = 1e-4 if self.estimate_wind else 1e-8
            self.noise_var = np.maximum(np.var(self.innovations, axis=0), floor)
            self.innovations = []

    def _attitude_under_disturbance(self, reference: np.ndarray, vbat_v: float) -> np.ndarray:
        """Roll and pitch ``(n, 2)`` that point the thrust against the model's own forces
        (drag in the estimated wind, the external acceleration) plus the reference's
        acceleration: the flat attitude under the model, not under calm air. At a level
        attitude the thrust is vertical, so the model's horizontal acceleration there is the
        other forces'; they are taken at the horizon's first state (one model call), and
        vertically the thrust balances gravity."""
        level = reference[0].copy()
        level[6:8] = 0.0
        level[9:12] = 0.0
        row = self.commands.inputs(self.model, self.plan[0], vbat_v)
        forces = self.planning.derivative_one(level, row)[3:5]
        accel = np.gradient(reference[:, 3:6], self.dt_s, axis=0)
        t = np.column_stack([forces[None, :] - accel[:, 0:2], GRAVITY_M_S2 - accel[:, 2]])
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
        n_h, model, cmds = s.horizon_steps, self.planning, self.commands
        problem = self.problem(j, measurement)
        result = solve_tracking(
            model, problem, initial_controls=self.plan, max_iter=s.max_iter, stall_tol=None,
            radius=s.radius, solver=s.solver, max_trials=s.max_trials,
        )  # fmt: skip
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

    def problem(self, j: int, measurement: Measurement) -> TrackingProblem:
        """The tracking problem of control step `j`: from the measured state over the
        horizon, warm-started by the current plan (what `step` solves).

        Parameters
        ----------
        j
            Control step (the reference's row).
        measurement
            The noisy state and battery voltage.
        """
        s = self.settings
        n_h, model, cmds = s.horizon_steps, self.planning, self.commands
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
        return TrackingProblem(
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
