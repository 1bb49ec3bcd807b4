"""The model contract shared by every family, and the model folder on disk.

Every family implements `DynamicsModel`: constructor arguments are hyperparameters stored as
given, `fit` takes flights and returns the model, fitted values end in ``_``, and using an
unfitted model raises `NotFittedError`. States are ``(n, 12)`` in the order of
`sysid.dataset.STATE_COLUMNS` (world NED, body FRD); inputs are ``(n, m)`` in the order of
`DynamicsModel.input_columns`: the control columns, then exogenous signals such as ``vbat``.

A model may declare a first-order lag per input (``input_lag_s_``, seconds, 0 for none). The
inputs given to `DynamicsModel.derivative` are the logged inputs already passed through that
filter: `model_inputs` does it for a dataset, `apply_input_lag` for an array, and
`lag_discretisation` gives the linear recursion for rollouts and SCP.

A saved model is a folder holding ``model.json`` and, for networks, ``weights.safetensors``::

    {
      "format_version": 1,
      "family": "greybox",                    # key of sysid.models.ALL_MODELS
      "sysid_version": "0.1.0",
      "hyperparameters": {...},               # constructor arguments as given
      "input_columns": ["m1", ..., "vbat"],
      "control_kind": "motors",
      "input_lag_s": [0.03, ..., 0.0] | null,
      "control_normalisation": {"rule": "declared range", "kind": str,
                                "normalised_columns": [...],
                                "ranges": [{"range": [[lo, hi], ...], "flights": [...]}]},
      "coefficients": {NAME: {"value": float | list, "stderr": float | list | null,
                              "unit": str}},
      "stderr_method": str | null,
      "normalisation": {NAME: list, ...} | null,
      "training_curve": {"epoch": [...], "train_loss": [...], "val_loss": [...]} | null,
      "fit_time_s": float | null,
      "training_data": [{"name": str, "sha256": str, "hash_of": "source" | "data",
                         "n_rows": int, "vehicle": str}, ...],
      "online_force": {"length_s": float, "chosen_on": str, "horizon_s": float,
                       "integrator": str, "pos_err_m": {str: float | null},
                       "not_chosen": str (only when no window was long enough;
                                          pos_err_m is then {})} | null,
      "weights": {"file": "weights.safetensors", "sha256": str} | null,
      "state": {...}                          # family-specific values needed to rebuild it
    }

`load_model` dispatches on ``family`` and checks the SHA-256 of the weights before reading them;
weights are never pickled.

Commands reach a model normalised by each dataset's declared range
(`sysid.models.controlspace`): `flight_arrays` and `model_inputs` apply it, and
``control_normalisation`` records it. A model.json without that record (written before the rule)
loads with a warning and is given raw commands, as it was trained.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import os
import warnings
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Self

import numpy as np
import pandas as pd

from sysid.atomic import atomic_write_text
from sysid.dataset import DERIVATIVE_COLUMNS, STATE_COLUMNS, FlightDataset, sha256_file
from sysid.errors import FitError, ModelFileError, ModelInputError, NotFittedError
from sysid.input_lag import apply_input_lag
from sysid.models.controlspace import LEGACY_WARNING, normalisation_record, normalised_columns

FORMAT_VERSION = 1
MODEL_FILE = "model.json"
WEIGHTS_FILE = "weights.safetensors"
N_STATES = len(STATE_COLUMNS)
# Rows of the state derivative that carry dynamics (the rest are kinematics p_dot = v and
# euler_dot = E w, which no family learns).
ACCEL_INDEX = (3, 4, 5)
ANGULAR_ACCEL_INDEX = (9, 10, 11)
DYNAMIC_INDEX = ACCEL_INDEX + ANGULAR_ACCEL_INDEX
DYNAMIC_TARGETS = tuple(DERIVATIVE_COLUMNS[i] for i in DYNAMIC_INDEX)
EXOGENOUS_COLUMNS = ("vbat",)


# -- inputs and lags ----------------------------------------------------------------------


def rk4_step(
    derivative: Callable[[np.ndarray, np.ndarray], np.ndarray],
    s: np.ndarray,
    u0: np.ndarray,
    u1: np.ndarray,
    dt_s: float,
) -> np.ndarray:
    """One classical Runge-Kutta step of ``s' = derivative(s, u)``, the input linear over the
    step (`u0` at its start, the mean in the middle, `u1` at its end), as `sysid validate
    --integrator rk4` integrates.

    Parameters
    ----------
    derivative
        ``(s, u) -> s'`` for rows of states and inputs.
    s, u0, u1
        States at the step's start, inputs at its start and end.
    dt_s
        Step (s).
    """
    um = 0.5 * (u0 + u1)
    k1 = derivative(s, u0)
    k2 = derivative(s + 0.5 * dt_s * k1, um)
    k3 = derivative(s + 0.5 * dt_s * k2, um)
    k4 = derivative(s + dt_s * k3, u1)
    return s + (dt_s / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def model_inputs(model: DynamicsModel, dataset: FlightDataset) -> np.ndarray:
    """Inputs ``(n, m)`` of `dataset` in `model`'s column order and control space, through
    its input lag.

    The commands are normalised by `dataset`'s own declared range
    (`sysid.models.controlspace`): motors to [0, 1], the collective thrust of
    ``attitude_thrust`` to [0, 1], wrenches as logged. A model loaded from a folder written
    before that rule (``control_normalisation_`` None) is given the raw commands.

    Parameters
    ----------
    model
        A fitted model; its `input_columns` and ``input_lag_s_`` (s, None for no lag) are used.
    dataset
        A flight holding every one of those columns.
    """
    if getattr(model, "control_normalisation_", None) is None:
        u = dataset.columns(model.input_columns)
    else:
        u = normalised_columns(dataset, model.input_columns)
    return apply_input_lag(u, dataset.dt_s, getattr(model, "input_lag_s_", None))


# -- training rows ------------------------------------------------------------------------


@dataclass(frozen=True)
class InputSpec:
    """Which inputs a model takes: the control kind and columns, then exogenous signals."""

    control_kind: str
    control_columns: tuple[str, ...]
    exogenous_columns: tuple[str, ...]
    normalisation: dict[str, Any] | None = None  # `normalisation_record` of the flights

    @property
    def columns(self) -> tuple[str, ...]:
        return self.control_columns + self.exogenous_columns


def resolve_inputs(
    train: Sequence[FlightDataset],
    val: Sequence[FlightDataset] = (),
    *,
    family: str,
    kinds: Sequence[str],
    use_vbat: bool | None = None,
) -> InputSpec:
    """Check that the flights can be fitted together and pick the input columns.

    Parameters
    ----------
    train, val
        Training and validation flights; they must share one control kind and its columns.
    family
        Name of the family, for messages.
    kinds
        Control kinds the family accepts.
    use_vbat
        True to require ``vbat``, False to ignore it, None to use it where every flight has it.

    Raises
    ------
    FitError
        No flight, control kind ``none`` or one the family does not accept, flights whose
        control kinds or columns differ, or ``vbat`` asked for but missing.
    """
    if not train:
        raise FitError(f"{family}: no training flight given; pass at least one dataset")
    flights = list(train) + list(val)
    by_kind: dict[str, list[str]] = {}
    for ds in flights:
        by_kind.setdefault(ds.control_kind, []).append(ds.name)
    if len(by_kind) > 1:
        listing = "; ".join(f"{k}: {', '.join(v)}" for k, v in by_kind.items())
        raise FitError(
            f"{family}: flights have different control kinds ({listing}); fit one kind at a "
            "time, or re-ingest with the same --controls"
        )
    kind = flights[0].control_kind
    if kind == "none":
        raise FitError(
            f"{family}: flight {flights[0].name} has control kind 'none' (no controls logged); "
            "a model needs inputs: re-ingest with --controls motors|wrench_si|..."
        )
    if kind not in kinds:
        raise FitError(
            f"{family}: control kind {kind!r} is not supported; this family takes "
            f"{', '.join(kinds)}"
        )
    columns = flights[0].control_columns
    for ds in flights:
        if ds.control_columns != columns:
            raise FitError(
                f"{family}: flight {ds.name} has control columns {list(ds.control_columns)}, "
                f"flight {flights[0].name} has {list(columns)}; fit flights of one vehicle "
                "set-up together"
            )
    exogenous: tuple[str, ...] = ()
    has_vbat = all("vbat" in ds.frame.columns for ds in flights)
    if use_vbat is True and not has_vbat:
        missing = [ds.name for ds in flights if "vbat" not in ds.frame.columns]
        raise FitError(
            f"{family}: use_vbat=True but flight(s) {', '.join(missing)} have no 'vbat' column"
        )
    if use_vbat is not False and has_vbat:
        exogenous = ("vbat",)
    every = tuple(columns) + exogenous
    return InputSpec(kind, tuple(columns), exogenous, normalisation_record(flights, every))


@dataclass(frozen=True)
class FlightArrays:
    """One flight's arrays for fitting: raw inputs (before any lag) and the rows to keep."""

    name: str
    dt_s: float
    states: np.ndarray  # (n, 12)
    inputs: np.ndarray  # (n, m), as logged
    targets: np.ndarray  # (n, 12)
    keep: np.ndarray  # (n,) bool
    # how the targets were made (the dataset's ``meta.derivative``), for models that
    # replay it on their predictions (`sysid.prep.derivatives.target_response`)
    derivative: Any = None


