"""Assemble the report: read model folders, get the results from validation, render the template.

`build_report` returns one self-contained HTML document: plotly.js is embedded once in a single
``<script>``; each figure is JSON (with ``<``, ``>`` and ``&`` escaped as ``\\uXXXX``) in a
``data-figure`` attribute that one small script hands to ``Plotly.newPlot``. Nothing is fetched
from the network. Every string from a log, a dataset or a model folder reaches the page through
jinja2 with autoescape on, or through `sysid.report.figures.label` inside figures.

The report computes nothing itself: predictions, one-step errors and forward differences come
from `sysid.validate.traces.one_step_results`, rollouts and SCP from the metrics of
``sysid validate``. Without metrics it shows the one-step errors of `one_step_results` (the
constant-velocity baseline ``naive-cv`` included) and marks the rollout and SCP parts as not
computed. The context of each section is built in `sysid.report.sections`.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import jinja2
import plotly.offline

from sysid.atomic import atomic_write_text
from sysid.dataset import FlightDataset, read_datasets
from sysid.errors import SysidError
from sysid.models import DynamicsModel, load_model
from sysid.models.base import MODEL_FILE, read_model_folder
from sysid.report import figures
from sysid.report.control_section import control_context
from sysid.report.frequency_section import frequency_context
from sysid.report.sections import (
    NAIVE,
    NOT_COMPUTED,
    TABLE_DIGITS,
    ModelEntry,
    comparison_context,
    data_context,
    derivative_context,
    fmt,
    models_context,
    provenance_context,
    source_of,
    summary_cards,
    truth_context,
    warnings_context,
)
from sysid.report.tune_section import tune_context
from sysid.report.verdict_section import verdict_context
from sysid.report.wind import wind_context
from sysid.validate.results import Metrics
from sysid.validate.traces import (
    DYNAMIC_TARGETS,
    FlightTraces,
    ModelUnderTest,
    OneStepResults,
    one_step_results,
)
from sysid.validate.verdict import DEFAULT_HORIZON_S, verdict

TEMPLATES = Path(__file__).parent / "templates"
MAX_3D_PANELS = 6

PathLike = str | os.PathLike[str]

__all__ = [
    "NOT_COMPUTED",
    "TABLE_DIGITS",
    "ModelEntry",
    "build_report",
    "expand_model_dirs",
    "fmt",
    "load_entries",
    "models_under_test",
    "report_context",
    "write_report",
]


# -- inputs ---------------------------------------------------------------------------------


def expand_model_dirs(model_dirs: Sequence[PathLike] | PathLike) -> list[Path]:
    """Model folders from folders that are one (hold model.json) or hold several.

    Parameters
    ----------
    model_dirs
        A path or several: each a model folder (holding ``model.json``) or a folder whose
        subfolders are model folders (``sysid fit --model all``), which are taken sorted.

    Raises
    ------
    SysidError
        A path that is neither, naming it and what `sysid fit` writes.
    """
    if isinstance(model_dirs, (str, os.PathLike)):
        model_dirs = [model_dirs]
    out: list[Path] = []
    for raw in model_dirs:
        path = Path(raw)
        if (path / MODEL_FILE).is_file():
            out.append(path)
            continue
        inner = sorted(p.parent for p in path.glob(f"*/{MODEL_FILE}")) if path.is_dir() else []
        if not inner:
            raise SysidError(
                f"{path}: not a model folder (no {MODEL_FILE}) nor a folder of model folders; "
                "give what `sysid fit -o MODEL_DIR` wrote"
            )
        out.extend(inner)
    return out


def _model_names(paths: Sequence[Path]) -> list[str]:
    """Folder names, made unique with their parent folder's name where two coincide."""
    names = [p.resolve().name for p in paths]
    counts = {n: names.count(n) for n in names}
    out = []
    for p, n in zip(paths, names, strict=True):
        out.append(f"{p.resolve().parent.name}/{n}" if counts[n] > 1 else n)
    return out


def load_entries(model_dirs: Sequence[PathLike] | PathLike) -> list[ModelEntry]:
    """One `ModelEntry` per model folder; a model that does not load keeps its record."""
    paths = expand_model_dirs(model_dirs)
    entries = []
    for path, name in zip(paths, _model_names(paths), strict=True):
        record, _ = read_model_folder(path)
        try:
            model: DynamicsModel | None = load_model(path)
            error = None
        except SysidError as err:
            model, error = None, str(err)
        entries.append(ModelEntry(name, path, record, model, error))
    return entries


