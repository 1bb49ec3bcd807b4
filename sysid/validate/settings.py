"""Defaults of validation that the command line shows in its help, in a module that imports
nothing: ``sysid --help`` must not load the models to print them."""

from __future__ import annotations

# Windows per flight by default: spread along it, enough for a median and a 95th percentile
# over a few flights, few enough that `sysid validate` finishes within the flights' duration.
DEFAULT_MAX_WINDOWS = 2
# The SCP subproblem solvers (`sysid.trajopt.solver.SOLVERS`, which a test checks this against):
# "qp", projected Newton on the condensed box QP, the default (faster at the same cost,
# bench/scp.py), and "slsqp", the seed's reference.
SCP_SOLVERS = ("qp", "slsqp")
DEFAULT_SCP_SOLVER = "qp"
