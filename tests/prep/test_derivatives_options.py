"""`sysid.prep.derivatives.options`: checks of method options."""

from __future__ import annotations

import numpy as np
import pytest
from derivative_signals import DT_S

from sysid.errors import SchemaError
from sysid.prep.derivatives import (
    differentiate,
)


def test_bad_option_values_and_shapes_are_schema_errors():
    values = np.zeros((50, 3))
    with pytest.raises(SchemaError, match="option noise must be one of spectral, difference"):
        differentiate(values, DT_S, "rts", noise="mad")
    with pytest.raises(SchemaError, match="3 channels"):
        differentiate(values, DT_S, "rts", measurement_std=[0.1, 0.2])
    with pytest.raises(SchemaError, match="jerk_psd must be positive"):
        differentiate(values, DT_S, "rts", jerk_psd=0.0)
    with pytest.raises(SchemaError, match="order must be a positive integer"):
        differentiate(values, DT_S, "savgol", order=1.5)
    with pytest.raises(SchemaError, match="2-D array"):
        differentiate(np.zeros(50), DT_S, "fd")
    with pytest.raises(SchemaError, match="dt_s must be positive"):
        differentiate(values, 0.0, "central")
