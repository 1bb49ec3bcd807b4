"""Welch spectra of each flight, the response per axis and each model's (see the package)."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sysid.dataset import DERIVATIVE_COLUMNS, FlightDataset
from sysid.errors import SysidError
from sysid.frames import GRAVITY_M_S2, quat_to_matrix
from sysid.progress import ProgressEvent
from sysid.validate.frequency.fit import fit_low_order
from sysid.validate.frequency.results import (
    AXES,
    H1_MAX_HZ,
    RATE_COLUMNS,
    WRENCH_ROW,
    AxisResponse,
    FrequencyError,
    FrequencyResult,
    FrequencySettings,
    ModelResponse,
)

# -- signals -------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Flight:
    """One dataset's signals: commands ``(n, 4)`` (collective, roll, pitch, yaw), responses
    per axis, the injected signal and its axis."""

    name: str
    dt_s: float
    commands: np.ndarray
    responses: dict[str, np.ndarray | None]
    sid: np.ndarray | None
    sid_axis: str


def _mixer_for(datasets: Sequence[FlightDataset], models: Mapping[str, Any]) -> tuple[Any, str]:
    """The mixer ``(4, n_motors)`` the motor commands go through, and where it came from."""
    from sysid.models import GreyBox
    from sysid.vehicles import builtin_vehicles, load_vehicle, vehicle_from_dict

    params = next((ds.meta.vehicle_params for ds in datasets if ds.meta.vehicle_params), None)
    if params:
        return vehicle_from_dict(params).mixer(), "vehicle file"
    names = {ds.meta.vehicle for ds in datasets} & set(builtin_vehicles())
    if len(names) == 1:  # a built-in vehicle named without its values (a simulated dataset)
        return load_vehicle(names.pop()).mixer(), "vehicle file"
    for model in models.values():
        if isinstance(model, GreyBox):
            return model.vehicle_.mixer(), "grey-box geometry"
    return None, ""


def _vertical_acceleration(ds: FlightDataset) -> tuple[np.ndarray, str]:
    """Upward acceleration (m/s^2): the IMU's specific force turned to the world, else the
    derivative of the vertical velocity."""
    cols = set(ds.frame.columns)
    if {"acc_x", "acc_y", "acc_z"} <= cols:
        rot = quat_to_matrix(ds.columns(["qw", "qx", "qy", "qz"]))
        world = np.einsum("nij,nj->ni", rot, ds.columns(["acc_x", "acc_y", "acc_z"]))
        return -(world[:, 2] + GRAVITY_M_S2), "upward acceleration from the IMU (m/s^2)"
    if "d_vz" in cols:
        return -ds.frame["d_vz"].to_numpy(float), "upward acceleration -d_vz (m/s^2)"
    raise FrequencyError(f"{ds.meta.label}: no acc_x..acc_z or d_vz for the thrust axis")


def _flight(ds: FlightDataset, mixer: np.ndarray | None) -> _Flight:
    from sysid.models.controlspace import normalised_columns

    kind = ds.control_kind
    if kind in ("wrench_normalised", "wrench_si"):
        commands = ds.controls()[:, :4]
    elif kind == "motors":
        if mixer is None:
            raise FrequencyError(
                f"{ds.meta.label}: motor commands but no mixer to make moments of them; ingest "
                "with --vehicle, or pass a grey-box with --model"
            )
        c = normalised_columns(ds, ds.control_columns)
        if c.shape[1] != mixer.shape[1]:
            raise FrequencyError(
                f"{ds.meta.label}: {c.shape[1]} motor columns, the mixer has {mixer.shape[1]}"
            )
        commands = c @ mixer.T
    else:
        raise FrequencyError(
            f"{ds.meta.label}: control kind {kind!r} carries no moment commands; the "
            "frequency response needs motors or a wrench"
        )
    responses = {axis: ds.frame[col].to_numpy(float) for axis, col in RATE_COLUMNS.items()}
    try:
        responses["thrust"] = _vertical_acceleration(ds)[0]
    except FrequencyError:
        responses["thrust"] = None  # no thrust axis for this flight
    system_id = ds.meta.system_id
    sid = None
    if system_id is not None and "sid_input" in ds.frame.columns:
        sid = ds.frame["sid_input"].to_numpy(float)
    return _Flight(
        name=ds.meta.label,
        dt_s=float(np.median(np.diff(ds.t_s))),
        commands=commands,
        responses=responses,
        sid=sid,
        sid_axis=system_id.axis if system_id is not None else "",
    )


# -- spectra -------------------------------------------------------------------------------


@dataclass
class _Spectra:
    """Welch spectra summed over flights, weighted by their segments."""

    freq_hz: np.ndarray | None = None
    sums: dict[str, np.ndarray] = field(default_factory=dict)
    segments: int = 0
    names: list[str] = field(default_factory=list)

    def add(self, freq_hz: np.ndarray, spectra: dict[str, np.ndarray], k: int, name: str) -> None:
        if self.freq_hz is None:
            self.freq_hz = freq_hz
        elif len(freq_hz) != len(self.freq_hz) or not np.allclose(freq_hz, self.freq_hz):
            raise FrequencyError(
                f"{name}: its rate gives other frequency bins than the first flight's; "
                "ingest the flights at one --rate"
            )
        for key, value in spectra.items():
            self.sums[key] = self.sums.get(key, 0.0) + k * value
        self.segments += k
        self.names.append(name)

    def mean(self, key: str) -> np.ndarray:
        return self.sums[key] / self.segments


def _welch(
    x: np.ndarray, ys: Mapping[str, np.ndarray], dt_s: float, settings: FrequencySettings
) -> tuple[np.ndarray, dict[str, np.ndarray], int] | None:
    """Cross spectra ``S_x,y`` (and ``S_xx``, ``S_yy``) of one flight; None if too short."""
    from scipy.signal import csd, welch

    fs = 1.0 / dt_s
    nperseg = int(round(settings.segment_s * fs))
    noverlap = int(round(settings.overlap * nperseg))
    if len(x) < nperseg or nperseg < 8:
        return None
    kw = {"fs": fs, "nperseg": nperseg, "noverlap": noverlap, "window": "hann"}
    freq, sxx = welch(x, **kw)
    out = {"xx": sxx}
    for key, y in ys.items():
        out["x" + key] = csd(x, y, **kw)[1]
        out[key + key] = welch(y, **kw)[1]
    return freq, out, 1 + (len(x) - nperseg) // (nperseg - noverlap)


def _excited_rows(sid: np.ndarray) -> slice:
    nonzero = np.flatnonzero(sid != 0)
    return slice(int(nonzero[0]), int(nonzero[-1]) + 1) if len(nonzero) else slice(0, 0)


def _coherence(sxy: np.ndarray, sxx: np.ndarray, syy: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.clip(np.abs(sxy) ** 2 / (sxx * syy), 0.0, 1.0)


def _estimate(spectra: _Spectra, reference: bool) -> tuple[np.ndarray, np.ndarray]:
    """The response and its coherence from summed spectra (module docstring)."""
    sxu, sxy = spectra.mean("xu"), spectra.mean("xy")
    sxx, suu, syy = spectra.mean("xx"), spectra.mean("uu"), spectra.mean("yy")
    with np.errstate(divide="ignore", invalid="ignore"):
        if not reference:  # x is the command itself
            return sxy / sxx, _coherence(sxy, sxx, syy)
        g_ry, g_ru = _coherence(sxy, sxx, syy), _coherence(sxu, sxx, suu)
        coherence = 1.0 / (1.0 / g_ry + 1.0 / g_ru - 1.0)
        return sxy / sxu, np.nan_to_num(np.clip(coherence, 0.0, 1.0))


# -- the whole computation -----------------------------------------------------------------


def _band(
    freq_hz: np.ndarray,
    dt_s: float,
    axis: str,
    reference: bool,
    datasets: Sequence[FlightDataset],
    settings: FrequencySettings,
) -> np.ndarray:
    """Which bins to report: the chirp's band, or up to `H1_MAX_HZ` and 80 % of Nyquist."""
    nyquist = 0.5 / dt_s
    lo, hi = 2.0 / settings.segment_s, min(H1_MAX_HZ, 0.8 * nyquist)
    if reference:
        records = [ds.meta.system_id for ds in datasets if ds.meta.system_id is not None]
        bands = [r.band_hz for r in records if r.axis == axis and len(r.band_hz) == 2]
        if bands:
            lo = max(min(b[0] for b in bands), 1.0 / settings.segment_s)
            hi = min(max(b[1] for b in bands), 0.8 * nyquist)
    return (freq_hz >= lo) & (freq_hz <= hi)


