"""``sysid fit``: fit model families to datasets and print their one-step RMSE."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape

from sysid.cli.console import err
from sysid.cli.options import MODEL_FAMILIES, Quiet, names, parse_params
from sysid.cli.printing import print_fit_report
from sysid.cli.progress_view import ProgressView


def fit(
    data: Annotated[list[Path], typer.Argument(help="datasets: Parquet files or folders")],
    output: Annotated[Path, typer.Option("-o", "--output", help="model folder")],
    model: Annotated[
        list[str],
        typer.Option(
            help=f"{', '.join(MODEL_FAMILIES)} or all; comma-separated or repeated, all fitted"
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
    drop_near_ground: Annotated[
        bool, typer.Option("--drop-near-ground", help="leave out samples near the ground")
    ] = False,
) -> None:
    """Fit model families and print their one-step RMSE on the validation flights."""
    families = names(model, "--model")
    if "all" in families and len(families) > 1:
        raise typer.BadParameter("all fits every family; give all alone", param_hint="--model")
    unknown = [f for f in families if f not in (*MODEL_FAMILIES, "all")]
    if unknown:
        raise typer.BadParameter(
            f"unknown family {', '.join(unknown)}; use {', '.join(MODEL_FAMILIES)} or all",
            param_hint="--model",
        )
    from sysid.dataset import dataset_files, read_datasets
    from sysid.fit import fit_models, read_split, thread_params
    from sysid.models import ALL_MODELS

    params = thread_params(threads)
    for family, values in parse_params(param or [], ALL_MODELS).items():
        params[family] = {**params.get(family, {}), **values}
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
    with ProgressView(quiet) as view:
        report = fit_models(
            train_sets, val_sets, model=families[0] if len(families) == 1 else families,
            out_dir=output, params=params, events=view, drop_near_ground=drop_near_ground,
        )  # fmt: skip
    print_fit_report(report)
