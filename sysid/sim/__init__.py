"""Reference quadrotor simulator and log writers, for fixtures, tests and the demo."""

from __future__ import annotations

from sysid.sim.config import BatteryConfig, NoiseConfig, SimConfig, SimulationError
from sysid.sim.controller import CascadedController, ControllerGains, ThrustMap
from sysid.sim.csv_writer import write_csv
from sysid.sim.plant import Measurement, StepPlant
from sysid.sim.sidecar import SIDECAR_SUFFIX, sidecar_path, write_sidecar
from sysid.sim.simulator import SimResult, simulate
from sysid.sim.trajectories import (
    TRAJECTORIES,
    Reference,
    TakeoffLand,
    Trajectory,
    TrajectoryError,
    make_trajectory,
)
from sysid.sim.wind import WindConfig

__all__ = [
    "SIDECAR_SUFFIX",
    "TRAJECTORIES",
    "BatteryConfig",
    "CascadedController",
    "ControllerGains",
    "Measurement",
    "NoiseConfig",
    "Reference",
    "SimConfig",
    "SimResult",
    "SimulationError",
    "StepPlant",
    "TakeoffLand",
    "ThrustMap",
    "Trajectory",
    "TrajectoryError",
    "WindConfig",
    "make_trajectory",
    "sidecar_path",
    "simulate",
    "write_csv",
    "write_sidecar",
]
