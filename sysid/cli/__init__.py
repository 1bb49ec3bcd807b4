"""The `sysid` command line: a thin typer layer over the typed functions of each stage.

Exit codes: 0 success, 1 a data or user error (a `SysidError`, message on stderr), 2 bad usage.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    SpinnerColumn,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

from sysid.cli.options import parse_options, parse_params, parse_tags
from sysid.errors import SysidError

if TYPE_CHECKING:
    from sysid.progress import ProgressEvent
    from sysid.validate.results import Metrics

app = typer.Typer(
    name="sysid",
    help="Offline flight-log analysis and system identification for quadrotors.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
out = Console(highlight=False, soft_wrap=True, width=None if sys.stdout.isatty() else 120)
err = Console(stderr=True, highlight=False, soft_wrap=True)

RosDistro = Annotated[
    str | None, typer.Option("--ros-distro", help="ROS distribution of the bag's message types")
]
MsgDir = Annotated[
    Path | None, typer.Option("--msg-dir", help="folder of custom .msg files (pkg/msg/Name.msg)")
]
Namespace = Annotated[
    str | None,
    typer.Option("--namespace", help="re-root topic names: /uav1 reads /uav1/mavros/..."),
]


Quiet = Annotated[bool, typer.Option("--quiet", "-q", help="no progress output")]
PLAIN_INTERVAL_S = 10.0  # off a terminal: at most one progress line per stage this often


class ProgressView:
    """Renders `sysid.progress.ProgressEvent` s on `err`: rich bars with counts and an ETA on
    a terminal; off a terminal (CI logs) plain lines, at most one per stage every
    `PLAIN_INTERVAL_S` and one when a stage's count completes; nothing when quiet.

    Parameters
    ----------
    quiet
        Show nothing.
    interval_s
        Least time between two plain lines of one stage.
    """

    def __init__(self, quiet: bool = False, interval_s: float = PLAIN_INTERVAL_S) -> None:
        self.quiet, self.interval_s = quiet, interval_s
        self.console = err
        self.live = self.console.is_terminal and not quiet
        self.bars = Progress(
            SpinnerColumn(), TextColumn("{task.description}"), BarColumn(),
            MofNCompleteColumn(), TimeElapsedColumn(), TextColumn("eta"),
            TimeRemainingColumn(), TextColumn("{task.fields[info]}"),
            console=self.console, disable=not self.live, transient=False,
        )  # fmt: skip
        self.tasks: dict[str, Any] = {}
        self.last_line_s: dict[str, float] = {}

    def __enter__(self) -> ProgressView:
        self.bars.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.bars.stop()

    def __call__(self, event: ProgressEvent) -> None:
        if self.quiet:
            return
        info = "  ".join(f"{k} {v:.4g}" for k, v in (event.info or {}).items())
        label = f"{event.stage} {event.item}".strip()
        if self.live:
            if event.stage not in self.tasks:
                self.tasks[event.stage] = self.bars.add_task("", total=event.total, info="")
            self.bars.update(
                self.tasks[event.stage], completed=event.done, total=event.total,
                description=escape(label), info=escape(info),
            )  # fmt: skip
            return
        complete = event.total is not None and event.done >= event.total
        now = time.monotonic()
        last = self.last_line_s.get(event.stage)
        if (
            (complete and event.status != "start")
            or last is None
            or (now - last >= self.interval_s)
        ):
            total = "?" if event.total is None else str(event.total)
            line = f"{label}: {event.done}/{total} {info}".rstrip()
            self.console.print(escape(line), highlight=False)
            self.last_line_s[event.stage] = now


@app.command()
def inspect(
    log: Annotated[Path, typer.Argument(help="a .csv, .ulg, .bag, .db3, .mcap or ROS2 bag folder")],
    ros_distro: RosDistro = None,
    msg_dir: MsgDir = None,
    namespace: Namespace = None,
    suggest_mapping: Annotated[
        Path | None,
        typer.Option(
            "--suggest-mapping", help="write a starting mapping profile (TOML) for this log"
        ),
    ] = None,
) -> None:
    """List a log's topics or columns with their rates, and which profiles match."""
    from sysid.ingest import IngestOptions, profile_matches
    from sysid.readers.dispatch import detect_format, inspect_log

    options = IngestOptions(ros_distro=ros_distro, msg_dir=msg_dir, namespace=namespace)
    fmt = detect_format(log)
    time_column = "t"
    if fmt == "csv":
        from sysid.readers.suggest import guess_time_column

        try:
            time_column, time_unit, _ = guess_time_column(log)
        except SysidError:
            time_unit = "s"  # inspect_log names the missing time column
    infos = inspect_log(log, time_column=time_column, ros_options=options.ros_options())
    if fmt == "csv":
        infos = _csv_column_groups(infos, time_unit)
    table = Table(title=f"{escape(str(log))} ({fmt})", title_justify="left")
    for column in ("stream", "type", "count", "rate (Hz)", "fields"):
        table.add_column(column, overflow="fold")
    for info in infos:
        fields = ", ".join(info.fields[:4]) + (
            f" (+{len(info.fields) - 4})" if len(info.fields) > 4 else ""
        )
        rate = f"{info.rate_hz:.1f}" if info.rate_hz == info.rate_hz else "-"
        table.add_row(escape(info.name), escape(info.type), str(info.count), rate, escape(fields))
    out.print(table)
    matches = profile_matches(log, options)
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
    if suggest_mapping is not None:
        from sysid.readers.suggest import write_suggested_mapping

        suggestion = write_suggested_mapping(
            log, suggest_mapping, ros_options=options.ros_options()
        )
        found = "; ".join(f"{g}: {', '.join(f)}" for g, f in suggestion.groups.items())
        out.print(f"wrote a suggested mapping to {escape(str(suggest_mapping))} ({escape(found)})")
        for note in suggestion.notes:
            out.print(f"[yellow]note[/yellow]: {escape(note)}")
        out.print("check its comments, then: sysid ingest LOG --mapping FILE -o OUT")
    if usable:
        print_excitation(log, options)


