"""The log-quality gate: stream statistics, the excitation band and the rule."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sysid.fit import quality_notes
from sysid.ingest import IngestOptions, ingest_log
from sysid.prep.quality import (
    DEFAULT_MOTOR_LAG_S,
    RATE_FACTOR,
    affects,
    excitation_hz,
    stream_stats,
)
from sysid.readers.mapping import Signal
from sysid.sim import NoiseConfig, simulate
from sysid.sim.dataflash_writer import ARDUPILOT_DEFAULT_RATES_HZ, write_dataflash
from tests.conftest import flight_dataset


def test_stream_stats_measure_rate_drops_and_jitter() -> None:
    rng = np.random.default_rng(0)
    t_ns = np.arange(1000) * 10_000_000  # 100 Hz
    kept = np.delete(t_ns, np.arange(100, 150))  # 50 samples dropped in one gap
    rate_hz, dropped, jitter_ms = stream_stats(kept)
    assert rate_hz == pytest.approx(100.0)
    assert dropped == pytest.approx(50 / 1000)
    assert jitter_ms == pytest.approx(0.0)
    jittered = t_ns + rng.normal(0.0, 1e6 / math.sqrt(2), len(t_ns)).astype(np.int64)  # 1 ms
    _, dropped, jitter_ms = stream_stats(jittered)
    assert dropped == 0.0
    assert jitter_ms == pytest.approx(1.0, rel=0.1)


def test_excitation_band_is_where_the_rates_stand_above_their_noise() -> None:
    rng = np.random.default_rng(1)
    t_s = np.arange(0.0, 60.0, 1 / 200.0)
    excitation = sum(np.sin(2 * np.pi * f * t_s + f) for f in (0.5, 1.5, 3.0, 6.0))
    values = np.column_stack([excitation + rng.normal(0.0, 0.05, len(t_s))] * 3)
    signal = Signal("body_rates", (t_s * 1e9).astype(np.int64), values, ("wx", "wy", "wz"), "X")
    assert 5.5 <= excitation_hz(signal) <= 7.0


@pytest.fixture(scope="module")
def circle():
    """A 14 s simulated flight at 250 Hz."""
    return simulate(trajectory="circle", duration_s=14.0, noise=NoiseConfig.zero(), rate_hz=250.0,
                    seed=3)  # fmt: skip


@pytest.mark.parametrize("rcou_hz, expect_lag_finding", [(10.0, True), (250.0, False)])
def test_motor_outputs_decimated_to_10_hz_get_the_motor_lag_finding(
    circle, tmp_path, rcou_hz: float, expect_lag_finding: bool
) -> None:
    rates = dict(ARDUPILOT_DEFAULT_RATES_HZ) | {"RCOU": rcou_hz}
    path = write_dataflash(circle.dataset, tmp_path / "f.bin", rates_hz=rates)
    result = ingest_log(path, IngestOptions(deriv="fd", keep_ground=True))
    quality = result.summary.quality
    controls = next(g for g in quality.groups if g.group == "controls")
    assert controls.rate_hz == pytest.approx(rcou_hz)
    tau_s = DEFAULT_MOTOR_LAG_S
    assert quality.needs_hz["motor lag"] == pytest.approx(1 / (2 * np.pi * tau_s), abs=1e-3)
    lag = [f for f in result.summary.findings if f.problem == "motor lag not identifiable"]
    assert bool(lag) == expect_lag_finding
    if expect_lag_finding:
        assert lag[0].message.startswith("motor lag not identifiable: motor outputs at 10.0 Hz")
        assert controls.rate_hz < RATE_FACTOR * quality.needs_hz["motor lag"]
        meta = result.datasets[0].meta
        assert any(f["problem"] == "motor lag not identifiable" for f in meta.findings)
        assert meta.quality.findings[0]["message"] == lag[0].message
    else:
        assert not [f for f in result.summary.findings if f.check == "quality"]


def test_fit_summary_repeats_the_findings_that_concern_each_family() -> None:
    finding = {"check": "quality", "problem": "motor lag not identifiable", "message": "slow"}
    ds = flight_dataset(flight="f1", quality={"findings": [finding]})
    assert quality_notes("greybox", [ds, ds]) == ("f1: slow",)
    assert quality_notes("nn-bansal", [ds]) == ()
    assert affects("moment dynamics not identifiable", "nn-bansal")
    assert not affects("motor lag not identifiable", "linear")


def test_vibration_above_the_rigid_body_band_is_not_excitation() -> None:
    rng = np.random.default_rng(2)
    t_s = np.arange(0.0, 30.0, 1 / 400.0)
    values = np.sin(2 * np.pi * 2.0 * t_s) + 0.5 * np.sin(2 * np.pi * 120.0 * t_s)  # a prop
    values = np.column_stack([values + rng.normal(0.0, 0.02, len(t_s))])
    signal = Signal("body_rates", (t_s * 1e9).astype(np.int64), values, ("wx",), "gyro")
    assert 1.5 <= excitation_hz(signal) <= 3.0


def test_groups_slower_than_the_excitation_get_the_moment_dynamics_finding() -> None:
    from pathlib import Path

    from sysid.prep.quality import assess_quality
    from sysid.readers.mapping import MappedLog
    from sysid.readers.profile import load_profile
    from sysid.readers.streams import RawLog

    rng = np.random.default_rng(3)

    def signal(group: str, rate_hz: float, stream: str, width: int) -> Signal:
        t_s = np.arange(0.0, 40.0, 1 / rate_hz)
        wave = sum(np.sin(2 * np.pi * f * t_s + f) for f in (0.7, 2.0, 4.0, 6.0))
        values = np.column_stack([wave + rng.normal(0.0, 0.02, len(t_s))] * width)
        return Signal(group, (t_s * 1e9).astype(np.int64), values, (), stream)

    signals = [
        signal("body_rates", 200.0, "GYRO", 3),  # sees the excitation up to 6 Hz
        signal("attitude", 12.0, "ATT", 4),  # below 2.5 x 6 Hz
        signal("controls", 50.0, "OUT", 4),  # above both needs
    ]
    mapped = MappedLog(RawLog(Path("x"), "csv", {}), load_profile("ardupilot"), signals, {})
    report = assess_quality(mapped, {"kind": "motors"}, motor_lag_s=0.02)
    assert report.motor_lag_source == "vehicle"
    assert report.needs_hz["motor lag"] == pytest.approx(1 / (2 * np.pi * 0.02))
    assert 5.5 <= report.needs_hz["moment dynamics"] <= 7.0
    assert report.excitation_stream == "GYRO"
    assert [(f.signal, f.problem) for f in report.findings] == [
        ("attitude", "moment dynamics not identifiable")
    ]
    assert report.findings[0].message.startswith(
        "moment dynamics not identifiable: attitude at 12.0 Hz (ATT), below 2.5 x"
    )
