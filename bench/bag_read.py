"""Benchmark: `read_bag` of mavros topics against AnyReader deserializing every message.

A 10-minute synthetic flight at 250 Hz is written as a ROS1 bag and a ROS2 MCAP with mavros
topics (pose 100 Hz, velocity 100 Hz, imu 250 Hz, actuator control 250 Hz, rc/out 100 Hz:
~480,000 messages). Timed in the same run, inside Python after imports, median of 3:

- sysid: ``read_bag`` of those topics, then one pandas DataFrame per topic;
- baseline: rosbags' ``AnyReader`` over the same connections, every message deserialized and its
  fields appended to Python lists, then one DataFrame per topic.

Peak memory is measured in a separate run of each reader: tracemalloc's peak of allocations
above the state after imports (numpy buffers included; the memory-mapped bag file is page cache
and not counted). Run: ``python bench/bag_read.py [--minutes M]``.
"""

from __future__ import annotations

import argparse
import gc
import resource
import statistics
import tempfile
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
from rosbags.highlevel import AnyReader

from sysid.dataset import FlightDataset
from sysid.frames import euler_to_quat
from sysid.readers.rosbag import read_bag
from sysid.sim.bag_writer import write_bag

RATES_HZ = {
    "pose": 100.0,
    "velocity": 100.0,
    "imu": 250.0,
    "actuator_control": 250.0,
    "rc_out": 100.0,
}
WANTED = {
    "/mavros/local_position/pose": [
        "pose.position.x", "pose.position.y", "pose.position.z",
        "pose.orientation.w", "pose.orientation.x", "pose.orientation.y", "pose.orientation.z",
    ],
    "/mavros/local_position/velocity_local": [
        "twist.linear.x", "twist.linear.y", "twist.linear.z",
        "twist.angular.x", "twist.angular.y", "twist.angular.z",
    ],
    "/mavros/imu/data": [
        "orientation.w", "orientation.x", "orientation.y", "orientation.z",
        "angular_velocity.x", "angular_velocity.y", "angular_velocity.z",
        "linear_acceleration.x", "linear_acceleration.y", "linear_acceleration.z",
    ],
    "/mavros/target_actuator_control": ["controls[0]", "controls[1]", "controls[2]", "controls[3]"],
    "/mavros/rc/out": ["channels[0]", "channels[1]", "channels[2]", "channels[3]"],
}  # fmt: skip


def synthetic_flight(minutes: float, rate_hz: float = 250.0, seed: int = 0) -> FlightDataset:
    """A smooth figure-of-eight with noisy commands; wrench controls plus motor columns."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(minutes * 60 * rate_hz)) / rate_hz
    w = 2 * np.pi * 0.1
    pos = np.c_[3 * np.sin(w * t), 1.5 * np.sin(2 * w * t), -2.0 - 0.3 * np.sin(w * t)]
    vel = np.gradient(pos, t, axis=0)
    rpy = np.c_[0.1 * np.sin(2 * w * t), 0.1 * np.cos(w * t), np.angle(np.exp(1j * w * t))]
    cols: dict[str, np.ndarray] = {"t": t}
    cols |= dict(zip(("x", "y", "z"), pos.T, strict=True))
    cols |= dict(zip(("vx", "vy", "vz"), vel.T, strict=True))
    cols |= dict(zip(("roll", "pitch", "yaw"), rpy.T, strict=True))
    cols |= dict(zip(("qw", "qx", "qy", "qz"), euler_to_quat(rpy).T, strict=True))
    cols |= dict(zip(("wx", "wy", "wz"), np.gradient(rpy, t, axis=0).T, strict=True))
    u = np.c_[0.5 + 0.05 * rng.standard_normal(len(t)), 0.05 * rng.standard_normal((len(t), 3))]
    cols |= dict(zip(("u1", "u2", "u3", "u4"), u.T, strict=True))
    motors = np.clip(0.5 + 0.05 * rng.standard_normal((len(t), 4)), 0, 1)
    cols |= dict(zip(("m1", "m2", "m3", "m4"), motors.T, strict=True))
    cols["vbat"] = 16.0 - 1e-3 * t
    meta = {
        "controls": {
            "kind": "wrench_normalised",
            "columns": ["u1", "u2", "u3", "u4"],
            "unit": "1",
            "range": [[0, 1], [-1, 1], [-1, 1], [-1, 1]],
        },
        "motor_range": [0.0, 1.0],
        "flight": "bench",
    }
    return FlightDataset(pd.DataFrame(cols), meta)


def sysid_read(path: Path) -> dict[str, pd.DataFrame]:
    log = read_bag(path, WANTED)
    return {name: pd.DataFrame({"t_ns": s.t_ns, **s.fields}) for name, s in log.streams.items()}


def _getter(path: str) -> Callable[[object], float]:
    parts = []
    for token in path.split("."):
        name, _, index = token.partition("[")
        parts.append((name, int(index[:-1]) if index else None))

    def get(message: object) -> float:
        value = message
        for name, index in parts:
            value = getattr(value, name)
            if index is not None:
                value = value[index]
        return float(value)

    return get


def baseline_read(path: Path) -> dict[str, pd.DataFrame]:
    """What one would write with rosbags' high-level API."""
    getters = {topic: [(f, _getter(f)) for f in fields] for topic, fields in WANTED.items()}
    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.topic in WANTED]
        columns: dict[str, dict[str, list[float]]] = {
            t: {"t_ns": [], **{f: [] for f in WANTED[t]}} for t in WANTED
        }
        for conn, _, raw in reader.messages(connections=conns):
            message = reader.deserialize(raw, conn.msgtype)
            cols = columns[conn.topic]
            stamp = message.header.stamp
            cols["t_ns"].append(stamp.sec * 1_000_000_000 + stamp.nanosec)
            for name, get in getters[conn.topic]:
                cols[name].append(get(message))
    return {t: pd.DataFrame(c) for t, c in columns.items()}


