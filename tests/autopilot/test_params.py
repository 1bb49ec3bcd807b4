"""Gains files: the QGC .params and ArduPilot .parm rows, read back as written."""

from __future__ import annotations

import pytest

from sysid.autopilot import AxisGains, GainsFileError, TunedGains, default_setup, read_gains


@pytest.mark.parametrize(("autopilot", "suffix"), [("px4", ".params"), ("ardupilot", ".parm")])
def test_gains_file_round_trips(tmp_path, autopilot, suffix):
    gains = (AxisGains(0.15, 0.2, 0.003), AxisGains(0.14, 0.19, 0.0029), AxisGains(0.3, 0.1, 0.0))
    lin = {"THR_MDL_FAC": 0.8} if autopilot == "px4" else {
        "MOT_THST_EXPO": 0.7, "MOT_SPIN_MIN": 0.15, "MOT_SPIN_MAX": 0.95}  # fmt: skip
    tuned = TunedGains(default_setup(autopilot), gains, lin)
    path = tmp_path / f"g{suffix}"
    path.write_text(tuned.render(["a comment"]))
    back = read_gains(path)
    assert back.setup == tuned.setup
    assert back.linearisation == pytest.approx(lin)
    for a, b in zip(back.gains, gains, strict=True):
        assert (a.p, a.i, a.d, a.ff) == pytest.approx((b.p, b.i, b.d, b.ff), rel=1e-5)
    text = path.read_text()
    if autopilot == "px4":
        assert "1\t1\tMC_ROLLRATE_P\t0.15\t9" in text
        assert "1\t1\tIMU_GYRO_RATEMAX\t400\t6" in text
    else:
        assert "ATC_RAT_RLL_P,0.15" in text and "ATC_RAT_YAW_FLTE,2.5" in text


def test_px4_rate_k_multiplies_p_i_and_d(tmp_path):
    path = tmp_path / "k.params"
    rows = [f"1\t1\tMC_{a}RATE_{g}\t0.1\t9" for a in ("ROLL", "PITCH", "YAW") for g in "PID"]
    path.write_text("\n".join([*rows, "1\t1\tMC_ROLLRATE_K\t2\t9"]) + "\n")
    roll = read_gains(path).gains[0]
    assert (roll.p, roll.i, roll.d) == pytest.approx((0.2, 0.2, 0.2))


def test_a_gains_file_without_a_gain_names_it(tmp_path):
    path = tmp_path / "bad.parm"
    path.write_text("ATC_RAT_RLL_P,0.1\n")
    with pytest.raises(GainsFileError, match="ATC_RAT_RLL_I"):
        read_gains(path)
    with pytest.raises(GainsFileError, match=r"\.params or an ArduPilot \.parm"):
        read_gains(tmp_path / "gains.txt")


@pytest.mark.parametrize(
    ("suffix", "body", "message"),
    [
        (".parm", b"ATC_RAT_RLL_P,\xff\xfe\n", "cannot be read as a text parameter file"),
        (".parm", b"SCHED_LOOP_RATE,0\n", "SCHED_LOOP_RATE is 0; the loop rate must be > 0"),
        (".parm", b"ATC_RAT_RLL_P,nan\n", "ATC_RAT_RLL_P's value 'nan' is not finite"),
        (".params", b"1\t1\tIMU_GYRO_RATEMAX\t-400\t6\n", "IMU_GYRO_RATEMAX is -400"),
    ],
)
def test_a_gains_file_that_cannot_be_flown_is_a_gains_file_error(tmp_path, suffix, body, message):
    path = tmp_path / f"bad{suffix}"
    path.write_bytes(body)
    with pytest.raises(GainsFileError, match=message):
        read_gains(path)
