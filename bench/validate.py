"""Benchmark: SCP windows per second of every family, batched against window by window.

Every family of ``fit --model all`` is fitted (networks for `EPOCHS` epochs) on two simulated
flights and tracks `WINDOWS` windows of N_H = 50 steps spread along a third, as
``sysid validate`` solves them (`sysid.validate.scp.scp_across_log`, all windows of a model in
lock step): once with the model evaluations batched over the windows (the default: one
``derivative`` call per rollout step for all windows, one call for all defects and one
``jacobians`` call), once with ``batched=False``, the same code answering each window's
requests on its own and its rollouts step by step through ``derivative_one``. Both give the
same solves (checked: converged fraction and cost RMS agree); the table prints the windows per
second of each and their ratio, per family, measured in the same run.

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

from sysid.dataset import DERIVATIVE_COLUMNS, FlightDataset  # noqa: E402
from sysid.fit import fit_models  # noqa: E402
from sysid.models import load_model  # noqa: E402
from sysid.prep.derivatives import differentiate  # noqa: E402
from sysid.sim import simulate  # noqa: E402
from sysid.validate.scp import scp_across_log  # noqa: E402

STEPS = 50
WINDOWS = 6
EPOCHS = 40


def with_derivatives(ds: FlightDataset) -> FlightDataset:
    """`ds` plus ``d_<state>`` targets by the default ``rts`` smoother, as ingest adds them."""
    frame = ds.frame.copy()
    result = differentiate(ds.states(), ds.dt_s, "rts")
    for i, name in enumerate(DERIVATIVE_COLUMNS):
        frame[name] = result.derivative[:, i]
    return FlightDataset(frame, {**ds.meta, "derivative": dict(result.settings)})


def flights() -> tuple[list[FlightDataset], FlightDataset]:
    """Two training flights and a held-out one, simulated."""
    train = [
        with_derivatives(simulate(trajectory=t, duration_s=20.0, seed=s).dataset)
        for s, t in ((1, "random_waypoints"), (2, "figure8"))
    ]
    held = with_derivatives(simulate(trajectory="circle", duration_s=10.0, seed=7).dataset)
    return train, held


def timed(model, held: FlightDataset, batched: bool) -> tuple[float, dict]:
    started = time.perf_counter()
    summary = scp_across_log(
        model, [held], steps=STEPS, every=STEPS, max_windows=WINDOWS, batched=batched
    )
    return time.perf_counter() - started, summary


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
        f"SCP windows per second: {WINDOWS} windows of {STEPS} steps of a simulated flight per "
        f"family, in lock step; batched model evaluations against window by window "
        f"(batched=False), in this run; 1 torch/BLAS thread"
    )
    header = f"{'family':14s} {'batched win/s':>14s} {'unbatched win/s':>16s} {'ratio':>7s}"
    print(header + f" {'converged':>10s}  same results")
    ok = True
    for name, model in models.items():
        t_on, on = timed(model, held, True)
        t_off, off = timed(model, held, False)
        same = on["converged_frac"] == off["converged_frac"] and np.isclose(
            on["pos_rmse_m"], off["pos_rmse_m"], rtol=1e-4
        )
        ok &= bool(same)
        n = on["windows"]
        print(
            f"{name:14s} {n / t_on:14.2f} {n / t_off:16.2f} {t_off / t_on:6.2f}x "
            f"{on['converged_frac']:10.2f}  {'yes' if same else 'NO'}"
        )
    if not ok:
        print("batched and unbatched solves differ")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
