"""One control space: commands normalised by each dataset's declared range.

Every model sees its commands normalised by the range that the dataset's own metadata declares
(``controls.range``: the profile's, the mapping's or the vehicle file's), never by a range
estimated from the data, so that flights of one vehicle logged by different stacks (PWM through
mavros, normalised commands through PX4) pool in one fit. The rule, per control kind:

==================  =====================================================================
kind                what the model sees
==================  =====================================================================
``motors``          each command mapped to [0, 1] by its declared ``[lo, hi]``
``attitude_thrust`` ``u1`` (collective thrust) mapped to [0, 1] by its declared range;
                    the attitude (``qsp_*``, signs made continuous in time) and body-rate
                    (``wsp_*``) setpoints as logged
``wrench_si``       as logged (SI units)
``wrench_normalised`` as logged (already normalised: ``u1`` in [0, 1], ``u2..u4`` in [-1, 1])
==================  =====================================================================

Exogenous inputs (``vbat``) are never normalised. The raw values stay in the dataset; only what
a model is given changes. A model records the rule and the ranges it was trained with
(`normalisation_record`, ``control_normalisation`` in model.json) and, at predict time, applies
each dataset's own range (`normalised_columns`), so a model fitted on a PWM bag predicts a
PX4 log of the same vehicle. A model folder written before this rule has no record: it is
taken as trained on raw commands (`LEGACY_WARNING`), and is given raw commands.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from sysid.dataset import FlightDataset
from sysid.errors import FitError

RULE = "declared range"
SETPOINT_QUATERNION = ("qsp_w", "qsp_x", "qsp_y", "qsp_z")
# The kinds whose first column (motors: every column) is mapped to [0, 1] by its range.
NORMALISED_KINDS = ("motors", "attitude_thrust")
UNDECLARED_SLACK = 0.05  # how far outside [0, 1] undeclared commands may stray (noise)
LEGACY_WARNING = (
    "{path}: model.json has no control_normalisation record (written before sysid normalised "
    "commands by each dataset's declared range); it is given raw commands, as it was trained, "
    "so it cannot pool or predict flights whose command range differs: refit it"
)


def declared_ranges(dataset: FlightDataset) -> np.ndarray | None:
    """The declared range ``(m_c, 2)`` of each control column, or None where none is declared.

    Parameters
    ----------
    dataset
        A flight; its ``controls.range`` is one ``[lo, hi]`` for every column, one per
        column, or absent.
    """
    controls = dataset.meta.controls
    rng = controls.range
    if rng is None:
        return None
    arr = np.asarray(rng, dtype=float)
    n = len(controls.columns)
    if arr.shape == (2,):
        return np.repeat(arr[None, :], n, axis=0)
    if arr.shape == (n, 2):
        return arr
    return None


def command_scaling(
    dataset: FlightDataset, columns: Sequence[str]
) -> tuple[np.ndarray, np.ndarray]:
    """Offset and scale ``(len(columns),)`` each: the model sees ``(raw - offset) / scale``.

    Parameters
    ----------
    dataset
        The flight whose declared range applies.
    columns
        Input columns in the model's order: controls, then exogenous signals (identity).

    Raises
    ------
    FitError
        A motor (or collective-thrust) column without a declared range, or with an empty one.
    """
    offset, scale = np.zeros(len(columns)), np.ones(len(columns))
    normalised = _normalised_names(dataset)
    if not normalised:
        return offset, scale
    kind, controls = dataset.control_kind, list(dataset.control_columns)
    ranges = declared_ranges(dataset)
    for j, name in enumerate(columns):
        if name not in normalised:
            continue
        if ranges is None:
            # No range declared: commands already in [0, 1] are taken as normalised (the
            # schema's unit of a collective thrust); anything else cannot be placed.
            values = dataset.columns([name])
            if np.nanmin(values) >= -UNDECLARED_SLACK and np.nanmax(values) <= 1 + UNDECLARED_SLACK:
                continue
            raise FitError(
                f"{dataset.name}: {kind} command {name!r} has no declared range in the "
                "metadata (controls.range) and its values are not in [0, 1]; models normalise "
                "commands by that range: re-ingest with --vehicle FILE or a mapping that "
                "states the range"
            )
        lo, hi = ranges[controls.index(name)]
        if not hi > lo:
            raise FitError(
                f"{dataset.name}: declared range [{lo}, {hi}] of {name!r} is empty; fix the "
                "profile, mapping or vehicle file"
            )
        offset[j], scale[j] = lo, hi - lo
    return offset, scale


def _normalised_names(dataset: FlightDataset) -> list[str]:
    """The control columns of `dataset` that are mapped to [0, 1] (see the module docstring)."""
    controls = list(dataset.control_columns)
    if dataset.control_kind == "motors":
        return controls
    return controls[:1] if dataset.control_kind == "attitude_thrust" else []


def normalised_columns(dataset: FlightDataset, columns: Sequence[str]) -> np.ndarray:
    """The named input columns ``(n, len(columns))`` in the model's control space.

    Parameters
    ----------
    dataset
        A flight holding every one of `columns`.
    columns
        Input columns: controls, then exogenous signals.
    """
    raw = dataset.columns(columns)
    offset, scale = command_scaling(dataset, columns)
    out = (raw - offset) / scale
    if all(c in columns for c in SETPOINT_QUATERNION):
        idx = [list(columns).index(c) for c in SETPOINT_QUATERNION]
        out[:, idx] = continuous_quaternions(out[:, idx])
    return out


def continuous_quaternions(q: np.ndarray) -> np.ndarray:
    """Quaternions ``(n, 4)`` with the sign of each chosen so that consecutive ones agree
    (``q . q_prev >= 0``) and the first has ``w >= 0``: the same attitudes, so that a lag
    filter on the components (a model's input lag) sees no jumps where a log flips the sign.

    Parameters
    ----------
    q
        Quaternions, scalar first (a setpoint ``qsp_w .. qsp_z``).
    """
    q = np.array(q, dtype=float)
    if len(q) == 0:
        return q
    flips = np.einsum("ij,ij->i", q[1:], q[:-1]) < 0
    sign = np.concatenate([[1.0], np.where(np.cumsum(flips) % 2 == 1, -1.0, 1.0)])
    q *= sign[:, None]
    return -q if q[0, 0] < 0 else q


def normalisation_record(
    datasets: Sequence[FlightDataset], columns: Sequence[str]
) -> dict[str, Any]:
    """What model.json records under ``control_normalisation``: the rule and the ranges used.

    Parameters
    ----------
    datasets
        The training (and validation) flights, of one control kind.
    columns
        The model's input columns.

    Returns
    -------
    dict
        ``rule`` (``"declared range"``), ``kind``, ``normalised_columns`` (those mapped to
        [0, 1]), and ``ranges``: one entry per distinct declared range, ``{"range": [[lo, hi],
        ...] per normalised column (null: none declared, taken as [0, 1]), "flights": [names]}``.
    """
    kind = datasets[0].control_kind if datasets else "none"
    groups: dict[str, dict[str, Any]] = {}
    chosen: list[str] = []
    for ds in datasets:
        offset, scale = command_scaling(ds, columns)
        idx = [j for j, c in enumerate(columns) if c in _normalised_names(ds)]
        chosen = [columns[j] for j in idx]
        rng = [[float(offset[j]), float(offset[j] + scale[j])] for j in idx]
        if declared_ranges(ds) is None:
            rng = None  # taken as normalised already (no range declared)
        key = repr(rng)
        groups.setdefault(key, {"range": rng, "flights": []})["flights"].append(ds.name)
    return {
        "rule": RULE,
        "kind": kind,
        "normalised_columns": chosen,
        "ranges": list(groups.values()),
    }


def known_record(kind: str, columns: Sequence[str]) -> dict[str, Any]:
    """The record of a model built from known parameters (no training flights).

    Parameters
    ----------
    kind
        Control kind.
    columns
        The model's control columns.
    """
    normalised = list(columns) if kind == "motors" else list(columns[:1])
    return {
        "rule": RULE,
        "kind": kind,
        "normalised_columns": normalised if kind in NORMALISED_KINDS else [],
        "ranges": [],
    }


__all__ = [
    "LEGACY_WARNING",
    "NORMALISED_KINDS",
    "RULE",
    "command_scaling",
    "continuous_quaternions",
    "declared_ranges",
    "known_record",
    "normalisation_record",
    "normalised_columns",
]
