"""Benchmark: the batch pipeline over eight simulated logs with one local worker and with two.

Eight 20 s flights of the generic_x quadrotor (circle and figure-8 twice each, three plane
sines, random waypoints; seeds 1-8, CSV) are simulated into a temporary folder, then one pipeline
(ingest, linear and greybox fits, per-log validation with rollouts and a few SCP windows, the
report) runs from scratch with ``workers=1`` and again, into a fresh output folder, with
``workers=2``. Prints both wall times, the speed-up and the load average before and after (the
machine's other jobs share the cores), and exits 1 if the speed-up is below 1.6.

Run as ``python bench/batch.py``.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

from sysid.batch import run_pipeline
from sysid.sim.export import SimulateRequest, simulate_log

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
output = "out-{workers}"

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


def timed_run(folder: Path, workers: int) -> float:
    path = folder / f"batch-{workers}.toml"
    path.write_text(PIPELINE.format(workers=workers))
    start = time.perf_counter()
    result = run_pipeline(path, workers=workers)
    seconds = time.perf_counter() - start
    if not result.ok:
        raise SystemExit(f"batch with {workers} worker(s) failed: {result.failures}")
    if set(result.status().values()) != {"ran"}:
        raise SystemExit(f"batch with {workers} worker(s) reused cached steps")
    return seconds


def main() -> int:
    with tempfile.TemporaryDirectory(prefix="sysid-bench-batch-") as tmp:
        folder = Path(tmp)
        simulate(folder / "logs")
        load_before = os.getloadavg()
        one = timed_run(folder, 1)
        two = timed_run(folder, 2)
        load_after = os.getloadavg()
    speedup = one / two
    print(f"{len(FLIGHTS)} logs of {DURATION_S:g} s, ingest + linear/greybox + validation + report")
    print(f"load average before: {', '.join(f'{v:.2f}' for v in load_before)}")
    print(f"load average after:  {', '.join(f'{v:.2f}' for v in load_after)}")
    print(f"1 worker:  {one:6.1f} s")
    print(f"2 workers: {two:6.1f} s")
    print(f"speed-up:  {speedup:6.2f}x (target {TARGET_SPEEDUP}x)")
    return 0 if speedup >= TARGET_SPEEDUP else 1


if __name__ == "__main__":
    sys.exit(main())
