"""The project's bundled fixtures: small logs made by the simulator, and their golden summaries.

Regenerate them, on purpose only, with ``python -m sysid.sim.fixtures``; the golden summaries
(``fixtures/golden/*.json``) record what ingest makes of each fixture, and a test compares
against them, so a change in ingest that alters a result shows up as a diff to review.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sysid.atomic import atomic_write_text
from sysid.dataset import STATE_COLUMNS, FlightDataset
from sysid.sim.export import SimulateRequest, simulate_log

FIXTURES_DIR = Path(__file__).resolve().parents[2] / "fixtures"

# name -> (format, topics, trajectory, vehicle, seed); every input format and both topic sets.
FIXTURES: dict[str, SimulateRequest] = {
    "circle.csv": SimulateRequest(Path("circle.csv"), "circle", 14.0, "generic_x", seed=1),
    "figure8.ulg": SimulateRequest(
        Path("figure8.ulg"), "figure8", 14.0, "generic_x", fmt="ulog", seed=2
    ),
    "sine_xy_mavros.bag": SimulateRequest(
        Path("sine_xy_mavros.bag"), "sine_xy", 12.0, "generic_x", fmt="bag", seed=3
    ),
    "sine_yz_px4.db3": SimulateRequest(
        Path("sine_yz_px4.db3"), "sine_yz", 12.0, "generic_x", fmt="db3", topics="px4_ros2", seed=4
    ),
    "waypoints_mavros.mcap": SimulateRequest(
        Path("waypoints_mavros.mcap"),
        "random_waypoints",
        12.0,
        "generic_x",
        wind_m_s=2.0,
        fmt="mcap",
        seed=5,
    ),  # fmt: skip
    "crazyflie_sine_xz.csv": SimulateRequest(
        Path("crazyflie_sine_xz.csv"), "sine_xz", 14.0, "crazyflie21", seed=6
    ),
    "figure8_ardupilot.bin": SimulateRequest(
        Path("figure8_ardupilot.bin"), "figure8", 14.0, "generic_x", fmt="dataflash", seed=7
    ),
}


def golden_summary(datasets: Sequence[FlightDataset]) -> dict[str, Any]:
    """Channels, lengths, first and last time, rounded statistics of each state."""
    segments = []
    for ds in datasets:
        frame = ds.frame
        stats = {
            c: [round(float(np.mean(frame[c])), 3), round(float(np.std(frame[c])), 3)]
            for c in STATE_COLUMNS
        }
        segments.append(
            {
                "columns": list(frame.columns),
                "samples": len(frame),
                "t_first_s": round(float(frame["t"].iloc[0]), 3),
                "t_last_s": round(float(frame["t"].iloc[-1]), 3),
                "control_kind": ds.control_kind,
                "profile": ds.meta.profile,
                "mean_std": stats,
            }
        )
    return {"segments": segments}


def golden_path(fixture: Path) -> Path:
    return fixture.parent / "golden" / f"{fixture.name}.json"


def ingest_fixture(path: Path) -> list[FlightDataset]:
    """Ingest a fixture the way the golden summaries were made (fixed, fast settings)."""
    from sysid.ingest import IngestOptions, ingest_log

    return ingest_log(path, IngestOptions(deriv="central", rate_hz=100.0)).datasets


def regenerate(folder: Path = FIXTURES_DIR, *, golden_only: bool = False) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for name, request in FIXTURES.items():
        target = folder / name
        if not golden_only:
            request = SimulateRequest(**{**request.__dict__, "output": target})
            written.append(simulate_log(request))
        golden = golden_path(target)
        written.append(golden)
        golden.parent.mkdir(exist_ok=True)
        text = json.dumps(golden_summary(ingest_fixture(target)), indent=1, sort_keys=True)
        atomic_write_text(golden, text + "\n")
    return written


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=FIXTURES_DIR, help="fixtures folder")
    parser.add_argument(
        "--golden-only", action="store_true", help="keep the logs, rewrite the summaries"
    )
    args = parser.parse_args(argv)
    for path in regenerate(args.out, golden_only=args.golden_only):
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
