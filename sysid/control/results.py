"""What `sysid control` writes: one `ControlRun` per controller and wind, in `ControlResults`.

``control.json``::

    {"format_version": 1, "model": ..., "family": ..., "vehicle": ..., "trajectory": ...,
     "duration_s": ..., "seed": ..., "rate_hz": ..., "wind_profile": ..., "settling_s": 2.0,
     "wall_time_s": ..., "weights": {...}, "mpc": {...},
     "runs": [{"controller", "wind_m_s", "pos_rmse_m", "max_err_m", "crashed", "crash_reason",
               "control_period_s", "step_time_median_s", "step_time_p95_s",
               "step_cpu_median_s", "step_cpu_p95_s", "wind_est_rmse_m_s",
               "accel_est_rmse_m_s2", "trajectory"}, ...]}

Each run's ``trajectory`` is the path of its Parquet file (relative to control.json's folder):
``t``, the reference ``ref_x ref_y ref_z``, the true states (`sysid.dataset.STATE_COLUMNS`),
the measured ones (``meas_<state>``), the raw commands ``m1..mN``, the position error
``err_m``, the true wind ``wind_x wind_y wind_z`` and, for adaptive-mpc, the wind estimate
``wind_est_x wind_est_y wind_est_z`` (m/s, NED; NaN where none), the external-acceleration
estimate ``accel_est_x ..`` and the acceleration the true wind adds ``wind_accel_x ..``
(m/s^2, NED).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from sysid.atomic import atomic_write_text
from sysid.errors import SysidError

__all__ = ["ControlResults", "ControlRun", "read_control_results"]

FORMAT_VERSION = 1


@dataclass
class ControlRun:
    """One controller flown in one wind.

    Attributes
    ----------
    controller
        ``lqr``, ``mpc`` or ``adaptive-mpc``.
    wind_m_s
        The mean wind speed as given on the command line (m/s).
    pos_rmse_m, max_err_m
        RMS and largest 3-D position error after the settling time (m).
    crashed, crash_reason
        Position error above 2 m, below the ground or tilt above 90 degrees (the run stops
        there); what happened, and when, or "".
    control_period_s
        Time between two commands (s).
    step_time_median_s, step_time_p95_s
        Median and 95th percentile of the controller's wall time per step (s).
    step_cpu_median_s, step_cpu_p95_s
        The same of the processor time of the controller's thread (s): what the step costs
        whatever else the machine runs.
    wind_est_rmse_m_s
        adaptive-mpc: RMS error of the horizontal wind estimate (the model's own, or the
        one its drag implies from the estimated external acceleration) against the true
        wind after the settling time (m/s); None for the others or a model without a wind.
    accel_est_rmse_m_s2
        adaptive-mpc with an external-acceleration estimate: its RMS error against the
        acceleration the true wind adds, ``R diag(d) R^T w`` (m/s^2, 3-D).
    trajectory
        The run's Parquet file, relative to control.json's folder.
    """

    controller: str
    wind_m_s: float
    pos_rmse_m: float
    max_err_m: float
    crashed: bool
    control_period_s: float
    step_time_median_s: float
    step_time_p95_s: float
    trajectory: str
    crash_reason: str = ""
    step_cpu_median_s: float | None = None
    step_cpu_p95_s: float | None = None
    wind_est_rmse_m_s: float | None = None
    accel_est_rmse_m_s2: float | None = None


@dataclass
class ControlResults:
    """Every run of one `sysid control` command and its settings.

    Attributes
    ----------
    runs
        The runs, controllers within winds in the order given.
    settings
        model, family, vehicle, trajectory, duration_s, seed, rate_hz, wind_profile,
        settling_s, weights, mpc: what the runs were flown with.
    wall_time_s
        Time the whole command took (s).
    """

    runs: list[ControlRun] = field(default_factory=list)
    settings: dict[str, Any] = field(default_factory=dict)
    wall_time_s: float = 0.0

    def to_json(self) -> dict[str, Any]:
        """The JSON record (module docstring)."""
        return {
            "format_version": FORMAT_VERSION,
            **self.settings,
            "wall_time_s": self.wall_time_s,
            # JSON has no NaN or infinity: a run cut short writes null there
            "runs": [{k: _finite_or_none(v) for k, v in asdict(r).items()} for r in self.runs],
        }

    @classmethod
    def from_json(cls, record: dict[str, Any]) -> ControlResults:
        """The results of a JSON record written by `to_json`.

        Parameters
        ----------
        record
            The parsed control.json.
        """
        settings = {
            k: v for k, v in record.items() if k not in ("runs", "wall_time_s", "format_version")
        }
        known = {f.name for f in fields(ControlRun)}
        try:
            runs = [
                ControlRun(**{k: v for k, v in run.items() if k in known}) for run in record["runs"]
            ]
        except (KeyError, TypeError) as err:
            raise SysidError(
                f"control.json: a run lacks a key ({err}); write it again with `sysid control`"
            ) from err
        return cls(runs, settings, float(record.get("wall_time_s", 0.0)))

    def write(self, path: str | os.PathLike[str]) -> Path:
        """Write control.json atomically; returns its path.

        Parameters
        ----------
        path
            The file to write.
        """
        return atomic_write_text(path, json.dumps(self.to_json(), indent=2) + "\n")


def _finite_or_none(value: Any) -> Any:
    return None if isinstance(value, float) and not math.isfinite(value) else value


def read_control_results(path: str | os.PathLike[str]) -> ControlResults:
    """Read a control.json written by `sysid control`.

    Parameters
    ----------
    path
        The file.

    Raises
    ------
    SysidError
        The file is missing or not a control.json.
    """
    path = Path(path)
    try:
        record = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise SysidError(
            f"{path}: cannot read control results ({err}); run `sysid control`"
        ) from err
    if not isinstance(record, dict) or "runs" not in record:
        raise SysidError(f"{path}: no 'runs' list; it is not a control.json of `sysid control`")
    return ControlResults.from_json(record)
