"""One simulated flight written in each log format the simulator writes, then ingested.

Shared by the control-space and identification tests: the same flight (trajectory, seed and
wind) written as a mavros bag (PWM), a PX4 ROS 2 db3 (normalised), a CSV, a ULog, ... so that
any difference between the fitted models is the format's, not the flight's.
"""

from __future__ import annotations

from pathlib import Path

from sysid.dataset import FlightDataset
from sysid.ingest import IngestOptions, ingest_log
from sysid.sim.csv_writer import CsvLayout, mapping_path
from sysid.sim.export import SimulateRequest, simulate_log

# format -> (suffix, bag topics): the four of issue 11's check first
FORMATS = {
    "bag": (".bag", "mavros"),
    "db3": (".db3", "px4_ros2"),
    "csv": (".csv", "mavros"),
    "ulog": (".ulg", "mavros"),
    "mcap": (".mcap", "mavros"),
    "dataflash": (".bin", "mavros"),
}


def simulated_flights(
    folder: Path,
    formats: tuple[str, ...] = ("bag", "db3", "csv", "ulog"),
    *,
    trajectory: str = "figure8",
    duration_s: float = 25.0,
    seed: int = 3,
    rate_hz: float = 100.0,
    vehicle_file: str | None = None,
    deriv: str = "rts",
) -> dict[str, list]:
    """Simulate one flight, write it in each of `formats` under `folder`, ingest each.

    Returns format -> its datasets (segments). `vehicle_file` overrides the vehicle that
    ingest takes from the sidecar (an approximate or wrong vehicle file).
    """
    out = {}
    for fmt in formats:
        suffix, topics = FORMATS[fmt]
        path = simulate_log(
            SimulateRequest(
                output=folder / f"{trajectory}_{fmt}{suffix}",
                trajectory=trajectory,
                duration_s=duration_s,
                fmt=fmt,
                topics=topics,
                seed=seed,
            )
        )
        options = IngestOptions(rate_hz=rate_hz, vehicle=vehicle_file, deriv=deriv)
        out[fmt] = ingest_log(path, options).datasets
    return out


def esc_csv_flights(
    folder: Path,
    layout: CsvLayout,
    trajectories: tuple[str, ...],
    *,
    expo: float,
    controls: str | None = None,
    keep_ground: bool = False,
) -> list[list[FlightDataset]]:
    """18 s, 50 Hz CSV flights of an ESC with ``spin_min`` 0.15 and `expo`, written in
    `layout`, read back through the mapping beside each and marked ``vehicle unknown``: one
    list of datasets (segments) per trajectory, seeds 20, 21, ...
    """
    out = []
    for k, name in enumerate(trajectories):
        path = simulate_log(
            SimulateRequest(
                output=folder / f"{name}.csv",
                trajectory=name,
                duration_s=18.0,
                seed=20 + k,
                rate_hz=50.0,
                csv_layout=layout,
                spin_min=0.15,
                thrust_expo=expo,
            )
        )
        options = IngestOptions(
            mapping=mapping_path(path), controls=controls, keep_ground=keep_ground
        )
        out.append([unknown_vehicle(ds) for ds in ingest_log(path, options).datasets])
    return out


def unknown_vehicle(ds: FlightDataset) -> FlightDataset:
    """`ds` marked ``vehicle unknown``, as a log from elsewhere with no vehicle file."""
    return FlightDataset(ds.frame, ds.meta.replace(vehicle="unknown", vehicle_params=None))
