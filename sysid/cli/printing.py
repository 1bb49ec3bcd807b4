"""What the commands print: tables and lines of the typed results, on `out`."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from rich import box
from rich.markup import escape
from rich.table import Table

from sysid.cli.console import out

if TYPE_CHECKING:
    from sysid.batch import PipelineResult
    from sysid.dataset_meta import QualityMeta
    from sysid.fit import FitReport
    from sysid.ingest import ExcitationTable, IngestSummary
    from sysid.readers.overview import LogOverview
    from sysid.readers.suggest import Suggestion
    from sysid.tune import TuneResult
    from sysid.validate.results import Metrics
    from sysid.validate.verdict import Verdict

__all__ = [
    "new_table",
    "print_batch_verdict",
    "print_excitation",
    "print_fit_report",
    "print_log_overview",
    "print_metrics",
    "print_profile_matches",
    "print_suggestion",
    "print_summary",
    "print_tune",
    "print_verdict",
]


def new_table(title: str, columns: Sequence[str], *, left: Sequence[str] = ("model",)) -> Table:
    """A table that fits an 80-column terminal, or wraps: no outer edge and no vertical rules,
    one space between columns, and text that wraps (or folds) rather than ends in "…". The
    first column (a model's or a stream's name) is never wrapped or cut.

    Parameters
    ----------
    title
        The table's title (rich markup).
    columns
        The column headers, in order.
    left
        The headers of the columns justified left; the others are numbers, justified right.
    """
    table = Table(
        title=title, title_justify="left", box=box.SIMPLE_HEAD, pad_edge=False,
        collapse_padding=True, show_edge=False,
    )  # fmt: skip
    for i, column in enumerate(columns):
        table.add_column(
            column, justify="left" if column in left or i == 0 else "right",
            no_wrap=i == 0, overflow="fold",
        )  # fmt: skip
    return table


def print_log_overview(log: Path, overview: LogOverview) -> None:
    """A log's streams (or CSV column groups): type, count, rate and the first fields."""
    table = new_table(
        f"{escape(str(log))} ({overview.format})",
        ("stream", "type", "count", "rate (Hz)", "fields"),
        left=("type", "fields"),
    )
    for info in overview.streams:
        fields = ", ".join(info.fields[:4]) + (
            f" (+{len(info.fields) - 4})" if len(info.fields) > 4 else ""
        )
        rate = f"{info.rate_hz:.1f}" if info.rate_hz == info.rate_hz else "-"
        table.add_row(escape(info.name), escape(info.type), str(info.count), rate, escape(fields))
    out.print(table)


def print_profile_matches(matches: list[tuple[str, int | None, list[str]]]) -> bool:
    """Which built-in profiles apply and what they find; returns whether any applies."""
    for name, score, kinds in matches:
        if score is None:
            out.print(f"profile {escape(name)}: does not apply")
        else:
            controls = ", ".join(kinds) if kinds else "no control inputs"
            out.print(f"profile {escape(name)}: finds {score} signal groups; controls: {controls}")
    usable = [m for m in matches if m[1] is not None]
    if usable:
        name, _, kinds = usable[0]
        out.print(f"--profile auto would use [bold]{escape(name)}[/bold]")
        if not kinds:
            out.print(
                "this log has no control inputs: it can be ingested, inspected and reported, "
                "not fitted"
            )
    else:
        out.print(
            "no built-in profile matches this log: `sysid inspect LOG --suggest-mapping FILE` "
            "writes a starting mapping to check and pass with --mapping FILE (see the README)"
        )
    return bool(usable)


def _number(value: float | None) -> str:
    return "-" if value is None else f"{value:.4f}"


