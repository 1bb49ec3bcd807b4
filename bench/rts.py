"""Benchmark: the steady-state rts smoother against filterpy's per-sample smoother.

Ten minutes at 100 Hz (60,000 samples) of 30 noisy channels, seeded. Times
``differentiate(..., "rts")`` (median of 5, noise levels estimated from the data) and the
filterpy baseline ``rts_reference`` with the same noise levels (once: it takes about 20 s),
prints both, the speed-up and the largest difference after the first 5 % of samples, and
exits 1 if rts takes over 2 s.

Run as ``python bench/rts.py``.
"""

from __future__ import annotations

import statistics
import sys
import time

import numpy as np

from sysid.prep.derivatives import differentiate, rts_reference

RATE_HZ = 100.0
DURATION_S = 600.0
N_CHANNELS = 30
RTS_REPEATS = 5
BUDGET_S = 2.0


def make_channels(rng: np.random.Generator) -> np.ndarray:
    """``(60000, 30)`` sums of random sines (0.05-3 Hz) plus white noise of 0.1-30 mm."""
    t_s = np.arange(int(DURATION_S * RATE_HZ))[:, None] / RATE_HZ
    values = np.zeros((t_s.shape[0], N_CHANNELS))
    for _ in range(3):
        freq_hz = rng.uniform(0.05, 3.0, N_CHANNELS)
        amplitude = rng.uniform(0.1, 2.0, N_CHANNELS)
        phase = rng.uniform(0.0, 2.0 * np.pi, N_CHANNELS)
        values += amplitude * np.sin(2.0 * np.pi * freq_hz * t_s + phase)
    noise_std = 10.0 ** rng.uniform(-4.0, np.log10(0.03), N_CHANNELS)
    return values + noise_std * rng.standard_normal(values.shape)


def main() -> int:
    values = make_channels(np.random.default_rng(20240601))
    dt_s = 1.0 / RATE_HZ

    times_s = []
    for _ in range(RTS_REPEATS):
        start = time.perf_counter()
        result = differentiate(values, dt_s, "rts")
        times_s.append(time.perf_counter() - start)
    rts_s = statistics.median(times_s)

    start = time.perf_counter()
    reference = rts_reference(
        values, dt_s, result.settings["measurement_std"], result.settings["jerk_psd"]
    )
    reference_s = time.perf_counter() - start

    after = values.shape[0] // 20
    difference = np.max(np.abs(result.derivative[after:] - reference[after:, :, 1]))
    print(f"data: {values.shape[0]} samples x {values.shape[1]} channels at {RATE_HZ:g} Hz")
    print(f"rts (steady-state, lfilter): {rts_s:.3f} s  (median of {RTS_REPEATS})")
    print(f"filterpy rts_reference:      {reference_s:.3f} s  (once)")
    print(f"speed-up:                    {reference_s / rts_s:.1f}x")
    print(f"max |velocity difference| after the first 5 %: {difference:.2e}")
    if rts_s > BUDGET_S:
        print(f"FAIL: rts took {rts_s:.3f} s, over the {BUDGET_S:g} s budget", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
