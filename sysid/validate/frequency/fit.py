"""The low-order fit of a measured response: gain, time constant, delay and their standard
errors, on CIFER's cost (`sysid.validate.frequency`'s docstring)."""

from __future__ import annotations

import math

import numpy as np

from sysid.validate.frequency.results import (
    CIFER_PHASE_WEIGHT,
    COHERENCE_MIN,
    LowOrderFit,
    low_order_response,
)


def fit_low_order(
    freq_hz: np.ndarray,
    response: np.ndarray,
    coherence: np.ndarray,
    *,
    integrating: bool,
    coherence_min: float = COHERENCE_MIN,
) -> LowOrderFit | None:
    """Fit gain, time constant and delay to a measured response (module docstring).

    Parameters
    ----------
    freq_hz, response, coherence
        Per bin: frequency (Hz), complex response, coherence.
    integrating
        The model has the rate axes' integrator ``1 / s``.
    coherence_min
        Bins below it are left out.

    Returns
    -------
    LowOrderFit or None
        None where fewer than 6 bins are coherent.
    """
    from scipy.optimize import least_squares

    freq_hz = np.asarray(freq_hz, float)
    keep = (coherence >= coherence_min) & np.isfinite(response) & (np.abs(response) > 0)
    if keep.sum() < 6:
        return None
    f, g, coh = freq_hz[keep], response[keep], coherence[keep]
    weight = np.sqrt((1.58 * (1.0 - np.exp(-coh))) ** 2)

    def residuals(x: np.ndarray) -> np.ndarray:
        ratio = g / low_order_response(f, math.exp(x[0]), x[1], x[2], integrating)
        mag = 20.0 * np.log10(np.abs(ratio))
        phase = np.rad2deg(np.angle(ratio))
        return np.concatenate([weight * mag, weight * math.sqrt(CIFER_PHASE_WEIGHT) * phase])

    s = 2j * math.pi * f
    gain0 = float(np.median(np.abs(g * s if integrating else g)[: max(3, len(f) // 4)]))
    best = None
    for tau0 in (0.01, 0.05, 0.2):  # a few starts: the phase can wrap from a poor one
        sol = least_squares(
            residuals,
            x0=[math.log(gain0), tau0, 0.005],
            bounds=([-np.inf, 0.0, 0.0], [np.inf, 2.0, 0.5]),
            x_scale=[1.0, 0.02, 0.005],
        )
        if best is None or sol.cost < best.cost:
            best = sol
    assert best is not None
    # A parameter on its bound (no lag, no delay) is not determined: no standard error (inf),
    # and the others' covariance is taken with it held.
    free = best.active_mask == 0
    rss = float(best.fun @ best.fun)
    jac = best.jac[:, free]
    err = np.full(3, np.inf)
    try:
        cov = np.linalg.inv(jac.T @ jac) * rss / max(len(best.fun) - int(free.sum()), 1)
        err[free] = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    except np.linalg.LinAlgError:
        pass
    gain = math.exp(best.x[0])
    return LowOrderFit(
        gain=gain,
        time_constant_s=float(best.x[1]),
        delay_s=float(best.x[2]),
        gain_stderr=gain * float(err[0]),
        time_constant_stderr_s=float(err[1]),
        delay_stderr_s=float(err[2]),
        band_hz=(float(f[0]), float(f[-1])),
        points=int(keep.sum()),
        cost=20.0 / len(f) * rss,  # rss already sums W_gamma (dB^2 + 0.01745 deg^2)
    )
