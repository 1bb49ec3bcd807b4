"""The motor geometry a grey-box fit takes from the data: motor order, spin and arms.

A vehicle file is taken as a starting value only. Before the nonlinear fit, the angular
accelerations are regressed on each motor's specific thrust (m/s^2) with a free mixer
``B`` ``(3, N)`` (rad/s^2 per m/s^2 of motor ``i``): the moment response of each motor on each
axis, as the data shows it. Then:

- with a vehicle file, each logged motor column is matched to the vehicle motor whose geometry
  (rows ``-y``, ``x``, ``-spin`` of `motor_geometry`) its column of ``B`` resembles most (an
  assignment over the identified axes); a match other than the identity is a wrong motor order,
  a yaw sign against the file's spin a flipped spin. Both are reported, and the fit continues
  with the corrected geometry;
- without one (``vehicle unknown``), the geometry is ``B`` itself scaled to a mean arm of 1 per
  axis: positions in arm units, spins from the yaw signs, mass 1 and isotropic inertia (so the
  gyroscopic term drops out); the thrust map and the moment gains are then mass-normalised,
  per unit arm, and the model says so.

An axis whose row of ``B`` is not significant (`AXIS_T_MIN`) is not identified: it does not
vote in the matching, and a spin cannot be checked on an unidentified yaw axis.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import linear_sum_assignment

from sysid.models.base import autocorrelation_factor
from sysid.models.greybox._params import motor_geometry
from sysid.vehicles import Vehicle

AXES = ("roll", "pitch", "yaw")
# A row of B counts as identified when its coefficients are, on average, this many standard
# errors from 0 (a t statistic; residuals are autocorrelated, so the bar is high).
AXIS_T_MIN = 8.0


@dataclass
class GeometryCheck:
    """What the data says of the motor geometry, and the geometry the fit uses.

    Attributes
    ----------
    source
        ``"vehicle file NAME"`` or ``"from the data (vehicle unknown)"``.
    order
        ``order[i]``: the vehicle motor (0-based) that logged motor column ``i`` behaves as.
    spin_flipped
        Logged motor columns (0-based) whose yaw response has the sign opposite to the file's.
    identified_axes
        Per axis (roll, pitch, yaw): whether the data determine its moment response.
    findings
        Sentences for the fit summary, the model.json and the report.
    """

    source: str
    order: list[int]
    spin_flipped: list[int] = field(default_factory=list)
    identified_axes: tuple[bool, bool, bool] = (True, True, True)
    findings: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, object]:
        return {
            "source": self.source,
            "order": self.order,
            "spin_flipped": self.spin_flipped,
            "identified_axes": dict(zip(AXES, map(bool, self.identified_axes), strict=True)),
            "findings": self.findings,
        }


def free_mixer(a: np.ndarray, ang: np.ndarray, flight: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares mixer ``B`` ``(3, N)`` with ``ang ~ a B^T`` and its t statistics.

    Parameters
    ----------
    a
        Specific thrust per motor ``(n, N)`` (m/s^2), through the motor lag.
    ang
        Angular accelerations less the thrust-free part ``(n, 3)`` (rad/s^2, body FRD).
    flight
        Flight index of each row ``(n,)``, for the autocorrelation of the residuals.
    """
    # An intercept per axis takes up trims (a centre of mass off the geometric centre).
    design = np.column_stack([a, np.ones(len(a))])
    coef, *_ = np.linalg.lstsq(design, ang, rcond=None)
    r = ang - design @ coef
    dof = max(len(a) - design.shape[1], 1)
    cov = np.linalg.pinv(design.T @ design)
    # residual variance per axis, inflated for autocorrelation (`autocorrelation_factor`)
    kappa = np.array([autocorrelation_factor(r[:, k], flight) for k in range(3)])
    se = np.sqrt(np.outer(np.diag(cov)[:-1], (r**2).sum(axis=0) / dof * kappa))  # (N, 3)
    b = coef[:-1].T
    t = np.abs(b) / np.where(se.T > 0, se.T, np.inf)
    return b, t


