"""Trajectory optimisation over windows of a held-out log (seed paper eq. 11), by SCP.

The package is split after python-control's ``optimal`` Problem/Result/solve shape:

- `sysid.trajopt.problem`: the tracking problem (`TrackingProblem`: window, weights,
  bounds, the model's rollout and linearisation about a node trajectory, the cost ``J``);
- `sysid.trajopt.result`: what a solve returns, `TrackingResult`, and why it stopped,
  `TrackingStatus` (beside each other, importing nothing of the package);
- `sysid.trajopt.solver`: `solve_tracking`, the sequential convex programming iteration
  (condensed multiple shooting, trust region, merit function, ratio and convergence tests;
  each subproblem solved by projected Newton, ``solver="qp"``, or SLSQP, ``"slsqp"``);
- `sysid.trajopt.boxqp`: `solve_box_qp`, the subproblem as a box-constrained convex QP;
- `sysid.trajopt.lockstep`: many solves driven in lock step, their model evaluations batched;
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
    command_range,
    command_span,
)
from sysid.trajopt.result import TrackingResult, TrackingStatus
from sysid.trajopt.solver import (
    ACCEPT_RATIO,
    GOOD_RATIO,
    POOR_RATIO,
    RIDGE,
    SHRINK,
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
