"""`sysid.prep.derivatives.savgol`: the Savitzky-Golay window."""

from __future__ import annotations

from derivative_signals import DT_S, sines

from sysid.prep.derivatives import (
    differentiate,
)


def test_savgol_records_its_window_in_seconds_and_samples():
    values, _ = sines(100, (1.0,))
    result = differentiate(values, DT_S, "savgol")
    assert result.settings == {
        "method": "savgol",
        "window_s": 0.11,
        "order": 2,
        "window_samples": 11,
        "mode": "interp",
    }
    wide = differentiate(values, DT_S, "savgol", window_s=0.2, order=3)
    assert wide.settings["window_samples"] == 21
    assert wide.settings["order"] == 3


def test_savgol_window_is_odd_and_at_least_order_plus_two_samples():
    values, _ = sines(100, (1.0,))
    assert differentiate(values, DT_S, "savgol", window_s=0.12).settings["window_samples"] == 13
    assert differentiate(values, DT_S, "savgol", window_s=0.001).settings["window_samples"] == 5