def print_excitation(table: ExcitationTable) -> None:
    """Per flight segment, the excitation per axis (`sysid.ingest.excitation_table`)."""
    if table.whole_log_because is not None:
        because = escape(table.whole_log_because)
        out.print(f"excitation of the whole log (ingest keeps nothing: {because})")
    for seg in table.segments:
        exc = seg.excitation
        if exc is None or not exc.summary:
            out.print(f"excitation of segment {seg.segment}: no controls, no score")
            continue
        rows = new_table(
            f"excitation, segment {seg.segment} ({seg.start_s:.1f}-{seg.end_s:.1f} s, "
            f"{exc.window_s:g} s windows)",
            ("axis", "excited", "median score", "threshold", "best window"),
        )
        thresholds = exc.thresholds or {}
        for axis, row in exc.summary.items():
            best = row.get("best_start_s")
            rows.add_row(
                escape(axis), f"{100 * row['excited_fraction']:.0f} %",
                _number(row.get("median_score")), _number(thresholds.get(axis)),
                f"{_number(row.get('best_score'))} at {best:.1f} s" if best is not None else "-",
            )  # fmt: skip
        out.print(rows)


def print_quality(quality: QualityMeta | None) -> None:
    """The log-quality gate: per signal group its logging, then what it cannot identify.

    Parameters
    ----------
    quality
        The gate's record (the metadata's ``quality``); None prints nothing.
    """
    if quality is None:
        return
    needs = ", ".join(
        f"{what} {hz:.1f} Hz" for what, hz in quality.needs_hz.items() if hz is not None
    )
    table = Table(
        title=f"log quality (needed: {needs}; rule: {quality.rate_factor:g} x)",
        title_justify="left",
    )
    for column in ("signal", "stream", "rate (Hz)", "dropped", "jitter (ms)", "saturated"):
        table.add_column(column)
    for g in quality.groups:
        saturated = "-" if g.saturated_fraction is None else f"{100 * g.saturated_fraction:.1f} %"
        table.add_row(
            g.group, escape(g.stream), "-" if g.rate_hz is None else f"{g.rate_hz:.1f}",
            "-" if g.dropped_fraction is None else f"{100 * g.dropped_fraction:.1f} %",
            "-" if g.jitter_ms is None else f"{g.jitter_ms:.2f}", saturated,
        )  # fmt: skip
    out.print(table)
    for finding in quality.findings:
        out.print(f"[yellow]quality[/yellow]: {escape(str(finding.get('message', '')))}")


def print_summary(summary: IngestSummary) -> None:
    """The ingest summary: streams, segments, controls, findings, what was dropped."""
    s = summary
    out.print(
        f"[bold]{escape(str(s.path))}[/bold]: {s.format}, profile {escape(s.profile)} "
        f"({escape(s.profile_reason)}), vehicle {escape(s.vehicle)}"
    )
    streams = new_table(
        "streams", ("signal", "stream", "samples", "rate (Hz)", "time", "gaps"),
        left=("stream", "time"),
    )  # fmt: skip
    for st in s.streams:
        streams.add_row(
            st.group, escape(st.stream), str(st.count), f"{st.rate_hz:.1f}",
            st.time_source, str(len(st.gaps_s)),
        )  # fmt: skip
    out.print(streams)
    out.print(
        f"controls: {s.controls.kind} {escape(' '.join(s.controls.columns))}; grid "
        f"{s.rate_hz:g} Hz ({s.rate_source}); derivatives: {s.derivative_method}"
    )
    for decided in s.airborne:
        out.print(f"airborne ({escape(decided.source)}): {escape(decided.reason)}")
    for seg in s.segments:
        takeoff = seg.takeoff_s
        flight = (
            f"flight {seg.flight_index}, "
            + ("in the air from the start" if takeoff is None else f"lift-off {takeoff:.2f} s")
            + ", "
            if seg.flight_index is not None
            else ""
        )
        near = seg.near_ground_fraction
        out.print(
            f"segment {seg.segment}: {seg.start_s:.2f}-{seg.end_s:.2f} s, {flight}"
            f"{seg.samples} samples, {seg.saturated_samples} saturated"
            + ("" if near is None else f", {100 * near:.0f} % near the ground")
        )
    for line in s.dropped:
        out.print(f"dropped: {escape(line)}")
    for line in s.derived:
        out.print(f"derived: {escape(line)}")
    print_quality(s.quality)
    for finding in s.findings:
        if finding.problem and finding.problem != "weak" and finding.check != "quality":
            out.print(f"[yellow]finding[/yellow]: {escape(finding.message)}")
    if s.clock_offsets_s:
        verb = "applied" if s.clock_offsets_applied else "estimated (not applied)"
        offsets = ", ".join(f"{k} {v * 1e3:+.1f} ms" for k, v in s.clock_offsets_s.items())
        out.print(f"clock offsets {verb}: {offsets}")
    for line in s.warnings:
        out.print(f"[yellow]warning[/yellow]: {escape(line)}")