def _as_datasets(datasets: Sequence[FlightDataset | PathLike]) -> list[FlightDataset]:
    out: list[FlightDataset] = []
    for item in datasets:
        out.extend([item] if isinstance(item, FlightDataset) else read_datasets(item))
    return out


def models_under_test(entries: Sequence[ModelEntry]) -> list[ModelUnderTest]:
    """What validation scores for the report: each entry with its record's family and fit time."""
    return [
        ModelUnderTest(
            name=e.name,
            model=e.model,
            family=e.family,
            path=str(e.path),
            fit_time_s=e.record.get("fit_time_s"),
            error=e.error,
        )
        for e in entries
    ]


def _as_metrics(metrics: Metrics | Mapping[str, Any] | None) -> Metrics | None:
    if metrics is None or isinstance(metrics, Metrics):
        return metrics
    return Metrics.from_json(metrics)


# -- figures --------------------------------------------------------------------------------


class FigureSet:
    """Figures of the page, each turned into escaped JSON once, with a stable element id."""

    def __init__(self) -> None:
        self.items: list[dict[str, str]] = []

    def add(self, fig: Any, caption: str = "") -> dict[str, str]:
        item = {
            "id": f"fig-{len(self.items) + 1}",
            "json": figures.figure_json(fig),
            "caption": caption,
        }
        self.items.append(item)
        return item


def _colours(entries: Sequence[ModelEntry], metrics: Metrics) -> dict[str, str]:
    metric_names = list(metrics.models)
    colours = figures.model_colours(
        [n for n in metric_names if n != NAIVE] + [e.name for e in entries] + [NAIVE]
    )
    for e in entries:  # a metrics key that is the family of a folder keeps the folder's colour
        if e.name not in metric_names and e.family in metric_names:
            colours[e.family] = colours[e.name]
    return colours


def _trajectories(datasets: Sequence[FlightDataset], figs: FigureSet) -> list[dict[str, str]]:
    if len(datasets) <= MAX_3D_PANELS:
        return [figs.add(figures.trajectory_3d([ds]), caption=ds.name) for ds in datasets]
    return [figs.add(figures.trajectory_3d(datasets), caption=f"{len(datasets)} flights")]


def _excitation(datasets: Sequence[FlightDataset], figs: FigureSet) -> list[dict[str, Any]]:
    """One excitation figure per flight segment that ingest scored, from its metadata only.

    The pieces that ``--select excited`` made of one segment share its timeline: drawn once.
    """
    items, seen = [], set()
    for ds in datasets:
        excitation = ds.meta.excitation
        if excitation is None or not excitation.t_start_s:
            continue
        selection = ds.meta.selection
        key = (ds.meta.flight, str(source_of(ds).get("sha256")), str(selection.get("segment_s")))
        if key in seen:
            continue
        seen.add(key)
        kept = selection.get("kept_s", []) if selection.get("mode") == "excited" else []
        fig = figures.excitation_timeline(excitation, kept_s=kept)
        item = figs.add(fig, caption=f"{ds.meta.flight}: {excitation.regressor}")
        items.append({**item, "flight": ds.meta.flight, "mode": selection.get("mode", "all")})
    return items


def _with_targets(
    datasets: Sequence[FlightDataset], results: OneStepResults
) -> list[tuple[FlightDataset, FlightTraces]]:
    return [
        (ds, t)
        for ds, t in zip(datasets, results.flights, strict=True)
        if t.targets is not None and t.n_samples > 3
    ]


def _predicted_plots(
    entries: Sequence[ModelEntry],
    with_targets: Sequence[FlightTraces],
    colours: Mapping[str, str],
    figs: FigureSet,
) -> dict[str, Any]:
    """Measured against predicted on the first flight that every loaded model predicted."""
    loaded = [e.name for e in entries if e.model is not None]
    shown = next(
        (t for t in with_targets if all(n in t.predictions for n in loaded)),
        with_targets[0] if with_targets else None,
    )
    if shown is None:
        return {"predicted": []}
    window = figures.display_window(shown)
    plots: dict[str, Any] = {
        "dataset": shown.name,
        "window": f"{fmt(shown.t_s[window.start])}–{fmt(shown.t_s[window.stop - 1])} s",
        "predicted": [],
    }
    for title, cols in (
        ("Linear acceleration", DYNAMIC_TARGETS[:3]),
        ("Angular acceleration", DYNAMIC_TARGETS[3:]),
    ):
        fig = figures.measured_vs_predicted(shown, shown.predictions, colours, cols)
        plots["predicted"].append(figs.add(fig, caption=title))
    return plots