def _rss_bytes() -> int:
    with open("/proc/self/statm") as handle:
        return int(handle.read().split()[1]) * resource.getpagesize()


def timed(fn: Callable[[Path], dict[str, pd.DataFrame]], path: Path, repeat: int = 3) -> float:
    times = []
    for _ in range(repeat):
        gc.collect()
        start = time.perf_counter()
        fn(path)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def traced_peak(fn: Callable[[Path], dict[str, pd.DataFrame]], path: Path) -> int:
    gc.collect()
    tracemalloc.start()
    result = fn(path)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    del result
    return peak


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    args = parser.parse_args()
    base_rss = _rss_bytes()
    ds = synthetic_flight(args.minutes)
    with tempfile.TemporaryDirectory() as tmp:
        bags = {
            "bag1": write_bag(ds, Path(tmp) / "flight.bag", fmt="bag1", rates_hz=RATES_HZ),
            "mcap": write_bag(ds, Path(tmp) / "flight_mcap", fmt="mcap", rates_hz=RATES_HZ),
        }
        del ds
        gc.collect()
        for fmt, path in bags.items():
            size = sum(f.stat().st_size for f in ([path] if path.is_file() else path.iterdir()))
            frames = sysid_read(path)
            n_messages = sum(len(f) for f in frames.values())
            check = baseline_read(path)
            for topic, frame in frames.items():  # same numbers from both readers
                np.testing.assert_array_equal(frame.to_numpy(), check[topic].to_numpy())
            dataset_bytes = sum(int(f.memory_usage(deep=True).sum()) for f in frames.values())
            del frames, check
            t_sysid = timed(sysid_read, path)
            t_base = timed(baseline_read, path)
            mem_sysid = traced_peak(sysid_read, path)
            mem_base = traced_peak(baseline_read, path)
            print(
                f"{fmt}: {n_messages} messages, bag {size / 1e6:.1f} MB, "
                f"dataset {dataset_bytes / 1e6:.1f} MB\n"
                f"  sysid read_bag + DataFrames : {t_sysid:7.3f} s  "
                f"{n_messages / t_sysid:12,.0f} msg/s  peak {mem_sysid / 1e6:6.1f} MB\n"
                f"  baseline AnyReader          : {t_base:7.3f} s  "
                f"{n_messages / t_base:12,.0f} msg/s  peak {mem_base / 1e6:6.1f} MB\n"
                f"  speed-up {t_base / t_sysid:.1f}x; memory limit 2 x bag + dataset = "
                f"{(2 * size + dataset_bytes) / 1e6:.1f} MB (peaks are tracemalloc's; the "
                "memory-mapped bag file is page cache, not counted)"
            )
    print(f"post-import RSS {base_rss / 1e6:.1f} MB")


if __name__ == "__main__":
    main()
