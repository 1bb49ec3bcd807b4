"""What adaptive families return: a per-flight wind estimate and online predictions.

`DynamicsModel.adapt(data, until_s=...)` (`sysid.models.base`) adapts a model on the samples of
one flight before a time; a family that estimates a wind (or a disturbance acceleration) reports
it as a `WindEstimate` (``wind_estimate_``). A family that adapts continuously also has
``predict_online(data, from_s=...) -> OnlinePrediction``: one-step derivatives where the
prediction at each sample from `from_s` on uses only samples strictly before it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["OnlinePrediction", "WindEstimate"]


@dataclass(frozen=True)
class WindEstimate:
    """A wind estimated on one flight, with its uncertainty.

    Attributes
    ----------
    wind_m_s
        ``(3,)`` air velocity (m/s, world NED): the direction it blows to.
    stderr_m_s
        ``(3,)`` standard errors (m/s): least-squares covariance corrected for autocorrelated
        residuals, or the filter's covariance at the end.
    until_s
        The estimate uses samples with ``t < until_s`` (s, the flight's clock).
    n_samples
        Samples used.
    method
        ``"window least squares"`` or ``"online Kalman filter"``.
    """

    wind_m_s: np.ndarray
    stderr_m_s: np.ndarray
    until_s: float
    n_samples: int
    method: str


@dataclass(frozen=True)
class OnlinePrediction:
    """One-step predictions of a model that adapts as the flight goes on.

    Attributes
    ----------
    derivatives
        ``(n, 12)`` predicted state derivative per sample (the `DynamicsModel.derivative`
        layout); from `from_s` on, row ``n`` uses only samples ``< n``.
    wind_m_s, wind_stderr_m_s
        ``(n, 3)`` the wind used at each sample and its standard error (m/s, NED).
    from_s
        First time (s) of online adaptation; earlier rows use the window estimate.
    """

    derivatives: np.ndarray
    wind_m_s: np.ndarray
    wind_stderr_m_s: np.ndarray
    from_s: float
