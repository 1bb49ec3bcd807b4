"""What a model can do beyond the `DynamicsModel` contract, as types.

Callers ask ``isinstance(model, Capability)``, never ``hasattr``: a family that has a
capability subclasses its abstract base class, so membership is declared where the family is
defined and a wrapper (`sysid.control.disturbed`) can say which capabilities it forwards.

- `SmoothedJacobians`, ``smoothed_jacobians(s, u, sharpness)``: the Jacobians with each ReLU
  a softplus, for SCP's staged linearisation. The network families (`NetworkModel`:
  ``nn-bansal``, ``nn-deep``, ``hybrid``, ``nn-adaptive``).
- `OnlineWind`, ``wind_m_s_`` and ``update_wind(...)``: one step of an in-flight wind filter,
  for adaptive MPC. ``greybox-wind``.
- `OnlinePredictor`, ``predict_online(data, from_s=...)``: one-step predictions that adapt
  along a flight. ``greybox-wind``, ``nn-adaptive``.

Every `DynamicsModel` has ``adapt`` (a no-op in the base), so adaptation is no capability.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from sysid.dataset import FlightDataset
    from sysid.models.adaptive import OnlinePrediction

__all__ = ["OnlinePredictor", "OnlineWind", "SmoothedJacobians"]


class SmoothedJacobians(ABC):
    """A model with a smoothed linearisation (the network families)."""

    @abstractmethod
    def smoothed_jacobians(
        self, s: np.ndarray, u: np.ndarray, sharpness: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """``A`` ``(n, 12, 12)`` and ``B`` ``(n, 12, m)`` of the model smoothed with
        sharpness `sharpness`; they tend to `jacobians` as it grows.

        Parameters
        ----------
        s
            States ``(n, 12)``, as for `jacobians`.
        u
            Inputs ``(n, m)``, as for `jacobians`.
        sharpness
            Softplus sharpness ``beta`` (> 0).
        """


class OnlineWind(ABC):
    """A model with a wind it predicts with (``wind_m_s_``, m/s NED) and a filter step that
    updates it in flight (``greybox-wind``)."""

    wind_m_s_: np.ndarray

    @abstractmethod
    def update_wind(
        self,
        state: np.ndarray,
        inputs: np.ndarray,
        accel_m_s2: np.ndarray,
        *,
        dt_s: float,
        noise_m2_s4: np.ndarray,
    ) -> np.ndarray:
        """One filter step on one measured acceleration; returns the innovation ``(3,)``.

        Parameters
        ----------
        state
            The state ``(12,)`` at the start of the step (measured).
        inputs
            The lagged inputs ``(m,)`` held over the step.
        accel_m_s2
            The acceleration ``(3,)`` measured over the step (m/s^2, NED).
        dt_s
            The step (s).
        noise_m2_s4
            The measurement noise variance per axis ``(3,)`` ((m/s^2)^2).
        """


class OnlinePredictor(ABC):
    """A model whose one-step predictions adapt along a flight (``predict_online``)."""

    @abstractmethod
    def predict_online(self, data: FlightDataset, *, from_s: float) -> OnlinePrediction:
        """One-step predictions that, from `from_s` on, use only earlier samples.

        Parameters
        ----------
        data
            One flight with the model's input columns.
        from_s
            Time (s, the flight's clock) at which online adaptation starts.
        """
