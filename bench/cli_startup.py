"""Benchmark: `sysid --help` and a rejected argument as whole processes, against
``python -c "import typer, rich"`` measured in the same run.

Each command is started as a new interpreter `REPEATS` times, interleaved with the reference so
that the machine's other load falls on both alike; the median wall time of each is printed with
its ratio to the reference's median, and the load average before and after. Issue 24 asks for
every ratio within `LIMIT` (it was 8.6x for ``--help``, 4.3-5.5 s to reject a bad argument);
exits 1 when one is above it.

The sysid commands run the console script's own entry point (``sysid.cli:run``) in the
interpreter running this file, with this checkout first on the path. Run as
``python bench/cli_startup.py [--repeats N]``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
REPEATS = 9
LIMIT = 2.5
REFERENCE = ["-c", "import typer, rich"]
# What a user types, after ``sysid``; each ends without loading a model or a dataset.
COMMANDS = {
    "sysid --help": ["--help"],
    "sysid fit --help": ["fit", "--help"],
    "sysid fit --bogus (unknown option)": ["fit", "data", "--bogus"],
    "sysid validate (missing --data)": ["validate", "models", "-o", "m.json"],
    "sysid control --horizon-steps 1 (bad value)": [
        "control",
        "models/greybox",
        "-o",
        "c.json",
        "--horizon-steps",
        "1",
    ],  # fmt: skip
    "sysid batch (missing pipeline)": ["batch"],
}


def wall_time_s(argv: list[str]) -> float:
    """Seconds from start to exit of ``python argv`` (its output discarded)."""
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
    }
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, *argv], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    return time.perf_counter() - start


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=REPEATS)
    args = parser.parse_args()
    entry = ["-c", "import sys; from sysid.cli import run; sys.argv[0] = 'sysid'; run()"]
    wall_time_s(entry + ["--help"])  # warm the file cache and the byte-code
    load_before = os.getloadavg()
    reference: list[float] = []
    times: dict[str, list[float]] = {name: [] for name in COMMANDS}
    for _ in range(args.repeats):
        for name, argv in COMMANDS.items():
            reference.append(wall_time_s(REFERENCE))
            times[name].append(wall_time_s(entry + argv))
    ref_s = statistics.median(reference)
    print(f"python -c 'import typer, rich': median {ref_s * 1e3:.0f} ms of {len(reference)}")
    worst = 0.0
    for name, samples in times.items():
        median_s = statistics.median(samples)
        ratio = median_s / ref_s
        worst = max(worst, ratio)
        print(f"{name:<46} median {median_s * 1e3:5.0f} ms  {ratio:4.2f}x")
    load = ", ".join(f"{a:.2f}/{b:.2f}" for a, b in zip(load_before, os.getloadavg(), strict=True))
    print(f"load average before/after (1/5/15 min): {load}; {os.cpu_count()} cores")
    print(f"worst ratio {worst:.2f}x (limit {LIMIT}x)")
    return 0 if worst <= LIMIT else 1


if __name__ == "__main__":
    sys.exit(main())
