"""Benchmark: fit every model family on 30 minutes of simulated flight, and the networks'
training throughput against a plain PyTorch loop.

Data: six 5-minute flights at 100 Hz from `sysid.sim.simulate` (trajectories `FLIGHTS`, fixed
seeds), with Savitzky-Golay derivative targets added as ingest adds them; the ``figure8`` flight
is held out for validation. The flights are cached as Parquet in a temporary folder, keyed by a
hash of the simulator's source, since simulating takes 10-15 s per flight (the generation time
is printed, and not counted in any fit time).

1. Fit time: every family of `sysid.models.ALL_MODELS` through `sysid.fit.fit_models`, the
   networks with ``n_threads=2`` (the target run) and again with ``n_threads=1``; each family's
   wall time (fit, save and scoring), its own ``fit_time_s_``, and its one-step ``accel`` RMSE
   on the validation flight. Target: under `FIT_BUDGET_S` in total with two threads.
2. Throughput: each network family is fitted for `THROUGHPUT_EPOCHS` epochs with early
   stopping disabled (``patience`` above ``max_epochs``). `sysid.models.nn.train_network` is
   wrapped, for this run only, to record the arrays and settings it is given and to time it.
   A plain PyTorch loop then trains the same network (`GroupMLP` of the same architecture,
   same seeded initial weights) on the same normalised arrays, prepared as tensors outside the
   timed region: shuffled minibatches of the same size, Adam with the same step, MSE, the same
   number of epochs and threads. Samples/s = training rows x epochs / time. Target: sysid at
   least `THROUGHPUT_RATIO_MIN` of the plain loop's samples/s for every network family.
   When the target is missed, the sysid training call is profiled (cProfile, and the torch
   profiler's operator table) and the top entries are printed.

Run as ``python bench/fit.py`` (``--no-single-thread`` skips the one-thread fits). Exits 1 if a
target is missed.
"""

from __future__ import annotations

import argparse
import cProfile
import hashlib
import io
import math
import os
import pstats
import sys
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

import sysid.models.nn as nn_module
import sysid.sim
from sysid.dataset import DERIVATIVE_COLUMNS, STATE_COLUMNS, FlightDataset
from sysid.fit import fit_models
from sysid.models import ALL_MODELS
from sysid.models.training import TrainConfig
from sysid.prep.derivatives import differentiate
from sysid.sim import simulate

FLIGHTS = (
    ("circle", 0),
    ("figure8", 1),
    ("sine_xy", 2),
    ("sine_yz", 3),
    ("sine_xz", 4),
    ("random_waypoints", 5),
)
VAL_TRAJECTORY = "figure8"
DURATION_S = 300.0
RATE_HZ = 100.0
DERIV_METHOD = "savgol"
N_THREADS = 2
FIT_BUDGET_S = 120.0
# Network families that train with their own loop (nn-adaptive fits its per-condition heads
# inside each step): no plain loop trains the same thing, so their throughput is not compared.
OWN_TRAINING_LOOP = ("nn-adaptive",)
THROUGHPUT_EPOCHS = 5
THROUGHPUT_REPEATS = 3
PROFILE_EPOCHS = 2
THROUGHPUT_RATIO_MIN = 0.9
CACHE_DIR = Path(tempfile.gettempdir()) / "sysid-bench-fit"


# -- data -----------------------------------------------------------------------------------


def sim_source_hash() -> str:
    """SHA-256 (first 12 hex digits) of the simulator's source, so a changed simulator
    invalidates the cache."""
    digest = hashlib.sha256()
    for path in sorted(Path(sysid.sim.__file__).parent.rglob("*.py")):
        digest.update(path.read_bytes())
    return digest.hexdigest()[:12]


