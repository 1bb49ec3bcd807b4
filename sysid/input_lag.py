"""First-order input lags: the exact zero-order-hold discretisation shared by models and sim.

A model may declare a lag per input (`input_lag_s_`); fitting, rollouts and SCP pass logged
inputs through it, and the simulator's synthetic flights use the same filter (ARCHITECTURE.md).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.signal import lfilter

from sysid.errors import ModelInputError

__all__ = ["apply_input_lag", "lag_discretisation"]


def lag_discretisation(dt_s: float, lag_s: Sequence[float] | np.ndarray) -> np.ndarray:
    """Pole ``a`` per input of the exact (zero-order hold) discretised first-order lag.

    The filtered input obeys ``y[k+1] = a y[k] + (1 - a) u[k]`` with ``a = exp(-dt / tau)``;
    an input without lag (``tau = 0``) passes through unchanged (``y[k] = u[k]``), which
    callers must special-case since it is not the limit ``a -> 0`` (a one-sample delay).

    Parameters
    ----------
    dt_s
        Sample step (s).
    lag_s
        Time constant per input ``(m,)`` (s), 0 for none.

    Returns
    -------
    ``(m,)`` poles in [0, 1), 0 where the input has no lag.
    """
    tau = np.asarray(lag_s, dtype=float)
    return np.where(tau > 0, np.exp(-dt_s / np.where(tau > 0, tau, 1.0)), 0.0)


def apply_input_lag(
    u: np.ndarray, dt_s: float, lag_s: Sequence[float] | np.ndarray | None
) -> np.ndarray:
    """Pass logged inputs through a first-order lag per input (exact discretisation).

    Parameters
    ----------
    u
        Logged inputs ``(n, m)`` of one contiguous flight, sampled every `dt_s`.
    dt_s
        Sample step (s).
    lag_s
        Time constant per input ``(m,)`` (s); 0 (or None for all) leaves an input unchanged.

    Returns
    -------
    ``(n, m)`` filtered inputs, starting at rest at the first sample (``y[0] = u[0]``). The map
    from `u` to the result is linear.
    """
    u = np.asarray(u, dtype=float)
    if lag_s is None:
        return u.copy()
    tau = np.asarray(lag_s, dtype=float).reshape(-1)
    if tau.shape[0] != u.shape[1]:
        raise ModelInputError(f"{tau.shape[0]} input lags for {u.shape[1]} input columns")
    out = u.copy()
    poles = lag_discretisation(dt_s, tau)
    for j in np.flatnonzero(tau > 0):
        a = poles[j]
        out[:, j], _ = lfilter([0.0, 1.0 - a], [1.0, -a], u[:, j], zi=[u[0, j]])
    return out
