"""Simulated flights in calm air and in wind, ingested without their sidecar (tests helper)."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

from sysid.dataset import FlightDataset
from sysid.ingest import IngestOptions, ingest_log
from sysid.sim import SimConfig, simulate
from sysid.sim.export import write_log
from sysid.sim.wind import WindConfig

SIDECAR = ".sim.json"


def wind_flight(
    folder: Path,
    name: str,
    *,
    speed_m_s: float = 0.0,
    from_deg: float = 0.0,
    profile: str = "steady",
    gusts: bool = False,
    duration_s: float = 14.0,
    seed: int = 0,
    trajectory: str = "figure8",
    airspeed_thrust: tuple[float, float] = (0.02, 0.03),
) -> tuple[FlightDataset, Path]:
    """A simulated CSV flight, ingested with its sidecar moved aside; returns the dataset and
    the sidecar's new path (for comparing with the truth, never for a model)."""
    wind = WindConfig(profile=profile)
    if speed_m_s:
        wind = WindConfig.of_speed(
            speed_m_s,
            from_heading_rad=math.radians(from_deg),
            profile=profile,
            gust_fraction=0.2 if gusts else 0.0,
        )
    config = SimConfig(
        trajectory=trajectory,
        duration_s=duration_s,
        rate_hz=100.0,
        takeoff_land=True,
        wind=wind,
        airspeed_thrust_gain_s_m=airspeed_thrust,
        seed=seed,
        flight=name,
    )
    result = simulate(config)
    log = write_log(result.dataset, folder / f"{name}.csv", fmt="csv", params=result.params)
    sidecar = log.with_name(log.name + SIDECAR)
    aside = folder / "truth" / sidecar.name
    aside.parent.mkdir(exist_ok=True)
    shutil.move(sidecar, aside)
    (ds,) = ingest_log(log, IngestOptions(deriv="savgol", vehicle="generic_x")).datasets
    return ds, aside
