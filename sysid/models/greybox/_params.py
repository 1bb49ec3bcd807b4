"""Grey-box settings, parameter layout entries and the thrust-map / vehicle helpers.

Shared by the model class (`sysid.models.greybox._model`) and its least-squares fit
(`sysid.models.greybox._fit`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sysid.vehicles import Vehicle

# Per-motor thrust structures (powers of the normalised command). ``polynomial`` keeps
# k2 >= 0 (convex, as a bare motor); ``signed`` lets k2 take either sign: an ESC's curve
# over the band above its spin_min (ArduPilot's MOT_THST_EXPO in [-1, 1], concave below 0;
# PX4's THR_MDL_FAC). ``auto`` (the default) chooses among them (`_select`).
THRUST_MAPS = {
    "quadratic": (2,),
    "affine": (0, 1),
    "polynomial": (0, 1, 2),
    "signed": (0, 1, 2),
}
AUTO_THRUST_MAP = "auto"
DRAG_MODELS = ("none", "linear", "quadratic")
INPUT_LAGS = ("fit", "nominal", "none")
ANGULAR_TARGETS = ("dataset", "rates")
VBAT_MODES = ("auto", "none", "power", "offset")
KINDS = ("motors", "wrench_si", "wrench_normalised")
STDERR_METHOD = (
    "effective sample size: sandwich covariance (J'J)^-1 J' diag(s_c^2 n/n_eff_c) J (J'J)^-1, "
    "n_eff_c = n / (1 + 2 sum_k rho_c,k) per residual channel c, rho the residual "
    "autocorrelation within each flight summed up to its first negative lag; with "
    "angular_targets='dataset' the angular residuals are those of the prediction passed "
    "through each flight's differentiator, on the rows where it has settled"
)
STDERR_METHOD_LOOP = (
    "effective sample size: least-squares standard errors at the fitted lags with the residual "
    "variance inflated by n/n_eff = 1 + 2 sum_k rho_k (residual autocorrelation within each "
    "flight up to its first negative lag); the lags themselves have none"
)
LAG_BOUNDS_S = (1e-3, 0.5)


@dataclass(frozen=True)
class _Param:
    """One block of the fitted parameter vector: name, size, start value and bounds."""

    name: str
    size: int
    init: np.ndarray
    lower: float
    upper: float


def motor_geometry(vehicle: Vehicle) -> np.ndarray:
    """(3, N) rows -y, x, -spin: per unit thrust, roll and pitch moment arms, yaw sign."""
    x, y = vehicle.motor_positions_m[:, 0], vehicle.motor_positions_m[:, 1]
    return np.vstack([-y, x, -vehicle.spin])


def vbat_mode(value: bool | str | None) -> str:
    """The vbat model of a `GreyBox.vbat_scaling` value: auto, none, power or offset."""
    if value is None:
        return "auto"
    if value is True:
        return "power"
    if value is False:
        return "none"
    return str(value)


def motor_gains(deviations: np.ndarray) -> np.ndarray:
    """Per-motor efficiencies ``(N,)`` of mean 1 from ``N - 1`` free deviations."""
    d = np.asarray(deviations, dtype=float)
    return 1.0 + np.append(d, -d.sum())


@dataclass(frozen=True)
class FitSettings:
    """What one grey-box fit is asked for: its hyperparameters resolved against the flights.

    Attributes
    ----------
    control_kind
        The flights' control kind.
    input_columns
        The input columns: controls, then ``vbat`` where it is used.
    vbat_mode
        ``none``, ``power`` or ``offset`` (``auto`` resolved).
    vbat_exponent_fixed
        ``power`` only: the exponent held at this value (a prior, not fitted); None fits it.
    thrust_map, drag, input_lag, motor_gains, thrust_tilt, external_force, angular_targets
        The `GreyBox` hyperparameters of those names.
    """

    control_kind: str
    input_columns: tuple[str, ...]
    vbat_mode: str
    thrust_map: str
    drag: str
    input_lag: str
    motor_gains: bool
    thrust_tilt: bool
    external_force: bool
    angular_targets: str
    vbat_exponent_fixed: float | None = None
