"""A fitted model with an external acceleration added to its own: adaptive MPC's plan model.

`disturbed(model)` wraps a fitted `DynamicsModel`; the wrapper is a `DynamicsModel` itself
(what `TrackingProblem` and `solve_tracking` are given) and forwards every capability of the
model it wraps (`sysid.models.capabilities`), so that a wrapped network is still linearised
smoothed by SCP:

- ``derivative`` and ``derivative_one``: the model's, plus ``accel_m_s2`` on ``d_vx .. d_vz``;
- ``jacobians`` and ``smoothed_jacobians``: the model's (the added acceleration is constant in
  the state and the inputs, so its partials are zero);
- ``update_wind`` and ``wind_m_s_``: the model's filter on the acceleration the model itself
  has to explain (the measured one less the added one), and its wind;
- ``predict_online``: the model's, plus the added acceleration.
"""

from __future__ import annotations

import dataclasses
from functools import cache
from typing import Any, Self

import numpy as np

from sysid.control.weights import ControlError
from sysid.dataset import FlightDataset
from sysid.models.adaptive import OnlinePrediction
from sysid.models.base import DynamicsModel
from sysid.models.capabilities import OnlinePredictor, OnlineWind, SmoothedJacobians

__all__ = ["Disturbed", "disturbed"]

SCALAR_ROWS = 32  # up to this many rows, the model is evaluated row by row


class Disturbed(DynamicsModel):
    """A fitted model plus a constant external acceleration (module docstring).

    Build it with `disturbed`, which adds the wrapped model's capabilities.

    Parameters
    ----------
    model
        The fitted model wrapped (the wrapper keeps a reference, not a copy).
    """

    name = "disturbed"
    kinds = ()

    def __init__(self, model: DynamicsModel) -> None:
        self.model = model
        self.accel_m_s2 = np.zeros(3)  # m/s^2, NED
        # the contract's fitted attributes are the wrapped model's
        self.input_columns_ = model.input_columns
        self.control_kind_ = model.control_kind_
        self.input_lag_s_ = model.input_lag_s_
        self.control_normalisation_ = model.control_normalisation_

    def __reduce__(self) -> tuple[Any, ...]:
        # the class depends on the wrapped model's capabilities: rebuilt by `disturbed`
        return (disturbed, (self.model,), {"accel_m_s2": self.accel_m_s2})

    def fit(self, train: Any, *, val: Any = ()) -> Self:
        """Not fitted itself: fit the model it wraps.

        Parameters
        ----------
        train, val
            Unused.
        """
        raise ControlError("a Disturbed model wraps a fitted model; fit the model itself")

    def derivative(self, s: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The model's derivative ``(n, 12)`` plus the external acceleration.

        Parameters
        ----------
        s
            States ``(n, 12)``, as for the model's `derivative`.
        u
            Lagged inputs ``(n, m)``, as for the model's `derivative`.
        """
        if len(s) <= SCALAR_ROWS:
            # a horizon's rows: the scalar path costs less than the array code's overhead
            out = np.array([self.model.derivative_one(a, b) for a, b in zip(s, u, strict=True)])
        else:
            out = np.array(self.model.derivative(s, u), dtype=float)
        out[:, 3:6] += self.accel_m_s2
        return out

    def derivative_one(self, s: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The model's `derivative_one` ``(12,)`` plus the external acceleration.

        Parameters
        ----------
        s
            One state ``(12,)``.
        u
            One lagged input ``(m,)``.
        """
        out = np.array(self.model.derivative_one(s, u), dtype=float)
        out[3:6] += self.accel_m_s2
        return out

    def jacobians(self, s: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The model's Jacobians: the added acceleration is constant, its partials zero.

        Parameters
        ----------
        s
            States ``(n, 12)``.
        u
            Lagged inputs ``(n, m)``.
        """
        return self.model.jacobians(s, u)

    def _to_record(self) -> tuple[dict[str, Any], None]:
        raise ControlError("a Disturbed model is not saved; save the model it wraps")

    def _set_record(self, record: dict[str, Any], weights: Any) -> None:
        raise ControlError("a Disturbed model is not loaded; load the model it wraps")


class _ForwardSmoothed(SmoothedJacobians):
    model: Any

    def smoothed_jacobians(
        self, s: np.ndarray, u: np.ndarray, sharpness: float
    ) -> tuple[np.ndarray, np.ndarray]:
        # the added acceleration has no partials, smoothed or not
        return self.model.smoothed_jacobians(s, u, sharpness)


class _ForwardWind(OnlineWind):
    model: Any
    accel_m_s2: np.ndarray

    @property  # type: ignore[override]
    def wind_m_s_(self) -> np.ndarray:
        return self.model.wind_m_s_

    @wind_m_s_.setter
    def wind_m_s_(self, value: np.ndarray) -> None:
        self.model.wind_m_s_ = value

    def update_wind(
        self,
        state: np.ndarray,
        inputs: np.ndarray,
        accel_m_s2: np.ndarray,
        *,
        dt_s: float,
        noise_m2_s4: np.ndarray,
    ) -> np.ndarray:
        # the model explains the measured acceleration less the added one
        explained = np.asarray(accel_m_s2, dtype=float) - self.accel_m_s2
        return self.model.update_wind(state, inputs, explained, dt_s=dt_s, noise_m2_s4=noise_m2_s4)


class _ForwardOnline(OnlinePredictor):
    model: Any
    accel_m_s2: np.ndarray

    def predict_online(self, data: FlightDataset, *, from_s: float) -> OnlinePrediction:
        prediction = self.model.predict_online(data, from_s=from_s)
        derivatives = np.array(prediction.derivatives, dtype=float)
        derivatives[:, 3:6] += self.accel_m_s2
        return dataclasses.replace(prediction, derivatives=derivatives)


# each capability, and the mixin that forwards it to the wrapped model
_FORWARDERS: tuple[tuple[type, type], ...] = (
    (SmoothedJacobians, _ForwardSmoothed),
    (OnlineWind, _ForwardWind),
    (OnlinePredictor, _ForwardOnline),
)


@cache
def _wrapper_class(capabilities: tuple[type, ...]) -> type[Disturbed]:
    """The `Disturbed` class with the forwarding mixins of `capabilities`."""
    mixins = tuple(mixin for cap, mixin in _FORWARDERS if cap in capabilities)
    if not mixins:
        return Disturbed
    label = "".join(cap.__name__ for cap in capabilities)
    return type(f"Disturbed{label}", (*mixins, Disturbed), {"__module__": __name__})


def disturbed(model: DynamicsModel) -> Disturbed:
    """`model` plus an external acceleration (``accel_m_s2``, zero to start), with every
    capability of `model` (`sysid.models.capabilities`) forwarded.

    Parameters
    ----------
    model
        A fitted model.
    """
    capabilities = tuple(cap for cap, _ in _FORWARDERS if isinstance(model, cap))
    return _wrapper_class(capabilities)(model)