def print_fit_report(report: FitReport) -> None:
    """One-step RMSE per derivative group, with the aggregates, one row per family."""
    where = "validation" if report.evaluated_on == "val" else "training (no validation given)"
    columns = ["accel", "angular_accel", "d_vx", "d_vy", "d_vz", "d_wx", "d_wy", "d_wz"]
    headers = ["accel", "ang. accel", *columns[2:], "fit s"]
    table = new_table(f"one-step RMSE on the {where} flights", ["model", *headers])
    for name, summary in report.models.items():
        fit_s = f"{summary.fit_time_s:.1f}" if summary.fit_time_s is not None else "-"
        table.add_row(escape(name), *(f"{summary.rmse[c]:.3g}" for c in columns), fit_s)
    out.print(table)
    for name, summary in report.models.items():
        for note in summary.notes:
            out.print(f"{escape(name)}: {escape(note)}")
        for note in summary.quality:
            out.print(f"[yellow]{escape(name)}: log quality[/yellow]: {escape(note)}")
    for name, reason in report.skipped.items():
        out.print(f"skipped {escape(name)}: {escape(reason)}")
    if report.near_ground_dropped is not None:
        left_out, of = report.near_ground_dropped
        share = f" ({100 * left_out / of:.1f} %)" if of else ""
        out.print(f"left out {left_out} near-ground training samples of {of}{share}")
    out.print(
        f"units: m/s^2 (accelerations), rad/s^2 (angular); models in {escape(str(report.out_dir))}"
    )


def print_verdict(verdict: Verdict, title: str = "which model to use") -> None:
    """The family to use for prediction, control and export, and the key table behind it.

    The same `sysid.validate.verdict.Verdict` the report's first screen shows.

    Parameters
    ----------
    verdict
        What `sysid.validate.verdict.verdict` returned.
    title
        The table's title.
    """
    h = f"{verdict.horizon_s:g}"
    table = new_table(
        f"{title} (primary: {verdict.primary_label})",
        ("model", f"pos {h} s", f"att {h} s", "accel 1-step", "ang. 1-step", "for"),
        left=("for",),
    )

    def number(value: float | None) -> str:
        return "-" if value is None else f"{value:.3g}"

    for row in verdict.rows:
        uses = ", ".join(p.use for p in verdict.picks if p.name == row.name)
        name = f"{row.name} (baseline)" if row.baseline else row.name
        table.add_row(
            escape(name), number(row.pos_err_m), number(row.att_err_rad), number(row.accel),
            number(row.angular_accel), uses,
        )  # fmt: skip
    out.print(table)
    for pick in verdict.picks:
        if pick.name is None:
            out.print(f"{pick.use}: none ({escape(pick.reason)})")
        else:
            out.print(
                f"{pick.use}: [bold]{escape(pick.name)}[/bold] "
                f"({number(pick.value)} {pick.unit}; {escape(pick.reason)})"
            )
    out.print("units: m, rad, m/s^2, rad/s^2; baselines for reference, never picked")


def print_batch_verdict(result: PipelineResult) -> None:
    """The verdict of a batch run's report page (`sysid.batch.page.batch_verdict`), if any.

    Parameters
    ----------
    result
        What `sysid.batch.run_pipeline` returned.
    """
    from sysid.batch.page import batch_verdict

    found = batch_verdict(result)
    if found is not None:
        group, chosen = found
        print_verdict(chosen, title=f"which model to use, group {group}")