def _metrics_plots(metrics: Metrics, colours: Mapping[str, str], figs: FigureSet) -> dict:
    """Rollout error against horizon; SCP controls of one window, else the SCP summary."""
    plots: dict[str, Any] = {"rollout": None, "scp": None, "scp_kind": None}
    rollouts = {n: m.rollout for n, m in metrics.models.items() if m.rollout is not None}
    if rollouts:
        plots["rollout"] = figs.add(figures.rollout_errors(rollouts, colours))
    series = {}
    for name, m in metrics.models.items():
        window = m.scp.series[0] if m.scp is not None and m.scp.series else None
        if isinstance(window, Mapping) and "u" in window and "u_logged" in window:
            series[name] = window
    if series:
        plots["scp"], plots["scp_kind"] = figs.add(figures.scp_controls(series, colours)), "series"
    else:
        scp = {n: m.scp for n, m in metrics.models.items() if m.scp is not None}
        if scp:
            plots["scp"], plots["scp_kind"] = figs.add(figures.scp_summary(scp, colours)), "summary"
    return plots


# -- the report -----------------------------------------------------------------------------


def environment() -> jinja2.Environment:
    """The report's jinja2 environment: its templates, autoescaping, undefined names fail."""
    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(TEMPLATES),
        autoescape=True,
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
    )


def _plotly_js() -> str:
    # The bundle holds no "</script"; guard anyway so a future one cannot end the element.
    return plotly.offline.get_plotlyjs().replace("</script", "<\\/script")


def report_context(
    entries: Sequence[ModelEntry],
    datasets: Sequence[FlightDataset],
    results: OneStepResults,
    given: Metrics | None,
    *,
    command: str | Sequence[str] | None = None,
    config: Mapping[str, Any] | str | None = None,
    control: Any = None,
    frequency: Any = None,
    tune: Any = None,
    horizon_s: float = DEFAULT_HORIZON_S,
) -> dict[str, Any]:
    """The template's context, section by section, from results computed by validation
    (and, given `control`, a control.json of `sysid control` or its `ControlResults`; given
    `frequency`, a frf.json of `sysid frequency` or its `FrequencyResult`); the verdict's
    primary metric is the rollout position error at `horizon_s`."""
    metrics = given if given is not None else results.metrics
    colours = _colours(entries, metrics)
    figs = FigureSet()
    data = data_context(datasets)
    data["trajectories"] = _trajectories(datasets, figs)
    data["excitation"] = _excitation(datasets, figs)
    with_targets = _with_targets(datasets, results)
    derivative = None
    if with_targets:
        figure = figs.add(figures.derivative_comparison(with_targets[0][1]))
        derivative = derivative_context(with_targets, figure)
    models = models_context(entries)
    curves = {m["name"]: m["curve"] for m in models if isinstance(m["curve"], Mapping)}
    training = figs.add(figures.training_curves(curves, colours)) if curves else None
    comparison = comparison_context(metrics, horizon_s)
    chosen = verdict(metrics, horizon_s)
    plots = _predicted_plots(entries, [t for _, t in with_targets], colours, figs)
    plots.update(_metrics_plots(metrics, colours, figs))
    return {
        "title": "sysid report",
        "subtitle": ", ".join(ds.name for ds in datasets[:4])
        + (f" and {len(datasets) - 4} more" if len(datasets) > 4 else ""),
        "cards": summary_cards(datasets, metrics, chosen),
        "verdict": verdict_context(chosen),
        "warnings": warnings_context(entries, datasets, given, results.problems),
        "metrics_given": given is not None,
        "not_computed": NOT_COMPUTED,
        "data": data,
        "derivative": derivative,
        "models": models,
        "truth": truth_context(metrics),
        "wind": wind_context(metrics),
        "training": training,
        "comparison": comparison,
        "plots": plots,
        "provenance": provenance_context(entries, datasets, given, command, config),
        "control": None if control is None else control_context(control, figs.add),
        "frequency": None if frequency is None else frequency_context(frequency, figs.add, colours),
        "tune": None if tune is None else tune_context(tune, figs.add),
        "colours": colours,
        "figures": figs.items,
    }


