"""PX4 and ArduPilot rate loops: the control laws, the mixer and thrust curve, the parameter
files. `sysid tune` designs with them and the simulator flies them (one implementation)."""

from sysid.autopilot.laws import (
    AUTOPILOTS,
    AXES,
    AxisGains,
    LawStepper,
    LoopSetup,
    axis_law,
    default_setup,
)
from sysid.autopilot.output import ArduPilotOutput, OutputStage, Px4Output, px4_mix
from sysid.autopilot.params import GainsFileError, TunedGains, read_gains, suffix_for
from sysid.autopilot.steps import STEP_WINDOW_S, StepMetrics, step_metrics

__all__ = [
    "AUTOPILOTS",
    "STEP_WINDOW_S",
    "AXES",
    "ArduPilotOutput",
    "AxisGains",
    "GainsFileError",
    "LawStepper",
    "LoopSetup",
    "OutputStage",
    "Px4Output",
    "StepMetrics",
    "TunedGains",
    "axis_law",
    "default_setup",
    "px4_mix",
    "read_gains",
    "step_metrics",
    "suffix_for",
]
