"""Rate-loop gains for PX4 and ArduPilot from an identified grey-box (`sysid tune`)."""

from sysid.tune.design import BANDWIDTH_RULE, AxisDesign, TuneError, TuneResult, tune_model

__all__ = ["BANDWIDTH_RULE", "AxisDesign", "TuneError", "TuneResult", "tune_model"]
