"""Frequency responses per axis with coherence, a low-order fit, and each model's response.

Per axis (``roll``, ``pitch``, ``yaw``: command to body rate; ``thrust``: collective to the
vertical acceleration) the response is estimated from Welch-averaged spectra
(`scipy.signal.csd`, Hann windows of ``segment_s`` overlapping by ``overlap``):

- with an injected signal ``r`` on that axis (a SystemID chirp, the ``sid_input`` column and
  ``meta.system_id``), ``G = S_ry / S_ru``: both spectra are with a signal that the feedback
  does not see, so the estimate stays unbiased in closed loop; its coherence is
  ``1 / (1 / g_ry + 1 / g_ru - 1)``, the coherence whose random error
  ``(1 - g) / g`` is the sum of those of the two spectra (g_ry, g_ru the ordinary coherences);
- without one, ``H1 = S_uy / S_uu`` with the ordinary coherence of u and y: biased wherever
  feedback correlates the command with the noise (a note says so).

The command is the normalised moment (collective for thrust) of a wrench log, or for a motor
log the mixer's moment of the normalised motor commands, ``M c`` (``M``: the vehicle file's
mixer, else a grey-box model's geometry); `FrequencyResult.command_source` says which.

The low-order fit per axis is ``K exp(-s d) / (s (tau s + 1))`` for the rates
(``K / (tau s + 1) exp(-s d)`` for thrust) by `scipy.optimize.least_squares` on CIFER's cost
(Tischler & Remple, Aircraft and Rotorcraft System Identification, 2nd ed., eq. 11.5: dB
magnitude error plus 0.01745 times the degrees of phase error squared, weighted by
``(1.58 (1 - exp(-g)))^2``) over the bins whose coherence is at least ``coherence_min``; the
standard errors come from the Jacobian's covariance scaled by the residual variance
(neighbouring bins of overlapped windows are not independent: take them as indicative).

A model's response is its one-step prediction (`sysid.validate.scoring.predict_derivatives`:
the model's derivative at the logged states and commands) put through the same estimator,
the rates' angular accelerations integrated by the trapezoid rule (``dt (z + 1) / (2 (z -
1))``): each model answers the same input as the vehicle did.
"""

from sysid.validate.frequency.estimate import frequency_responses
from sysid.validate.frequency.fit import fit_low_order
from sysid.validate.frequency.results import (
    AXES,
    COHERENCE_MIN,
    DEFAULT_OVERLAP,
    DEFAULT_SEGMENT_S,
    AxisResponse,
    FrequencyError,
    FrequencyResult,
    FrequencySettings,
    LowOrderFit,
    ModelResponse,
    low_order_response,
    read_frequency,
    write_frequency,
)

__all__ = [
    "AXES",
    "COHERENCE_MIN",
    "DEFAULT_OVERLAP",
    "DEFAULT_SEGMENT_S",
    "AxisResponse",
    "FrequencyError",
    "FrequencyResult",
    "FrequencySettings",
    "LowOrderFit",
    "ModelResponse",
    "fit_low_order",
    "frequency_responses",
    "low_order_response",
    "read_frequency",
    "write_frequency",
]
