"""Numerical differentiation of uniformly sampled signals, as swappable methods.

Every method is a small frozen dataclass whose fields are its settings (stored as given) with
one method, ``differentiate(values, dt_s) -> DerivativeResult``. ``values`` is
``(n_samples, n_channels)`` float64 on a uniform grid with step ``dt_s`` seconds, time on
axis 0; the derivative has the same shape and unit/s, and rows a method cannot estimate
are NaN. The result also carries a JSON-serialisable record of every setting used,
including noise levels estimated from the data, for the dataset metadata.

One module per method, after pysindy's ``differentiation/``: `base` (the contract and the
input checks, done once for every method), `fd` (with `forward_difference`, the one forward
difference of sysid), `central`, `savgol`, `rts` (with its noise estimators in `noise` and
the filterpy baseline in `reference`), and `matched`: a dataset's differentiator replayed
on a model's predicted derivative.

``DERIVATIVE_METHODS`` maps the names used on the command line (``fd``, ``central``,
``savgol``, ``rts``) to the classes; ``differentiate(values, dt_s, method, **options)`` is
the checked entry point. ``rts_reference`` is a slow filterpy implementation of the ``rts``
smoother, kept as the baseline for tests and ``bench/rts.py``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from sysid.dataset import DERIVATIVE_COLUMNS, FlightDataset
from sysid.errors import SchemaError
from sysid.prep.derivatives.base import DerivativeMethod, DerivativeResult, SmoothedStates
from sysid.prep.derivatives.central import CentralDifference
from sysid.prep.derivatives.fd import ForwardDifference, forward_difference
from sysid.prep.derivatives.matched import (
    TargetResponse,
    replay_differentiator,
    target_response,
)
from sysid.prep.derivatives.noise import (
    SpectralNoise,
    estimate_jerk_psd,
    estimate_measurement_std,
    estimate_spectral_noise,
)
from sysid.prep.derivatives.reference import rts_reference
from sysid.prep.derivatives.rts import RtsSmoother
from sysid.prep.derivatives.savgol import SavitzkyGolay

__all__ = [
    "DERIVATIVE_METHODS",
    "with_derivative_targets",
    "TargetResponse",
    "replay_differentiator",
    "target_response",
    "CentralDifference",
    "DerivativeMethod",
    "DerivativeResult",
    "ForwardDifference",
    "RtsSmoother",
    "SavitzkyGolay",
    "SmoothedStates",
    "SpectralNoise",
    "differentiate",
    "estimate_jerk_psd",
    "estimate_measurement_std",
    "estimate_spectral_noise",
    "forward_difference",
    "rts_reference",
]


DERIVATIVE_METHODS: dict[str, type[DerivativeMethod]] = {
    ForwardDifference.name: ForwardDifference,
    CentralDifference.name: CentralDifference,
    SavitzkyGolay.name: SavitzkyGolay,
    RtsSmoother.name: RtsSmoother,
}


def differentiate(
    values: np.ndarray, dt_s: float, method: str = "rts", **options: Any
) -> DerivativeResult:
    """Differentiate uniformly sampled signals with a named method.

    Parameters
    ----------
    values
        ``(n_samples, n_channels)`` float64 signals, time on axis 0, finite.
    dt_s
        Sample step, s.
    method
        A key of `DERIVATIVE_METHODS`: ``fd``, ``central``, ``savgol`` or ``rts``.
    **options
        Settings of that method (its constructor arguments).

    Returns
    -------
    `DerivativeResult`: derivative ``(n_samples, n_channels)`` in unit/s and the settings.

    Raises
    ------
    SchemaError
        For an unknown method or option, too few samples for the method, or non-finite
        values.
    """
    if method not in DERIVATIVE_METHODS:
        raise SchemaError(
            f"unknown derivative method {method!r}; use one of {', '.join(DERIVATIVE_METHODS)}"
        )
    cls = DERIVATIVE_METHODS[method]
    valid = [field.name for field in dataclasses.fields(cls)]
    unknown = sorted(set(options) - set(valid))
    if unknown:
        listing = ", ".join(valid) if valid else "none"
        raise SchemaError(
            f"unknown option {', '.join(unknown)} for derivative method {method!r}; "
            f"valid options: {listing}"
        )
    return cls(**options).differentiate(values, dt_s)


def with_derivative_targets(
    ds: FlightDataset, method: str = "rts", **options: Any
) -> FlightDataset:
    """`ds` with its ``d_<state>`` targets made by `method`, the settings in
    ``meta.derivative`` (as ingest adds them; a simulated flight's exact derivatives are
    replaced by what a log's would be).

    Parameters
    ----------
    ds
        A flight on a uniform grid.
    method, **options
        As `differentiate`.
    """
    frame = ds.frame.copy()
    result = differentiate(ds.states(), ds.dt_s, method, **options)
    for i, name in enumerate(DERIVATIVE_COLUMNS):
        frame[name] = result.derivative[:, i]
    return FlightDataset(frame, ds.meta.replace(derivative=dict(result.settings)))
