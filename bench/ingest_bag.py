"""Benchmark: ``ingest_log`` of mavros bags against AnyReader deserializing every message.

The 10-minute synthetic flight of ``bench/bag_read.py`` (wrench controls and motor columns, so
that both ``target_actuator_control`` and ``rc/out`` are written) becomes a ROS1 bag and a ROS2
MCAP with mavros topics at pose 100 Hz, velocity 100 Hz, imu 250 Hz, actuator control 250 Hz
and rc/out 100 Hz (~480,000 messages). For each format, in the same run:

- inside Python after imports, median of 3 each, alternating (one untimed run of each first):
  ``ingest_log(path, IngestOptions(deriv="central", keep_ground=True))`` (what
  ``sysid ingest BAG -o OUT --deriv central --keep-ground`` calls) against ``bag_read.py``'s
  baseline: rosbags' ``AnyReader``, every message of those topics deserialized into Python
  lists, one pandas DataFrame per topic; target: ingest at least 3 x faster;
- peak memory of the ingest call above what the process held before it: tracemalloc's peak
  (numpy buffers included; the memory-mapped bag is page cache and not counted), the target
  being at most 2 x bag size + the ingested datasets' size. Beside it, for information, the
  peak RSS of a fresh process above its RSS after imports (``resource.getrusage``), which
  does count the bag pages the reader touches;
- whole process, median of 3: ``sysid ingest`` writing Parquet against ``python -c`` running
  the baseline (it imports rosbags and pandas only).

Exits 1 if a target is missed. Run: ``python bench/ingest_bag.py [--minutes M]``.
"""

from __future__ import annotations

import argparse
import gc
import inspect
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bag_read  # noqa: E402 - the sibling benchmark, for its flight and baseline
from bag_read import RATES_HZ, WANTED, baseline_read, synthetic_flight  # noqa: E402

from sysid.ingest import IngestOptions, ingest_log  # noqa: E402
from sysid.sim.bag_writer import write_bag  # noqa: E402

REPEATS = 3
PROCESS_REPEATS = 3
TARGET_SPEEDUP = 3.0
OPTIONS = IngestOptions(deriv="central", keep_ground=True)

# A fresh process: RSS after the imports, then the peak RSS over the call (bytes).
RSS_CHILD = """
import resource, sys
{imports}
with open("/proc/self/statm") as f:
    after_imports = int(f.read().split()[1]) * resource.getpagesize()
{call}
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
print(after_imports, peak)
"""
INGEST_IMPORTS = "from sysid.ingest import IngestOptions, ingest_log"
INGEST_CALL = 'ingest_log(sys.argv[1], IngestOptions(deriv="central", keep_ground=True))'


BASELINE_IMPORTS = """
from collections.abc import Callable
from pathlib import Path
import pandas as pd
from rosbags.highlevel import AnyReader
"""


def baseline_definitions() -> str:
    """``bag_read.baseline_read`` and what it needs, as standalone source after
    `BASELINE_IMPORTS` (rosbags and pandas only)."""
    return "\n".join(
        [
            f"WANTED = {WANTED!r}",
            inspect.getsource(bag_read._getter),
            inspect.getsource(baseline_read),
        ]
    )


def medians_s(runs: list[Callable[[], object]], repeats: int) -> list[float]:
    """Median time of each run; the runs alternate so that machine load hits them alike."""
    times: list[list[float]] = [[] for _ in runs]
    for _ in range(repeats):
        for run, samples in zip(runs, times, strict=True):
            gc.collect()
            start = time.perf_counter()
            run()
            samples.append(time.perf_counter() - start)
    return [statistics.median(samples) for samples in times]


def _run(command: list[str]) -> str:
    done = subprocess.run(command, capture_output=True, text=True)
    if done.returncode:
        raise RuntimeError(f"{' '.join(command[:3])} ... failed:\n{done.stderr}")
    return done.stdout


def process_medians_s(
    commands: list[list[str]], repeats: int, before: Callable[[], None]
) -> list[float]:
    """Median wall time of each command as a fresh process, alternating; `before` runs
    (untimed) before each command, to clear its output."""
    times: list[list[float]] = [[] for _ in commands]
    for _ in range(repeats):
        for command, samples in zip(commands, times, strict=True):
            before()
            start = time.perf_counter()
            _run(command)
            samples.append(time.perf_counter() - start)
    return [statistics.median(samples) for samples in times]


def traced_peak_bytes(path: Path) -> int:
    """tracemalloc's peak over one ingest call, above what was allocated before it."""
    gc.collect()
    tracemalloc.start()
    result = ingest_log(path, OPTIONS)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    del result
    return peak


def rss_increase_bytes(imports: str, call: str, path: Path) -> int:
    """Peak RSS of a fresh process running `call` above its RSS after `imports`."""
    code = RSS_CHILD.format(imports=imports, call=call)
    after_imports, peak = map(int, _run([sys.executable, "-c", code, str(path)]).split())
    return peak - after_imports


