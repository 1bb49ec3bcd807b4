"""Benchmark: ``sysid ingest`` of an ArduPilot DataFlash log against pymavlink's own read.

Simulates a 10-minute flight written as DataFlash at the writer's ArduPilot rates (into a
temporary folder), then, in the same run, whole process, alternating, median of several:

- ``sysid ingest LOG -o OUT.parquet --deriv central --keep-ground`` (profile, read, mapping,
  alignment, checks, derivatives, Parquet);
- ``python -c`` importing pymavlink and reading the messages the ``ardupilot`` profile needs
  the fastest plain pymavlink way: ``DFReader_binary`` and a loop of
  ``recv_match(type=[...])`` to the end, touching one field of each message.

Target: ingest at most 2 x pymavlink's time. Exits 1 if it is missed.
Run: ``python bench/ingest_dataflash.py [--minutes M] [--repeats N]``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from sysid.readers.profile import load_profile
from sysid.sim.export import SimulateRequest, simulate_log

TARGET_RATIO = 2.0
REPEATS = 5
MINUTES = 10.0


def process_medians_s(
    commands: list[list[str]], repeats: int, before: Callable[[], None] = lambda: None
) -> list[float]:
    """Median wall time of each command as a fresh process, alternating; `before` runs
    (untimed) before each command, to clear its output. Output is captured, not shown."""
    times: list[list[float]] = [[] for _ in commands]
    for _ in range(repeats):
        for command, samples in zip(commands, times, strict=True):
            before()
            start = time.perf_counter()
            done = subprocess.run(command, capture_output=True, text=True)
            if done.returncode:
                raise RuntimeError(f"{command[:3]} failed:\n{done.stderr}")
            samples.append(time.perf_counter() - start)
    return [statistics.median(samples) for samples in times]


def sysid_command() -> list[str]:
    exe = shutil.which("sysid")
    if exe is None:
        return [sys.executable, "-c", "import sys; from sysid.cli import run; sys.exit(run())"]
    return [exe]


def pymavlink_script(path: Path, types: list[str]) -> str:
    """Read every message of `types` with DFReader_binary + recv_match, as a user would."""
    return (
        "from pymavlink.DFReader import DFReader_binary\n"
        f"log = DFReader_binary({str(path)!r}, zero_time_base=True)\n"
        "n = 0\n"
        "while True:\n"
        f"    m = log.recv_match(type={types!r})\n"
        "    if m is None:\n"
        "        break\n"
        "    m.TimeUS\n"
        "    n += 1\n"
        "print(n)\n"
    )


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=MINUTES, help="simulated flight length")
    parser.add_argument("--repeats", type=int, default=REPEATS, help="runs of each command")
    args = parser.parse_args(argv)
    types = sorted(load_profile("ardupilot").wanted_fields())
    load = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "flight.bin"
        start = time.perf_counter()
        simulate_log(
            SimulateRequest(
                output=log,
                fmt="dataflash",
                duration_s=args.minutes * 60.0,
                trajectory="random_waypoints",
            )  # fmt: skip
        )
        simulate_s = time.perf_counter() - start
        out = Path(tmp) / "out.parquet"
        ingest_cmd = [*sysid_command(), "ingest", str(log), "-o", str(out)]
        ingest_cmd += ["--deriv", "central", "--keep-ground"]
        read_cmd = [sys.executable, "-c", pymavlink_script(log, types)]
        count = subprocess.run(read_cmd, capture_output=True, text=True, check=True).stdout
        ingest_s, pymavlink_s = process_medians_s(
            [ingest_cmd, read_cmd], args.repeats, before=lambda: out.unlink(missing_ok=True)
        )
        size_mb = log.stat().st_size / 1e6
    ratio = ingest_s / pymavlink_s
    print(
        f"log: {args.minutes:g} min simulated DataFlash, {size_mb:.1f} MB, {int(count)} messages "
        f"of {', '.join(types)} (simulated in {simulate_s:.0f} s)\n"
        f"load average at start {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} (1/5/15 min) on "
        f"{os.cpu_count()} cores\n"
        f"whole process (median of {args.repeats}):\n"
        f"  sysid ingest ... --deriv central --keep-ground: {ingest_s:6.2f} s\n"
        f"  pymavlink DFReader_binary + recv_match loop:   {pymavlink_s:6.2f} s\n"
        f"  ratio ingest / pymavlink: {ratio:.2f} (target <= {TARGET_RATIO})"
    )
    if ratio > TARGET_RATIO:
        print(f"FAIL: ingest took {ratio:.2f} x pymavlink's time", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