def with_derivatives(ds: FlightDataset) -> FlightDataset:
    """`ds` plus ``d_<state>`` targets by `DERIV_METHOD`, as ingest's ``_finish_frame`` adds
    them (rows with a non-finite derivative dropped, settings in ``meta.derivative``)."""
    frame = ds.frame.copy()
    t_s = frame["t"].to_numpy(dtype=float)
    dt_s = float((t_s[-1] - t_s[0]) / (len(t_s) - 1))
    result = differentiate(frame[list(STATE_COLUMNS)].to_numpy(dtype=float), dt_s, DERIV_METHOD)
    for i, name in enumerate(DERIVATIVE_COLUMNS):
        frame[name] = result.derivative[:, i]
    frame = frame.loc[np.isfinite(result.derivative).all(axis=1)].reset_index(drop=True)
    return FlightDataset(frame, ds.meta.replace(derivative=dict(result.settings)))


def make_flight(trajectory: str, seed: int, path: Path) -> float:
    """Simulate one flight, add its targets and write it to `path`; returns seconds taken."""
    started = time.perf_counter()
    ds = simulate(trajectory=trajectory, duration_s=DURATION_S, rate_hz=RATE_HZ, seed=seed).dataset
    with_derivatives(ds).write_parquet(path)
    return time.perf_counter() - started


def load_flights(cache_dir: Path) -> tuple[list[FlightDataset], float, int]:
    """The `FLIGHTS` datasets, simulating (two processes) those not cached yet.

    Returns the datasets, the wall time of simulating the missing ones (s), and how many were
    simulated.
    """
    folder = cache_dir / f"sim-{sim_source_hash()}-{DURATION_S:g}s-{RATE_HZ:g}hz-{DERIV_METHOD}"
    paths = [folder / f"{traj}-{seed}.parquet" for traj, seed in FLIGHTS]
    missing = [(traj, seed, p) for (traj, seed), p in zip(FLIGHTS, paths, strict=True)]
    missing = [m for m in missing if not m[2].exists()]
    started = time.perf_counter()
    if missing:
        with ProcessPoolExecutor(max_workers=N_THREADS) as pool:
            list(pool.map(make_flight, *zip(*missing, strict=True)))
    generation_s = time.perf_counter() - started
    return [FlightDataset.read_parquet(p) for p in paths], generation_s, len(missing)


# -- fitting --------------------------------------------------------------------------------


def is_network(family: str) -> bool:
    return "n_threads" in ALL_MODELS[family]().get_params()


@dataclass(frozen=True)
class FitTiming:
    family: str
    n_threads: int | None
    wall_s: float
    fit_s: float | None
    accel_rmse: float
    epochs: int | None
    stopped: str


def fit_family(
    family: str,
    train: list[FlightDataset],
    val: list[FlightDataset],
    out_dir: Path,
    params: dict[str, Any],
) -> tuple[FitTiming, Any]:
    """Fit one family through `fit_models`; returns its timing and the fitted model."""
    started = time.perf_counter()
    report = fit_models(train, val, model=family, out_dir=out_dir, params={family: params})
    wall_s = time.perf_counter() - started
    summary = report.models[family]
    model = ALL_MODELS[family].load(summary.path)
    curve = getattr(model, "training_curve_", None) or {}
    epochs = len(curve["epoch"]) if curve else None
    timing = FitTiming(
        family,
        params.get("n_threads"),
        wall_s,
        summary.fit_time_s,
        summary.rmse["accel"],
        epochs,
        str(curve.get("stopped", "")),
    )
    return timing, model


# -- training throughput --------------------------------------------------------------------


@dataclass
class TrainCall:
    """What `train_network` was given in one fit, and how long it took (s)."""

    build: Callable[[], torch.nn.Module]
    x: np.ndarray
    y: np.ndarray
    x_val: np.ndarray
    y_val: np.ndarray
    config: TrainConfig
    seconds: float = math.nan
    epochs: int = 0


