"""Benchmark: SCP windows per second of every family, batched against window by window.

Every family of ``fit --model all`` is fitted (networks for `EPOCHS` epochs) on two simulated
flights and tracks `WINDOWS` windows of N_H = 50 steps spread along a third, as
``sysid validate`` solves them (`sysid.trajopt.solver.solve_tracking_many`, all windows of a
model in lock step): once with the model evaluations batched over the windows (the default: one
``derivative`` call per rollout step for all windows, one call for all defects and one
``jacobians`` call), once with ``batched=False``, the same code answering each window's
requests on its own and its rollouts step by step through ``derivative_one``. Both give the
same solves to rounding (the table prints how many statuses agree and the largest relative
difference of the costs) and the windows per second of each and their ratio, per family,
measured in the same run.

BLAS and torch use one thread. Run as ``python bench/validate.py`` (a few minutes on 2 cores).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from sysid.dataset import FlightDataset  # noqa: E402
from sysid.fit import fit_models  # noqa: E402
from sysid.models import load_model  # noqa: E402
from sysid.prep.derivatives import with_derivative_targets  # noqa: E402
from sysid.sim import simulate  # noqa: E402
from sysid.trajopt import TrackingProblem  # noqa: E402
from sysid.trajopt.solver import _Solver, solve_tracking_many  # noqa: E402
from sysid.validate.scp import _window_starts  # noqa: E402

STEPS = 50
WINDOWS = 12  # as many as the default sysid validate of six flights solves per model
EPOCHS = 40


def flights() -> tuple[list[FlightDataset], FlightDataset]:
    """Two training flights and a held-out one, simulated."""
    train = [
        with_derivative_targets(simulate(trajectory=t, duration_s=20.0, seed=s).dataset)
        for s, t in ((1, "random_waypoints"), (2, "figure8"))
    ]
    held = with_derivative_targets(simulate(trajectory="circle", duration_s=10.0, seed=7).dataset)
    return train, held


SUBPROBLEM_S = [0.0]  # time inside the subproblem solves of the current timed call


def _timed_subproblem(original):  # noqa: ANN001, ANN202 - a bench's wrapper
    def wrapper(self, *args, **kwargs):  # noqa: ANN001, ANN002, ANN003, ANN202
        started = time.perf_counter()
        try:
            return original(self, *args, **kwargs)
        finally:
            SUBPROBLEM_S[0] += time.perf_counter() - started

    return wrapper


_Solver.solve_subproblem = _timed_subproblem(_Solver.solve_subproblem)


def timed(
    model, problems: list[TrackingProblem], batched: bool, solver: str = "qp"
) -> tuple[float, list, float]:
    """Wall time, results and the share of the time spent in the subproblem solves."""
    SUBPROBLEM_S[0] = 0.0
    started = time.perf_counter()
    results = solve_tracking_many(model, problems, batched=batched, solver=solver)
    elapsed = time.perf_counter() - started
    return elapsed, results, SUBPROBLEM_S[0] / elapsed


def main() -> int:
    torch.set_num_threads(1)
    train, held = flights()
    epochs = {"max_epochs": EPOCHS}
    with tempfile.TemporaryDirectory() as tmp:
        report = fit_models(
            train,
            [held],
            "all",
            tmp,
            params={"nn-bansal": epochs, "nn-deep": epochs, "hybrid": epochs},
        )
        models = {name: load_model(s.path) for name, s in report.models.items()}
    print(
        f"SCP windows per second: {WINDOWS} windows of {STEPS} steps spread along a simulated "
        "flight per family, solved in lock step (solve_tracking_many, as sysid validate); "
        "batched model evaluations against window by window (batched=False), in this run; "
        "1 torch/BLAS thread"
    )
    print(
        f"{'family':14s} {'batched win/s':>14s} {'unbatched win/s':>16s} {'ratio':>7s} "
        f"{'converged':>10s} {'same status':>12s} {'max cost diff':>14s} {'in QP':>6s} "
        f"{'SLSQP win/s':>12s} {'in SLSQP':>9s} {'qp/SLSQP':>9s}"
    )
    starts = _window_starts(held.n_samples, STEPS, STEPS, WINDOWS)
    for name, model in models.items():
        problems = [TrackingProblem.from_flight(model, held, int(s), STEPS) for s in starts]
        t_on, on, share_on = timed(model, problems, True)
        t_off, off, _ = timed(model, problems, False)
        t_sl, _, share_sl = timed(model, problems, True, "slsqp")
        n = len(problems)
        same = sum(a.status == b.status for a, b in zip(on, off, strict=True))
        diff = max(abs(a.cost - b.cost) / max(b.cost, 1e-300) for a, b in zip(on, off, strict=True))
        converged = np.mean([r.success for r in on])
        print(
            f"{name:14s} {n / t_on:14.2f} {n / t_off:16.2f} {t_off / t_on:6.2f}x "
            f"{converged:10.2f} {same:>8d}/{n:<3d} {diff:14.1e} {share_on:6.0%} "
            f"{n / t_sl:12.2f} {share_sl:9.0%} {t_sl / t_on:8.2f}x"
        )
    print(
        "(a network's solves agree to rounding until a rounding difference takes a ratio "
        "test at a kink of the ReLU dynamics the other way; the two solves then follow "
        "different paths, to costs a few % apart at most; the other families agree to rounding)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
