"""Which vehicle a grey-box starts from: a hyperparameter, the flights' metadata, or none.

The flights' metadata is read one way, through `DatasetMeta`'s attributes: ``meta.vehicle``
(the name, ``unknown`` when the log did not tell) and ``meta.vehicle_params`` (the vehicle
file ingest read, when it read one).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from sysid.dataset import FlightDataset
from sysid.errors import FitError
from sysid.vehicles import Vehicle, load_vehicle, vehicle_from_dict


def resolve_vehicle(vehicle: str | None, train: Sequence[FlightDataset]) -> Vehicle | None:
    """The vehicle file's vehicle, or None when the flights say ``vehicle unknown``.

    Parameters
    ----------
    vehicle
        `GreyBox`'s ``vehicle`` hyperparameter: a built-in name or a TOML path; None takes
        the training flights' own.
    train
        The training flights: one vehicle name among them, with the vehicle file ingest read
        (``vehicle_params``) or a built-in name.

    Raises
    ------
    FitError
        The flights name several vehicles, or some name one and others none.
    """
    if vehicle is not None:
        return load_vehicle(vehicle)
    names = {ds.meta.vehicle for ds in train}
    if names == {"unknown"}:
        return None
    if len(names) != 1:
        raise FitError(
            f"greybox: training flights name vehicle(s) {sorted(names)} in their metadata; "
            "give one with GreyBox(vehicle=NAME_OR_TOML)"
        )
    params = train[0].meta.vehicle_params
    return vehicle_from_dict(params) if params else load_vehicle(names.pop())


def as_vehicle(vehicle: str | Vehicle | Mapping[str, Any]) -> Vehicle:
    """A `Vehicle` from a name, a TOML path, a `Vehicle.to_dict` dict or a `Vehicle`.

    Parameters
    ----------
    vehicle
        The vehicle, in any of those forms.
    """
    if isinstance(vehicle, Vehicle):
        return vehicle
    if isinstance(vehicle, Mapping):
        return vehicle_from_dict(vehicle)
    return load_vehicle(str(vehicle))


def default_columns(vehicle: Vehicle, control_kind: str) -> tuple[str, ...]:
    """``m1 .. mN`` for motor commands, ``u1 .. u4`` for a wrench.

    Parameters
    ----------
    vehicle
        The vehicle (its motor count).
    control_kind
        ``motors`` or a wrench kind.
    """
    if control_kind == "motors":
        return tuple(f"m{i}" for i in range(1, vehicle.n_motors + 1))
    return ("u1", "u2", "u3", "u4")
