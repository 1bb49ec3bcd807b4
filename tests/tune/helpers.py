"""Shared helpers of the tune tests: a grey-box of the simulator's own vehicle, the rate-steps
flight flown with a gains file, and its step metrics."""

from __future__ import annotations

from sysid.autopilot import StepMetrics, TunedGains, step_metrics
from sysid.models import GreyBox
from sysid.sim import NoiseConfig, SimConfig, simulate
from sysid.sim.rate_loop import RateLoopSpec, RateSteps, rate_step_response
from sysid.sim.truth import greybox_parameters


def truth_greybox() -> GreyBox:
    """The grey-box holding generic_x's true physics (the simulator's sidecar)."""
    params = simulate(SimConfig(trajectory="hover", duration_s=0.5, takeoff_land=False)).params
    return GreyBox.from_params(**greybox_parameters(params))


def simulated_step(tuned: TunedGains, axis: str, step_deg_s: float) -> StepMetrics:
    """Rise time and overshoot of the simulator's true vehicle flying `tuned` (no noise)."""
    steps = RateSteps(axis, step_deg_s, start_s=1.0)
    loop_hz = tuned.setup.loop_rate_hz
    result = simulate(
        SimConfig(
            trajectory="hover", takeoff_land=False, duration_s=3.5, rate_hz=1000.0,
            internal_rate_hz=2000.0, controller_rate_hz=loop_hz, noise=NoiseConfig.zero(),
            rate_loop=RateLoopSpec(tuned, steps),
        )
    )  # fmt: skip
    t, y = rate_step_response(result.truth.frame, steps)
    return step_metrics(t, y, step_deg_s)