# The one-step prediction's column per axis: angular accelerations, and d_vz (down) for thrust.
PREDICTED_COLUMN = {
    axis: DERIVATIVE_COLUMNS.index(name)
    for axis, name in (("roll", "d_wx"), ("pitch", "d_wy"), ("yaw", "d_wz"), ("thrust", "d_vz"))
}


def _integrator(freq_hz: np.ndarray, dt_s: float) -> np.ndarray:
    z = np.exp(2j * math.pi * freq_hz * dt_s)
    return dt_s * (z + 1.0) / (2.0 * (z - 1.0))


def _phase_deg(response: np.ndarray) -> np.ndarray:
    return np.rad2deg(np.unwrap(np.angle(response)))


def _mag_db(response: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return 20.0 * np.log10(np.abs(response))


def frequency_responses(
    datasets: Sequence[FlightDataset],
    models: Mapping[str, Any] | None = None,
    *,
    settings: FrequencySettings | None = None,
    axes: Sequence[str] = AXES,
    progress: Callable[[ProgressEvent], None] | None = None,
) -> FrequencyResult:
    """Measured frequency responses per axis, their fits, and each model's response.

    Parameters
    ----------
    datasets
        The flights (their spectra are averaged together, weighted by segments).
    models
        Model name -> fitted model (the `DynamicsModel` interface); each model's one-step
        response to the logged input is estimated beside the measured one.
    settings
        Segment length, overlap, the fit's coherence threshold.
    axes
        Which axes to estimate.
    progress
        Receives a `ProgressEvent` per axis.
    """
    from sysid.validate.scoring import predict_derivatives

    settings = settings or FrequencySettings()
    models = dict(models or {})
    if not datasets:
        raise FrequencyError("no datasets given")
    kinds = {ds.control_kind for ds in datasets}
    if len(kinds) > 1:
        raise FrequencyError(
            f"the datasets hold control kinds {', '.join(sorted(kinds))}; estimate one kind "
            "at a time (their commands differ in meaning)"
        )
    mixer, source = (None, "wrench")
    if "motors" in kinds:
        mixer, source = _mixer_for(datasets, models)
    flights = [_flight(ds, mixer) for ds in datasets]
    predictions: dict[str, list[np.ndarray | None]] = {}
    model_notes: list[str] = []
    for name, model in models.items():
        preds: list[np.ndarray | None] = []
        for ds in datasets:
            try:
                preds.append(predict_derivatives(model, ds))
            except SysidError as err:
                preds.append(None)
                model_notes.append(f"model {name}: no prediction on {ds.meta.label} ({err})")
        predictions[name] = preds
    result_axes: dict[str, AxisResponse] = {}
    result_models: dict[str, dict[str, ModelResponse]] = {name: {} for name in models}
    for done, axis in enumerate(axes):
        if progress is not None:
            progress(ProgressEvent("frequency", axis, "start", done, len(axes)))
        reference = any(f.sid is not None and f.sid_axis == axis for f in flights)
        measured, per_model = _Spectra(), {name: _Spectra() for name in models}
        skipped: list[str] = []
        row = WRENCH_ROW[axis]
        for k, fl in enumerate(flights):
            if reference and (fl.sid is None or fl.sid_axis != axis):
                continue  # flights without the chirp on this axis add noise only
            response = fl.responses[axis]
            if response is None:
                skipped.append(fl.name)
                continue
            rows = _excited_rows(fl.sid) if reference else slice(None)
            x = fl.sid[rows] if reference and fl.sid is not None else fl.commands[rows, row]
            ys = {"u": fl.commands[rows, row], "y": response[rows]}
            welch_out = _welch(x, ys, fl.dt_s, settings)
            if welch_out is None:
                continue
            freq, spectra, n_seg = welch_out
            measured.add(freq, spectra, n_seg, fl.name)
            for name, preds in predictions.items():
                pred = preds[k]
                if pred is None:
                    continue
                column = PREDICTED_COLUMN[axis]
                y_model = -pred[rows, column] if axis == "thrust" else pred[rows, column]
                model_out = _welch(x, {"u": ys["u"], "y": y_model}, fl.dt_s, settings)
                if model_out is not None:
                    per_model[name].add(model_out[0], model_out[1], model_out[2], fl.name)
        if skipped:
            model_notes.append(f"{axis}: left out {', '.join(skipped)} (no acc_x..acc_z or d_vz)")
        if measured.freq_hz is None:
            continue
        band = _band(measured.freq_hz, flights[0].dt_s, axis, reference, datasets, settings)
        freq_hz = measured.freq_hz[band]
        response, coherence = (v[band] for v in _estimate(measured, reference))
        integrating = axis != "thrust"
        fit = fit_low_order(
            freq_hz, response, coherence, integrating=integrating,
            coherence_min=settings.coherence_min,
        )  # fmt: skip
        notes = []
        if not reference:
            notes.append(
                "no injected signal on this axis: H1 = S_uy / S_uu, biased where feedback "
                "correlates the command with the noise (closed loop)"
            )
        if fit is None:
            notes.append(f"fewer than 6 bins with coherence >= {settings.coherence_min}: no fit")
        else:
            undetermined = [
                name
                for name, err in (("time constant", fit.time_constant_stderr_s),
                                  ("delay", fit.delay_stderr_s))
                if not math.isfinite(err)
            ]  # fmt: skip
            if undetermined:
                notes.append(f"{' and '.join(undetermined)} on the bound 0: not determined")
        result_axes[axis] = AxisResponse(
            axis=axis,
            estimator="reference" if reference else "h1",
            freq_hz=freq_hz,
            mag_db=_mag_db(response),
            phase_deg=_phase_deg(response),
            coherence=coherence,
            fit=fit,
            command=_command_words(axis, source),
            response=(
                "upward acceleration (m/s^2)"
                if axis == "thrust"
                else f"body rate {RATE_COLUMNS[axis]} (rad/s)"
            ),  # fmt: skip
            segments=measured.segments,
            datasets=tuple(measured.names),
            notes=tuple(notes),
        )
        dt_s = flights[0].dt_s
        for name, spectra in per_model.items():
            if spectra.freq_hz is None:
                continue
            model_response = _estimate(spectra, reference)[0][band]
            if integrating:
                model_response = model_response * _integrator(freq_hz, dt_s)
            result_models[name][axis] = ModelResponse.against(
                _mag_db(model_response),
                _phase_deg(model_response),
                result_axes[axis],
                settings.coherence_min,
            )
    if progress is not None:
        progress(ProgressEvent("frequency", "", "done", len(axes), len(axes)))
    if not result_axes:
        raise FrequencyError(
            f"no flight is longer than one segment ({settings.segment_s:g} s); use longer "
            "flights or a shorter --segment-s"
        )
    notes = [
        "models: one-step response (the model's derivative at the logged states and commands),"
        " angular accelerations integrated by the trapezoid rule",
        *model_notes,
    ]
    return FrequencyResult(
        axes=result_axes,
        models={k: v for k, v in result_models.items() if v},
        settings=settings,
        command_source=source,
        notes=tuple(notes if models else model_notes),
    )


def _command_words(axis: str, source: str) -> str:
    what = "collective" if axis == "thrust" else f"{axis} moment"
    if source == "wrench":
        return f"logged normalised {what} (u{WRENCH_ROW[axis] + 1})"
    return f"{what} of the motor commands normalised to [0, 1] through the mixer ({source})"