def _csv_column_groups(infos: list[Any], time_unit: str) -> list[Any]:
    """A CSV's columns as one row per candidate group (``q*``: qw qx qy qz), then the rest;
    rates in Hz of the time column's guessed unit (`inspect_log` reads it as seconds)."""
    from sysid.readers.profile import TIME_UNIT_NS
    from sysid.readers.streams import StreamInfo
    from sysid.readers.suggest_names import field_groups

    per_s = TIME_UNIT_NS["s"] / TIME_UNIT_NS[time_unit]
    infos = [info._replace(rate_hz=info.rate_hz * per_s) for info in infos]

    by_name = {info.name: info for info in infos}
    rows, used = [], set()
    for cand in field_groups("csv", list(by_name)):
        if used & set(cand.fields):
            continue  # a column belongs to its first group only
        used |= set(cand.fields)
        first = by_name[cand.fields[0]]
        name = cand.key.replace("{}", "*").replace("#", "*")
        kind = f"{len(cand.fields)} columns"
        rows.append(StreamInfo(name, kind, first.count, first.rate_hz, cand.fields))
    rows += [info for info in infos if info.name not in used]
    return rows


def _number(value: float | None) -> str:
    return "-" if value is None else f"{value:.4f}"


def print_excitation(log: Path, options: Any) -> None:
    """Per flight segment, the excitation per axis, from an in-memory ingest (nothing written)."""
    from dataclasses import replace

    from sysid.ingest import ingest_log

    # Forward differences: the cheapest derivative; the score does not use it.
    fast = replace(options, deriv="fd")
    try:
        result = ingest_log(log, fast)
    except SysidError as error:
        try:  # a log the trim keeps nothing of: score it whole, and say so
            result = ingest_log(log, replace(fast, keep_ground=True))
            out.print(f"excitation of the whole log (ingest keeps nothing: {escape(str(error))})")
        except SysidError as again:
            out.print(f"excitation: not available ({escape(str(again))})")
            return
    for ds in result.datasets:
        exc = ds.meta.excitation
        if exc is None or not exc.summary:
            out.print(f"excitation of segment {ds.meta.segment}: no controls, no score")
            continue
        table = Table(
            title=f"excitation, segment {ds.meta.segment} ({ds.t_s[0]:.1f}-{ds.t_s[-1]:.1f} s, "
            f"{exc.window_s:g} s windows)",
            title_justify="left",
        )
        for column in ("axis", "excited", "median score", "threshold", "best window"):
            table.add_column(column, justify="left" if column == "axis" else "right")
        thresholds = exc.thresholds or {}
        for axis, row in exc.summary.items():
            best = row.get("best_start_s")
            table.add_row(
                escape(axis), f"{100 * row['excited_fraction']:.0f} %",
                _number(row.get("median_score")), _number(thresholds.get(axis)),
                f"{_number(row.get('best_score'))} at {best:.1f} s" if best is not None else "-",
            )  # fmt: skip
        out.print(table)