def check_geometry(
    b: np.ndarray, t: np.ndarray, vehicle: Vehicle | None
) -> tuple[GeometryCheck, Vehicle]:
    """Match the data's mixer to the vehicle file, or build a geometry from the data.

    Parameters
    ----------
    b, t
        Free mixer ``(3, N)`` and its t statistics (`free_mixer`).
    vehicle
        The vehicle file's vehicle, or None when the dataset names none.

    Returns
    -------
    The check, and the vehicle to fit with: the file's with its motors reordered and spins
    corrected where the data say so, or one made from the data.
    """
    n = b.shape[1]
    identified = tuple(bool(np.mean(t[r]) >= AXIS_T_MIN) for r in range(3))
    if vehicle is None:
        return _from_data(b, identified)
    geometry = motor_geometry(vehicle)
    rows = [r for r in range(3) if identified[r]]
    order = list(range(n))
    findings: list[str] = []
    if rows:
        bn = b[rows] / np.sqrt((b[rows] ** 2).mean(axis=1, keepdims=True))
        gn = geometry[rows] / np.sqrt((geometry[rows] ** 2).mean(axis=1, keepdims=True))
        score = bn.T @ gn  # (data motor, vehicle motor)
        _, best = linear_sum_assignment(-score)
        order = [int(j) for j in best]
    if order != list(range(n)):
        findings.append(
            f"motor order: logged motor columns m1..m{n} respond as the vehicle file's motors "
            f"{', '.join(f'm{j + 1}' for j in order)}; the fit uses the order the data show: "
            "fix the vehicle file's [[motors]] order (or the log's channel mapping)"
        )
    spin = vehicle.spin[order].copy()
    flipped: list[int] = []
    if identified[2]:
        # the yaw row of the geometry is -spin: the data's yaw sign gives the spin
        flipped = [i for i in range(n) if np.sign(b[2, i]) != np.sign(-spin[i])]
        if flipped:
            names = ", ".join(f"m{i + 1}" for i in flipped)
            findings.append(
                f"mixer sign: the yaw response of {names} has the sign opposite to the vehicle "
                "file's spin; the fit uses the spin the data show: fix spin in the vehicle file"
            )
            spin[flipped] = -spin[flipped]
    else:
        findings.append(
            "yaw: the flights do not excite the yaw moments, so the spin directions and the yaw "
            "gain are not identified (the vehicle file's spins are kept)"
        )
    check = GeometryCheck(f"vehicle file {vehicle.name}", order, flipped, identified, findings)
    return check, _reordered(vehicle, order, spin)


def placeholder_vehicle(n_columns: int, kind: str) -> Vehicle:
    """A stand-in for an unknown vehicle until the data give its geometry: mass 1, isotropic
    inertia, `n_columns` motors (4 for a wrench, whose geometry is not used).

    Parameters
    ----------
    n_columns
        Number of control columns.
    kind
        Control kind.
    """
    n = n_columns if kind == "motors" else 4
    return _from_data(np.ones((3, n)), (True, True, True))[1]


def _reordered(vehicle: Vehicle, order: list[int], spin: np.ndarray) -> Vehicle:
    """`vehicle` with motor ``i`` at the file's motor ``order[i]`` and the given spins."""
    return replace(vehicle, motor_positions_m=vehicle.motor_positions_m[order].copy(), spin=spin)


def _from_data(b: np.ndarray, identified: tuple[bool, bool, bool]) -> tuple[GeometryCheck, Vehicle]:
    """A geometry in arm units from the free mixer, mass 1 and isotropic inertia."""
    n = b.shape[1]
    arm = np.abs(b).mean(axis=1)
    arm = np.where(arm > 0, arm, 1.0)
    unit = b / arm[:, None]  # rows -y, x, -spin, each of mean magnitude 1
    positions = np.column_stack([unit[1], -unit[0], np.zeros(n)])
    spin = -np.sign(unit[2])
    spin[spin == 0] = 1.0
    vehicle = Vehicle(
        name="unknown",
        mass_kg=1.0,
        inertia_kg_m2=(1.0, 1.0, 1.0),
        motor_positions_m=positions,
        spin=spin,
        command_unit="normalised",
        command_min=0.0,
        command_max=1.0,
        description="geometry from the data's moment responses (vehicle unknown)",
        source="data",
    )
    findings = [
        "vehicle unknown: thrust map and moment gains are mass-normalised; the motor geometry "
        "comes from the data's moment responses (positions in arm units, spins from the yaw "
        "response), the inertia is unknown so the gyroscopic term is left out"
    ]
    if not identified[2]:
        findings.append(
            "yaw: the flights do not excite the yaw moments, so the spin directions and the yaw "
            "gain are not identified"
        )
    check = GeometryCheck("from the data (vehicle unknown)", list(range(n)), [], identified)
    check.findings = findings
    return check, vehicle
