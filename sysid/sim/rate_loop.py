"""An autopilot's rate loop as the simulator's inner loop (`sysid simulate --gains`).

The cascade (`sysid.sim.controller`) keeps its position and attitude loops; with a
`RateLoop` its body-rate setpoints go to the autopilot's rate law (`sysid.autopilot.laws`,
the same transfer functions `sysid tune` predicted with), whose normalised torques go through
the autopilot's mixer and thrust curve (`sysid.autopilot.output`) to the motors. The
collective thrust enters as the autopilot's normalised thrust of the per-motor command that
the cascade's thrust asks for (a hover-thrust estimate that is exact).

`RateSteps` (the ``rate-steps`` trajectory) holds hover and, at ``start_s``, sets one axis's
rate setpoint to ``+step`` for ``hold_s``, then ``-step`` for ``hold_s`` (a doublet, so that the
attitude comes back to level), then hands the axis back to the attitude loop.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from sysid.autopilot import AXES, STEP_WINDOW_S, LawStepper, TunedGains
from sysid.vehicles import Vehicle

__all__ = ["RateLoop", "RateLoopSpec", "RateSteps", "rate_step_response"]


@dataclass(frozen=True)
class RateSteps:
    """The ``rate-steps`` schedule: a doublet on one axis's rate setpoint.

    Attributes
    ----------
    axis
        ``roll``, ``pitch`` or ``yaw``.
    step_deg_s
        Step size (deg/s).
    start_s, hold_s
        When the step starts (s from the controller's take-over) and how long each half lasts.
    """

    axis: str
    step_deg_s: float = 20.0
    start_s: float = 2.0
    hold_s: float = STEP_WINDOW_S

    def setpoint(self, t_s: float, rate_sp: list[float]) -> list[float]:
        """The rate setpoint ``(3,)`` at `t_s`, the step's axis overridden inside the doublet.

        Parameters
        ----------
        t_s
            Time since the controller took over (s).
        rate_sp
            The attitude loop's rate setpoint (rad/s, FRD).
        """
        k = AXES.index(self.axis)
        step = math.radians(self.step_deg_s)
        if self.start_s <= t_s < self.start_s + self.hold_s:
            rate_sp[k] = step
        elif self.start_s + self.hold_s <= t_s < self.start_s + 2 * self.hold_s:
            rate_sp[k] = -step
        return rate_sp

    def to_dict(self) -> dict[str, float | str]:
        """The sidecar's record."""
        return {"axis": self.axis, "step_deg_s": self.step_deg_s, "start_s": self.start_s,
                "hold_s": self.hold_s}  # fmt: skip


@dataclass(frozen=True)
class RateLoopSpec:
    """What `SimConfig.rate_loop` holds: the gains file's content and an optional schedule.

    Attributes
    ----------
    tuned
        The autopilot, its loop setup, gains and thrust linearisation.
    steps
        A rate-steps schedule, or None to fly the attitude loop's setpoints only.
    """

    tuned: TunedGains
    steps: RateSteps | None = None

    def build(self, vehicle: Vehicle) -> RateLoop:
        """A fresh (stateful) loop for one flight of `vehicle`.

        Parameters
        ----------
        vehicle
            The simulated vehicle: its mixer and command range.
        """
        return RateLoop(self, vehicle)

    def to_dict(self) -> dict[str, object]:
        """The sidecar's record: the parameters flown and the schedule."""
        return {
            "autopilot": self.tuned.autopilot,
            "parameters": self.tuned.parameters(),
            "steps": None if self.steps is None else self.steps.to_dict(),
        }


class RateLoop:
    """The autopilot's rate law, mixer and thrust curve, stepped at its loop rate.

    Parameters
    ----------
    spec
        Gains and schedule.
    vehicle
        The simulated vehicle.
    """

    def __init__(self, spec: RateLoopSpec, vehicle: Vehicle) -> None:
        self.spec = spec
        self.dt_s = spec.tuned.setup.dt_s
        self.stage = spec.tuned.output_stage(vehicle.mixer())
        self.c_min, self.c_span = vehicle.command_min, vehicle.command_max - vehicle.command_min
        tuned = spec.tuned
        self._laws = [LawStepper(tuned.setup, k, g) for k, g in enumerate(tuned.gains)]
        self.reset()

    def reset(self) -> None:
        """Clear the laws' states and the clock (the controller is taking over)."""
        for law in self._laws:
            law.reset()
        self._k = 0

    def commands(
        self,
        command: float,
        rate_sp: Sequence[float],
        rates: Sequence[float],
    ) -> tuple[np.ndarray, bool]:
        """One loop step: motor commands in the vehicle's units, and whether any saturated.

        Parameters
        ----------
        command
            The per-motor command (vehicle units) of the collective thrust the cascade asks
            for, every motor sharing it.
        rate_sp
            The attitude loop's rate setpoint (rad/s, FRD).
        rates
            Body rates (rad/s, FRD).
        """
        t_s = self._k * self.dt_s
        self._k += 1
        sp = list(rate_sp)
        if self.spec.steps is not None:
            sp = self.spec.steps.setpoint(t_s, sp)
        torque = [law.step(s, w) for law, s, w in zip(self._laws, sp, rates, strict=True)]
        collective = self.stage.thrust((command - self.c_min) / self.c_span)
        out = self.stage.commands(collective, torque)
        saturated = bool(np.any(out <= 0.0) or np.any(out >= 1.0))
        return self.c_min + self.c_span * out, saturated


def rate_step_response(frame: pd.DataFrame, steps: RateSteps) -> tuple[np.ndarray, np.ndarray]:
    """The first half of the doublet: time from the step (s) and the rate's change (deg/s).

    Parameters
    ----------
    frame
        A run's truth (or dataset) frame: ``t`` and ``wx wy wz`` (rad/s); its ``t`` counted
        from the controller's take-over (a run that starts airborne).
    steps
        The schedule flown.
    """
    t = frame["t"].to_numpy()
    w = np.degrees(frame[("wx", "wy", "wz")[AXES.index(steps.axis)]].to_numpy())
    inside = (t >= steps.start_s - 1e-9) & (t < steps.start_s + steps.hold_s - 1e-9)
    before = w[np.flatnonzero(inside)[0] - 1] if np.flatnonzero(inside)[0] > 0 else 0.0
    return t[inside] - t[inside][0], w[inside] - before
