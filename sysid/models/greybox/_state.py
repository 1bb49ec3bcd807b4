"""The grey-box's fitted state: one frozen record, `GreyBoxParams`.

The least-squares fit (`sysid.models.greybox._fit`) and the attitude-loop fit
(`sysid.models.greybox._attitude`) return it, `GreyBox.from_params` builds it from known
coefficients, model.json is written from it and read back into it
(`sysid.models.greybox._record`); the model holds it as ``params_`` and its fitted attributes
(``thrust_coef_``, ``moment_gain_``...) are read-only views of its fields. A new coefficient is
one field here, its use in `sysid.models.greybox._predict` and its line in `_record`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from sysid.models.greybox._loop import AttitudeLoop
from sysid.vehicles import Vehicle


@dataclass(frozen=True, eq=False)
class GreyBoxParams:
    """Every fitted value of one grey-box; its arrays are read-only.

    Attributes
    ----------
    vehicle
        The geometry the model uses: the vehicle file's, matched to the data's motor order,
        or the data's own (``source == "data"``, `sysid.models.greybox._geometry`).
    inertia_kg_m2
        Diagonal inertia ``(3,)`` of the gyroscopic term (kg m^2; ones for a loop model).
    input_lag_s
        First-order lag time constant per input column ``(m,)`` (s; 0 for ``vbat``).
    thrust_coef
        ``(k0, k1, k2)`` per-motor specific thrust (m/s^2) of the command in [0, 1] (motors);
        of ``u1`` for a loop model; zeros for wrench controls.
    collective_gain
        ``k_T``, m/s^2 per unit of ``u1`` (wrench controls; 0 otherwise).
    moment_gain
        ``G`` ``(3,)`` (module docstring of `sysid.models.greybox._model`); a loop's ``kp``.
    motor_gain
        Per-motor efficiency ``(N,)`` of mean 1 (motors; empty otherwise).
    thrust_tilt
        Thrust axis tilt ``(2,)`` (rad), body FRD.
    vbat_mode
        ``none``, ``power`` or ``offset``: how ``vbat`` enters the thrust map.
    vbat_exponent
        ``p`` of ``(vbat / vbat_ref)^p`` (``power``; 0 otherwise).
    vbat_ref_v
        The reference voltage (V): the training mean.
    vbat_offset
        ``k_v``, m/s^2 per V per motor (``offset``; 0 otherwise).
    drag_per_s
        Linear body-frame drag ``(3,)`` (1/s), FRD.
    drag_quadratic_per_m
        Quadratic body-frame drag ``(3,)`` (1/m), FRD.
    accel_ext_per_flight
        External acceleration per training flight ``(k, 3)`` (m/s^2, NED).
    accel_ext_m_s2
        The external acceleration predictions use ``(3,)``: the flights' mean.
    stderr
        Standard errors by parameter block (``thrust_k0``, ``moment_gain``...).
    command_offset, command_span
        The model's commands are ``(u - offset) / span`` in [0, 1]: 0 and 1 for a model on the
        control space, the vehicle file's range for a legacy model on raw commands.
    loop
        The fitted attitude loop (``attitude_thrust`` controls), else None.
    moment_offset
        A constant angular acceleration ``(3,)`` (rad/s^2, body FRD) added to the moments'
        (a centre of mass off the geometry's, motors that differ); zeros unless the
        output-error fit (`sysid.models.greybox._output_error`) set it.
    rate_damping_per_s
        Rate damping ``(3,)`` (1/s): ``-D w`` added to the angular acceleration (an effective
        one, what a half-second prediction needs); zeros unless the output-error fit set it
        (roll and pitch only).
    """

    vehicle: Vehicle
    inertia_kg_m2: np.ndarray
    input_lag_s: np.ndarray
    thrust_coef: np.ndarray
    collective_gain: float
    moment_gain: np.ndarray
    motor_gain: np.ndarray
    thrust_tilt: np.ndarray
    vbat_mode: str
    vbat_exponent: float
    vbat_ref_v: float
    vbat_offset: float
    drag_per_s: np.ndarray
    drag_quadratic_per_m: np.ndarray
    accel_ext_per_flight: np.ndarray
    accel_ext_m_s2: np.ndarray
    stderr: Mapping[str, Any] = field(default_factory=dict)
    command_offset: float = 0.0
    command_span: float = 1.0
    loop: AttitudeLoop | None = None
    moment_offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rate_damping_per_s: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        # the record is frozen: its arrays too, so that no caller edits a fitted model in place
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, np.ndarray):
                frozen = np.array(value, dtype=float)
                frozen.setflags(write=False)
                object.__setattr__(self, f.name, frozen)

    def replace(self, **changes: Any) -> GreyBoxParams:
        """A copy with `changes` (field name -> new value), as `dataclasses.replace`.

        Parameters
        ----------
        **changes
            New values of some fields.
        """
        return replace(self, **changes)
