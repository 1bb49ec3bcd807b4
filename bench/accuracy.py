"""Benchmark: accuracy of every model family on unseen NanoBench trajectories.

The protocol (fixed; a change to it changes `PROTOCOL_VERSION` and the committed results):

- Data: the 18 shared NanoBench flights (Crazyflie 2.1 under Vicon, ``../shared/data/nanobench``
  beside the checkout), ingested with the ``nanobench`` profile at 100 Hz.
- Folds: leave one trajectory type out. The type is the file name's second field
  (``circle``, ``figure8``, ``helix``, ``linear_ramp``, ``oval``, ``star``); each fold trains
  on the flights of the other five types and scores on the held-out type's flights, so every
  type is held out once.
- Targets: training flights are differentiated by ``rts`` (ingest's default) and held-out
  flights by ``savgol``, so no model is rewarded for matching the smoother of its training
  data.
- Families: every family of `sysid.models.ALL_MODELS` with its default hyperparameters (the
  networks stop early on the last fifth of each training flight), plus the baselines
  ``naive-cv`` (constant velocity, attitude held) and ``naive-ca`` (the previous sample's
  linear and angular acceleration held: one step ahead it is the previous sample's
  acceleration).
- Each fitted family is scored a second time as ``FAMILY+force``: the same model with an
  online force estimate (`sysid.validate.rollout`, "Online force"), the linear acceleration
  the model missed over a short stretch before each start point, from the logged positions up
  to it only (a log's velocity may be a centred derivative of later positions), held through
  the window; as a disturbance observer, or a wind-aware
  model's wind, adds it in flight. Its length is chosen per fold on the *training* flights
  (`choose_online_force_s`, the candidates `ONLINE_FORCE_CANDIDATES_S`, 0 among them) by
  ``sysid fit`` itself (model.json's ``online_force``, what ``sysid validate`` applies by
  default) and recorded as ``online_force_s``. One step ahead it adds the estimate from the samples
  before each row to the model's linear acceleration; the angular acceleration is the
  model's own.
- Scores per fold and family: one-step ``accel`` and ``angular_accel`` RMSE (the vector
  aggregates of `sysid validate`), and open-loop errors at 1, 10, 25 and 50 steps (10 ms to
  0.5 s) for position (m), velocity (m/s), attitude (rad) and body rates (rad/s), RK4, from
  `sysid.validate.validate_metrics`'s start points.
- Noise: the networks are trained with `SEEDS` (three seeds) and the spread over them, the
  largest relative deviation from the first seed's value, is reported per family and score;
  the committed table is the first seed's. The physics families are deterministic, so they
  are fitted on the first seed only (their spread is 0).

Run as ``python bench/accuracy.py`` (all six folds, three seeds: the networks and the other
families run side by side as two ``--family`` runs on 2 cores took 1274 s and 1550 s) or
``--quick`` (the ``figure8`` fold, first seed only), ``--out FILE``
to write the results (``bench/results/accuracy.json`` is the committed copy), ``--param
FAMILY.KEY=VALUE`` to change a family's hyperparameter, ``--family NAME`` to fit only some
families, ``--quiet`` to print only the table. It compares its numbers with the committed
results (`regressions`) and exits 1 where a family's one-step accel or 50-step position error
is worse than committed by more than the committed seed spread (at least 2 %).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

# Run as a script: one BLAS thread, set before numpy loads it (OpenBLAS reads it once): the
# models' batched evaluations are small, and two threads per process on a shared machine spin
# against each other (a network's 0.5 s rollouts ran 12x slower beside other work). Imported
# (the guard test), the importer's settings stand.
if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
DATA_DIR = REPO.parent / "shared" / "data" / "nanobench"
RESULTS = REPO / "bench" / "results" / "accuracy.json"
PROTOCOL_VERSION = 2  # 2: the FAMILY+force rows
TRAIN_DERIV = "rts"
HELD_OUT_DERIV = "savgol"
HORIZON_STEPS = (1, 10, 25, 50)
SEEDS = (0, 1, 2)
QUICK_FOLDS = ("figure8",)
NETWORK_SEED_KEY = "seed"
ONLINE = "+force"  # suffix of a family scored with its online force estimate
GROUPS = {
    "pos_m": "pos_err_m",
    "vel_m_s": "vel_err_m_s",
    "att_rad": "att_err_rad",
    "rate_rad_s": "rate_err_rad_s",
}
_NAME = re.compile(r"^B\d+_(?P<trajectory>[a-z0-9]+(?:_ramp)?)_")


def trajectory_type(flight: str) -> str:
    """The trajectory type of a NanoBench flight name, e.g. ``B6_linear_ramp_rep1``."""
    match = _NAME.match(flight)
    if match is None:
        raise ValueError(f"{flight}: not a NanoBench flight name (B<n>_<trajectory>_...)")
    return match.group("trajectory")


class Progress:
    """Counts and an ETA on stderr; silent with ``quiet``."""

    def __init__(self, total: int, quiet: bool) -> None:
        self.total, self.quiet, self.done, self.start = total, quiet, 0, time.perf_counter()

    def step(self, what: str) -> None:
        self.done += 1
        if self.quiet:
            return
        elapsed = time.perf_counter() - self.start
        eta = elapsed / self.done * (self.total - self.done)
        print(
            f"[{self.done}/{self.total}] {what}  ({elapsed:.0f} s, ETA {eta:.0f} s)",
            file=sys.stderr,
        )


def ingest_all(paths: Sequence[Path], deriv: str) -> dict[str, list[Any]]:
    """Flight name -> its datasets, every flight ingested with one derivative method."""
    from sysid.ingest import IngestOptions, ingest_log

    options = IngestOptions(profile="nanobench", deriv=deriv)
    return {p.stem: ingest_log(p, options).datasets for p in paths}


def naive_ca_scores(datasets: Sequence[Any], dt_s: float) -> dict[str, Any]:
    """``naive-ca``: the previous sample's accelerations held, one step and open loop.

    Position and velocity integrate the held linear acceleration exactly; the body rates the
    held angular acceleration; the attitude integrates those rates through the Euler-rate
    matrix (explicit steps of ``dt_s``). Start points are every sample with one before it and
    50 after it.
    """
    from sysid.frames import euler_rate_matrix
    from sysid.validate.rollout import attitude_error_rad

    lin, ang = [], []
    errors = {group: {h: [] for h in HORIZON_STEPS} for group in GROUPS}
    for ds in datasets:
        f = ds.frame
        dv = f[["d_vx", "d_vy", "d_vz"]].to_numpy()
        dw = f[["d_wx", "d_wy", "d_wz"]].to_numpy()
        lin.append(dv[1:] - dv[:-1])
        ang.append(dw[1:] - dw[:-1])
        p, v = f[["x", "y", "z"]].to_numpy(), f[["vx", "vy", "vz"]].to_numpy()
        e, w = f[["roll", "pitch", "yaw"]].to_numpy(), f[["wx", "wy", "wz"]].to_numpy()
        h_max = max(HORIZON_STEPS)
        starts = np.arange(1, len(f) - h_max)
        if len(starts) == 0:
            continue
        a, alpha = dv[starts - 1], dw[starts - 1]
        euler = e[starts].copy()
        for h in range(1, h_max + 1):
            rates_before = w[starts] + alpha * (h - 1) * dt_s
            euler = euler + dt_s * np.einsum(
                "nij,nj->ni", euler_rate_matrix(euler[:, 0], euler[:, 1]), rates_before
            )
            if h not in HORIZON_STEPS:
                continue
            t = h * dt_s
            pos = p[starts] + v[starts] * t + 0.5 * a * t**2
            errors["pos_m"][h].append(np.linalg.norm(pos - p[starts + h], axis=1))
            errors["vel_m_s"][h].append(np.linalg.norm(v[starts] + a * t - v[starts + h], axis=1))
            errors["att_rad"][h].append(attitude_error_rad(euler, e[starts + h]))
            rates = w[starts] + alpha * t
            errors["rate_rad_s"][h].append(np.linalg.norm(rates - w[starts + h], axis=1))
    return {
        "accel": _vector_rmse(lin),
        "angular_accel": _vector_rmse(ang),
        "horizons": {
            str(h): {g: float(np.mean(np.concatenate(errors[g][h]))) for g in GROUPS}
            for h in HORIZON_STEPS
        },
    }


def _vector_rmse(errors: Sequence[np.ndarray]) -> float:
    stacked = np.concatenate(errors)
    return float(np.sqrt(np.mean(np.sum(stacked**2, axis=1))))


def model_scores(scores: Any) -> dict[str, Any]:
    """The fold's table entry of one model's `sysid.validate.ModelScores`."""
    rmse = scores.one_step_rmse or {}
    curve = scores.rollout

    def at(steps: int, group: str) -> float | None:
        return None if curve is None else curve.at(steps * curve.dt_s, group)

    return {
        "accel": rmse.get("accel"),
        "angular_accel": rmse.get("angular_accel"),
        "horizons": {
            str(h): {key: at(h, group) for key, group in GROUPS.items()} for h in HORIZON_STEPS
        },
    }


def online_scores(scores: Any, model_path: Path, horizon_s: float) -> dict[str, Any]:
    """``FAMILY+force``: the table entry of a model scored by `validate_metrics` with the
    online force length its fit chose on the training flights (`sysid.validate.rollout`,
    "Online force"), and that choice.

    One step ahead: the model's linear acceleration plus the estimate from the samples before
    (the angular acceleration is the model's own); open loop: the same start points as the
    model alone.
    """
    chosen = json.loads((model_path / "model.json").read_text())["online_force"]
    if abs(chosen["horizon_s"] - horizon_s) > 1e-9 or "not_chosen" in chosen:
        raise SystemExit(f"{model_path}: online force not chosen at {horizon_s} s: {chosen}")
    return {
        **model_scores(scores),
        "online_force_s": scores.online_force_s,
        "online_force_chosen_on": {
            "flights": "training",
            "pos_m_at_horizon": dict(chosen["pos_err_m"]),
        },
    }


def run_fold(
    held_out: str,
    train: dict[str, list[Any]],
    test: dict[str, list[Any]],
    work: Path,
    params: dict[str, dict[str, Any]],
    progress: Progress,
    families: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Fit the families (default all) on the other types' flights, score them and the
    baselines on the held-out type's."""
    from sysid.fit import fit_models
    from sysid.validate import validate_metrics

    train_sets = [ds for name, sets in train.items() for ds in sets]
    test_sets = [ds for sets in test.values() for ds in sets]
    out = work / held_out
    report = fit_models(train_sets, (), list(families) if families else "all", out, params=params)
    progress.step(f"fold {held_out}: fitted {', '.join(report.models)}")
    paths = [report.models[name].path for name in report.models]
    horizon_s = max(HORIZON_STEPS) * test_sets[0].dt_s
    settings = {"horizon_s": horizon_s, "integrator": "rk4"}
    alone = validate_metrics(paths, test_sets, online_force_s=0.0, **settings)
    forced = validate_metrics(paths, test_sets, **settings)  # each model's own length
    families = {name: model_scores(scores) for name, scores in alone.models.items()}
    for name in report.models:
        families[f"{name}{ONLINE}"] = online_scores(
            forced.models[name], report.models[name].path, horizon_s
        )
    families["naive-ca"] = naive_ca_scores(test_sets, test_sets[0].dt_s)
    progress.step(f"fold {held_out}: scored on {', '.join(test)}")
    return {
        "held_out": held_out,
        "train_flights": sorted(train),
        "test_flights": sorted(test),
        "families": families,
    }


def run(
    folds: Sequence[str] | None,
    seeds: Sequence[int],
    params: dict[str, dict[str, Any]],
    quiet: bool,
    families: Sequence[str] | None = None,
) -> dict[str, Any]:
    """The benchmark's results: the first seed's folds, and the spread over `seeds`."""
    from sysid.models import ALL_MODELS

    paths = sorted(DATA_DIR.glob("*.csv"))
    if not paths:
        raise SystemExit(
            f"no NanoBench flights at {DATA_DIR}: put ../shared/data beside the checkout"
        )
    types = sorted({trajectory_type(p.stem) for p in paths})
    chosen = list(folds) if folds else types
    unknown = sorted(set(chosen) - set(types))
    if unknown:
        raise SystemExit(f"unknown trajectory type(s) {unknown}; the flights have {types}")
    start = time.perf_counter()
    seeded = [n for n, cls in ALL_MODELS.items() if NETWORK_SEED_KEY in _init_args(cls)]
    n_runs = 1 + sum(bool(_seeded_only(families, seeded)) for _ in seeds[1:])
    progress = Progress(2 + 2 * len(chosen) * n_runs, quiet)
    train_all = ingest_all(paths, TRAIN_DERIV)
    progress.step(f"ingested {len(paths)} flights ({TRAIN_DERIV})")
    test_all = ingest_all(paths, HELD_OUT_DERIV)
    progress.step(f"ingested {len(paths)} flights ({HELD_OUT_DERIV})")
    runs: list[list[dict[str, Any]]] = []
    with tempfile.TemporaryDirectory(prefix="sysid-accuracy-") as tmp:
        for seed in seeds:
            seed_params = {n: dict(params.get(n, {})) for n in ALL_MODELS}
            for name in seeded:
                seed_params[name].setdefault(NETWORK_SEED_KEY, seed)
            # the physics families are deterministic: fitted on the first seed only
            fit = families if seed == seeds[0] else _seeded_only(families, seeded)
            if fit is not None and not fit:  # None is every family
                continue
            fold_results = []
            for held_out in chosen:
                train = {n: d for n, d in train_all.items() if trajectory_type(n) != held_out}
                test = {n: d for n, d in test_all.items() if trajectory_type(n) == held_out}
                work = Path(tmp) / f"seed{seed}"
                fold_results.append(
                    run_fold(held_out, train, test, work, seed_params, progress, fit)
                )
            runs.append(fold_results)
    spreads = seed_spread(runs)
    for fold, spread in zip(runs[0], spreads, strict=True):
        fold["seed_spread"] = spread
    return {
        "protocol": {
            "version": PROTOCOL_VERSION,
            "data": "NanoBench, 18 shared flights (../shared/data/nanobench)",
            "folds": "leave one trajectory type out",
            "train_derivative": TRAIN_DERIV,
            "held_out_derivative": HELD_OUT_DERIV,
            "horizon_steps": list(HORIZON_STEPS),
            "integrator": "rk4",
            "seeds": list(seeds),
            "params": params,
        },
        "run_time_s": round(time.perf_counter() - start, 1),
        "folds": runs[0],
        "seed_spread": {
            name: {key: max(s[name][key] for s in spreads) for key in spreads[0][name]}
            for name in spreads[0]
        },
    }


def _seeded_only(families: Sequence[str] | None, seeded: Sequence[str]) -> list[str]:
    """The families of `families` (None: all) whose fit depends on the seed."""
    return [name for name in seeded if families is None or name in families]


def _init_args(cls: type) -> set[str]:
    import inspect

    return set(inspect.signature(cls.__init__).parameters)


def guarded_scores(family: dict[str, Any]) -> dict[str, float | None]:
    """The two scores the regression guard watches: one-step accel, 50-step position."""
    return {"accel": family.get("accel"), "pos_m_50": family["horizons"]["50"]["pos_m"]}


def seed_spread(runs: Sequence[Sequence[dict[str, Any]]]) -> list[dict[str, dict[str, float]]]:
    """Per fold, family and guarded score: the largest relative deviation of any seed's value
    from the first seed's (0 for a deterministic family or a single seed)."""
    spreads: list[dict[str, dict[str, float]]] = []
    for k, base in enumerate(runs[0]):
        fold: dict[str, dict[str, float]] = {}
        for name, family in base["families"].items():
            mine = guarded_scores(family)
            entry = fold.setdefault(name, {key: 0.0 for key in mine})
            for other in runs[1:]:
                if name not in other[k]["families"]:  # deterministic: fitted on one seed
                    continue
                theirs = guarded_scores(other[k]["families"][name])
                for key, value in mine.items():
                    if value and theirs[key] is not None and math.isfinite(value):
                        entry[key] = max(entry[key], abs(theirs[key] - value) / abs(value))
        spreads.append(fold)
    return spreads


def regressions(new: dict[str, Any], committed: dict[str, Any], floor: float = 0.02) -> list[str]:
    """Where `new` is worse than `committed` by more than the committed seed spread of that
    fold (else the largest over the folds; at least `floor`), on the folds both have: one line
    per family and score."""
    old_folds = {f["held_out"]: f for f in committed["folds"]}
    found = []
    for fold in new["folds"]:
        old = old_folds.get(fold["held_out"])
        if old is None:
            continue
        spread = old.get("seed_spread") or committed.get("seed_spread", {})
        for name, family in fold["families"].items():
            if name not in old["families"]:
                continue
            mine, before = guarded_scores(family), guarded_scores(old["families"][name])
            for key, value in mine.items():
                ref = before[key]
                if ref is None:
                    continue
                tol = max(floor, spread.get(name, {}).get(key, 0.0))
                if value is None or not math.isfinite(value) or value > ref * (1 + tol):
                    found.append(
                        f"{fold['held_out']}/{name}/{key}: {value} against {ref:.4g} "
                        f"(tolerance {100 * tol:.1f} %)"
                    )
    return found


def table(results: dict[str, Any]) -> str:
    """The field's table: per fold and family, one-step errors and errors at each horizon."""
    head = f"{'fold':<12} {'family':<20} {'accel':>7} {'ang_acc':>8}"
    for h in HORIZON_STEPS:
        head += f" {'pos@' + str(h):>8} {'att@' + str(h):>8}"
    lines = [head, "-" * len(head)]
    for fold in results["folds"]:
        for name, fam in fold["families"].items():
            row = f"{fold['held_out']:<12} {name:<20} {_fmt(fam['accel']):>7} "
            row += f"{_fmt(fam['angular_accel']):>8}"
            for h in HORIZON_STEPS:
                cell = fam["horizons"][str(h)]
                row += f" {_fmt(cell['pos_m']):>8} {_fmt(cell['att_rad']):>8}"
            lines.append(row)
    return "\n".join(lines)


def _fmt(value: float | None) -> str:
    return "-" if value is None or not math.isfinite(value) else f"{value:.4f}"


def _parse_params(pairs: Sequence[str]) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        family, dot, name = key.partition(".")
        if not sep or not dot:
            raise SystemExit(f"--param {pair!r}: use FAMILY.KEY=VALUE")
        try:
            parsed: Any = json.loads(value)
        except json.JSONDecodeError:
            parsed = value
        out.setdefault(family, {})[name] = parsed
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the figure8 fold, one seed")
    parser.add_argument("--fold", action="append", default=None, help="held-out type(s)")
    parser.add_argument("--seeds", type=int, default=None, help="how many of SEEDS to run")
    parser.add_argument("--param", action="append", default=[], help="FAMILY.KEY=VALUE")
    parser.add_argument("--family", action="append", default=None, help="fit only these")
    parser.add_argument("--out", type=Path, default=None, help="write the results here")
    parser.add_argument("--compare", type=Path, default=RESULTS, help="committed results")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    folds = args.fold or (list(QUICK_FOLDS) if args.quick else None)
    seeds = SEEDS[: args.seeds or (1 if args.quick else len(SEEDS))]
    results = run(folds, seeds, _parse_params(args.param), args.quiet, args.family)
    print(table(results))
    print(
        f"run time {results['run_time_s']:.0f} s "
        f"({len(results['folds'])} folds, {len(seeds)} seeds)"
    )
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=1, sort_keys=True) + "\n")
    if args.compare.is_file():
        worse = regressions(results, json.loads(args.compare.read_text()))
        print("against the committed results: " + ("; ".join(worse) if worse else "no regression"))
        return 1 if worse else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
