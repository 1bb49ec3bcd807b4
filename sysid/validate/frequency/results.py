"""The records of ``sysid frequency`` (frf.json): settings, per-axis responses and fits,
models' responses; their JSON and the file's read and write (`sysid.validate.frequency`)."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sysid.atomic import atomic_write_text
from sysid.errors import SysidError

FORMAT_VERSION = 1
AXES = ("roll", "pitch", "yaw", "thrust")
RATE_COLUMNS = {"roll": "wx", "pitch": "wy", "yaw": "wz"}
WRENCH_ROW = {"thrust": 0, "roll": 1, "pitch": 2, "yaw": 3}
DEFAULT_SEGMENT_S = 5.0
DEFAULT_OVERLAP = 0.5
COHERENCE_MIN = 0.6  # below it a bin is too noisy to judge: left out of the fit, greyed
H1_MAX_HZ = 40.0
CIFER_PHASE_WEIGHT = 0.01745  # dB^2 per deg^2 in CIFER's cost


class FrequencyError(SysidError, ValueError):
    """The data cannot give a frequency response (too short, no controls it can use)."""


@dataclass(frozen=True)
class FrequencySettings:
    """How the spectra are estimated and which bins the fit uses.

    Attributes
    ----------
    segment_s
        Length of each Welch segment (s); the frequency resolution is ``1 / segment_s``.
    overlap
        Fraction of a segment that the next one overlaps, in [0, 1).
    coherence_min
        Bins with a lower coherence are left out of the fit (and marked in the report).
    """

    segment_s: float = DEFAULT_SEGMENT_S
    overlap: float = DEFAULT_OVERLAP
    coherence_min: float = COHERENCE_MIN

    def __post_init__(self) -> None:
        if not self.segment_s > 0 or not 0 <= self.overlap < 1:
            raise FrequencyError(
                f"segment {self.segment_s} s, overlap {self.overlap}: need a positive segment "
                "and an overlap in [0, 1)"
            )

    def to_json(self) -> dict[str, Any]:
        return {
            "segment_s": self.segment_s,
            "overlap": self.overlap,
            "window": "hann",
            "coherence_min": self.coherence_min,
        }


@dataclass(frozen=True)
class LowOrderFit:
    """The fitted ``K exp(-s d) / (s (tau s + 1))`` (rates) or ``/ (tau s + 1)`` (thrust).

    Attributes
    ----------
    gain
        ``K``: rad/s^2 per unit command (rates) or m/s^2 per unit command (thrust).
    time_constant_s, delay_s
        ``tau`` and ``d`` (s).
    gain_stderr, time_constant_stderr_s, delay_stderr_s
        Their standard errors; inf (null in frf.json) for a parameter that ended on its bound
        (a lag or delay of 0), which the data did not determine.
    band_hz
        ``[lo, hi]`` of the bins fitted.
    points
        How many bins were fitted.
    cost
        CIFER's cost at the optimum (dB^2; under about 100 is a good fit).
    """

    gain: float
    time_constant_s: float
    delay_s: float
    gain_stderr: float
    time_constant_stderr_s: float
    delay_stderr_s: float
    band_hz: tuple[float, float]
    points: int
    cost: float

    def to_json(self) -> dict[str, Any]:
        numbers = ("gain", "time_constant_s", "delay_s", "gain_stderr")
        numbers += ("time_constant_stderr_s", "delay_stderr_s", "cost")
        # an undetermined parameter (singular Jacobian) has no finite standard error: null
        out: dict[str, Any] = {k: _finite(getattr(self, k)) for k in numbers}
        return out | {"band_hz": list(self.band_hz), "points": self.points}

    @classmethod
    def from_json(cls, record: Mapping[str, Any]) -> LowOrderFit:
        """The fit of a stored record.

        Parameters
        ----------
        record
            What `to_json` wrote.
        """
        values = {k: math.inf if v is None else v for k, v in record.items()}
        values["band_hz"] = tuple(record.get("band_hz") or (math.nan, math.nan))
        names = cls.__dataclass_fields__
        return cls(**{k: v for k, v in values.items() if k in names})

    def response(self, freq_hz: np.ndarray, integrating: bool) -> np.ndarray:
        """The fitted model's complex response at ``freq_hz``.

        Parameters
        ----------
        freq_hz
            Frequencies (Hz).
        integrating
            With the integrator ``1 / s`` (the rate axes).
        """
        return low_order_response(
            np.asarray(freq_hz, float), self.gain, self.time_constant_s, self.delay_s, integrating
        )


@dataclass(frozen=True)
class AxisResponse:
    """The measured response of one axis.

    Attributes
    ----------
    axis
        ``roll``, ``pitch``, ``yaw`` or ``thrust``.
    estimator
        ``reference`` (``S_ry / S_ru`` on the injected signal) or ``h1`` (``S_uy / S_uu``).
    freq_hz, mag_db, phase_deg, coherence
        Per bin: frequency, magnitude (dB of the response's unit), unwrapped phase (deg),
        coherence in [0, 1].
    fit
        The low-order fit, or None where too few bins are coherent.
    command, response
        What the input and the output are, in words with units.
    segments
        Welch segments averaged, over every dataset.
    datasets
        The flights used.
    notes
        What was assumed or left out.
    """

    axis: str
    estimator: str
    freq_hz: np.ndarray
    mag_db: np.ndarray
    phase_deg: np.ndarray
    coherence: np.ndarray
    fit: LowOrderFit | None
    command: str
    response: str
    segments: int
    datasets: tuple[str, ...]
    notes: tuple[str, ...] = ()

    @property
    def integrating(self) -> bool:
        """Whether the response has the integrator of a rate axis."""
        return self.axis != "thrust"

    def to_json(self) -> dict[str, Any]:
        return {
            "estimator": self.estimator,
            "freq_hz": _floats(self.freq_hz),
            "mag_db": _floats(self.mag_db),
            "phase_deg": _floats(self.phase_deg),
            "coherence": _floats(self.coherence),
            "fit": None if self.fit is None else self.fit.to_json(),
            "command": self.command,
            "response": self.response,
            "segments": self.segments,
            "datasets": list(self.datasets),
            "notes": list(self.notes),
        }

    @classmethod
    def from_json(cls, axis: str, record: Mapping[str, Any]) -> AxisResponse:
        """The axis of a stored record.

        Parameters
        ----------
        axis
            Its name.
        record
            What `to_json` wrote.
        """
        fit = record.get("fit")
        return cls(
            axis=axis,
            estimator=str(record.get("estimator", "")),
            freq_hz=_array(record["freq_hz"]),
            mag_db=_array(record["mag_db"]),
            phase_deg=_array(record["phase_deg"]),
            coherence=_array(record["coherence"]),
            fit=None if fit is None else LowOrderFit.from_json(fit),
            command=str(record.get("command", "")),
            response=str(record.get("response", "")),
            segments=int(record.get("segments", 0)),
            datasets=tuple(record.get("datasets", ())),
            notes=tuple(record.get("notes", ())),
        )


@dataclass(frozen=True)
class ModelResponse:
    """A model's response on one axis, at the measured bins.

    Attributes
    ----------
    mag_db, phase_deg
        Magnitude (dB) and unwrapped phase (deg) per bin of the axis' ``freq_hz``.
    mag_error_db, phase_error_deg
        RMS of the model's magnitude and phase less the measured, over the bins whose
        coherence reaches the threshold (None where none does).
    """

    mag_db: np.ndarray
    phase_deg: np.ndarray
    mag_error_db: float | None = None
    phase_error_deg: float | None = None

    def to_json(self) -> dict[str, Any]:
        return {
            "mag_db": _floats(self.mag_db),
            "phase_deg": _floats(self.phase_deg),
            "mag_error_db": self.mag_error_db,
            "phase_error_deg": self.phase_error_deg,
        }

    @classmethod
    def from_json(cls, record: Mapping[str, Any]) -> ModelResponse:
        """The model's response of a stored record.

        Parameters
        ----------
        record
            What `to_json` wrote.
        """
        return cls(
            _array(record["mag_db"]),
            _array(record["phase_deg"]),
            record.get("mag_error_db"),
            record.get("phase_error_deg"),
        )

    @classmethod
    def against(
        cls, mag_db: np.ndarray, phase_deg: np.ndarray, axis: AxisResponse, coherence_min: float
    ) -> ModelResponse:
        """A model's response with its RMS errors against the measured `axis`.

        Parameters
        ----------
        mag_db, phase_deg
            The model's magnitude (dB) and unwrapped phase (deg) at the axis' bins.
        axis
            The measured response.
        coherence_min
            Only bins at or above this coherence are compared.
        """
        judged = (axis.coherence >= coherence_min) & np.isfinite(mag_db) & np.isfinite(phase_deg)
        if not judged.any():
            return cls(mag_db, phase_deg)
        mag = (mag_db - axis.mag_db)[judged]
        phase = ((phase_deg - axis.phase_deg + 180.0) % 360.0 - 180.0)[judged]
        return cls(
            mag_db,
            phase_deg,
            round(float(np.sqrt(np.mean(mag**2))), 4),
            round(float(np.sqrt(np.mean(phase**2))), 4),
        )


@dataclass(frozen=True)
class FrequencyResult:
    """What ``sysid frequency`` writes to frf.json.

    Attributes
    ----------
    axes
        Axis name -> its measured response.
    models
        Model name -> axis name -> its response at the axis' bins.
    settings
        The estimator's settings.
    command_source
        ``wrench`` (the logged normalised wrench), ``vehicle file`` or ``grey-box geometry``
        (the mixer the motor commands went through).
    notes
        What was assumed or left out, for the whole file.
    extra
        Keys of a stored file this class does not know, kept.
    """

    axes: dict[str, AxisResponse]
    models: dict[str, dict[str, ModelResponse]] = field(default_factory=dict)
    settings: FrequencySettings = field(default_factory=FrequencySettings)
    command_source: str = ""
    notes: tuple[str, ...] = ()
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {
            **self.extra,
            "format_version": FORMAT_VERSION,
            "settings": self.settings.to_json(),
            "command_source": self.command_source,
            "notes": list(self.notes),
            "axes": {name: a.to_json() for name, a in self.axes.items()},
            "models": {
                name: {axis: r.to_json() for axis, r in per_axis.items()}
                for name, per_axis in self.models.items()
            },
        }

    @classmethod
    def from_json(cls, record: Mapping[str, Any]) -> FrequencyResult:
        """The result of a stored frf.json.

        Parameters
        ----------
        record
            What `to_json` wrote.
        """
        known = {"format_version", "settings", "command_source", "notes", "axes", "models"}
        settings = dict(record.get("settings") or {})
        return cls(
            axes={k: AxisResponse.from_json(k, v) for k, v in (record.get("axes") or {}).items()},
            models={
                name: {axis: ModelResponse.from_json(r) for axis, r in per_axis.items()}
                for name, per_axis in (record.get("models") or {}).items()
            },
            settings=FrequencySettings(
                segment_s=float(settings.get("segment_s", DEFAULT_SEGMENT_S)),
                overlap=float(settings.get("overlap", DEFAULT_OVERLAP)),
                coherence_min=float(settings.get("coherence_min", COHERENCE_MIN)),
            ),
            command_source=str(record.get("command_source", "")),
            notes=tuple(record.get("notes", ())),
            extra={k: v for k, v in record.items() if k not in known},
        )


def _finite(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def _floats(values: np.ndarray, digits: int = 6) -> list[float | None]:
    return [round(float(v), digits) if np.isfinite(v) else None for v in np.asarray(values, float)]


def _array(values: Sequence[Any]) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in values], dtype=float)


def write_frequency(result: FrequencyResult, path: str | os.PathLike[str]) -> Path:
    """Write ``result`` as JSON to ``path`` atomically; returns the path.

    Parameters
    ----------
    result
        The frequency responses.
    path
        The frf.json to write.
    """
    return atomic_write_text(Path(path), json.dumps(result.to_json(), indent=1) + "\n")


def read_frequency(path: str | os.PathLike[str]) -> FrequencyResult:
    """Read a frf.json that `write_frequency` wrote.

    Parameters
    ----------
    path
        The file.
    """
    path = Path(path)
    try:
        record = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise FrequencyError(f"{path}: not a readable frf.json ({err})") from err
    if not isinstance(record, dict) or "axes" not in record:
        raise FrequencyError(f"{path}: no `axes`; write it with `sysid frequency -o {path.name}`")
    try:
        return FrequencyResult.from_json(record)
    except (KeyError, TypeError, ValueError) as err:
        raise FrequencyError(f"{path}: malformed frf.json ({err!r})") from err


def low_order_response(
    freq_hz: np.ndarray, gain: float, tau_s: float, delay_s: float, integrating: bool
) -> np.ndarray:
    """The response ``K exp(-s d) / (tau s + 1)``, over ``s`` where `integrating`.

    Parameters
    ----------
    freq_hz
        Frequencies (Hz).
    gain, tau_s, delay_s
        ``K``, ``tau`` (s), ``d`` (s).
    integrating
        With the rate axes' integrator ``1 / s``.
    """
    s = 2j * math.pi * freq_hz
    g = gain * np.exp(-s * delay_s) / (tau_s * s + 1.0)
    return g / s if integrating else g