@app.command()
def ingest(
    logs: Annotated[list[Path], typer.Argument(help="log files or ROS2 bag folders")],
    output: Annotated[Path, typer.Option("-o", "--output", help="OUT.parquet or a folder")],
    profile: Annotated[str, typer.Option(help="profile name, or auto")] = "auto",
    mapping: Annotated[Path | None, typer.Option(help="your own mapping profile (TOML)")] = None,
    vehicle: Annotated[str | None, typer.Option(help="vehicle name or TOML file")] = None,
    rate: Annotated[
        float | None, typer.Option(help="grid rate in Hz (default: from the log)")
    ] = None,
    deriv: Annotated[str, typer.Option(help="fd, central, savgol or rts")] = "rts",
    deriv_opt: Annotated[
        list[str] | None, typer.Option("--deriv-opt", help="KEY=VALUE setting of the method")
    ] = None,
    controls: Annotated[
        str | None, typer.Option(help="motors, wrench_si, wrench_normalised, attitude_thrust, none")
    ] = None,
    start: Annotated[
        float | None, typer.Option(help="window start, s since the log's start")
    ] = None,
    end: Annotated[float | None, typer.Option(help="window end, s since the log's start")] = None,
    keep_ground: Annotated[bool, typer.Option(help="keep time on the ground")] = False,
    align_clocks: Annotated[bool, typer.Option(help="apply the estimated clock offsets")] = False,
    tag: Annotated[
        list[str] | None,
        typer.Option(help="KEY=VALUE condition tag of these flights (wind_m_s=4.2), repeatable"),
    ] = None,
    ros_distro: RosDistro = None,
    msg_dir: MsgDir = None,
    namespace: Namespace = None,
    quiet: Quiet = False,
    select: Annotated[
        str, typer.Option(help="all, or excited: keep the windows that carry information")
    ] = "all",
) -> None:
    """Read logs, map them to the canonical dataset and write Parquet."""
    from sysid.dataset import write_datasets
    from sysid.ingest import IngestOptions, ingest_log

    resolved = {p.resolve() for p in logs}
    if output.resolve() in resolved:
        raise typer.BadParameter("the output would overwrite an input log", param_hint="-o")
    options = IngestOptions(
        profile=profile,
        mapping=mapping,
        vehicle=vehicle,
        rate_hz=rate,
        deriv=deriv,
        deriv_options=parse_options(deriv_opt or []),
        controls=controls,
        start_s=start,
        end_s=end,
        keep_ground=keep_ground,
        align_clocks=align_clocks,
        tags=parse_tags(tag or []),
        ros_distro=ros_distro,
        msg_dir=msg_dir,
        namespace=namespace,
        select=select,
    )
    from sysid.progress import emit

    results = []
    with ProgressView(quiet) as view:
        for done, log in enumerate(logs):
            emit(view, "ingest", log.name, "start", done, len(logs))
            results.append(ingest_log(log, options))
            emit(view, "ingest", log.name, "ran", done + 1, len(logs))
    datasets = [ds for r in results for ds in r.datasets]
    written = write_datasets(datasets, output)
    for result in results:
        print_summary(result.summary)
    out.print(f"wrote {len(written)} segment(s) to {escape(str(output))}")


