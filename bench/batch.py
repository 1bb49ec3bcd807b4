"""Benchmark: the batch pipeline over eight simulated logs on one local worker, on two, and
on a two-worker Dask cluster.

Eight 45 s flights of the generic_x quadrotor (circle and figure-8 twice each, three plane
sines, random waypoints; seeds 1-8, CSV) are simulated into a temporary folder, then one pipeline
(ingest, linear and greybox fits, per-log validation with rollouts and a few SCP windows, the
report) runs from scratch with ``workers=1``, again, into a fresh output folder, with
``workers=2``, and once more on a Dask cluster of two workers (one thread each) started with
``dask scheduler`` and ``dask worker`` as tests/batch/test_cluster.py starts it (its start-up
is not timed: a cluster is started once for many runs). Prints each wall time, the logs per
minute per worker and its ratio to the one local process measured in the same run, and the load
average before and after (the machine's other jobs share the cores). Exits 1 if the local
speed-up with two workers is below 1.6; the cluster's figures are reported, not judged.

Without dask.distributed the cluster run is left out. Run as ``python bench/batch.py``.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

from sysid.batch import run_pipeline
from sysid.sim.export import SimulateRequest, simulate_log

# The cluster the cluster test starts (dask scheduler + dask worker processes, 127.0.0.1 only).
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "batch"))

FLIGHTS = (
    ("circle", 1),
    ("figure8", 2),
    ("sine_xy", 3),
    ("sine_yz", 4),
    ("sine_xz", 5),
    ("random_waypoints", 6),
    ("circle", 7),
    ("figure8", 8),
)
DURATION_S = 45.0  # long enough that per-log work outweighs pool start-up and the report
TARGET_SPEEDUP = 1.6

PIPELINE = """
[pipeline]
name = "bench-batch"
output = "out-{name}"

[[logs]]
glob = "logs/*.csv"
tag_pattern = "(?P<trajectory>[a-z0-9_]+)_s(?P<seed>[0-9]+)"

[split]
train = ["*_s1", "*_s2", "*_s3", "*_s4", "*_s5", "*_s6"]
val = ["*_s7", "*_s8"]

[models]
families = ["linear", "greybox"]

[validate]
horizon_s = 1.0
integrator = "rk4"
scp_steps = 20
scp_every = 200
"""


def simulate(folder: Path) -> None:
    folder.mkdir(parents=True)
    for trajectory, seed in FLIGHTS:
        out = folder / f"{trajectory}_s{seed}.csv"
        simulate_log(SimulateRequest(out, trajectory, DURATION_S, "generic_x", seed=seed))


def timed_run(folder: Path, name: str, workers: int = 1, scheduler: str | None = None) -> float:
    """Wall time (s) of one run from scratch into ``out-<name>``."""
    path = folder / f"batch-{name}.toml"
    path.write_text(PIPELINE.format(name=name))
    start = time.perf_counter()
    result = run_pipeline(path, workers=workers, scheduler=scheduler)
    seconds = time.perf_counter() - start
    if not result.ok:
        raise SystemExit(f"batch {name} failed: {result.failures}")
    if set(result.status().values()) != {"ran"}:
        raise SystemExit(f"batch {name} reused cached steps")
    return seconds


def cluster_run(folder: Path, workers: int) -> float | None:
    """Wall time (s) on a fresh cluster of `workers` Dask workers; None without distributed."""
    try:
        from cluster_helpers import cli_cluster
    except ImportError:
        return None
    with cli_cluster(folder / "cluster", workers=workers) as cluster:
        return timed_run(folder, "cluster", scheduler=cluster.address)


def per_worker(seconds: float, workers: int) -> float:
    """Logs per minute per worker."""
    return len(FLIGHTS) / (seconds / 60.0) / workers


def main() -> int:
    with tempfile.TemporaryDirectory(prefix="sysid-bench-batch-") as tmp:
        folder = Path(tmp)
        simulate(folder / "logs")
        load_before = os.getloadavg()
        one = timed_run(folder, "local-1", workers=1)
        two = timed_run(folder, "local-2", workers=2)
        cluster = cluster_run(folder, 2)
        load_after = os.getloadavg()
    speedup = one / two
    base = per_worker(one, 1)
    print(f"{len(FLIGHTS)} logs of {DURATION_S:g} s, ingest + linear/greybox + validation + report")
    print(f"load average before: {', '.join(f'{v:.2f}' for v in load_before)}")
    print(f"load average after:  {', '.join(f'{v:.2f}' for v in load_after)}")
    print("run                    wall (s)  logs/min/worker  vs 1 local process")
    rows = [("local, 1 process", one, 1), ("local, 2 processes", two, 2)]
    if cluster is not None:
        rows.append(("dask, 2 workers", cluster, 2))
    for label, seconds, workers in rows:
        rate = per_worker(seconds, workers)
        print(f"{label:20s} {seconds:10.1f} {rate:16.2f} {rate / base:19.2f}x")
    if cluster is None:
        print("dask cluster: skipped (dask.distributed is not installed)")
    print(f"local speed-up with 2 processes: {speedup:.2f}x (target {TARGET_SPEEDUP}x)")
    return 0 if speedup >= TARGET_SPEEDUP else 1


if __name__ == "__main__":
    sys.exit(main())