def build_report(
    model_dirs: Sequence[PathLike] | PathLike,
    datasets: Sequence[FlightDataset | PathLike],
    *,
    metrics: Metrics | Mapping[str, Any] | None = None,
    command: str | Sequence[str] | None = None,
    config: Mapping[str, Any] | str | None = None,
    control: Any = None,
    frequency: Any = None,
    tune: Any = None,
    horizon_s: float = DEFAULT_HORIZON_S,
) -> str:
    """One self-contained HTML report of data, derivatives, models and their comparison.

    Parameters
    ----------
    model_dirs
        Model folders written by ``sysid fit``, or folders of them (``fit --model all``). A
        model's name in the report is its folder's name.
    datasets
        Held-out `FlightDataset`s (or Parquet files/folders of them).
    metrics
        What `sysid.validate.metrics.validate_metrics` returns, or its JSON dict
        (``metrics.json``); None shows the one-step errors of
        `sysid.validate.traces.one_step_results` and marks rollouts and SCP as not computed.
    command
        The command line that made the report, for the provenance section.
    config
        Configuration to record (a mapping shown as JSON, or text such as a TOML file).
    control
        A control.json of ``sysid control`` (path) or its `ControlResults`: the closed-loop
        section; None leaves it out.
    frequency
        A frf.json of ``sysid frequency`` (path) or its `FrequencyResult`: Bode plots with
        coherence, measured against each model; None leaves them out.
    tune
        The JSON of ``sysid tune --json`` (path or dict): the rate-loop section (Bode and step
        plots); None leaves it out.
    horizon_s
        Horizon (s) of the primary metric, the rollout position error that picks the model to
        use (`sysid.validate.verdict`); default 0.5 s.

    Returns
    -------
    The HTML document. It opens offline: plotly.js is embedded once, nothing is fetched.
    """
    context = page_context(
        model_dirs, datasets, metrics=metrics, command=command, config=config, control=control,
        frequency=frequency, tune=tune, horizon_s=horizon_s,
    )  # fmt: skip
    return environment().get_template("report.html.j2").render(**context)


def page_context(
    model_dirs: Sequence[PathLike] | PathLike,
    datasets: Sequence[FlightDataset | PathLike],
    *,
    metrics: Metrics | Mapping[str, Any] | None = None,
    command: str | Sequence[str] | None = None,
    config: Mapping[str, Any] | str | None = None,
    control: Any = None,
    frequency: Any = None,
    tune: Any = None,
    horizon_s: float = DEFAULT_HORIZON_S,
) -> dict[str, Any]:
    """The template context of `build_report`, for pages that extend the report's template.

    Parameters
    ----------
    model_dirs, datasets, metrics, command, config, control, frequency, tune, horizon_s
        As for `build_report`.
    """
    entries = load_entries(model_dirs)
    datasets = _as_datasets(datasets)
    results = one_step_results(models_under_test(entries), datasets)
    context = report_context(
        entries, datasets, results, _as_metrics(metrics), command=command, config=config,
        control=control, frequency=frequency, tune=tune, horizon_s=horizon_s,
    )  # fmt: skip
    context["plotly_js"] = _plotly_js()
    return context


def write_report(
    model_dirs: Sequence[PathLike] | PathLike,
    datasets: Sequence[FlightDataset | PathLike],
    path: PathLike,
    *,
    metrics: Metrics | Mapping[str, Any] | None = None,
    command: str | Sequence[str] | None = None,
    config: Mapping[str, Any] | str | None = None,
    control: Any = None,
    frequency: Any = None,
    tune: Any = None,
    horizon_s: float = DEFAULT_HORIZON_S,
) -> Path:
    """`build_report` written to `path` atomically (temporary file beside it, then rename).

    Parameters
    ----------
    model_dirs, datasets
        As for `build_report`.
    path
        The HTML file to write; replaced if it exists, and left readable by all (mode 0644).
    metrics, command, config, control, frequency, tune, horizon_s
        As for `build_report`.
    """
    text = build_report(
        model_dirs, datasets, metrics=metrics, command=command, config=config, control=control,
        frequency=frequency, tune=tune, horizon_s=horizon_s,
    )  # fmt: skip
    # A report is meant to be shared, so not the temporary file's private mode.
    return atomic_write_text(path, text, mode=0o644)
