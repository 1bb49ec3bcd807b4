"""Typed validation results: the metrics file as objects, after python-control's TimeResponseData.

`Metrics` is the whole ``metrics.json``; `ModelScores` one model's entry under ``models``;
`RolloutCurve` its ``rollout`` entry and `ScpSummary` its ``scp`` entry. Each has
``to_json()`` (plain lists, numbers and strings, the keys documented in the README and in
`sysid.validate.metrics`) and ``from_json(dict)``. Readers are tolerant: a documented key that is
missing reads as None (or an empty curve) and is left out again by ``to_json()``; every key they
do not know is kept in ``extra`` and written back, so that older files and the entries the
batch pipeline adds (``horizon_shortened_from_s``, ...) survive a round trip unchanged. The
top level always writes every documented key, ``format_version`` included.

The file carries ``format_version`` (`FORMAT_VERSION`); a file without one is version 1, the
layout before the key was added, which is the same layout.

`RolloutCurve.at` is the one lookup of "the error at horizon h" (see its docstring).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

FORMAT_VERSION = 1

ROLLOUT_GROUPS = ("pos_err_m", "vel_err_m_s", "att_err_rad", "rate_err_rad_s")
SCP_KEYS = (
    "steps",
    "every",
    "max_windows",
    "windows",
    "converged_frac",
    "pos_rmse_m",
    "att_rmse_rad",
    "control_rmse",
    "median_solve_s",
    "p95_solve_s",
    "median_iterations",
)


def _extra(record: Mapping[str, Any], known: tuple[str, ...]) -> dict[str, Any]:
    return {k: v for k, v in record.items() if k not in known}


def _present(record: Mapping[str, Any], known: tuple[str, ...]) -> tuple[str, ...] | None:
    """The documented keys a record has; None when it has them all (the usual case)."""
    have = tuple(k for k in known if k in record)
    return None if len(have) == len(known) else have


def _only(out: dict[str, Any], present: tuple[str, ...] | None, known: tuple[str, ...]) -> dict:
    # A record read without some documented keys is written back without them: the round
    # trip returns what was read (an scp callable's own dict, an older or a partial file).
    if present is None:
        return out
    return {k: v for k, v in out.items() if k in present or k not in known}


def _tuple(values: Any) -> tuple[Any, ...]:
    return tuple(values) if values is not None else ()


@dataclass(frozen=True)
class RolloutCurve:
    """Mean open-loop rollout errors per horizon step: the ``rollout`` entry of one model.

    Attributes
    ----------
    horizon_s
        The last step, ``H dt`` (s).
    steps
        Horizon of each entry, ``h dt`` for ``h = 1 .. H`` (s).
    pos_err_m, vel_err_m_s, att_err_rad, rate_err_rad_s
        One mean error per step (see `sysid.validate.rollout`).
    alive
        Windows in each mean; empty when the record has none.
    diverged, starts
        Windows that diverged within the horizon; windows in all.
    extra
        Keys of the record that are not documented here, kept for the round trip.
    present
        The documented keys a partial record had (None: all of them), so that `to_json`
        leaves the others out again; not part of equality.
    """

    horizon_s: float | None
    steps: tuple[float, ...]
    pos_err_m: tuple[float, ...]
    vel_err_m_s: tuple[float, ...]
    att_err_rad: tuple[float, ...]
    rate_err_rad_s: tuple[float, ...]
    alive: tuple[int, ...] = ()
    diverged: int | None = None
    starts: int | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    present: tuple[str, ...] | None = field(default=None, compare=False, repr=False)

    _KEYS = ("horizon_s", "steps", *ROLLOUT_GROUPS, "alive", "diverged", "starts")

    @property
    def dt_s(self) -> float | None:
        """The step of the curve, ``steps[0]`` (the curve starts one step ahead); None if empty."""
        return float(self.steps[0]) if self.steps else None

    def at(self, horizon_s: float, group: str = "pos_err_m") -> float | None:
        """The mean error of `group` at `horizon_s`, or None where the curve has no such step.

        The rule: the exact step ``h = round(horizon_s / dt)`` with ``dt = steps[0]`` (Python's
        round, as the rollouts' own ``H = round(horizon / dt)``), i.e. the step nearest to
        `horizon_s`, never more than half a step away. A horizon whose ``h`` falls outside
        ``1 .. H`` is None, not the last value: a 1 s column of a 0.5 s run must not show the
        0.5 s error.

        Parameters
        ----------
        horizon_s
            Horizon (s), e.g. 0.1, 0.5, 1.0.
        group
            One of `ROLLOUT_GROUPS`.
        """
        if group not in ROLLOUT_GROUPS:
            raise KeyError(f"unknown rollout group {group!r}; use one of {ROLLOUT_GROUPS}")
        values = getattr(self, group)
        dt = self.dt_s
        if dt is None or not dt > 0 or not math.isfinite(horizon_s):
            return None
        h = round(horizon_s / dt)
        if h < 1 or h > min(len(values), len(self.steps)):
            return None
        value = values[h - 1]
        return None if value is None else float(value)

    def step_at(self, horizon_s: float) -> float | None:
        """The horizon (s) of the step `at` reads for `horizon_s`, None where it reads none.

        Parameters
        ----------
        horizon_s
            Horizon (s), as for `at`.
        """
        if self.at(horizon_s, ROLLOUT_GROUPS[0]) is None or self.dt_s is None:
            return None
        return float(self.steps[round(horizon_s / self.dt_s) - 1])

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "horizon_s": self.horizon_s,
            "steps": list(self.steps),
            **{g: list(getattr(self, g)) for g in ROLLOUT_GROUPS},
            "alive": list(self.alive),
            "diverged": self.diverged,
            "starts": self.starts,
        }
        out.update(self.extra)
        return _only(out, self.present, self._KEYS)

    @classmethod
    def from_json(cls, record: Mapping[str, Any]) -> RolloutCurve:
        """A rollout curve from its metrics entry.

        Parameters
        ----------
        record
            The ``rollout`` entry of a model's scores; unknown keys are kept in ``extra``.
        """
        return cls(
            horizon_s=record.get("horizon_s"),
            steps=_tuple(record.get("steps")),
            **{g: _tuple(record.get(g)) for g in ROLLOUT_GROUPS},
            alive=_tuple(record.get("alive")),
            diverged=record.get("diverged"),
            starts=record.get("starts"),
            extra=_extra(record, cls._KEYS),
            present=_present(record, cls._KEYS),
        )


@dataclass(frozen=True)
class ScpSummary:
    """Trajectory optimisation over windows of the held-out flights: one model's ``scp`` entry.

    Built from the dict `sysid.validate.scp.scp_across_log` returns. Every number may be None
    (no window converged or ran). ``series`` holds per-window control traces where a caller
    recorded them (``{"t_s", "columns", "u", "u_logged"}`` each); the report plots the first.
    ``extra`` and ``present`` as in `RolloutCurve`.

    Attributes
    ----------
    windows
        Windows solved, over every flight.
    converged_frac
        Fraction of the windows whose solve converged, 0 to 1.
    pos_rmse_m
        RMS over windows and steps of the 3-D position error (m, world NED) of the optimised
        trajectory against the log.
    att_rmse_rad
        RMS of its Euler-angle error (rad).
    control_rmse
        RMS of the optimised minus the logged commands, each divided by its command's range
        (dimensionless).
    median_solve_s, p95_solve_s
        Median and 95th percentile of the solve time of a window (s).
    median_iterations
        Median SCP iterations per window.
    steps
        Window length (samples).
    every
        Samples between the starts of consecutive windows.
    max_windows
        The budget of windows per flight (spread along it); None for no cap.
    series
        Per-window control traces, or None.
    extra, present
        As in `RolloutCurve`.
    """

    windows: int | None = None
    converged_frac: float | None = None
    pos_rmse_m: float | None = None
    att_rmse_rad: float | None = None
    control_rmse: float | None = None
    median_solve_s: float | None = None
    p95_solve_s: float | None = None
    median_iterations: float | None = None
    steps: int | None = None
    every: int | None = None
    max_windows: int | None = None
    series: list[dict[str, Any]] | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    present: tuple[str, ...] | None = field(default=None, compare=False, repr=False)

    def get(self, key: str) -> Any:
        """The value of a documented key (None when absent): what the figures and tables read.

        Parameters
        ----------
        key
            One of `SCP_KEYS` (an attribute), or any other key of the record (from `extra`).
        """
        return getattr(self, key) if key in SCP_KEYS else self.extra.get(key)

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {k: getattr(self, k) for k in SCP_KEYS}
        if self.series is not None:
            out["series"] = self.series
        out.update(self.extra)
        return _only(out, self.present, SCP_KEYS)

    @classmethod
    def from_json(cls, record: Mapping[str, Any]) -> ScpSummary:
        """An SCP summary from its metrics entry.

        Parameters
        ----------
        record
            The ``scp`` entry of a model's scores (`scp_across_log`'s summary); unknown keys are
            kept in ``extra``.
        """
        series = record.get("series")
        return cls(
            **{k: record.get(k) for k in SCP_KEYS},
            series=list(series) if isinstance(series, list) else None,
            extra=_extra(record, (*SCP_KEYS, "series")),
            present=_present(record, SCP_KEYS),
        )


@dataclass(frozen=True)
class ModelScores:
    """One model's entry under ``models``: one-step RMSEs, rollout curve, SCP summary, fit time.

    Attributes
    ----------
    family
        Model family (``"naive-cv"`` for the baseline).
    path
        Model folder, None for objects and the baseline.
    fit_time_s
        From model.json; None for ``naive-cv``.
    one_step_rmse
        ``d_x`` .. ``d_wz``, ``accel``, ``angular_accel``; None where not computed.
    rollout, scp
        None where not computed (``scp`` is always None for ``naive-cv``).
    wind_estimate
        Per held-out flight, the wind a model estimated (`sysid.validate.adapt`); None if none.
    online_force_s
        Length (s) of the online force estimate the model was scored with, one step ahead and
        in its rollouts (`sysid.validate.rollout`, "Online force"; 0: the model alone); None
        for the baselines, adapted models and files written before the key.
    extra, present
        As in `RolloutCurve`.
    """

    family: str
    path: str | None = None
    fit_time_s: float | None = None
    one_step_rmse: dict[str, float] | None = None
    rollout: RolloutCurve | None = None
    scp: ScpSummary | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    present: tuple[str, ...] | None = field(default=None, compare=False, repr=False)
    # Per held-out flight: wind_m_s, stderr_m_s, until_s, n_samples, method, truth_m_s,
    # error_m_s (sysid.validate.adapt); None for models that estimate no wind.
    wind_estimate: list[dict[str, Any]] | None = None
    online_force_s: float | None = None

    _KEYS = ("family", "path", "fit_time_s", "one_step_rmse", "rollout", "scp")

    def to_json(self) -> dict[str, Any]:
        out = {
            "family": self.family,
            "path": self.path,
            "fit_time_s": self.fit_time_s,
            "one_step_rmse": None if self.one_step_rmse is None else dict(self.one_step_rmse),
            "rollout": None if self.rollout is None else self.rollout.to_json(),
            "scp": None if self.scp is None else self.scp.to_json(),
        }
        out.update(self.extra)
        out = _only(out, self.present, self._KEYS)
        if self.wind_estimate is not None:
            out["wind_estimate"] = [dict(w) for w in self.wind_estimate]
        if self.online_force_s is not None:
            out["online_force_s"] = self.online_force_s
        return out

    @classmethod
    def from_json(cls, record: Mapping[str, Any]) -> ModelScores:
        """One model's scores from its metrics entry.

        Parameters
        ----------
        record
            One model's entry under ``models``; unknown keys are kept in ``extra``.
        """
        one, roll, scp = record.get("one_step_rmse"), record.get("rollout"), record.get("scp")
        return cls(
            family=str(record.get("family", "?")),
            path=record.get("path"),
            fit_time_s=record.get("fit_time_s"),
            one_step_rmse=dict(one) if isinstance(one, Mapping) else None,
            rollout=RolloutCurve.from_json(roll) if isinstance(roll, Mapping) else None,
            scp=ScpSummary.from_json(scp) if isinstance(scp, Mapping) else None,
            extra=_extra(record, (*cls._KEYS, "wind_estimate", "online_force_s")),
            present=_present(record, cls._KEYS),
            online_force_s=record.get("online_force_s"),
            wind_estimate=[dict(w) for w in record["wind_estimate"]]
            if isinstance(record.get("wind_estimate"), list)
            else None,
        )


@dataclass(frozen=True)
class TruthComparison:
    """One fitted physical quantity beside the simulator's truth (`sysid.validate.truth`).

    Attributes
    ----------
    model
        Model name (as under ``models``).
    flights
        The held-out flights sharing this truth, comma separated.
    quantity
        ``thrust at c = 0.612 (p50)``, ``moment gain roll``, ...
    unit
        Unit of `fitted` and `truth`.
    fitted, truth
        The model's value and the simulator's.
    identified
        False where the model names the quantity as not identified from its training flights.
    """

    model: str
    flights: str
    quantity: str
    unit: str
    fitted: float
    truth: float
    identified: bool = True

    @property
    def rel_err(self) -> float | None:
        """``fitted / truth - 1``; None for a zero truth."""
        return self.fitted / self.truth - 1.0 if self.truth else None

    def to_json(self) -> dict[str, Any]:
        return {
            "model": self.model,
            "flights": self.flights,
            "quantity": self.quantity,
            "unit": self.unit,
            "fitted": self.fitted,
            "truth": self.truth,
            "rel_err": self.rel_err,
            "identified": self.identified,
        }

    @classmethod
    def from_json(cls, record: Mapping[str, Any]) -> TruthComparison:
        return cls(
            model=str(record.get("model", "?")),
            flights=str(record.get("flights", "")),
            quantity=str(record.get("quantity", "")),
            unit=str(record.get("unit", "")),
            fitted=float(record.get("fitted", math.nan)),
            truth=float(record.get("truth", math.nan)),
            identified=bool(record.get("identified", True)),
        )


@dataclass(frozen=True)
class Metrics(Mapping[str, Any]):
    """The metrics file: settings of the run, the held-out flights, one `ModelScores` per model.

    Read-only mapping access (``metrics["models"]``, ``set(metrics)``, ``metrics == dict``)
    goes through `to_json`, as TimeResponseData keeps its old tuple interface: code that read
    the plain dict keeps working while it moves to the attributes.

    Attributes
    ----------
    models
        Model name -> `ModelScores`, ``naive-cv`` included.
    data
        One record per held-out flight segment (``flight``, ``segment``, ``path``, ``sha256``,
        ``hash_of``, ``samples``, ``duration_s``), as plain dicts.
    sysid_version, derivative_method, horizon_s, integrator, dt_s
        Settings of the run; None where not computed (a report without ``--json``).
    truth_comparison
        Fitted grey-box thrust maps and moment gains beside the simulator's truth, for
        simulated held-out flights (`TruthComparison`); empty without any; None (and not
        written) for a file read without the key.
    format_version
        Layout version of the file, `FORMAT_VERSION` when written.
    adapt_s, adapt_mode
        ``--adapt-s`` and ``--adapt-mode`` of the run; None without adaptation.
    online_force_s
        ``--online-force-s`` of the run (`sysid.validate.rollout`, "Online force"), one
        length for every fitted model; None when each model had its own (each model's
        ``online_force_s`` says which).
    extra
        Top-level keys not documented here (e.g. ``horizon_shortened_from_s`` from the batch
        pipeline, ``computed_by`` from the report), kept for the round trip.
    """

    models: dict[str, ModelScores]
    data: list[dict[str, Any]] = field(default_factory=list)
    sysid_version: str | None = None
    derivative_method: str | None = None
    horizon_s: float | None = None
    integrator: str | None = None
    dt_s: float | None = None
    truth_comparison: list[TruthComparison] | None = None
    format_version: int = FORMAT_VERSION
    extra: dict[str, Any] = field(default_factory=dict)
    # --adapt-s and --adapt-mode (sysid.validate.adapt); written only when adapt_s is set.
    adapt_s: float | None = None
    adapt_mode: str | None = None
    # --online-force-s (sysid.validate.rollout); written only when given.
    online_force_s: float | None = None

    _KEYS = (
        "format_version",
        "sysid_version",
        "data",
        "derivative_method",
        "horizon_s",
        "integrator",
        "dt_s",
        "models",
        "truth_comparison",
    )

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "format_version": self.format_version,
            "sysid_version": self.sysid_version,
            "data": [dict(d) for d in self.data],
            "derivative_method": self.derivative_method,
            "horizon_s": self.horizon_s,
            "integrator": self.integrator,
            "dt_s": self.dt_s,
            "models": {name: m.to_json() for name, m in self.models.items()},
        }
        if self.adapt_s is not None:
            out.update(adapt_s=self.adapt_s, adapt_mode=self.adapt_mode)
        if self.online_force_s is not None:
            out["online_force_s"] = self.online_force_s
        if self.truth_comparison is not None:
            out["truth_comparison"] = [row.to_json() for row in self.truth_comparison]
        out.update(self.extra)
        return out

    @classmethod
    def from_json(cls, record: Mapping[str, Any]) -> Metrics:
        """A metrics dict as `sysid validate` writes it (any version), or one entry of

        Parameters
        ----------
        record
            The metrics dict; unknown keys are kept in ``extra``.
        ``groups.<vehicle>.comparison`` / ``logs.<flight>.metrics`` of a batch metrics file."""
        models = {
            str(n): ModelScores.from_json(m or {}) for n, m in (record.get("models") or {}).items()
        }
        given = record.get("online_force_s")
        if given is not None:  # a file written before each model recorded its own
            models = {
                n: m
                if m.online_force_s is not None or m.family in ("naive-cv", "naive-ca")
                else dataclasses.replace(m, online_force_s=given)
                for n, m in models.items()
            }
        return cls(
            models=models,
            data=[dict(d) for d in record.get("data") or []],
            sysid_version=record.get("sysid_version"),
            derivative_method=record.get("derivative_method"),
            horizon_s=record.get("horizon_s"),
            integrator=record.get("integrator"),
            dt_s=record.get("dt_s"),
            truth_comparison=None
            if record.get("truth_comparison") is None
            else [TruthComparison.from_json(r) for r in record["truth_comparison"]],
            format_version=int(record.get("format_version", 1)),
            extra=_extra(record, (*cls._KEYS, "adapt_s", "adapt_mode", "online_force_s")),
            adapt_s=record.get("adapt_s"),
            adapt_mode=record.get("adapt_mode"),
            online_force_s=record.get("online_force_s"),
        )

    @classmethod
    def from_batch(cls, record: Mapping[str, Any]) -> dict[str, Metrics]:
        """Group name -> `Metrics` of a batch metrics file's ``groups.<name>.comparison``

        Parameters
        ----------
        record
            A batch pipeline's ``metrics.json`` (with ``groups``).
        (groups without a comparison left out)."""
        groups = record.get("groups") or {}
        return {
            str(name): cls.from_json(g["comparison"])
            for name, g in groups.items()
            if isinstance(g, Mapping) and isinstance(g.get("comparison"), Mapping)
        }

    # -- read-only mapping view of to_json(), for callers of the plain dict -------------------

    def __getitem__(self, key: str) -> Any:
        return self.to_json()[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self.to_json())

    def __len__(self) -> int:
        return len(self.to_json())

    def __eq__(self, other: object) -> bool:
        if isinstance(other, Metrics):
            return self.to_json() == other.to_json()
        if isinstance(other, Mapping):
            return self.to_json() == dict(other)
        return NotImplemented

    __hash__ = None  # type: ignore[assignment]  # mutable contents, like a dict


__all__ = [
    "FORMAT_VERSION",
    "ROLLOUT_GROUPS",
    "Metrics",
    "ModelScores",
    "RolloutCurve",
    "ScpSummary",
    "TruthComparison",
]