def recorded_fit(
    family: str, train: list[FlightDataset], val: list[FlightDataset], params: dict[str, Any]
) -> tuple[TrainCall | None, float]:
    """Fit `family` with `train_network` wrapped to record and time its call.

    Returns the recorded call (None for a family with its own training loop) and the
    model's ``fit_time_s_``.
    """
    calls: list[TrainCall] = []
    original = nn_module.train_network

    def recording(build, x, y, xv, yv, config):
        call = TrainCall(build, x, y, xv, yv, config)
        started = time.perf_counter()
        net, curve = original(build, x, y, xv, yv, config)
        call.seconds = time.perf_counter() - started
        call.epochs = len(curve.epoch)
        calls.append(call)
        return net, curve

    nn_module.train_network = recording
    try:
        model = ALL_MODELS[family](**params).fit(train, val=val)
    finally:
        nn_module.train_network = original
    if family in OWN_TRAINING_LOOP and not calls:
        return None, float(model.fit_time_s_)
    if len(calls) != 1:
        raise RuntimeError(f"{family}: expected one train_network call, saw {len(calls)}")
    return calls[0], float(model.fit_time_s_)


def plain_loop(call: TrainCall, epochs: int, n_threads: int) -> float:
    """Train the recorded network with a plain PyTorch loop; returns seconds of training."""
    config = call.config
    previous = torch.get_num_threads()
    torch.set_num_threads(n_threads)
    try:
        torch.manual_seed(config.seed)
        net = call.build().float()
        xt = torch.as_tensor(call.x, dtype=torch.float32)
        yt = torch.as_tensor(call.y, dtype=torch.float32)
        optimiser = torch.optim.Adam(
            net.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay
        )
        generator = torch.Generator().manual_seed(config.seed)
        n = len(xt)
        batch = n if config.batch_size is None else min(int(config.batch_size), n)
        loss_fn = torch.nn.MSELoss()
        net.train()
        started = time.perf_counter()
        for _ in range(epochs):
            order = torch.randperm(n, generator=generator)
            for start in range(0, n, batch):
                idx = order[start : start + batch]
                optimiser.zero_grad(set_to_none=True)
                loss = loss_fn(net(xt[idx]), yt[idx])
                loss.backward()
                optimiser.step()
        return time.perf_counter() - started
    finally:
        torch.set_num_threads(previous)


def sysid_loop(call: TrainCall, epochs: int, n_threads: int) -> float:
    """sysid's `train_network` on the recorded arrays, `epochs` epochs without early
    stopping; returns seconds."""
    config = TrainConfig(
        **{
            **call.config.__dict__,
            "max_epochs": epochs,
            "patience": epochs + 1,
            "n_threads": n_threads,
        }
    )
    started = time.perf_counter()
    _, curve = nn_module.train_network(call.build, call.x, call.y, call.x_val, call.y_val, config)
    seconds = time.perf_counter() - started
    if len(curve.epoch) != epochs:
        raise RuntimeError(f"train_network ran {len(curve.epoch)} epochs, not {epochs}")
    return seconds


def op_table(run: Callable[[], float]) -> dict[str, tuple[float, int]]:
    """Self CPU time (ms) and call count per torch operator while `run` runs."""
    with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU]) as prof:
        run()
    return {e.key: (e.self_cpu_time_total / 1e3, e.count) for e in prof.key_averages()}


