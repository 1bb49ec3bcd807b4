"""Benchmark: `read_ulog` of the px4_ulog profile's topics against pyulog's own filtered read.

On ``../shared/data/px4/sample.ulg`` (4 MB, 68 s of bench hardware), timed in the same run,
inside Python after imports, median of 5 each, alternating (one warm-up read first):

- sysid: ``read_ulog(path, wanted, missing="skip")`` with ``wanted`` the streams and fields of
  every alternative of the ``px4_ulog`` profile: pyulog parse with the message filter, end of
  file check, int64 ns times and float64 fields per stream;
- baseline: ``pyulog.core.ULog(path, message_name_filter_list=<the same topics>)``.

Prints both, and the ratio; exits 1 if sysid takes more than 1.5 x pyulog's time.
Run: ``python bench/ulog_read.py [LOG]``.
"""

from __future__ import annotations

import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

from pyulog.core import ULog

from sysid.readers.profile import load_profile
from sysid.readers.ulog import read_ulog

DEFAULT_LOG = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "px4" / "sample.ulg"
REPEATS = 5
TARGET_RATIO = 1.5


def _medians_s(runs: list[Callable[[], object]]) -> list[float]:
    """Median time of each run; the runs alternate so that machine load hits them alike."""
    for run in runs:
        run()  # warm-up: page cache and lazy imports
    times: list[list[float]] = [[] for _ in runs]
    for _ in range(REPEATS):
        for run, samples in zip(runs, times, strict=True):
            start = time.perf_counter()
            run()
            samples.append(time.perf_counter() - start)
    return [statistics.median(samples) for samples in times]


def main(argv: list[str]) -> int:
    path = Path(argv[0]) if argv else DEFAULT_LOG
    if not path.is_file():
        print(f"{path}: not found; pass a .ulg path", file=sys.stderr)
        return 1
    wanted = {
        name: sorted(fields) for name, fields in load_profile("px4_ulog").wanted_fields().items()
    }
    topics = sorted(wanted)
    raw = read_ulog(path, wanted, missing="skip")
    n_samples = sum(len(s) for s in raw.streams.values())

    ours_s, pyulog_s = _medians_s(
        [
            lambda: read_ulog(path, wanted, missing="skip"),
            lambda: ULog(str(path), message_name_filter_list=topics),
        ]
    )
    ratio = ours_s / pyulog_s
    print(f"log: {path.name}, {path.stat().st_size / 1e6:.1f} MB")
    print(f"topics wanted: {len(topics)}, present: {len(raw.streams)} ({n_samples} samples)")
    print(f"read_ulog:            {ours_s * 1e3:8.1f} ms (median of {REPEATS})")
    print(f"pyulog ULog filtered: {pyulog_s * 1e3:8.1f} ms (median of {REPEATS})")
    print(f"ratio sysid / pyulog: {ratio:.2f} (target <= {TARGET_RATIO})")
    return 0 if ratio <= TARGET_RATIO else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