@app.command()
def simulate(
    output: Annotated[Path, typer.Option("-o", "--output", help="the log to write")],
    trajectory: Annotated[
        str,
        typer.Option(help="hover, circle, figure8, sine_xy, sine_yz, sine_xz, random_waypoints"),
    ] = "circle",
    duration: Annotated[
        float, typer.Option(help="flight length in s, ground time included")
    ] = 20.0,
    wind: Annotated[float, typer.Option(help="mean wind speed in m/s")] = 0.0,
    wind_profile: Annotated[
        str,
        typer.Option(
            help="steady (gusts of 20% of the speed), sinusoidal (speed + 0.28 speed sin t) "
            "or dryden (turbulence)"
        ),
    ] = "steady",
    wind_from_deg: Annotated[
        float, typer.Option(help="where the wind comes from, degrees clockwise from north")
    ] = 0.0,
    airspeed_thrust: Annotated[
        str,
        typer.Option(
            help="G_H,G_A: thrust change per m/s of horizontal and axial air speed (body); "
            "0,0 is off"
        ),
    ] = "0,0",
    fmt: Annotated[
        str, typer.Option("--format", help="csv, ulog, bag, db3, mcap or dataflash")
    ] = "csv",
    topics: Annotated[str, typer.Option(help="bag topics: mavros or px4_ros2")] = "mavros",
    vehicle: Annotated[str, typer.Option(help="vehicle name or TOML file")] = "generic_x",
    seed: Annotated[int, typer.Option(help="random seed")] = 0,
    takeoff_land: Annotated[bool, typer.Option(help="start and end on the ground")] = True,
    motor_lag: Annotated[bool, typer.Option(help="first-order motor lag")] = True,
    noise: Annotated[bool, typer.Option(help="sensor noise")] = True,
    defects: Annotated[
        list[str] | None,
        typer.Option(
            "--defects",
            help="write real-log junk on purpose (repeatable): junk-tail (non-unit "
            "quaternions, a NaN, an inf and a repeated stamp at the end), zero-imu-acc",
        ),
    ] = None,
    pwm_range: Annotated[
        str | None,
        typer.Option(help="mavros bags: PWM range LO,HI (us) of /mavros/rc/out, e.g. 780,1390"),
    ] = None,
    start_airborne: Annotated[
        bool, typer.Option(help="start hovering at the trajectory's start, never land")
    ] = False,
    altitude: Annotated[
        float | None, typer.Option(help="flight altitude in m (default: the trajectory's)")
    ] = None,
    flights: Annotated[
        int, typer.Option(help="take-offs and landings in the log, each its own flight")
    ] = 1,
) -> None:
    """Simulate a flight with the reference simulator and write it as a log plus its truth."""
    from sysid.sim.defects import Defects
    from sysid.sim.export import SimulateRequest, simulate_log

    trajectory_params: dict[str, Any] = {}
    if altitude is not None:
        trajectory_params["altitude_m"] = altitude
    if flights != 1:
        trajectory_params["flights"] = flights

    path = simulate_log(
        SimulateRequest(
            output=output,
            trajectory=trajectory,
            duration_s=duration,
            vehicle=vehicle,
            wind_m_s=wind,
            wind_profile=wind_profile,
            wind_from_deg=wind_from_deg,
            airspeed_thrust_gain_s_m=_two_floats(airspeed_thrust, "--airspeed-thrust"),
            fmt=fmt,
            topics=topics,
            seed=seed,
            takeoff_land=takeoff_land and not start_airborne,
            motor_lag=motor_lag,
            noise=noise,
            defects=Defects.parse(defects or [], pwm_range),
            trajectory_params=trajectory_params,
        )  # fmt: skip
    )
    out.print(f"wrote {escape(str(path))} and its ground truth {escape(str(path))}.sim.json")


def _two_floats(text: str, option: str) -> tuple[float, float]:
    try:
        first, second = (float(v) for v in text.split(","))
    except ValueError:
        raise typer.BadParameter(
            f"{option} takes two numbers, e.g. 0.02,0.05; got {text!r}"
        ) from None
    return first, second


REPO_DIR = Path(__file__).resolve().parents[2]


def _run_pipeline_with_progress(path: Path, quiet: bool = False, **options: Any) -> Any:
    """Run a pipeline file with one progress bar per stage; print failures and warnings."""
    from sysid.batch import run_pipeline

    with ProgressView(quiet) as view:
        result = run_pipeline(path, progress=view, **options)
    for step, error in result.failures.items():
        err.print(f"[red]failed[/red] {escape(step)}: {escape(str(error))}")
    for warning in result.warnings:
        err.print(f"[yellow]warning[/yellow]: {escape(str(warning))}")
    if result.report_path:
        out.print(f"report: {escape(str(result.report_path))}")
    if not result.ok:
        raise typer.Exit(1)
    return result


