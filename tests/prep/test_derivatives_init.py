"""The package facade `sysid.prep.derivatives`: the method registry and `differentiate`."""

from __future__ import annotations

import numpy as np
import pytest
from derivative_signals import DT_S

from sysid.errors import SchemaError
from sysid.prep.derivatives import (
    DERIVATIVE_METHODS,
    differentiate,
)


def test_registry_holds_the_four_cli_methods_each_with_a_differentiate_method():
    assert set(DERIVATIVE_METHODS) == {"fd", "central", "savgol", "rts"}
    for name, cls in DERIVATIVE_METHODS.items():
        assert cls.name == name
        assert callable(cls().differentiate)


def test_unknown_method_is_a_schema_error_listing_the_known_ones():
    with pytest.raises(SchemaError, match=r"unknown derivative method 'spline'.*fd, central"):
        differentiate(np.zeros((20, 1)), DT_S, "spline")


def test_unknown_option_is_a_schema_error_naming_it_and_the_valid_ones():
    with pytest.raises(SchemaError, match=r"unknown option window .*valid options: window_s"):
        differentiate(np.zeros((20, 1)), DT_S, "savgol", window=0.2)
    with pytest.raises(SchemaError, match=r"unknown option q .*measurement_std, jerk_psd"):
        differentiate(np.zeros((20, 1)), DT_S, "rts", q=1.0)
    with pytest.raises(SchemaError, match=r"unknown option order .*valid options: none"):
        differentiate(np.zeros((20, 1)), DT_S, "fd", order=2)
