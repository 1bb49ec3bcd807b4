"""Grey-box model: the rigid-body model of `sysid.rigid_body` with fitted coefficients.

Split along its concerns:

- `sysid.models.greybox._params`: settings (`KINDS`, `THRUST_MAPS`, ...), the parameter
  layout entries and the thrust-map / vehicle helpers;
- `sysid.models.greybox._fit`: the least-squares problem of one fit;
- `sysid.models.greybox._model`: the `GreyBox` model class (see its module docstring for the
  model's equations).
"""

from __future__ import annotations

from sysid.models.greybox._model import GreyBox
from sysid.models.greybox._params import (
    DRAG_MODELS,
    INPUT_LAGS,
    KINDS,
    LAG_BOUNDS_S,
    STDERR_METHOD,
    THRUST_MAPS,
    VBAT_MODES,
    motor_gains,
    motor_geometry,
)
from sysid.vehicles import vehicle_from_dict

__all__ = [
    "DRAG_MODELS",
    "INPUT_LAGS",
    "KINDS",
    "LAG_BOUNDS_S",
    "STDERR_METHOD",
    "THRUST_MAPS",
    "VBAT_MODES",
    "GreyBox",
    "motor_gains",
    "motor_geometry",
    "vehicle_from_dict",
]