def profile_training(call: TrainCall, epochs: int, n_threads: int) -> str:
    """Where sysid's `train_network` spends its time: the torch operators beside the plain
    loop's (same epochs), then cProfile's top Python-level entries."""
    sysid_ops = op_table(lambda: sysid_loop(call, epochs, n_threads))
    plain_ops = op_table(lambda: plain_loop(call, epochs, n_threads))
    lines = [
        f"torch profiler, {epochs} epochs, self CPU ms (calls): sysid vs plain, by difference",
        f"{'operator':<48} {'sysid ms':>9} {'calls':>7} {'plain ms':>9} {'calls':>7}",
    ]
    keys = sorted(
        set(sysid_ops) | set(plain_ops),
        key=lambda k: -(sysid_ops.get(k, (0.0, 0))[0] - plain_ops.get(k, (0.0, 0))[0]),
    )
    for key in keys[:12]:
        s_ms, s_n = sysid_ops.get(key, (0.0, 0))
        p_ms, p_n = plain_ops.get(key, (0.0, 0))
        lines.append(f"{key[:48]:<48} {s_ms:>9.1f} {s_n:>7} {p_ms:>9.1f} {p_n:>7}")
    total_s = sum(v[0] for v in sysid_ops.values())
    total_p = sum(v[0] for v in plain_ops.values())
    lines.append(f"{'total':<48} {total_s:>9.1f} {'':>7} {total_p:>9.1f}")
    profiler = cProfile.Profile()
    profiler.enable()
    sysid_loop(call, epochs, n_threads)
    profiler.disable()
    text = io.StringIO()
    pstats.Stats(profiler, stream=text).sort_stats("tottime").print_stats(12)
    lines.append("cProfile of sysid's train_network (tottime):")
    lines.append(text.getvalue().strip())
    return "\n".join(lines)


# -- report ---------------------------------------------------------------------------------


