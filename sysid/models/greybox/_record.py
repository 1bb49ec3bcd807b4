"""The grey-box's model.json fields, written from and read back into `GreyBoxParams`.

``coefficients`` (each with its standard error and unit, for people and the report) and
``state`` (everything the model needs to predict again) are both written from the parameter
record; `params_from_record` reads ``state`` back, including folders written before some
coefficients existed.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from sysid.models.base import coefficient
from sysid.models.greybox._loop import ATTITUDE_KIND, AttitudeLoop
from sysid.models.greybox._state import GreyBoxParams
from sysid.vehicles import vehicle_from_dict

# `state` entries read back as float arrays as they are
_ARRAYS = (
    "inertia_kg_m2",
    "thrust_coef",
    "moment_gain",
    "drag_per_s",
    "drag_quadratic_per_m",
    "accel_ext_m_s2",
    "accel_ext_per_flight",
)
# `state` entries that folders written before them lack (read as zeros)
_ARRAYS_SINCE = ("moment_offset", "rate_damping_per_s")


def record_fields(
    params: GreyBoxParams,
    control_kind: str,
    input_columns: Sequence[str],
    stderr_method: str | None,
    identification: dict[str, Any] | None,
) -> dict[str, Any]:
    """The grey-box's fields of model.json: ``coefficients``, ``stderr_method``,
    ``identification`` and ``state``.

    Parameters
    ----------
    params
        The fitted record.
    control_kind
        The model's control kind.
    input_columns
        The model's input columns, in order.
    stderr_method
        How the standard errors were computed, or None (known coefficients).
    identification
        What the fit found about the geometry and the coefficients, or None.
    """
    if control_kind == ATTITUDE_KIND:
        assert params.loop is not None  # an attitude-thrust fit always sets its loop
        coeffs = params.loop.coefficients(loop_lags(params.input_lag_s, input_columns))
    else:
        coeffs = _input_map_coefficients(params, control_kind)
        coeffs.update(_body_coefficients(params))
    return {
        "coefficients": coeffs,
        "stderr_method": stderr_method,
        "identification": identification,
        "state": _state(params, control_kind),
    }


def loop_lags(input_lag_s: np.ndarray, input_columns: Sequence[str]) -> tuple[float, float]:
    """The (thrust, setpoint) lags (s) of an attitude-thrust grey-box.

    Parameters
    ----------
    input_lag_s
        The lag per input column ``(m,)`` (s).
    input_columns
        The input columns: ``u1``, ``qsp_w`` .. among them.
    """
    lags = np.asarray(input_lag_s, dtype=float)
    columns = list(input_columns)
    return float(lags[columns.index("u1")]), float(lags[columns.index("qsp_w")])


def _input_map_coefficients(p: GreyBoxParams, control_kind: str) -> dict[str, Any]:
    """model.json coefficients of the thrust and moment map, with standard errors."""
    se = p.stderr
    coeffs: dict[str, Any] = {}
    if control_kind == "motors":
        for j in range(3):
            coeffs[f"thrust_k{j}_m_s2"] = coefficient(
                p.thrust_coef[j],
                se.get(f"thrust_k{j}"),
                f"m/s^2 per motor at command c normalised to [0, 1] (c^{j})",
            )
        coeffs["vbat_exponent"] = coefficient(
            p.vbat_exponent,
            se.get("vbat_exponent"),
            "1 (thrust scales as (vbat / vbat_ref)^p; 0 without vbat_scaling)",
        )
        coeffs["vbat_ref_v"] = coefficient(p.vbat_ref_v, None, "V")
        coeffs["vbat_offset_m_s2_per_v"] = coefficient(
            p.vbat_offset,
            se.get("vbat_offset"),
            "m/s^2 per V per motor (vbat_scaling='offset'; 0 otherwise)",
        )
        coeffs["motor_gain"] = coefficient(
            p.motor_gain, se.get("motor_gain"), "1, per motor, mean 1"
        )
        unit = "roll, pitch: m/J (1/m^2); yaw: m k_yaw / J_z (1/m)"
        if p.vehicle.source == "data":
            # no mass or inertia: gains per unit of the data's arm, no k_yaw to derive
            unit = "rad/s^2 per m/s^2 of one motor's specific thrust, per unit arm"
        else:
            kyaw_scale = p.inertia_kg_m2[2] / p.vehicle.mass_kg
            se_yaw = se.get("moment_gain")
            coeffs["yaw_torque_per_thrust_m"] = coefficient(
                p.moment_gain[2] * kyaw_scale,
                None if se_yaw is None else se_yaw[2] * kyaw_scale,
                "m (derived from moment_gain[2] with the vehicle file's J_z / mass)",
            )
    else:
        coeffs["collective_gain"] = coefficient(
            p.collective_gain, se.get("collective_gain"), "m/s^2 per unit of u1"
        )
        unit = "rad/s^2 per unit of u2, u3, u4"
    coeffs["moment_gain"] = coefficient(p.moment_gain, se.get("moment_gain"), unit)
    return coeffs


def _body_coefficients(p: GreyBoxParams) -> dict[str, Any]:
    """model.json coefficients of the lag, drag, tilt and external acceleration."""
    se = p.stderr
    coeffs: dict[str, Any] = {}
    coeffs["input_lag_s"] = coefficient(
        float(p.input_lag_s[0]) if len(p.input_lag_s) else 0.0,
        se.get("input_lag"),
        "s (first-order lag of the commands)",
    )
    coeffs["drag_per_s"] = coefficient(p.drag_per_s, se.get("drag"), "1/s, body FRD")
    coeffs["thrust_tilt_rad"] = coefficient(
        p.thrust_tilt, se.get("thrust_tilt"), "rad, thrust axis -(t_x, t_y, 1) body FRD"
    )
    coeffs["drag_quadratic_per_m"] = coefficient(
        p.drag_quadratic_per_m, se.get("drag_quadratic"), "1/m, body FRD"
    )
    coeffs["moment_offset_rad_s2"] = coefficient(
        p.moment_offset, se.get("moment_offset"), "rad/s^2, body FRD (output-error fit)"
    )
    coeffs["rate_damping_per_s"] = coefficient(
        p.rate_damping_per_s, se.get("rate_damping"), "1/s, body FRD (output-error fit)"
    )
    coeffs["accel_ext_m_s2"] = coefficient(
        p.accel_ext_per_flight,
        se.get("accel_ext"),
        "m/s^2 NED, per training flight (predictions use their mean)",
    )
    return coeffs


def _state(p: GreyBoxParams, control_kind: str) -> dict[str, Any]:
    """Everything `params_from_record` needs to rebuild the record."""
    return {
        "vehicle": p.vehicle.to_dict(),
        "inertia_kg_m2": p.inertia_kg_m2,
        "thrust_coef": p.thrust_coef,
        "collective_gain": p.collective_gain,
        "moment_gain": p.moment_gain,
        "vbat_exponent": p.vbat_exponent,
        "vbat_ref_v": p.vbat_ref_v,
        "vbat_mode": p.vbat_mode,
        "vbat_offset": p.vbat_offset,
        "motor_gain": p.motor_gain,
        "thrust_tilt": p.thrust_tilt,
        "drag_per_s": p.drag_per_s,
        "drag_quadratic_per_m": p.drag_quadratic_per_m,
        "accel_ext_m_s2": p.accel_ext_m_s2,
        "accel_ext_per_flight": p.accel_ext_per_flight,
        "moment_offset": p.moment_offset,
        "rate_damping_per_s": p.rate_damping_per_s,
        # an unidentifiable coefficient (an infinite standard error, e.g. a motor lag from
        # motor outputs logged at 10 Hz) is stored as null: model.json holds no inf or nan
        "stderr": {k: _finite_or_none(v) for k, v in p.stderr.items()},
        "attitude_loop": p.loop.to_state() if control_kind == ATTITUDE_KIND and p.loop else None,
    }


def _finite_or_none(value: Any) -> Any:
    """A standard error as model.json stores it: non-finite values as None."""
    if value is None:
        return None
    values = np.asarray(value, dtype=float)
    if values.ndim == 0:
        return float(values) if np.isfinite(values) else None
    return [float(v) if np.isfinite(v) else None for v in values.ravel()]


def params_from_record(
    record: Mapping[str, Any],
    input_columns: Sequence[str],
    control_kind: str,
    control_normalisation: Mapping[str, Any] | None,
) -> GreyBoxParams:
    """The parameter record of a grey-box's model.json record (or one nested in another
    family's).

    Parameters
    ----------
    record
        The record: its ``state`` and ``input_lag_s``.
    input_columns
        The model's input columns, in order.
    control_kind
        The model's control kind.
    control_normalisation
        The model's control normalisation record; None for a legacy model on raw commands,
        which it normalises inside by the vehicle file's range.
    """
    st = record["state"]
    vehicle = vehicle_from_dict(st["vehicle"])
    if control_normalisation is None:
        # a legacy model: raw commands, normalised inside by the vehicle's range
        offset, span = vehicle.command_min, vehicle.command_max - vehicle.command_min
    else:
        offset, span = 0.0, 1.0
    arrays = {key: np.asarray(st[key], dtype=float) for key in _ARRAYS}
    arrays.update({key: np.asarray(st.get(key, np.zeros(3)), dtype=float) for key in _ARRAYS_SINCE})
    # model folders written before these coefficients existed lack them
    legacy_mode = "power" if "vbat" in input_columns else "none"
    n_mot = vehicle.n_motors if control_kind == "motors" else 0
    lag = record.get("input_lag_s")
    loop = st.get("attitude_loop")
    return GreyBoxParams(
        vehicle=vehicle,
        input_lag_s=np.zeros(len(input_columns)) if lag is None else np.asarray(lag, dtype=float),
        collective_gain=float(st["collective_gain"]),
        motor_gain=np.asarray(st.get("motor_gain", np.ones(n_mot)), dtype=float),
        thrust_tilt=np.asarray(st.get("thrust_tilt", np.zeros(2)), dtype=float),
        vbat_mode=str(st.get("vbat_mode", legacy_mode)),
        vbat_exponent=float(st["vbat_exponent"]),
        vbat_ref_v=float(st["vbat_ref_v"]),
        vbat_offset=float(st.get("vbat_offset", 0.0)),
        stderr={
            k: (np.asarray(v, dtype=float) if isinstance(v, list) else v)
            for k, v in st["stderr"].items()
        },
        command_offset=offset,
        command_span=span,
        loop=None if loop is None else AttitudeLoop.from_state(loop),
        **arrays,
    )
