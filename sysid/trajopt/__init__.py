"""Trajectory optimisation over windows of a held-out log (seed paper eq. 11), by SCP with SLSQP.

The package is split after python-control's ``optimal`` Problem/Result/solve shape:

- `sysid.trajopt.problem`: the tracking problem (`TrackingProblem`: window, weights,
  bounds, the model's rollout and linearisation about a node trajectory, the cost ``J``) and
  its result (`TrackingResult`);
- `sysid.trajopt.solver`: `solve_tracking`, the sequential convex programming iteration
  (condensed multiple shooting, SLSQP subproblems with Cholesky preconditioning, trust
  region, merit function, ratio and convergence tests; `TrackingStatus`);
- `sysid.validate.scp`: `scp_across_log`, windows along held-out flights and the
  summary over them.

The public names are re-exported here; import them from ``sysid.validate.scp``.
"""

from __future__ import annotations

from sysid.trajopt.problem import (
    DEFAULT_RATE_WEIGHT,
    DEFAULT_WIDEN,
    N_STATES,
    NOMINAL_STATE_SCALE,
    YAW_INDEX,
    TrackingError,
    TrackingProblem,
    TrackingResult,
    command_range,
    command_span,
)
from sysid.trajopt.solver import (
    ACCEPT_RATIO,
    GOOD_RATIO,
    POOR_RATIO,
    RIDGE,
    SHRINK,
    TrackingStatus,
    solve_tracking,
)

__all__ = [
    "ACCEPT_RATIO",
    "DEFAULT_RATE_WEIGHT",
    "DEFAULT_WIDEN",
    "GOOD_RATIO",
    "NOMINAL_STATE_SCALE",
    "N_STATES",
    "POOR_RATIO",
    "RIDGE",
    "SHRINK",
    "YAW_INDEX",
    "TrackingError",
    "TrackingProblem",
    "TrackingResult",
    "TrackingStatus",
    "command_range",
    "command_span",
    "solve_tracking",
]
