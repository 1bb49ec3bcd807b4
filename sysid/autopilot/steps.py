"""Rise time and overshoot of a step response, the one measure tune and the simulator share."""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np

__all__ = ["STEP_WINDOW_S", "StepMetrics", "step_metrics"]

# The stretch of a step response both the prediction and the simulated rate-steps measure:
# the simulator holds each half of its doublet this long, so the two see the same window.
STEP_WINDOW_S = 1.0


@dataclass(frozen=True)
class StepMetrics:
    """Attributes
    ----------
    rise_time_s
        10 % to 90 % of the step (python-control's ``step_info``).
    overshoot_pct
        Peak above the step, percent of the step.
    settling_time_s
        Last entry into the 2 % band.
    """

    rise_time_s: float
    overshoot_pct: float
    settling_time_s: float


def step_metrics(t_s: np.ndarray, response: np.ndarray, step: float) -> StepMetrics:
    """Step metrics of a response to a setpoint step of size `step` at ``t_s[0]``.

    Parameters
    ----------
    t_s
        ``(n,)`` times from the step (s).
    response
        ``(n,)`` the output, minus its value before the step, in the step's unit.
    step
        The step's size; the final value the loop should reach (integral action).
    """
    info = control.step_info(
        np.asarray(response, dtype=float) / step, T=np.asarray(t_s, dtype=float), yfinal=1.0
    )
    return StepMetrics(
        float(info["RiseTime"]), float(info["Overshoot"]), float(info["SettlingTime"])
    )