# A segment that climbs this far above its first sample is a flight from the ground up.
TOUCHDOWN_CLIMB_M = 0.3


def touchdown_row(height_m: np.ndarray) -> int | None:
    """First row of ground contact at the end of a segment that starts at lift-off, or None.

    A segment that starts at its lowest point and climbs more than `TOUCHDOWN_CLIMB_M` above
    it is taken to start at lift-off; its touch-down is the first row after its highest point
    at or below that first height. Rows from there on are ground contact (the landing impact
    and any bounce), not flight dynamics: a segment trimmed at the *last* sample above the
    lift-off height keeps them (a bounce lifts the vehicle again). Savitzky-Golay and RTS
    targets smear the impact over half a window, so the cut at lift-off height, some
    centimetres above the floor, also drops the rows just before contact.

    Parameters
    ----------
    height_m
        Height ``(n,)`` (m, up), ``-z`` of the NED state.
    """
    h = np.asarray(height_m, dtype=float)
    if len(h) < 2:
        return None
    top = int(np.argmax(h))
    if h[top] - h[0] < TOUCHDOWN_CLIMB_M or h[0] > h[: top + 1].min() + 0.02:
        return None
    down = np.flatnonzero(h[top:] <= h[0])
    return top + int(down[0]) if len(down) else None