@app.command()
def batch(
    pipeline: Annotated[Path, typer.Argument(help="pipeline file (TOML)")],
    scheduler: Annotated[
        str | None,
        typer.Option(
            help="dask.distributed scheduler, tcp://host:8786 (or DASK_SCHEDULER_ADDRESS)"
        ),
    ] = None,
    workers: Annotated[int | None, typer.Option(help="local worker processes")] = None,
    quiet: Quiet = False,
) -> None:
    """Run a batch pipeline: ingest, fit, validate and report many logs."""
    _run_pipeline_with_progress(pipeline, quiet, scheduler=scheduler, workers=workers)


@app.command()
def demo(
    workers: Annotated[int | None, typer.Option(help="local worker processes")] = None,
) -> None:
    """Run pipelines/demo.toml on the bundled fixtures (every format, every model family)."""
    path = REPO_DIR / "pipelines" / "demo.toml"
    if not path.exists():
        raise SysidError(
            f"{path} not found: `sysid demo` runs from a source checkout (pip install -e .)"
        )
    _run_pipeline_with_progress(path, workers=workers)


@app.command()
def fit(
    data: Annotated[list[Path], typer.Argument(help="datasets: Parquet files or folders")],
    output: Annotated[Path, typer.Option("-o", "--output", help="model folder")],
    model: Annotated[
        str,
        typer.Option(
            help="linear, greybox, nn-bansal, nn-deep, hybrid, greybox-wind, nn-adaptive or all"
        ),
    ],
    val: Annotated[
        list[Path] | None, typer.Option("--val", help="validation datasets, repeatable")
    ] = None,
    split: Annotated[
        Path | None, typer.Option(help="split file (TOML) assigning DATA's flights to train/val")
    ] = None,
    threads: Annotated[int, typer.Option(help="torch threads for the networks")] = 1,
    param: Annotated[
        list[str] | None,
        typer.Option(
            "--param",
            help="FAMILY.KEY=VALUE: a hyperparameter of one family, repeatable "
            "(e.g. greybox.angular_targets=rates)",
        ),
    ] = None,
    quiet: Quiet = False,
) -> None:
    """Fit model families and print their one-step RMSE on the validation flights."""
    from sysid.dataset import dataset_files, read_datasets
    from sysid.fit import fit_models, read_split
    from sysid.models import ALL_MODELS

    files = [f for p in data for f in dataset_files(p)]
    datasets = read_datasets(files)
    val_sets = read_datasets(val) if val else []
    if split is not None:
        chosen = read_split(split).select(datasets, [str(f) for f in files])
        train_sets, val_sets = chosen.train, chosen.val + val_sets
        for pattern in chosen.unmatched:
            err.print(f"[yellow]warning[/yellow]: split entry {escape(pattern)} matched no flight")
    else:
        train_sets = datasets
    networks = {"nn-bansal", "nn-deep", "hybrid", "nn-adaptive"}
    params = {name: {"n_threads": threads} for name in ALL_MODELS if name in networks}
    for family, values in parse_params(param or [], ALL_MODELS).items():
        params[family] = {**params.get(family, {}), **values}
    with ProgressView(quiet) as view:
        report = fit_models(
            train_sets, val_sets, model=model, out_dir=output, params=params, events=view
        )
    print_fit_report(report)


def print_fit_report(report: Any) -> None:
    """One-step RMSE per derivative group, with the aggregates, one row per family."""
    where = "validation" if report.evaluated_on == "val" else "training (no validation given)"
    table = Table(title=f"one-step RMSE on the {where} flights", title_justify="left")
    columns = ["accel", "angular_accel", "d_vx", "d_vy", "d_vz", "d_wx", "d_wy", "d_wz"]
    table.add_column("model", no_wrap=True)
    for column in (*columns, "fit (s)"):
        table.add_column(column, justify="right", no_wrap=True)
    for name, summary in report.models.items():
        fit_s = f"{summary.fit_time_s:.1f}" if summary.fit_time_s is not None else "-"
        table.add_row(escape(name), *(f"{summary.rmse[c]:.4g}" for c in columns), fit_s)
    out.print(table)
    for name, summary in report.models.items():
        for note in getattr(summary, "notes", ()):
            out.print(f"{escape(name)}: {escape(note)}")
    for name, reason in report.skipped.items():
        out.print(f"skipped {escape(name)}: {escape(reason)}")
    out.print(
        f"units: m/s^2 (accelerations), rad/s^2 (angular); models in {escape(str(report.out_dir))}"
    )


