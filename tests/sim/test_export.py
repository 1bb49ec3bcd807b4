from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sysid.cli import main
from sysid.dataset import read_datasets


@pytest.mark.parametrize(
    ("fmt", "name", "topics", "profile"),
    [
        ("csv", "f.csv", "mavros", "canonical"),
        ("ulog", "f.ulg", "mavros", "px4_ulog"),
        ("bag", "f.bag", "mavros", "mavros"),
        ("db3", "f.db3", "px4_ros2", "px4_ros2"),
        ("mcap", "f.mcap", "mavros", "mavros"),
    ],
)
def test_simulate_writes_each_format_with_a_truth_sidecar_that_ingest_reads(
    tmp_path, fmt, name, topics, profile
):
    log = tmp_path / name
    code = main(["simulate", "-o", str(log), "--format", fmt, "--topics", topics,
                 "--duration", "13", "--trajectory", "sine_xy", "--wind", "1.5"])  # fmt: skip
    assert code == 0
    params = json.loads((tmp_path / f"{name}.sim.json").read_text())
    assert params["vehicle"]["name"] == "generic_x"
    assert main(["ingest", str(log), "--deriv", "central", "-o", str(tmp_path / "out")]) == 0
    ds = read_datasets(tmp_path / "out")[0]
    assert ds.meta.profile == profile
    assert ds.meta.vehicle == "generic_x"  # from the sidecar where the profile names none


def test_simulate_refuses_an_unknown_format(tmp_path, capsys):
    assert main(["simulate", "-o", str(tmp_path / "x"), "--format", "rosbag3"]) == 1
    assert "unknown log format 'rosbag3'" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_motors_fly_the_integer_pwm_a_pwm_log_holds():
    # A flight controller's PWM output has 1 us steps and its motors get exactly that: a PWM
    # log then holds what the motors flew, where rounding only the log would leave the fit
    # regressors with errors (the pitch gain ~10 % low, issue 11).
    from sysid.sim import SimConfig, simulate
    from sysid.sim.export import SimulateRequest, pwm_command_step

    flown = simulate(SimConfig(duration_s=2.0, command_step=1e-3)).dataset.controls()
    assert np.allclose(flown, np.round(flown / 1e-3) * 1e-3, rtol=0, atol=1e-12)
    steps = {
        (fmt, topics): pwm_command_step(SimulateRequest(output=Path("f"), fmt=fmt, topics=topics))
        for fmt, topics in [("bag", "mavros"), ("mcap", "mavros"), ("dataflash", "mavros"),
                            ("db3", "px4_ros2"), ("csv", "mavros"), ("ulog", "mavros")]
    }  # fmt: skip
    assert steps == {
        ("bag", "mavros"): 1e-3,  # generic_x: commands in [0, 1] over 1000-2000 us
        ("mcap", "mavros"): 1e-3,
        ("dataflash", "mavros"): 1e-3,
        ("db3", "px4_ros2"): 0.0,
        ("csv", "mavros"): 0.0,
        ("ulog", "mavros"): 0.0,
    }