def flight_arrays(
    datasets: Sequence[FlightDataset],
    columns: Sequence[str],
    *,
    family: str,
    skip_saturated: bool = True,
    skip_touchdown: bool = True,
) -> list[FlightArrays]:
    """Arrays of each flight, checked finite; ``keep`` drops ``saturated`` samples if asked,
    near-ground samples where the flight's selection says so (``fit --drop-near-ground``),
    and rows of ground contact after the touch-down (`touchdown_row`) unless told not to.
    The inputs are in the control space of `sysid.models.controlspace` (each flight's
    commands normalised by its own declared range).

    Raises
    ------
    FitError
        A flight without derivative targets, or with a non-finite value in a state, input or
        target column.
    """
    out = []
    for ds in datasets:
        if not ds.has_derivatives:
            raise FitError(
                f"{family}: flight {ds.name} has no derivative targets d_*; ingest it with "
                "--deriv METHOD"
            )
        s, u, d = ds.states(), normalised_columns(ds, columns), ds.derivatives()
        for label, arr, names in (
            ("state", s, STATE_COLUMNS),
            ("input", u, tuple(columns)),
            ("target", d, DERIVATIVE_COLUMNS),
        ):
            bad = ~np.isfinite(arr)
            if bad.any():
                row, col = np.argwhere(bad)[0]
                raise FitError(
                    f"{family}: flight {ds.name} has a non-finite {label} in column "
                    f"{names[col]!r} at row {row}; drop or fill it before fitting"
                )
        keep = np.ones(len(s), dtype=bool)
        if skip_saturated and "saturated" in ds.frame.columns:
            keep &= ~ds.frame["saturated"].to_numpy(dtype=bool)
        # `fit --drop-near-ground` (sysid.prep.ground.leave_out_near_ground) marks the flight.
        if ds.meta.selection.get("near_ground") == "dropped" and "near_ground" in ds.frame:
            keep &= ~ds.frame["near_ground"].to_numpy(dtype=bool)
        contact = touchdown_row(-s[:, 2]) if skip_touchdown else None
        if contact is not None:
            keep[contact:] = False
        derivative = ds.meta.derivative or None
        out.append(FlightArrays(ds.name, ds.dt_s, s, u, d, keep, derivative))
    return out


