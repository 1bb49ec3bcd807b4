"""Fitted grey-box physics against the simulator's truth, for simulated held-out flights.

Ingest carries a simulated log's sidecar (``<log>.sim.json``) into the dataset metadata under
``sim_truth``; no model reads it. Here, in validation, every grey-box (and the grey-box part
of a hybrid) is compared with it:

- the thrust map: each motor's specific thrust (m/s^2) at the 5th, 50th and 95th percentile
  of the commands flown (normalised to [0, 1] by each flight's declared range), the truth
  scaled to the model's reference battery voltage;
- the moment gains per axis: with a vehicle file's geometry, ``m / J_x``, ``m / J_y`` and
  ``m k_yaw / J_z``; with a geometry taken from the data (vehicle unknown), per unit arm,
  against the truth's gain times its mean arm on that axis.

- the thrust map's slope at the median command, and the moment per unit command per axis (the
  gain times that slope): the angular accelerations determine only that product, so where
  the flights do not fix the slope its error shows in the gains, in the opposite direction,
  while the product stays right.

A quantity the model names as not identified is compared but marked so (a constant-yaw flight
does not excite the yaw gain). The rows go to ``metrics.json`` as ``truth_comparison``; the
report only renders them.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from sysid.dataset import FlightDataset
from sysid.models.base import model_inputs
from sysid.models.greybox import GreyBox, motor_geometry
from sysid.sim.truth import SidecarError, greybox_parameters
from sysid.validate.results import TruthComparison
from sysid.vehicles import load_vehicle, vehicle_from_dict

PERCENTILES = (5, 50, 95)
AXES = ("roll", "pitch", "yaw")


def _physics(model: Any) -> GreyBox | None:
    """The grey-box of a model: itself, a hybrid's physics part, or None."""
    if isinstance(model, GreyBox):
        return model
    physics = getattr(model, "physics_", None)
    return physics if isinstance(physics, GreyBox) else None


def truth_comparison(
    models: Sequence[tuple[str, Any]], flights: Sequence[FlightDataset]
) -> list[TruthComparison]:
    """Rows comparing each motor-command grey-box with the truth of the simulated `flights`.

    Parameters
    ----------
    models
        ``(name, model)`` pairs; those without a grey-box of motor commands are skipped.
    flights
        Held-out flights; those without ``sim_truth`` in their metadata are skipped.

    Returns
    -------
    One `TruthComparison` per model, quantity and flight group sharing one truth; empty when
    no flight is simulated.
    """
    groups: dict[str, tuple[dict[str, Any], list[FlightDataset]]] = {}
    for ds in flights:
        truth = ds.meta.sim_truth
        if truth:
            key = repr(sorted(truth.get("vehicle", {}).items())) + repr(truth.get("thrust_map"))
            key += repr(truth.get("esc")) + repr(truth.get("log_command_range"))
            groups.setdefault(key, (truth, []))[1].append(ds)
    rows: list[TruthComparison] = []
    for name, model in models:
        physics = _physics(model)
        if physics is None or physics.control_kind_ != "motors":
            continue
        if physics.control_normalisation_ is None:
            continue  # a legacy model on raw commands: its map is not in [0, 1]
        for sidecar, group in groups.values():
            try:
                truth = greybox_parameters(sidecar)
            except (SidecarError, KeyError, TypeError, ValueError):
                continue
            truth["thrust_coef_m_s2"] = _in_declared_range(truth, sidecar, group[0])
            flights_label = ", ".join(ds.name for ds in group)
            n_mot = physics.vehicle_.n_motors
            u = np.concatenate([model_inputs(physics, ds)[:, :n_mot] for ds in group])
            rows += _thrust_rows(name, physics, u, truth, flights_label)
            gains = _gain_rows(name, physics, truth, flights_label)
            rows += gains + _slope_rows(name, physics, u, truth, gains, flights_label)
    return rows


