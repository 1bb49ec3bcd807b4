"""`export_model`: a fitted grey-box's folder to a simulator vehicle file (`sysid export`)."""

from __future__ import annotations

import os
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from sysid.atomic import atomic_write_text
from sysid.vehicle_export.formats import (
    FORMATS,
    REPRESENTATION_WARN,
    SET_KEYS,
    write_ardupilot_json,
    write_gz_sdf,
    write_yaml,
)
from sysid.vehicle_export.quantities import ExportError, VehicleQuantities, vehicle_quantities

EXPORTABLE = ("greybox", "greybox-wind")
SUFFIXES = {"gz-sdf": ".sdf", "ardupilot-json": ".json", "yaml": ".yaml"}


@dataclass(frozen=True)
class ExportResult:
    """What `export_model` wrote: the file, the quantities, the worst thrust error over the
    flown band, and findings (the representation warning among them)."""

    path: Path
    quantities: VehicleQuantities
    representation_error: float
    notes: tuple[str, ...]


def export_model(
    model_dir: str | os.PathLike[str],
    fmt: str,
    output: str | os.PathLike[str],
    *,
    mass_kg: float | None = None,
    given: Mapping[str, float] | None = None,
    vbat_v: float | None = None,
    vehicle: str | os.PathLike[str] | None = None,
    strict: bool = False,
    force: bool = False,
) -> ExportResult:
    """Write the grey-box in `model_dir` as a `fmt` vehicle file at `output`.

    Parameters
    ----------
    model_dir
        A folder `sysid fit` wrote for ``greybox`` or ``greybox-wind`` on motor commands.
    fmt
        ``gz-sdf``, ``ardupilot-json`` or ``yaml``.
    output
        The file to write; an existing one is refused unless `force`.
    mass_kg
        The vehicle's mass (kg), overriding the vehicle file's.
    given
        ``--set`` values by the format's field names (`SET_KEYS`).
    vbat_v
        The battery voltage at which the thrust is stated (V); None for the flights' mean.
    vehicle
        A vehicle name or TOML giving mass, inertia and rotor positions to a model fitted
        without a vehicle file (motors in the model's order).
    strict
        Refuse (write nothing) where the thrust curve misses the identified one by more than
        3 % somewhere over the flown band; otherwise a warning.
    force
        Replace an existing `output`.

    Raises
    ------
    ExportError
        Unknown format or ``--set`` key, an existing output without `force`, a family that
        is not a grey-box, a model without a mass, or (`strict`) a poor representation.
    """
    from sysid.models import load_model
    from sysid.models.greybox import GreyBox
    from sysid.models.greybox_wind import GreyBoxWind
    from sysid.vehicles import load_vehicle

    if fmt not in FORMATS:
        raise ExportError(f"export: unknown format {fmt!r}; use one of {', '.join(FORMATS)}")
    given = dict(given or {})
    unknown = sorted(set(given) - set(SET_KEYS[fmt]))
    if unknown:
        raise ExportError(
            f"export: --set {', '.join(unknown)} is no field of {fmt}; its keys are "
            f"{', '.join(SET_KEYS[fmt])}"
        )
    output = Path(output)
    if output.exists() and not force:
        raise ExportError(f"export: {output} exists; pass --force to replace it")
    from sysid.models.base import read_model_folder

    family = read_model_folder(model_dir)[0]["family"]
    if family not in EXPORTABLE:
        raise ExportError(
            f"export: {model_dir} holds a {family!r} model; only the physical grey-box "
            f"families ({', '.join(EXPORTABLE)}) have coefficients a simulator takes: fit "
            "`sysid fit --model greybox` and export that folder"
        )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # a legacy folder: its rule is not used
        model = load_model(model_dir)
    greybox = model.base_ if isinstance(model, GreyBoxWind) else model
    assert isinstance(greybox, GreyBox)
    params = greybox.params_
    if isinstance(model, GreyBoxWind):
        # still air: the wind model scales the base's collective force by (1 + k_A) and
        # leaves its angular accelerations; the moment gains shrink by as much, so that the
        # exported torque per command over the inertia stays the fitted model's
        k_a = float(model.shared_[5])
        params = params.replace(
            thrust_coef=params.thrust_coef * (1.0 + k_a),
            moment_gain=params.moment_gain / (1.0 + k_a),
        )
    flights = tuple(str(d.get("name", "")) for d in getattr(model, "training_data_", []))
    quantities = vehicle_quantities(
        params,
        greybox.identification_,
        flights,
        mass_kg=mass_kg,
        given={k: v for k, v in given.items() if k in ("mass", "ixx", "iyy", "izz")},
        vbat_v=vbat_v,
        geometry=None if vehicle is None else load_vehicle(vehicle),
    )
    if fmt == "gz-sdf":
        written = write_gz_sdf(quantities, given)
    elif fmt == "ardupilot-json":
        written = write_ardupilot_json(quantities, given, _pwm_range(model))
    else:
        record, _ = read_model_folder(model_dir)
        written = write_yaml(quantities, record.get("coefficients", {}), record)
    notes = list(written.notes)
    if written.representation_error > REPRESENTATION_WARN:
        message = (
            f"export: the {fmt} thrust curve misses the identified one by up to "
            f"{100 * written.representation_error:.1f} % over the flown band (above 3 %)"
        )
        if strict:
            raise ExportError(message + "; nothing written (--strict)")
        notes.append(message)
    atomic_write_text(output, written.text)
    return ExportResult(output, quantities, written.representation_error, tuple(notes))


def _pwm_range(model) -> tuple[float, float]:
    """The declared command range the model normalised by; (1000, 2000) for normalised."""
    norm = model.control_normalisation_ or {}
    ranges = norm.get("ranges") or []
    if ranges and ranges[0].get("range"):
        lo, hi = ranges[0]["range"][0]
        if hi - lo > 10:  # PWM-like units
            return float(lo), float(hi)
    return 1000.0, 2000.0