def sysid_command() -> list[str]:
    exe = shutil.which("sysid")
    if exe is None:
        return [sys.executable, "-c", "import sys; from sysid.cli import run; sys.exit(run())"]
    return [exe]


def bench_format(fmt: str, path: Path, tmp: Path) -> tuple[list[str], bool]:
    """Every figure of one bag, as report lines, and whether the targets are met."""
    size = sum(f.stat().st_size for f in ([path] if path.is_file() else path.iterdir()))
    result = ingest_log(path, OPTIONS)  # untimed first runs: page cache, lazy imports
    frames = baseline_read(path)
    n_messages = sum(len(frame) for frame in frames.values())
    del frames
    dataset_bytes = sum(int(ds.frame.memory_usage(deep=True).sum()) for ds in result.datasets)
    samples = sum(len(ds.frame) for ds in result.datasets)
    read = {s["stream"]: s["count"] for s in result.summary.streams}  # a topic feeds >= 1 group
    extra = ", ".join(sorted(set(read) - set(WANTED))) or "none"
    unread = ", ".join(sorted(set(WANTED) - set(read))) or "none"
    ingest_s, base_s = medians_s(
        [lambda: ingest_log(path, OPTIONS), lambda: baseline_read(path)], REPEATS
    )
    speedup = base_s / ingest_s
    traced = traced_peak_bytes(path)
    limit = 2 * size + dataset_bytes
    rss_ingest = rss_increase_bytes(INGEST_IMPORTS, INGEST_CALL, path)
    base_call = baseline_definitions() + "\nbaseline_read(Path(sys.argv[1]))"
    rss_base = rss_increase_bytes(BASELINE_IMPORTS, base_call, path)

    out = tmp / f"out_{fmt}"
    ingest_cmd = [*sysid_command(), "ingest", str(path), "-o", str(out)]
    ingest_cmd += ["--deriv", "central", "--keep-ground"]
    base_code = BASELINE_IMPORTS + baseline_definitions() + f"\nbaseline_read(Path({str(path)!r}))"
    cli_s, cli_base_s = process_medians_s(
        [ingest_cmd, [sys.executable, "-c", base_code]],
        PROCESS_REPEATS,
        before=lambda: shutil.rmtree(out, ignore_errors=True),
    )
    ok = speedup >= TARGET_SPEEDUP and traced <= limit
    lines = [
        f"{fmt}: {n_messages:,} messages, bag {size / 1e6:.1f} MB; ingest: profile "
        f"{result.summary.profile}, controls {result.summary.controls['kind']}, "
        f"{len(result.datasets)} segment(s), {samples:,} samples at "
        f"{result.summary.rate_hz:g} Hz, {dataset_bytes / 1e6:.1f} MB; it reads "
        f"{sum(read.values()):,} messages of {len(read)} topics (beyond the baseline's: {extra}; "
        f"of the baseline's not read: {unread})",
        f"  ingest_log (central, keep_ground): {ingest_s:7.3f} s {n_messages / ingest_s:11,.0f} "
        f"msg/s (median of {REPEATS})",
        f"  baseline AnyReader + DataFrames:   {base_s:7.3f} s {n_messages / base_s:11,.0f} msg/s",
        f"  speed-up {speedup:.1f}x (target >= {TARGET_SPEEDUP:g}x)",
        f"  ingest peak, tracemalloc: {traced / 1e6:7.1f} MB (limit 2 x bag + dataset = "
        f"{limit / 1e6:.1f} MB)",
        f"  peak RSS above post-import RSS, fresh process: ingest {rss_ingest / 1e6:.1f} MB, "
        f"baseline {rss_base / 1e6:.1f} MB",
        f"  whole process (median of {PROCESS_REPEATS}): sysid ingest {cli_s:.2f} s, "
        f"python -c baseline {cli_base_s:.2f} s, speed-up {cli_base_s / cli_s:.1f}x",
    ]
    return lines, ok


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    args = parser.parse_args()
    load = os.getloadavg()
    ds = synthetic_flight(args.minutes)
    all_ok = True
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        bags = {
            "bag1": write_bag(ds, tmp / "flight.bag", fmt="bag1", rates_hz=RATES_HZ),
            "mcap": write_bag(ds, tmp / "flight_mcap", fmt="mcap", rates_hz=RATES_HZ),
        }
        del ds
        print(
            f"load average at start {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} "
            f"(1/5/15 min) on {os.cpu_count()} cores; OPENBLAS_NUM_THREADS="
            f"{os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}; {args.minutes:g} min flight"
        )
        for fmt, path in bags.items():
            lines, ok = bench_format(fmt, path, tmp)
            print("\n".join(lines), flush=True)
            all_ok &= ok
    load = os.getloadavg()
    print(f"load average at end {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f}")
    if not all_ok:
        print("FAIL: a target was missed (see above)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
