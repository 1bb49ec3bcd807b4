"""Grey-box model: the rigid-body model of `sysid.rigid_body` with fitted coefficients.

Split along its concerns:

- `sysid.models.greybox._params`: settings (`KINDS`, `THRUST_MAPS`, ...), a fit's resolved
  settings (`FitSettings`), the parameter layout entries and the thrust-map helpers;
- `sysid.models.greybox._state`: `GreyBoxParams`, the one frozen record of every fitted value;
- `sysid.models.greybox._fit`: the least-squares problem of one fit (returns the record);
- `sysid.models.greybox._loop` and `_attitude`: the attitude-loop model of ``attitude_thrust``
  flights and its fit (returns the record, the loop in it);
- `sysid.models.greybox._geometry`: the motor geometry the data show;
- `sysid.models.greybox._vehicle`: which vehicle a fit starts from;
- `sysid.models.greybox._predict`: derivative, Jacobians and hover input of a record;
- `sysid.models.greybox._record`: model.json's fields, written from and read into the record;
- `sysid.models.greybox._model`: the `GreyBox` model class (see its module docstring for the
  model's equations); it holds the record as ``params_``.
"""

from __future__ import annotations

from sysid.models.greybox._loop import AttitudeLoop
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
from sysid.models.greybox._state import GreyBoxParams
from sysid.vehicles import vehicle_from_dict

__all__ = [
    "DRAG_MODELS",
    "INPUT_LAGS",
    "KINDS",
    "LAG_BOUNDS_S",
    "STDERR_METHOD",
    "THRUST_MAPS",
    "VBAT_MODES",
    "AttitudeLoop",
    "GreyBox",
    "GreyBoxParams",
    "motor_gains",
    "motor_geometry",
    "vehicle_from_dict",
]