def _in_declared_range(
    truth: dict[str, Any], sidecar: dict[str, Any], ds: FlightDataset
) -> list[float]:
    """The truth's thrust polynomial in the command as the model sees it: normalised by the
    dataset's declared range, where the log wrote the vehicle's range elsewhere (a PWM span,
    ``log_command_range``)."""
    coef = list(truth["thrust_coef_m_s2"])
    ends = sidecar.get("log_command_range")
    declared = ds.meta.controls.range
    if not ends or not declared:
        return coef
    lo, hi = np.asarray(declared, dtype=float).reshape(-1, 2)[0]
    a, b = (float(v) for v in ends)
    # c_vehicle = (lo + c (hi - lo) - a) / (b - a)
    inner = np.polynomial.Polynomial([(lo - a) / (b - a), (hi - lo) / (b - a)])
    composed = np.polynomial.Polynomial(coef)(inner).coef
    out = np.zeros(3)
    out[: min(3, len(composed))] = composed[:3]
    return out.tolist()


def _slope(coef: Sequence[float], c: float) -> float:
    """d/dc of the thrust polynomial with coefficients `coef` (k0, k1, k2) at `c`."""
    return float(coef[1] + 2.0 * coef[2] * c)


def _slope_rows(
    name: str,
    model: GreyBox,
    u: np.ndarray,
    truth: dict[str, Any],
    gains: list[TruthComparison],
    label: str,
) -> list[TruthComparison]:
    c = float(np.median(u))
    scale = _battery_scale(model, truth)
    fitted = _slope(model.thrust_coef_, c)
    true = _slope(truth["thrust_coef_m_s2"], c) * scale
    out = [
        TruthComparison(
            model=name,
            flights=label,
            quantity=f"thrust slope at c = {c:.3f} (p50)",
            unit="m/s^2 per motor per unit command",
            fitted=fitted,
            truth=true,
            identified=True,
        )
    ]
    for row, axis in zip(gains, AXES, strict=True):
        out.append(
            TruthComparison(
                model=name,
                flights=label,
                quantity=f"moment per unit command {axis} (gain x slope)",
                unit=f"({row.unit}) x m/s^2",
                fitted=row.fitted * fitted,
                truth=row.truth * true,
                identified=row.identified,
            )
        )
    return out


def _battery_scale(model: GreyBox, truth: dict[str, Any]) -> float:
    """The truth's thrust at the model's reference battery voltage, relative to its own."""
    vref = truth.get("vbat_ref_v")
    return (model.vbat_ref_v_ / vref) ** 2 if vref and model.vbat_mode_ != "none" else 1.0


def _thrust_rows(
    name: str, model: GreyBox, u: np.ndarray, truth: dict[str, Any], label: str
) -> list[TruthComparison]:
    """The thrust map at percentiles of the motor commands flown, `u` ``(n, n_motors)``."""
    scale = _battery_scale(model, truth)
    out = []
    for p, c in zip(PERCENTILES, np.percentile(u, PERCENTILES), strict=True):
        fitted = float(np.polynomial.polynomial.polyval(c, model.thrust_coef_))
        true = float(np.polynomial.polynomial.polyval(c, truth["thrust_coef_m_s2"]) * scale)
        out.append(
            TruthComparison(
                model=name,
                flights=label,
                quantity=f"thrust at c = {c:.3f} (p{p})",
                unit="m/s^2 per motor",
                fitted=fitted,
                truth=true,
                identified=True,
            )
        )
    return out


def _gain_rows(
    name: str, model: GreyBox, truth: dict[str, Any], label: str
) -> list[TruthComparison]:
    true = np.asarray(truth["moment_gain"], dtype=float)
    from_data = model.vehicle_.source == "data"
    unit = "1/m^2 (roll, pitch), 1/m (yaw)"
    if from_data:
        # the data's geometry has a mean arm of 1: compare the gain times the true mean arm
        vdef = truth["vehicle"]
        vehicle = vehicle_from_dict(vdef) if isinstance(vdef, dict) else load_vehicle(str(vdef))
        true = true * np.abs(motor_geometry(vehicle)).mean(axis=1)
        unit = "rad/s^2 per m/s^2 of one motor, per unit arm"
    record = getattr(model, "identification_", None) or {}
    unidentified = " ".join(record.get("not_identified", []))
    return [
        TruthComparison(
            model=name,
            flights=label,
            quantity=f"moment gain {axis}",
            unit=unit,
            fitted=float(model.moment_gain_[r]),
            truth=float(true[r]),
            identified=f"moment_gain[{r}]" not in unidentified,
        )
        for r, axis in enumerate(AXES)
    ]