def print_metrics(metrics: Metrics, horizon_s: float | None = None) -> None:
    """One row per model of a `Metrics`: one-step RMSE, rollout errors at 0.1, 0.5, 1 s, SCP;
    then the verdict (`print_verdict`) at `horizon_s` (default
    `sysid.validate.verdict.DEFAULT_HORIZON_S`)."""
    from sysid.validate.verdict import DEFAULT_HORIZON_S, verdict

    table = new_table(
        "validation on the held-out flights",
        ("model", "accel", "ang. accel", "pos 0.1 s", "pos 0.5 s", "pos 1 s", "div.",
         "SCP pos", "SCP ctrl", "SCP conv."),
    )  # fmt: skip

    def number(value: float | None, digits: int = 3) -> str:
        return "-" if value is None else f"{value:.{digits}f}"

    for name, entry in metrics.models.items():
        one, rollout, scp = entry.one_step_rmse or {}, entry.rollout, entry.scp
        at = [number(rollout.at(h) if rollout else None) for h in (0.1, 0.5, 1.0)]
        table.add_row(
            escape(name), number(one.get("accel")), number(one.get("angular_accel")), *at,
            str(rollout.diverged) if rollout else "-",
            number(scp.pos_rmse_m if scp else None),
            number(scp.control_rmse if scp else None),
            number(scp.converged_frac if scp else None, 2),
        )  # fmt: skip
    out.print(table)
    forces = {n: e.online_force_s for n, e in metrics.models.items() if e.online_force_s}
    if forces:
        lengths = ", ".join(f"{escape(n)} {s:g} s" for n, s in forces.items())
        out.print(
            f"with an online force estimate (the acceleration missed before each row and "
            f"window; not in SCP): {lengths}; --online-force-s 0 scores the models alone"
        )
    near = metrics.extra.get("near_ground")
    if near:
        out.print(
            f"scored away from the ground: {near['dropped_samples']} near-ground samples of "
            f"{near['of']} left out"
        )
    out.print(
        "units: m/s^2, rad/s^2, m; div.: rollouts that diverged; SCP control error as a "
        "fraction of the command range"
    )
    print_verdict(verdict(metrics, DEFAULT_HORIZON_S if horizon_s is None else horizon_s))


def print_suggestion(path: Path, suggestion: Suggestion) -> None:
    """What `sysid inspect --suggest-mapping` wrote: the groups found and the notes."""
    found = "; ".join(f"{g}: {', '.join(f)}" for g, f in suggestion.groups.items())
    out.print(f"wrote a suggested mapping to {escape(str(path))} ({escape(found)})")
    for note in suggestion.notes:
        out.print(f"[yellow]note[/yellow]: {escape(note)}")
    out.print("check its comments, then: sysid ingest LOG --mapping FILE -o OUT")


def print_tune(result: TuneResult) -> None:
    """What `sysid tune` designed: gains and the predicted loop per axis, then the notes."""
    table = Table(
        title=f"{result.tuned.autopilot} rate loop at {result.tuned.setup.loop_rate_hz:g} Hz "
        f"(predicted, {result.step_deg_s:g} deg/s step)",
        title_justify="left",
    )
    for column in ("axis", "P", "I", "D", "FF", "crossover Hz", "PM deg", "GM dB", "rise ms",
                   "overshoot %"):  # fmt: skip
        table.add_column(column, justify="left" if column == "axis" else "right")
    for a in result.axes:
        g = a.gains
        table.add_row(
            a.axis, f"{g.p:.4g}", f"{g.i:.4g}", f"{g.d:.4g}", f"{g.ff:.3g}",
            f"{a.crossover_hz:.2f}", f"{a.phase_margin_deg:.1f}", f"{a.gain_margin_db:.1f}",
            f"{1e3 * a.rise_time_s:.0f}", f"{a.overshoot_pct:.1f}",
        )  # fmt: skip
    out.print(table)
    for name, entry in result.linearisation.items():
        if entry["differs"]:
            out.print(f"[yellow]note[/yellow]: {escape(entry['why'])}")
        else:
            out.print(f"{name} = {entry['value']:g} ({escape(entry['why'])})")
    for a in result.axes:
        for note in a.notes:
            out.print(f"[yellow]note[/yellow]: {a.axis}: {escape(note)}")