@app.command()
def validate(
    model_dirs: Annotated[list[Path], typer.Argument(help="model folders (or a folder of them)")],
    data: Annotated[list[Path], typer.Option("--data", help="held-out datasets, repeatable")],
    output: Annotated[Path, typer.Option("-o", "--output", help="metrics.json")],
    horizon: Annotated[float, typer.Option(help="rollout horizon in s")] = 1.0,
    integrator: Annotated[str, typer.Option(help="euler (eq. 11) or rk4")] = "euler",
    scp_steps: Annotated[
        int, typer.Option(help="SCP window length N_H in steps; 0 skips SCP")
    ] = 50,
    scp_every: Annotated[
        int | None,
        typer.Option(help="start an SCP window every K steps (default: N_H, side by side)"),
    ] = None,
    max_windows: Annotated[
        int, typer.Option(help="at most N SCP windows per flight, spread along it; 0: all")
    ] = 2,  # scp.across_logs.DEFAULT_MAX_WINDOWS, written out to keep the CLI's import light
    workers: Annotated[int, typer.Option(help="validate N models at once in worker processes")] = 1,
    quiet: Quiet = False,
    adapt_s: Annotated[
        float | None, typer.Option(help="adapt on each flight's first S s, score the rest")
    ] = None,
    adapt_mode: Annotated[str, typer.Option(help="window or online")] = "window",
) -> None:
    """Validate models on held-out flights: one-step RMSE, rollouts, SCP; write metrics.json."""
    import functools

    import torch

    from sysid.validate import validate_metrics, write_metrics

    if max_windows < 0 or workers < 1:
        raise typer.BadParameter("--max-windows must be >= 0 and --workers >= 1")
    torch.set_num_threads(1)  # small batched nets: threads cost more than they save
    scp = None
    if scp_steps > 0:
        from sysid.validate.scp import scp_across_log

        scp = functools.partial(
            scp_across_log, steps=scp_steps, every=scp_every, max_windows=max_windows or None
        )
    with ProgressView(quiet) as view:
        metrics = validate_metrics(
            [str(p) for p in model_dirs], [str(p) for p in data], horizon_s=horizon,
            integrator=integrator, scp=scp, workers=workers, progress=view,
            adapt_s=adapt_s, adapt_mode=adapt_mode,
        )  # fmt: skip
    write_metrics(metrics, output)
    print_metrics(metrics)
    out.print(f"wrote {escape(str(output))}")


def print_metrics(metrics: Metrics) -> None:
    """One row per model of a `Metrics`: one-step RMSE, rollout errors at 0.1, 0.5, 1 s, SCP."""
    table = Table(title="validation on the held-out flights", title_justify="left")
    for column in ("model", "accel", "ang. accel", "pos 0.1 s", "pos 0.5 s", "pos 1 s",
                   "diverged", "SCP pos", "SCP ctrl", "SCP conv."):  # fmt: skip
        table.add_column(column, justify="left" if column == "model" else "right")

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
    out.print("units: m/s^2, rad/s^2, m; SCP control error as a fraction of the command range")


@app.command()
def report(
    model_dirs: Annotated[list[Path], typer.Argument(help="model folders (or a folder of them)")],
    data: Annotated[list[Path], typer.Option("--data", help="held-out datasets, repeatable")],
    output: Annotated[Path, typer.Option("-o", "--output", help="report.html")],
    metrics_json: Annotated[
        Path | None, typer.Option("--json", help="metrics.json written by `sysid validate`")
    ] = None,
    control: Annotated[
        Path | None, typer.Option("--control", help="control.json written by `sysid control`")
    ] = None,
) -> None:
    """Write one self-contained HTML report: data, derivatives, models, comparison, plots."""
    import json

    from sysid.dataset import read_datasets
    from sysid.report import write_report
    from sysid.validate import Metrics

    metrics = None
    if metrics_json is not None:
        try:
            # Tolerant of older files and of extra keys; read_metrics would also insist on
            # every top-level key, which a hand-made or batch comparison file may lack.
            metrics = Metrics.from_json(json.loads(metrics_json.read_text()))
        except (OSError, ValueError, AttributeError, TypeError) as error:
            raise SysidError(
                f"{metrics_json}: not a readable metrics file ({error}); write one with "
                "`sysid validate`"
            ) from error
    with err.status("rendering the report"):
        path = write_report(
            [str(p) for p in model_dirs], read_datasets(data), output, metrics=metrics,
            command=["sysid", *sys.argv[1:]], control=control,
        )  # fmt: skip
    out.print(f"wrote {escape(str(path))}")


