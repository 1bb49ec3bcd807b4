"""ArduPilot's SystemID chirp: an exponential frequency sweep with a fade-in and a fade-out.

The waveform is ArduCopter's ``ModeSystemId::waveform`` (ArduCopter/mode_systemid.cpp at
ArduPilot commit 00f3ec237e2db3f269db47af51b47d85eddb4419; the same formula as
``Chirp::update`` in libraries/AP_Math/chirp.cpp at 0957e06bbcbc80da289ea8f1e550b6d34336e7c7):
with ``wMin = 2 pi f_start``, ``wMax = 2 pi f_stop``, ``B = ln(wMax / wMin)`` and ``T_C = 2 /
f_start`` (two cycles at the start frequency),

- window: 0.5 - 0.5 cos(pi t / T_fade_in) while t <= T_fade_in, 1 until T_rec - T_fade_out,
  then 0.5 - 0.5 cos(pi (t - (T_rec - T_fade_out)) / T_fade_out + pi), 0 after T_rec;
- t <= T_C: window * mag * sin(wMin t - wMin T_C);
- T_C < t <= T_rec: window * mag * sin((wMin (T_rec - T_C) / B) (exp(B (t - T_C) / (T_rec -
  T_C)) - 1)), at the instantaneous frequency wMin exp(B (t - T_C) / (T_rec - T_C)).

The mode waits ``SYSTEM_ID_DELAY`` (1 s) after it starts before the waveform's time 0. On the
rate axes (``SID_AXIS`` 7, 8, 9) the sample in deg/s is added to the body-rate target after the
attitude controller; on ``Mixer Thrust`` (13) the sample (0-1 throttle) is added to the
throttle. ArduPilot logs the settings once as ``SIDS`` and every sample as ``SIDD``
(`sysid.sim.dataflash_writer`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from sysid.errors import SysidError

CHIRP_AXES = ("roll", "pitch", "yaw", "thrust")
# ArduCopter's SID_AXIS values: 7..9 Rate Roll/Pitch/Yaw, 13 Mixer Thrust.
ARDUPILOT_AXIS = {"roll": 7, "pitch": 8, "yaw": 9, "thrust": 13}
SYSTEM_ID_DELAY_S = 1.0  # ArduCopter's SYSTEM_ID_DELAY
# ArduCopter's defaults: SID_MAGNITUDE 15, SID_F_START_HZ 0.5, SID_F_STOP_HZ 40,
# SID_T_FADE_IN 15, SID_T_REC 70, SID_T_FADE_OUT 2.
DEFAULT_BAND_HZ = (0.5, 40.0)
DEFAULT_FADE_IN_S = 15.0
DEFAULT_FADE_OUT_S = 2.0
# The simulator's default magnitudes: deg/s on the rate axes (ArduPilot's 15 excites the
# simulator's stiff roll and pitch loops too little above a few Hz; on yaw, whose moment
# per thrust is small, 30 drives motors to a stop), throttle fraction on thrust.
DEFAULT_MAGNITUDE = {"roll": 30.0, "pitch": 30.0, "yaw": 8.0, "thrust": 0.05}


class ChirpError(SysidError, ValueError):
    """A chirp setting is out of range."""


@dataclass(frozen=True)
class Chirp:
    """One SystemID chirp, as ArduCopter's SID_* parameters set it.

    Attributes
    ----------
    axis
        ``roll``, ``pitch``, ``yaw`` (added to the body-rate setpoint) or ``thrust`` (to the
        collective).
    start_hz, stop_hz
        The sweep's band (SID_F_START_HZ, SID_F_STOP_HZ).
    magnitude
        SID_MAGNITUDE: deg/s on the rate axes, a fraction of the full collective on thrust.
    record_s
        SID_T_REC: the waveform's length from its time 0 (s).
    fade_in_s, fade_out_s
        SID_T_FADE_IN, SID_T_FADE_OUT (s).
    delay_s
        Time from the mode's start to the waveform's time 0 (ArduCopter's 1 s).
    """

    axis: str
    start_hz: float = DEFAULT_BAND_HZ[0]
    stop_hz: float = DEFAULT_BAND_HZ[1]
    magnitude: float = 30.0
    record_s: float = 70.0
    fade_in_s: float = DEFAULT_FADE_IN_S
    fade_out_s: float = DEFAULT_FADE_OUT_S
    delay_s: float = SYSTEM_ID_DELAY_S

    def __post_init__(self) -> None:
        if self.axis not in CHIRP_AXES:
            raise ChirpError(f"chirp axis {self.axis!r}: use one of {', '.join(CHIRP_AXES)}")
        if not 0 < self.start_hz < self.stop_hz:
            raise ChirpError(f"chirp band {self.start_hz:g},{self.stop_hz:g} Hz: need 0 < LO < HI")
        if self.record_s <= self.const_freq_s:
            raise ChirpError(
                f"chirp record {self.record_s:g} s is not longer than its {self.const_freq_s:g} s "
                f"at the start frequency (2 / {self.start_hz:g} Hz); fly longer (--duration) or "
                "raise the band's start"
            )
        if self.fade_in_s < 0 or self.fade_out_s < 0:
            raise ChirpError("chirp fade-in and fade-out must not be negative")

    @property
    def const_freq_s(self) -> float:
        """ArduCopter's ``time_const_freq``: two cycles at the start frequency (s)."""
        return 2.0 / self.start_hz

    @property
    def injection(self) -> str:
        """Where the chirp enters the loop: ``rate`` setpoint or ``mixer_thrust``."""
        return "mixer_thrust" if self.axis == "thrust" else "rate"

    @property
    def unit(self) -> str:
        """The unit of the samples (and of `magnitude`)."""
        return "throttle" if self.axis == "thrust" else "deg/s"

    @property
    def end_s(self) -> float:
        """Time from the mode's start to the waveform's end (s)."""
        return self.delay_s + self.record_s

    def waveform(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The samples and instantaneous frequency (Hz) at ``t_s`` since the mode's start.

        Parameters
        ----------
        t_s
            ``(n,)`` times (s) since the mode started; the waveform's own time is ``t_s -
            delay_s``, 0 before it and after ``record_s``.
        """
        t = np.asarray(t_s, dtype=float) - self.delay_s
        w_min, w_max = 2 * math.pi * self.start_hz, 2 * math.pi * self.stop_hz
        b = math.log(w_max / w_min)
        rec, fin, fout, tc = self.record_s, self.fade_in_s, self.fade_out_s, self.const_freq_s
        with np.errstate(divide="ignore", invalid="ignore"):
            window = np.select(
                [t <= 0, t <= fin, t <= rec - fout, t <= rec],
                [
                    0.0,
                    0.5 - 0.5 * np.cos(math.pi * t / (fin or 1.0)),
                    1.0,
                    0.5 - 0.5 * np.cos(math.pi * (t - (rec - fout)) / (fout or 1.0) + math.pi),
                ],
                0.0,
            )
        x = np.clip((t - tc) / (rec - tc), 0.0, 1.0)
        sweep = np.sin((w_min * (rec - tc) / b) * (np.exp(b * x) - 1.0))
        dwell = np.sin(w_min * t - w_min * tc)
        output = np.where(t <= 0, 0.0, np.where(t <= tc, dwell, np.where(t <= rec, sweep, 0.0)))
        freq_rad_s = np.where(t <= tc, w_min, np.where(t <= rec, w_min * np.exp(b * x), w_max))
        return window * self.magnitude * output, freq_rad_s / (2 * math.pi)

    def describe(self) -> dict[str, Any]:
        """The chirp as plain JSON (the sidecar's and the metadata's ``system_id``)."""
        return {
            "axis": self.axis,
            "ardupilot_axis": ARDUPILOT_AXIS[self.axis],
            "injection": self.injection,
            "band_hz": [self.start_hz, self.stop_hz],
            "magnitude": self.magnitude,
            "unit": self.unit,
            "record_s": self.record_s,
            "fade_in_s": self.fade_in_s,
            "fade_out_s": self.fade_out_s,
            "const_freq_s": self.const_freq_s,
            "delay_s": self.delay_s,
            "waveform": "ArduCopter ModeSystemId::waveform (mode_systemid.cpp)",
        }


def chirp_for_flight(
    axis: str,
    flight_s: float,
    *,
    band_hz: tuple[float, float] = DEFAULT_BAND_HZ,
    magnitude: float | None = None,
    fade_in_s: float | None = None,
    fade_out_s: float | None = None,
) -> Chirp:
    """The chirp that fills a hover of ``flight_s``: the mode's 1 s delay, the record, 1 s to
    settle; ArduPilot's fades, cut to 30 % and 10 % of a shorter record.

    Parameters
    ----------
    axis
        One of `CHIRP_AXES`.
    flight_s
        The hover's length (s).
    band_hz
        ``(start, stop)`` of the sweep (Hz).
    magnitude
        SID_MAGNITUDE; None for `DEFAULT_MAGNITUDE` of the axis.
    fade_in_s, fade_out_s
        None for ArduPilot's 15 s and 2 s, at most 30 % and 10 % of the record.
    """
    record_s = flight_s - SYSTEM_ID_DELAY_S - 1.0
    if axis not in CHIRP_AXES:
        raise ChirpError(f"chirp axis {axis!r}: use one of {', '.join(CHIRP_AXES)}")
    return Chirp(
        axis=axis,
        start_hz=float(band_hz[0]),
        stop_hz=float(band_hz[1]),
        magnitude=DEFAULT_MAGNITUDE[axis] if magnitude is None else float(magnitude),
        record_s=record_s,
        fade_in_s=min(DEFAULT_FADE_IN_S, 0.3 * record_s) if fade_in_s is None else fade_in_s,
        fade_out_s=min(DEFAULT_FADE_OUT_S, 0.1 * record_s) if fade_out_s is None else fade_out_s,
    )
