"""Export a fitted grey-box as a simulator's vehicle file (`sysid export`): a PX4 gz-sim SDF,
an ArduPilot SITL frame JSON or a YAML of every coefficient. The files are read back by
`sysid.vehicles.formats` (``sysid simulate --vehicle FILE``)."""

from sysid.vehicle_export.export import EXPORTABLE, ExportResult, export_model
from sysid.vehicle_export.formats import FORMATS, SET_KEYS
from sysid.vehicle_export.quantities import ExportError, Quantity, VehicleQuantities

__all__ = [
    "EXPORTABLE",
    "FORMATS",
    "SET_KEYS",
    "ExportError",
    "ExportResult",
    "Quantity",
    "VehicleQuantities",
    "export_model",
]
