"""Benchmark: ``ingest_log`` of a PX4 ULog against pyulog's own filtered parse.

On ``../shared/data/px4/sample.ulg`` (4 MB, 68 s of bench hardware), in the same run:

- inside Python after imports, median of 5 each, alternating (one warm-up each first):
  ``ingest_log(path, IngestOptions(deriv="central", keep_ground=True))`` (what
  ``sysid ingest LOG -o OUT --deriv central --keep-ground`` calls: profile detection, read,
  mapping, alignment, checks, derivatives) against
  ``pyulog.core.ULog(path, message_name_filter_list=<the px4_ulog profile's messages>)``;
  target: ingest at most 1.5 x pyulog's time;
- whole process, median of 3: ``sysid ingest`` writing Parquet against ``python -c`` importing
  pyulog and parsing the same messages;
- ``differentiate(values, 0.01, "rts")`` on 10 minutes at 100 Hz of the 12 state channels
  (synthetic, seeded: the simulator takes ~35 s for this span) against filterpy's
  ``rts_reference`` of the same data with the same noise levels (once: it takes tens of s).

Exits 1 if the ingest target is missed; skips (exit 0) if the log is absent.
Run: ``python bench/ingest_ulog.py [LOG] [--no-rts]``.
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

import numpy as np
from pyulog.core import ULog

from sysid.dataset import STATE_COLUMNS
from sysid.ingest import IngestOptions, ingest_log
from sysid.prep.derivatives import differentiate, rts_reference
from sysid.readers.profile import load_profile

DEFAULT_LOG = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "px4" / "sample.ulg"
REPEATS = 5
PROCESS_REPEATS = 3
TARGET_RATIO = 1.5
RTS_RATE_HZ = 100.0
RTS_DURATION_S = 600.0
RTS_REPEATS = 5


def medians_s(runs: list[Callable[[], object]], repeats: int) -> list[float]:
    """Median time of each run; the runs alternate so that machine load hits them alike."""
    for run in runs:
        run()  # warm-up: page cache and lazy imports
    times: list[list[float]] = [[] for _ in runs]
    for _ in range(repeats):
        for run, samples in zip(runs, times, strict=True):
            start = time.perf_counter()
            run()
            samples.append(time.perf_counter() - start)
    return [statistics.median(samples) for samples in times]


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


def state_channels(rng: np.random.Generator) -> np.ndarray:
    """``(60000, 12)`` states: sums of random sines (0.05-2 Hz) plus white noise.

    Amplitudes follow the columns (m, m/s, rad, rad/s); noise of 1-20 mm or mrad.
    """
    n = int(RTS_DURATION_S * RTS_RATE_HZ)
    t_s = np.arange(n)[:, None] / RTS_RATE_HZ
    scale = np.repeat([3.0, 1.5, 0.3, 0.8], 3)  # x, v, attitude, body rates
    values = np.zeros((n, len(STATE_COLUMNS)))
    for _ in range(3):
        freq_hz = rng.uniform(0.05, 2.0, len(STATE_COLUMNS))
        phase = rng.uniform(0.0, 2.0 * np.pi, len(STATE_COLUMNS))
        values += scale * rng.uniform(0.2, 1.0) * np.sin(2.0 * np.pi * freq_hz * t_s + phase)
    noise_std = 10.0 ** rng.uniform(-3.0, np.log10(0.02), len(STATE_COLUMNS))
    return values + noise_std * rng.standard_normal(values.shape)


def bench_rts() -> None:
    values = state_channels(np.random.default_rng(20240601))
    dt_s = 1.0 / RTS_RATE_HZ
    times = []
    for _ in range(RTS_REPEATS):
        start = time.perf_counter()
        result = differentiate(values, dt_s, "rts")
        times.append(time.perf_counter() - start)
    rts_s = statistics.median(times)
    start = time.perf_counter()
    reference = rts_reference(
        values, dt_s, result.settings["measurement_std"], result.settings["jerk_psd"]
    )
    reference_s = time.perf_counter() - start
    after = values.shape[0] // 20
    difference = np.max(np.abs(result.derivative[after:] - reference[after:, :, 1]))
    print(f"rts, {values.shape[0]} samples x {values.shape[1]} state channels at 100 Hz:")
    print(f"  differentiate(..., 'rts'): {rts_s:8.3f} s (median of {RTS_REPEATS})")
    print(f"  filterpy rts_reference:    {reference_s:8.3f} s (once)")
    print(f"  speed-up {reference_s / rts_s:.0f}x; max |dv| after the first 5 %: {difference:.1e}")


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("log", nargs="?", type=Path, default=DEFAULT_LOG)
    parser.add_argument("--no-rts", action="store_true", help="skip the rts comparison")
    args = parser.parse_args(argv)
    path: Path = args.log
    if not path.is_file():
        print(f"{path}: not found; skipping (pass a .ulg path to run)")
        return 0
    load = os.getloadavg()
    topics = sorted(load_profile("px4_ulog").wanted_fields())
    options = IngestOptions(deriv="central", keep_ground=True)
    result = ingest_log(path, options)
    samples = sum(len(ds.frame) for ds in result.datasets)

    ingest_s, pyulog_s = medians_s(
        [
            lambda: ingest_log(path, options),
            lambda: ULog(str(path), message_name_filter_list=topics),
        ],
        REPEATS,
    )
    ratio = ingest_s / pyulog_s

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out"
        ingest_cmd = [*sysid_command(), "ingest", str(path), "-o", str(out)]
        ingest_cmd += ["--deriv", "central", "--keep-ground"]
        parse = f"ULog({str(path)!r}, message_name_filter_list={topics!r})"
        pyulog_cmd = [sys.executable, "-c", f"from pyulog.core import ULog; {parse}"]
        cli_s, cli_pyulog_s = process_medians_s(
            [ingest_cmd, pyulog_cmd],
            PROCESS_REPEATS,
            before=lambda: shutil.rmtree(out, ignore_errors=True),
        )

    cores = os.cpu_count()
    print(
        f"log: {path.name}, {path.stat().st_size / 1e6:.1f} MB; load average at start "
        f"{load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} (1/5/15 min) on {cores} cores, "
        f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}\n"
        f"ingest: profile {result.summary.profile}, {len(result.datasets)} segment(s), "
        f"{samples} samples at {result.summary.rate_hz:g} Hz\n"
        f"  ingest_log (central, keep_ground): {ingest_s * 1e3:8.1f} ms (median of {REPEATS})\n"
        f"  pyulog ULog, {len(topics)} messages:      {pyulog_s * 1e3:8.1f} ms\n"
        f"  ratio ingest / pyulog: {ratio:.2f} (target <= {TARGET_RATIO})\n"
        f"whole process (median of {PROCESS_REPEATS}):\n"
        f"  sysid ingest ... --deriv central --keep-ground: {cli_s:6.2f} s\n"
        f"  python -c 'import pyulog; parse the same':      {cli_pyulog_s:6.2f} s\n"
        f"  ratio {cli_s / cli_pyulog_s:.2f}"
    )
    if not args.no_rts:
        bench_rts()
    if ratio > TARGET_RATIO:
        print(f"FAIL: ingest took {ratio:.2f} x pyulog's time (> {TARGET_RATIO})", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