def fmt_s(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-single-thread", action="store_true", help="skip n_threads=1 fits")
    parser.add_argument("--epochs", type=int, default=THROUGHPUT_EPOCHS)
    args = parser.parse_args(argv)
    failures: list[str] = []

    flights, generation_s, n_made = load_flights(CACHE_DIR)
    train = [ds for ds in flights if ds.meta.sim["trajectory"] != VAL_TRAJECTORY]
    val = [ds for ds in flights if ds.meta.sim["trajectory"] == VAL_TRAJECTORY]
    n_rows = sum(ds.n_samples for ds in flights)
    print(
        f"data: {len(flights)} flights x {DURATION_S:g} s at {RATE_HZ:g} Hz = {n_rows} rows "
        f"({n_rows / RATE_HZ / 60:.1f} min), derivatives {DERIV_METHOD}; "
        f"train {len(train)} flights, val {VAL_TRAJECTORY}"
    )
    print(
        f"data generation: {generation_s:.1f} s wall for {n_made} simulated flight(s) "
        f"in {N_THREADS} processes ({len(flights) - n_made} read from {CACHE_DIR}); "
        "not counted in fit times"
    )
    print(f"torch {torch.__version__}, {os.cpu_count()} CPUs, load {os.getloadavg()}")

    with tempfile.TemporaryDirectory(prefix="sysid-bench-fit-") as tmp:
        out = Path(tmp)

        # 1. fit time per family
        thread_runs = [N_THREADS] if args.no_single_thread else [N_THREADS, 1]
        timings: list[FitTiming] = []
        for family in ALL_MODELS:
            network = is_network(family)
            for n_threads in thread_runs if network else [None]:
                params = {"n_threads": n_threads} if network else {}
                tag = f"{family}-t{n_threads}" if network else family
                timing, _ = fit_family(family, train, val, out / tag, params)
                timings.append(timing)
                print(f"  fitted {tag}: {timing.wall_s:.2f} s", flush=True)
        print()
        print(f"fit ({len(train)} training flights; accel RMSE one step ahead on {VAL_TRAJECTORY})")
        print(
            f"{'family':<10} {'threads':>7} {'wall s':>8} {'fit_time_s':>10} {'epochs':>6} "
            f"{'accel RMSE m/s2':>15}  stopped"
        )
        for t in timings:
            print(
                f"{t.family:<10} {t.n_threads or '-':>7} {t.wall_s:>8.2f} {fmt_s(t.fit_s):>10} "
                f"{t.epochs or '-':>6} {t.accel_rmse:>15.4f}  {t.stopped}"
            )
        target_runs = [t for t in timings if t.n_threads in (None, N_THREADS)]
        total_s = sum(t.wall_s for t in target_runs)
        verdict = "ok" if total_s < FIT_BUDGET_S else "MISSED"
        print(
            f"total ({N_THREADS} threads for the networks): {total_s:.2f} s wall, "
            f"target < {FIT_BUDGET_S:g} s: {verdict}"
        )
        if total_s >= FIT_BUDGET_S:
            failures.append(f"fitting every family took {total_s:.1f} s >= {FIT_BUDGET_S:g} s")
        if len(thread_runs) > 1:
            single = sum(t.wall_s for t in timings if t.n_threads in (None, 1))
            print(f"total (1 thread for the networks): {single:.2f} s wall")

        # 2. training throughput against a plain loop
        print()
        print(
            f"training throughput: {args.epochs} epochs, early stopping disabled, "
            f"{N_THREADS} threads (samples/s = training rows x epochs / time)"
        )
        rows: list[tuple[str, TrainCall, float, float, int, float, float]] = []
        profiles: list[tuple[str, str]] = []
        for family in [f for f in ALL_MODELS if is_network(f)]:
            params = {
                "n_threads": N_THREADS,
                "max_epochs": args.epochs,
                "patience": args.epochs + 1,
            }
            call, fit_s = recorded_fit(family, train, val, params)
            if call is None:
                print(f"  {family}: its own training loop, not compared ({fit_s:.2f} s)")
                continue
            if call.epochs != args.epochs:
                failures.append(f"{family}: trained {call.epochs} epochs, not {args.epochs}")
            # Alternate the two loops and keep each one's best, so a burst of load from
            # other processes does not land on one side only.
            sysid_times = [call.seconds]
            plain_times = []
            for k in range(THROUGHPUT_REPEATS):
                plain_times.append(plain_loop(call, call.epochs, N_THREADS))
                if k + 1 < THROUGHPUT_REPEATS:
                    sysid_times.append(sysid_loop(call, call.epochs, N_THREADS))
            sysid_s, plain_s = min(sysid_times), min(plain_times)
            samples = len(call.x) * call.epochs
            ratio = plain_s / sysid_s
            rows.append((family, call, sysid_s, plain_s, samples, ratio, fit_s))
            print(
                f"  {family}: sysid {', '.join(f'{t:.2f}' for t in sysid_times)} s; "
                f"plain {', '.join(f'{t:.2f}' for t in plain_times)} s; "
                f"load {os.getloadavg()[0]:.2f}",
                flush=True,
            )
            if ratio < THROUGHPUT_RATIO_MIN:
                failures.append(
                    f"{family}: sysid trains at {ratio:.2f}x the plain loop's samples/s "
                    f"(target >= {THROUGHPUT_RATIO_MIN:g})"
                )
                profiles.append((family, profile_training(call, PROFILE_EPOCHS, N_THREADS)))
        print(
            f"{'family':<10} {'rows':>7} {'batch':>5} {'sysid s':>8} {'plain s':>8} "
            f"{'sysid samp/s':>12} {'plain samp/s':>12} {'ratio':>6} {'fit_time_s':>10}"
        )
        for family, call, sysid_s, plain_s, samples, ratio, fit_s in rows:
            verdict = "ok" if ratio >= THROUGHPUT_RATIO_MIN else "MISSED"
            print(
                f"{family:<10} {len(call.x):>7} {call.config.batch_size or 'full':>5} "
                f"{sysid_s:>8.2f} {plain_s:>8.2f} {samples / sysid_s:>12.0f} "
                f"{samples / plain_s:>12.0f} {ratio:>6.2f} {fit_s:>10.2f}  {verdict}"
            )
        for family, text in profiles:
            print()
            print(f"profile of {family}:")
            print(text)

    print(f"load after: {os.getloadavg()}")
    for failure in failures:
        print(f"FAIL: {failure}", file=sys.stderr)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
