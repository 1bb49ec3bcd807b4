"""Controllers synthesised from a fitted model, flown in closed loop against the simulator.

`run_control` (``sysid control``) flies `LqrController` and `MpcController` (plain and
adaptive) against `sysid.sim.plant.StepPlant` and writes `ControlResults`; the weights of
every controller follow one rule (`sysid.control.weights`, Bryson's).
"""

from sysid.control.lqr import LqrController
from sysid.control.mpc import MpcController, MpcSettings
from sysid.control.results import ControlResults, ControlRun, read_control_results
from sysid.control.runner import CONTROLLERS, SETTLING_S, fly, run_control, training_vehicle
from sysid.control.weights import ControlError, ModelCommands, bryson_weights, reference_states

__all__ = [
    "CONTROLLERS",
    "SETTLING_S",
    "ControlError",
    "ControlResults",
    "ControlRun",
    "LqrController",
    "ModelCommands",
    "MpcController",
    "MpcSettings",
    "bryson_weights",
    "fly",
    "read_control_results",
    "reference_states",
    "run_control",
    "training_vehicle",
]
