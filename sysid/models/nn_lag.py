"""The input lag of the network families (`sysid.models.nn`): given, or estimated from the data.

A net has no memory, so it cannot learn a motor's first-order lag: without it, the lagged
moments are learnt as attitude and rate terms the vehicle does not have (ARCHITECTURE.md,
"The networks' input lag"). The lag is applied to the control columns before the nets.

``input_lag_s="auto"`` takes it from the training flights: the motor lag of an equation-error
grey-box fitted on them (`sysid.models.greybox.GreyBox`, ``objective="equation"``; the
output-error grey-box keeps that same lag, so this is the lag the grey-box and the hybrid use).
It is kept where the data identify it: motor or wrench controls, a fit that succeeds, the lag
off its bounds and at least `LAG_T_MIN` standard errors from zero. Otherwise the nets take no
lag, and `LagChoice.why` says why (model.json's ``state.input_lag``, the fit summary's notes).
A number is taken as given; 0, the default, is none ("auto" made the networks' 0.5 s attitude
worse on unseen NanoBench trajectories: ARCHITECTURE.md, "The networks' input lag").
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from sysid.dataset import FlightDataset
from sysid.errors import FitError, SysidError
from sysid.models.greybox import GreyBox

AUTO = "auto"
# The estimate is kept when it is at least this many standard errors from zero (about 95 %
# one-sided): below it the data cannot tell the lag from none.
LAG_T_MIN = 2.0
# Control kinds whose columns drive the motors (directly or through a mixer): the grey-box's
# lag there is the motors'. Attitude setpoints' lags are the attitude loop's.
MOTOR_KINDS = ("motors", "wrench_si", "wrench_normalised")
SOURCES = ("given", "estimated", "none")


@dataclass(frozen=True)
class LagChoice:
    """The input lag the nets take and how it was found.

    Attributes
    ----------
    lag_s
        First-order time constant of every control column (s); 0 for none.
    source
        ``"given"`` (the hyperparameter's number), ``"estimated"`` (from the flights) or
        ``"none"`` (``"auto"`` found none the data identify).
    stderr_s
        Standard error of an estimated lag (s); None otherwise.
    why
        One sentence for the fit summary: what was used and why.
    """

    lag_s: float
    source: str
    stderr_s: float | None
    why: str

    def to_dict(self) -> dict[str, Any]:
        """The model.json record (``state.input_lag``)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, record: dict[str, Any]) -> LagChoice:
        """The choice of a model.json record written by `to_dict`.

        Parameters
        ----------
        record
            ``state.input_lag`` of model.json.
        """
        return cls(
            lag_s=float(record["lag_s"]),
            source=str(record["source"]),
            stderr_s=None if record.get("stderr_s") is None else float(record["stderr_s"]),
            why=str(record.get("why", "")),
        )


def check_lag_setting(family: str, setting: Any) -> None:
    """Refuse an ``input_lag_s`` that is neither ``"auto"`` nor a number >= 0.

    Parameters
    ----------
    family
        The family's name, for the message.
    setting
        The ``input_lag_s`` hyperparameter.
    """
    if setting == AUTO:
        return
    number = not isinstance(setting, bool) and isinstance(setting, (int, float))
    if not number or not math.isfinite(setting) or setting < 0:
        raise FitError(
            f"{family}: input_lag_s {setting!r}; use a time constant in seconds (>= 0, 0 for "
            f"none) or {AUTO!r} to estimate it from the training flights"
        )


def choose_input_lag(
    family: str,
    setting: float | str,
    control_kind: str,
    train: Sequence[FlightDataset],
    val: Sequence[FlightDataset] = (),
    skip_saturated: bool = True,
) -> LagChoice:
    """The lag a network family takes: `setting` if a number, else estimated (module docstring).

    Parameters
    ----------
    family
        The family's name, for the messages.
    setting
        The ``input_lag_s`` hyperparameter: seconds (0 for none) or ``"auto"``.
    control_kind
        The flights' control kind.
    train, val
        The training and validation flights of the network's fit.
    skip_saturated
        Leave out samples flagged ``saturated`` from the grey-box fit, as the network does.
    """
    check_lag_setting(family, setting)
    if setting != AUTO:
        lag_s = float(setting)
        why = f"input lag {1e3 * lag_s:.1f} ms as given" if lag_s > 0 else "no input lag (given)"
        return LagChoice(lag_s, "given", None, f"{family}: {why}")
    if control_kind not in MOTOR_KINDS:
        return _none(
            family,
            f"the controls are {control_kind}, whose lags are the attitude loop's, not a "
            "motor's, and the nets see that loop through the state",
        )
    try:
        physics = GreyBox(objective="equation", skip_saturated=skip_saturated).fit(train, val=val)
    except SysidError as err:
        return _none(family, f"the grey-box fit that estimates it failed ({err})")
    lag_s = float(physics.input_lag_s_[0])
    stderr = (physics.stderr_ or {}).get("input_lag")
    stderr_s = math.nan if stderr is None else float(np.asarray(stderr, dtype=float).reshape(-1)[0])
    at_bound = [b for b in (physics.identification_ or {}).get("at_bound", []) if "input_lag" in b]
    if at_bound:
        return _none(family, f"the grey-box's motor lag ended on its bound ({1e3 * lag_s:.1f} ms)")
    if not math.isfinite(stderr_s) or lag_s < LAG_T_MIN * stderr_s:
        return _none(
            family,
            f"the flights do not identify the motor lag ({1e3 * lag_s:.1f} ms, standard error "
            f"{1e3 * stderr_s:.1f} ms: under {LAG_T_MIN:g} standard errors from zero)",
        )
    return LagChoice(
        lag_s,
        "estimated",
        stderr_s,
        f"{family}: input lag {1e3 * lag_s:.1f} ms (standard error {1e3 * stderr_s:.1f} ms), "
        "estimated from the training flights by an equation-error grey-box fit",
    )


def _none(family: str, reason: str) -> LagChoice:
    return LagChoice(
        0.0, "none", None, f"{family}: no input lag: {reason}; pass input_lag_s to set one"
    )