def print_summary(summary: Any) -> None:
    """The ingest summary: streams, segments, controls, findings, what was dropped."""
    s = summary
    out.print(
        f"[bold]{escape(str(s.path))}[/bold]: {s.format}, profile {escape(s.profile)} "
        f"({escape(s.profile_reason)}), vehicle {escape(s.vehicle)}"
    )
    streams = Table(title="streams", title_justify="left")
    for column in ("signal", "stream", "samples", "rate (Hz)", "time", "gaps"):
        streams.add_column(column)
    for st in s.streams:
        streams.add_row(
            st["group"], escape(st["stream"]), str(st["count"]), f"{st['rate_hz']:.1f}",
            st["time_source"], str(len(st["gaps_s"])),
        )  # fmt: skip
    out.print(streams)
    kind = s.controls.get("kind", "none")
    out.print(
        f"controls: {kind} {escape(' '.join(s.controls.get('columns', [])))}; grid "
        f"{s.rate_hz:g} Hz ({s.rate_source}); derivatives: {s.derivative.get('method', '?')}"
    )
    for decided in getattr(s, "airborne", []):
        out.print(f"airborne ({escape(decided['source'])}): {escape(decided['reason'])}")
    for seg in s.segments:
        takeoff = seg.get("takeoff_s")
        flight = (
            f"flight {seg['flight_index']}, "
            + ("in the air from the start" if takeoff is None else f"lift-off {takeoff:.2f} s")
            + ", "
            if "flight_index" in seg
            else ""
        )
        out.print(
            f"segment {seg['segment']}: {seg['start_s']:.2f}-{seg['end_s']:.2f} s, {flight}"
            f"{seg['samples']} samples, {seg['saturated_samples']} saturated"
        )
    for line in s.dropped:
        out.print(f"dropped: {escape(line)}")
    for line in s.derived:
        out.print(f"derived: {escape(line)}")
    for finding in s.findings:
        if finding["problem"] and finding["problem"] != "weak":
            out.print(f"[yellow]finding[/yellow]: {escape(finding['message'])}")
    if s.clock_offsets_s:
        verb = "applied" if s.clock_offsets_applied else "estimated (not applied)"
        offsets = ", ".join(f"{k} {v * 1e3:+.1f} ms" for k, v in s.clock_offsets_s.items())
        out.print(f"clock offsets {verb}: {offsets}")
    for line in s.warnings:
        out.print(f"[yellow]warning[/yellow]: {escape(line)}")


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code (tests call this directly)."""
    from threadpoolctl import threadpool_limits

    try:
        # sysid's linear algebra is on small matrices, where BLAS threads cost far more than
        # they save (a 200x200 Cholesky: 0.2 ms on one thread, 0.3 s with two on a busy box).
        with threadpool_limits(limits=1, user_api="blas"):
            # Outside standalone mode click returns the code of a `typer.Exit` instead.
            code = app(args=argv, standalone_mode=False, prog_name="sysid")
    except SysidError as error:
        err.print(f"[red]error:[/red] {escape(str(error))}")
        return 1
    except typer.Exit as exit_:
        return int(exit_.exit_code or 0)
    except typer.Abort:
        return 1
    except typer.TyperException as usage:  # bad usage: unknown option, missing argument, ...
        usage.show(file=sys.stderr)  # type: ignore[attr-defined]
        return 2
    return code if isinstance(code, int) else 0


def run() -> None:
    sys.exit(main())


# Commands in modules of their own register on `app` when imported (last: they import it).
from sysid.cli import control as _control  # noqa: E402, F401
