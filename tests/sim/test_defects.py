"""`sysid.sim.defects`: real-log junk written on purpose into simulated logs."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sysid.cli import main
from sysid.errors import SysidError
from sysid.sim import simulate
from sysid.sim.defects import Defects, inject_defects, writer_pwm_range


@pytest.fixture(scope="module")
def flight():
    return simulate(trajectory="hover", duration_s=4.0, seed=1).dataset


def test_junk_tail_writes_off_unit_quaternions_a_nan_an_inf_and_a_repeated_stamp(flight):
    before = flight.frame.copy()
    junk = inject_defects(flight, Defects(junk_tail=True)).frame
    pd.testing.assert_frame_equal(flight.frame, before)  # the input is unchanged
    norms = np.linalg.norm(junk[["qw", "qx", "qy", "qz"]].to_numpy(), axis=1)
    np.testing.assert_allclose(norms[-2:], 0.985)
    np.testing.assert_allclose(norms[:-2], 1.0)
    assert np.isnan(junk["x"].iloc[-10]) and np.isinf(junk["wx"].iloc[-15])
    t = junk["t"].to_numpy()
    assert t[-20] == t[-21] and (np.diff(t) > 0).sum() == len(t) - 2


def test_zero_imu_acc_leaves_the_specific_force_at_zero(flight):
    junk = inject_defects(flight, Defects(zero_imu_acc=True)).frame
    assert (junk[["acc_x", "acc_y", "acc_z"]].to_numpy() == 0.0).all()


def test_the_writer_pwm_range_makes_the_commands_span_the_requested_range(flight):
    lo, hi = writer_pwm_range(flight, (780.0, 1390.0))
    rng = np.asarray(flight.meta.controls.range, dtype=float).reshape(-1, 2)[0]
    u = flight.controls()
    pwm = lo + (hi - lo) * (u - rng[0]) / (rng[1] - rng[0])
    assert pwm.min() == pytest.approx(780.0) and pwm.max() == pytest.approx(1390.0)


def test_defects_parse_names_and_refuse_unknown_ones():
    d = Defects.parse(["junk-tail"], "780,1390")
    assert d.junk_tail and not d.zero_imu_acc and d.pwm_range_us == (780.0, 1390.0)
    with pytest.raises(SysidError, match="unknown defect.*junk-head.*junk-tail"):
        Defects.parse(["junk-head"])
    with pytest.raises(SysidError, match="--pwm-range '1390': give two numbers"):
        Defects.parse([], "1390")


def test_simulate_cli_writes_defects_and_refuses_a_pwm_range_for_a_ulog(tmp_path, capsys):
    out = tmp_path / "junk.csv"
    assert main(["simulate", "-o", str(out), "--duration", "12", "--defects", "junk-tail",
                 "--defects", "zero-imu-acc"]) == 0  # fmt: skip
    frame = pd.read_csv(out)
    assert frame["x"].isna().sum() == 1 and (frame["acc_z"] == 0).all()
    # a CSV writes its motors in PWM (issue 22); a ULog has no PWM stream
    assert main(["simulate", "-o", str(tmp_path / "p.ulg"), "--format", "ulog",
                 "--pwm-range", "780,1390"]) == 1  # fmt: skip
    assert "mavros bags only" in capsys.readouterr().err