@dataclass(frozen=True)
class Rows:
    """Stacked training rows: states, lagged inputs, targets ``(n, 12)`` and flight index."""

    states: np.ndarray
    inputs: np.ndarray
    targets: np.ndarray
    flight: np.ndarray

    @property
    def n(self) -> int:
        return len(self.states)


def stack_rows(
    flights: Sequence[FlightArrays], lag_s: Sequence[float] | np.ndarray | None = None
) -> Rows:
    """Filter each flight's inputs through the lag, then keep the rows marked ``keep``."""
    parts = []
    for i, f in enumerate(flights):
        u = apply_input_lag(f.inputs, f.dt_s, lag_s)
        k = f.keep
        parts.append((f.states[k], u[k], f.targets[k], np.full(int(k.sum()), i)))
    if not parts:
        return Rows(np.zeros((0, 12)), np.zeros((0, 0)), np.zeros((0, 12)), np.zeros(0, int))
    return Rows(*(np.concatenate(p) for p in zip(*parts, strict=True)))


def check_sample_count(family: str, n_rows: int, n_parameters: int, n_outputs: int) -> None:
    """Require at least as many scalar targets as parameters, and at least 20 rows.

    The network families pass a tenth of their weight count: they are over-parameterised by
    design, and early stopping, not the count, guards them against over-fitting.

    Raises
    ------
    FitError
        Fewer than ``max(20, ceil(n_parameters / n_outputs))`` usable rows.
    """
    needed = max(20, -(-n_parameters // n_outputs))
    if n_rows < needed:
        raise FitError(
            f"{family}: too few samples: {n_rows} usable row(s) (saturated samples skipped) "
            f"for {n_parameters} parameters; give at least {needed} rows, longer or more flights"
        )


def split_tail(
    flights: Sequence[FlightArrays], fraction: float
) -> tuple[list[FlightArrays], list[FlightArrays]]:
    """Hold out the last `fraction` of each flight's samples (time-contiguous) for validation."""
    head, tail = [], []
    for f in flights:
        n = len(f.states)
        cut = int(round(n * (1.0 - fraction)))
        cut = min(max(cut, 2), n - 2) if n >= 4 else n
        head.append(_slice_flight(f, slice(0, cut)))
        if cut < n:
            tail.append(_slice_flight(f, slice(cut, n), suffix="tail"))
    return head, tail


def split_flights(
    flights: Sequence[FlightArrays], fraction: float, seed: int = 0
) -> tuple[list[FlightArrays], list[FlightArrays]]:
    """Hold out whole flights (about `fraction` of them, at least one) for validation.

    Early stopping on the tails of the training flights cannot see what differs from flight
    to flight (a battery, a motion-capture frame set up anew, the weather), so it lets a
    network learn each flight's quirks; held-out flights can, if there are at least two of
    them (one flight is a single draw of that variation, and a noisy stopping signal). With
    fewer flights than that at this `fraction` it falls back to `split_tail`. The flights
    held out are drawn with `seed`.
    """
    k = int(round(len(flights) * fraction))
    if k < 2 or k >= len(flights):
        return split_tail(flights, fraction)
    held = set(np.random.default_rng(seed).permutation(len(flights))[:k].tolist())
    train = [f for i, f in enumerate(flights) if i not in held]
    val = [f for i, f in enumerate(flights) if i in held]
    return train, val


def _slice_flight(f: FlightArrays, sl: slice, suffix: str = "") -> FlightArrays:
    name = f"{f.name}[{suffix}]" if suffix else f.name
    return FlightArrays(
        name, f.dt_s, f.states[sl], f.inputs[sl], f.targets[sl], f.keep[sl], f.derivative
    )


def autocorrelation_factor(r: np.ndarray, flight: np.ndarray) -> float:
    """Variance inflation ``n / n_eff = 1 + 2 sum_k rho_k`` of residuals `r` ``(n,)``.

    The autocorrelation ``rho_k`` is computed within each flight (`flight` ``(n,)`` labels
    the rows), summed up to its first negative lag, and pooled weighted by flight length;
    the result is at least 1.
    """
    total, weight = 0.0, 0
    for i in np.unique(flight):
        x = r[flight == i]
        x = x - x.mean()
        n = len(x)
        if n < 4 or not np.any(x):
            continue
        size = 1 << int(np.ceil(np.log2(2 * n)))
        spec = np.fft.rfft(x, size)
        acf = np.fft.irfft(spec * np.conj(spec), size)[:n]
        rho = acf[1 : n // 2] / acf[0]
        negative = np.flatnonzero(rho < 0)
        cut = negative[0] if len(negative) else len(rho)
        total += n * (1.0 + 2.0 * rho[:cut].sum())
        weight += n
    return max(total / weight, 1.0) if weight else 1.0


def dataset_hash(ds: FlightDataset) -> dict[str, Any]:
    """Identity of a training flight: its source file's SHA-256 where known, else the data's."""
    sha = ds.meta.source.sha256
    # the vehicle, so that a model knows what it was fitted on (`sysid control`'s default plant)
    vehicle = ds.meta.vehicle
    if sha:
        return {
            "name": ds.name,
            "sha256": str(sha),
            "hash_of": "source",
            "n_rows": ds.n_samples,
            "vehicle": vehicle,
        }
    values = pd.util.hash_pandas_object(ds.frame, index=False).to_numpy()
    digest = hashlib.sha256(values.tobytes())
    digest.update(json.dumps(list(map(str, ds.frame.columns))).encode())
    return {
        "name": ds.name,
        "sha256": digest.hexdigest(),
        "hash_of": "data",
        "n_rows": ds.n_samples,
        "vehicle": vehicle,
    }


# -- the contract -------------------------------------------------------------------------


class DynamicsModel(ABC):
    """A model of the state derivative, ``s_dot = f(s, u)``.

    Subclasses set the class attribute `name` (the family key of `ALL_MODELS`), take only
    hyperparameters in ``__init__`` and store them unchanged, and implement `fit`,
    `derivative`, `jacobians` and the two halves of storage, `_to_record` and `_set_record`.
    """

    name: ClassVar[str]
    kinds: ClassVar[tuple[str, ...]]  # control kinds the family can fit
    input_columns_: tuple[str, ...]
    control_kind_: str
    input_lag_s_: np.ndarray | None = None
    # `sysid.models.controlspace.normalisation_record`; None: a legacy model on raw commands
    control_normalisation_: dict[str, Any] | None = None
    # hyperparameters added since folders were first written, with the value that reproduces
    # how a folder written without them was fitted (its record does not name them)
    legacy_hyperparameters: ClassVar[dict[str, Any]] = {}

    # -- hyperparameters --------------------------------------------------------------
    def get_params(self) -> dict[str, Any]:
        """The constructor arguments, as given."""
        sig = inspect.signature(type(self).__init__)
        return {
            p: getattr(self, p)
            for p in sig.parameters
            if p != "self" and sig.parameters[p].kind is not inspect.Parameter.VAR_KEYWORD
        }

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"{type(self).__name__}({args})"

    # -- fitted state -----------------------------------------------------------------
    @property
    def is_fitted(self) -> bool:
        return hasattr(self, "input_columns_")

    def check_fitted(self) -> None:
        if not self.is_fitted:
            raise NotFittedError(
                f"this {type(self).__name__} ({self.name}) is not fitted yet; call fit(train) "
                "or load a saved model with sysid.models.load_model(path)"
            )

    @property
    def input_columns(self) -> tuple[str, ...]:
        """Input columns: controls in order, then exogenous signals (``vbat``)."""
        self.check_fitted()
        return self.input_columns_

    @property
    def n_inputs(self) -> int:
        return len(self.input_columns)

    def _check_arrays(self, s: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.check_fitted()
        s = np.asarray(s, dtype=float)
        u = np.asarray(u, dtype=float)
        if s.ndim == 1:
            s = s[None, :]
        if u.ndim == 1:
            u = u[None, :]
        m = len(self.input_columns_)
        if s.ndim != 2 or s.shape[1] != N_STATES:
            raise ModelInputError(f"{self.name}: states must be (n, 12), got {s.shape}")
        if u.ndim != 2 or u.shape[1] != m or u.shape[0] != s.shape[0]:
            raise ModelInputError(
                f"{self.name}: inputs must be (n, {m}) for columns "
                f"{list(self.input_columns_)} with n = {s.shape[0]}, got {u.shape}"
            )
        return s, u

    # -- the interface ----------------------------------------------------------------
    @abstractmethod
    def fit(self, train: Sequence[FlightDataset], *, val: Sequence[FlightDataset] = ()) -> Self:
        """Fit on training flights; validation flights steer early stopping where used.

        Parameters
        ----------
        train
            Training flights, with derivative targets (``d_<state>`` columns) and one control kind.
        val
            Validation flights, same vehicle and control kind; may be empty.
        """

    @abstractmethod
    def derivative(self, s: np.ndarray, u: np.ndarray) -> np.ndarray:
        """State derivative ``(n, 12)`` from states ``(n, 12)`` and lagged inputs ``(n, m)``.

        Parameters
        ----------
        s
            States ``(n, 12)``: x y z (m, world NED), vx vy vz (m/s, world NED), roll pitch yaw
            (rad, ZYX Euler of body FRD in NED), wx wy wz (rad/s, body FRD).
        u
            Inputs ``(n, m)`` in the order of `input_columns` (controls, then exogenous signals
            such as ``vbat`` in V), already through the model's input lag (`model_inputs`).
        """

    @abstractmethod
    def jacobians(self, s: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``A = df/ds`` ``(n, 12, 12)`` and ``B = df/du`` ``(n, 12, m)`` at each sample.

        Parameters
        ----------
        s
            States ``(n, 12)``: x y z (m, world NED), vx vy vz (m/s, world NED), roll pitch yaw
            (rad, ZYX Euler of body FRD in NED), wx wy wz (rad/s, body FRD).
        u
            Inputs ``(n, m)`` in the order of `input_columns` (controls, then exogenous signals
            such as ``vbat`` in V), already through the model's input lag (`model_inputs`).
        """

    def adapt(self, data: FlightDataset, *, until_s: float) -> Self:
        """Adapt to one flight from its samples with ``t < until_s`` (never after); a no-op
        here, for the families that do not adapt (wind-aware ones override it:
        `sysid.models.adaptive`). Returns the model.

        Parameters
        ----------
        data
            One flight (the model's input columns, ``d_*`` targets).
        until_s
            Time (s, the flight's clock) before which samples may be used.
        """
        return self

    def derivative_one(self, s: np.ndarray, u: np.ndarray) -> np.ndarray:
        """`derivative` of one state ``(12,)`` and input ``(m,)``: the step of a sequential
        rollout. Families whose array code costs far more per call than its arithmetic
        override it with a scalar path giving the same values to rounding.

        Parameters
        ----------
        s
            One state ``(12,)``, as a row of the states of `derivative`.
        u
            One lagged input ``(m,)``, as a row of the inputs of `derivative`.
        """
        return self.derivative(s[None, :], u[None, :])[0]

    @abstractmethod
    def _to_record(self) -> tuple[dict[str, Any], dict[str, np.ndarray] | None]:
        """The model.json fields of this family, and the weights to store (or None)."""

    @abstractmethod
    def _set_record(self, record: dict[str, Any], weights: dict[str, np.ndarray] | None) -> None:
        """Set the fitted values from a model.json record and its weights."""

    def _set_input_lag(self, lag: np.ndarray | None) -> None:
        """Set model.json's top-level ``input_lag_s`` on a model being loaded (a family whose
        parameter record holds the lag reads it in `_set_record` instead)."""
        self.input_lag_s_ = lag

    # -- storage ----------------------------------------------------------------------
    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the model folder `path` (created if needed): model.json and any weights.

        Parameters
        ----------
        path
            The model folder; created with its parents if needed. Its ``model.json`` is replaced,
            and a ``weights.safetensors`` of an earlier save is removed when the model has none.
        """
        self.check_fitted()
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        fields, weights = self._to_record()
        record: dict[str, Any] = {
            "format_version": FORMAT_VERSION,
            "family": self.name,
            "sysid_version": _version(),
            "hyperparameters": _jsonable(self.get_params()),
            "input_columns": list(self.input_columns_),
            "control_kind": self.control_kind_,
            "input_lag_s": None
            if self.input_lag_s_ is None
            else list(map(float, self.input_lag_s_)),
            "control_normalisation": self.control_normalisation_,
            "coefficients": {},
            "stderr_method": None,
            "normalisation": None,
            "training_curve": None,
            "fit_time_s": getattr(self, "fit_time_s_", None),
            "training_data": getattr(self, "training_data_", []),
            # set by `sysid.fit.fit_models` (`sysid.validate.rollout.online_force_record`)
            "online_force": getattr(self, "online_force_", None),
            "weights": None,
            "state": {},
        }
        record.update(_jsonable(fields))
        weights_path = path / WEIGHTS_FILE
        if weights is not None:
            from safetensors.numpy import save_file

            save_file({k: np.ascontiguousarray(v) for k, v in weights.items()}, weights_path)
            record["weights"] = {"file": WEIGHTS_FILE, "sha256": sha256_file(weights_path)}
        else:
            weights_path.unlink(missing_ok=True)
        text = json.dumps(record, indent=2, sort_keys=True, allow_nan=False)
        atomic_write_text(path / MODEL_FILE, text + "\n")

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Self:
        """Read a model folder written by `save`; the family must be this class's.

        Parameters
        ----------
        path
            The model folder (``model.json``, and ``weights.safetensors`` for networks).
        """
        record, weights = read_model_folder(path)
        if record["family"] != cls.name:
            raise ModelFileError(
                f"{Path(path) / MODEL_FILE}: family is {record['family']!r}, not {cls.name!r}; "
                "load it with sysid.models.load_model(path)"
            )
        given = record.get("hyperparameters", {})
        accepted = inspect.signature(cls.__init__).parameters
        legacy = {k: v for k, v in cls.legacy_hyperparameters.items() if k in accepted}
        model = cls(**{**legacy, **given})
        model.input_columns_ = tuple(record["input_columns"])
        model.control_kind_ = record["control_kind"]
        lag = record.get("input_lag_s")
        model._set_input_lag(None if lag is None else np.asarray(lag, dtype=float))
        model.control_normalisation_ = record.get("control_normalisation")
        if model.control_normalisation_ is None and "control_normalisation" not in record:
            warnings.warn(LEGACY_WARNING.format(path=Path(path) / MODEL_FILE), stacklevel=2)
        model.fit_time_s_ = record.get("fit_time_s")
        model.training_data_ = record.get("training_data", [])
        model.online_force_ = record.get("online_force")
        model._set_record(record, weights)
        return model


def read_model_folder(
    path: str | os.PathLike[str],
) -> tuple[dict[str, Any], dict[str, np.ndarray] | None]:
    """model.json and the weights of a model folder, the weights checked against their hash.

    Raises
    ------
    ModelFileError
        No folder or model.json, malformed JSON, or weights missing or not matching the
        SHA-256 recorded in model.json.
    """
    path = Path(path)
    file = path / MODEL_FILE
    if not file.is_file():
        raise ModelFileError(
            f"{file} does not exist: {path} is not a model folder written by `sysid fit`"
        )
    try:
        record = json.loads(file.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ModelFileError(f"{file}: not valid JSON ({err}); refit the model") from err
    if not isinstance(record, dict) or "family" not in record:
        raise ModelFileError(f"{file}: no 'family' field; refit the model")
    if record.get("format_version", 0) > FORMAT_VERSION:
        raise ModelFileError(
            f"{file}: format version {record['format_version']} is newer than this sysid "
            f"reads ({FORMAT_VERSION}); upgrade sysid"
        )
    info = record.get("weights")
    if not info:
        return record, None
    wfile = path / info["file"]
    if not wfile.is_file():
        raise ModelFileError(f"{wfile} is missing; model.json names it as the weights file")
    actual = sha256_file(wfile)
    if actual != info["sha256"]:
        raise ModelFileError(
            f"{wfile}: SHA-256 {actual} does not match {info['sha256']} recorded in {file}; "
            "the weights were changed or damaged: refit or restore the model folder"
        )
    from safetensors import SafetensorError
    from safetensors.numpy import load_file

    try:
        weights = load_file(wfile)
    except (SafetensorError, OSError) as err:
        raise ModelFileError(f"{wfile}: not a readable safetensors file ({err})") from err
    return record, weights


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("sysid")
    except Exception:  # noqa: BLE001 - an uninstalled checkout still saves models
        return "unknown"


def _jsonable(value: Any) -> Any:
    """Arrays and numpy scalars to lists and floats, recursively."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    if isinstance(value, Path):
        return str(value)
    return value


def coefficient(
    value: float | np.ndarray, stderr: float | np.ndarray | None, unit: str
) -> dict[str, Any]:
    """One model.json coefficient entry; a non-finite standard error (a coefficient the data
    cannot identify) is stored as null."""
    se = _jsonable(stderr)
    if isinstance(se, float) and not np.isfinite(se):
        se = None
    elif isinstance(se, list):
        se = [None if isinstance(v, float) and not np.isfinite(v) else v for v in se]
    return {"value": _jsonable(value), "stderr": se, "unit": unit}
