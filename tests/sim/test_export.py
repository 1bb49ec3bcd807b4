from __future__ import annotations

import json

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
    assert ds.meta["profile"] == profile
    assert ds.meta["vehicle"] == "generic_x"  # from the sidecar where the profile names none


def test_simulate_refuses_an_unknown_format(tmp_path, capsys):
    assert main(["simulate", "-o", str(tmp_path / "x"), "--format", "rosbag3"]) == 1
    assert "unknown log format 'rosbag3'" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())
