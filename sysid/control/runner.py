"""Fly controllers synthesised from a fitted model against the simulator (`sysid control`).

Per wind speed and controller: a `StepPlant` of the simulator (its vehicle, motor lag,
battery, sensor noise and the wind of `sysid.sim.wind`, from the north, with the profile's
default gusts) starts hovering at the reference's first point; the controller sees the
measured state at its rate and returns commands in the model's control space, mapped to the
plant's raw commands (`ModelCommands`). Every controller meets the same wind and noise for a
given speed (one seed per speed). The error is the 3-D distance from the reference position
after `SETTLING_S`; a run stops as crashed when it exceeds `CRASH_ERROR_M`, the vehicle
falls below the ground (z > 0, NED) or tilts beyond 90 degrees.
"""

from __future__ import annotations

import contextlib
import math
import os
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sysid.atomic import atomic_path
from sysid.control.lqr import LqrController
from sysid.control.mpc import MpcController, MpcSettings
from sysid.control.results import ControlResults, ControlRun
from sysid.control.weights import (
    BRYSON_COMMAND_SCALE,
    BRYSON_INTEGRAL_SCALE,
    BRYSON_STATE_SCALE,
    ControlError,
    ModelCommands,
    reference_states,
)
from sysid.dataset import STATE_COLUMNS, motor_columns
from sysid.models import load_model
from sysid.models.base import DynamicsModel
from sysid.progress import ProgressCallback, emit
from sysid.rigid_body import rotation_matrix
from sysid.sim.config import NoiseConfig
from sysid.sim.plant import StepPlant
from sysid.sim.trajectories import make_trajectory
from sysid.sim.wind import WindConfig
from sysid.vehicles import Vehicle, load_vehicle

__all__ = ["CONTROLLERS", "SETTLING_S", "fly", "run_control", "training_vehicle"]

CONTROLLERS = ("lqr", "mpc", "adaptive-mpc")
SETTLING_S = 2.0
CRASH_ERROR_M = 2.0
CRASH_TILT_RAD = math.pi / 2


def training_vehicle(model: DynamicsModel) -> str | None:
    """The name of the vehicle `model` was fitted on, where the model knows it.

    Parameters
    ----------
    model
        A fitted model: grey-box families keep their vehicle; any family names the vehicle
        of its training flights (`training_data` in model.json).
    """
    for holder in (model, getattr(model, "base_", None)):
        vehicle = getattr(holder, "vehicle_", None)
        if vehicle is not None and getattr(vehicle, "name", "unknown") != "unknown":
            return str(vehicle.name)
    name = getattr(model, "vehicle", None)
    if isinstance(name, str):
        return name
    # any family: the vehicle of its training flights, where they name one and only one
    trained = {d.get("vehicle") for d in getattr(model, "training_data_", None) or []}
    trained.discard(None)
    trained.discard("unknown")
    return trained.pop() if len(trained) == 1 else None


def run_control(
    model_dir: str | os.PathLike[str],
    output: str | os.PathLike[str],
    *,
    trajectory: str = "figure8",
    winds_m_s: Sequence[float] = (0.0,),
    controllers: Sequence[str] = CONTROLLERS,
    duration_s: float = 20.0,
    vehicle: str | None = None,
    seed: int = 0,
    rate_hz: float = 50.0,
    wind_profile: str = "steady",
    mpc: MpcSettings | None = None,
    noise: NoiseConfig | None = None,
    progress: ProgressCallback | None = None,
) -> ControlResults:
    """Fly each controller in each wind, write control.json and one Parquet per run.

    Parameters
    ----------
    model_dir
        A fitted model folder (`sysid fit`).
    output
        control.json to write; the trajectories go to ``<stem>_runs/`` beside it.
    trajectory
        A simulator trajectory name (`sysid.sim.trajectories.TRAJECTORIES`).
    winds_m_s
        Mean wind speeds (m/s), from the north.
    controllers
        Names of `CONTROLLERS`.
    duration_s
        Time flown per run (s).
    vehicle
        The plant's vehicle; default the model's training vehicle.
    seed
        Seeds the wind and the noise (one stream per wind speed, shared by the controllers).
    rate_hz
        Control rate (Hz); must divide the simulator's internal 1000 Hz.
    wind_profile
        ``steady``, ``sinusoidal`` or ``dryden`` (`sysid.sim.wind`).
    mpc
        MPC horizon and iterations; default `MpcSettings()`.
    noise
        Sensor noise; default the simulator's.
    progress
        Receives one ``control`` event per run.

    Raises
    ------
    ControlError
        An unknown controller, no vehicle known, or a model the controllers cannot fly.
    """
    started = time.perf_counter()
    unknown = [c for c in controllers if c not in CONTROLLERS]
    if unknown or not controllers:
        raise ControlError(
            f"sysid control: unknown controller(s) {unknown}; use {', '.join(CONTROLLERS)}"
        )
    if rate_hz <= 0 or duration_s <= SETTLING_S:
        raise ControlError(
            f"sysid control: --rate-hz must be positive and --duration above the {SETTLING_S:g} s "
            f"settling time; got {rate_hz:g} Hz, {duration_s:g} s"
        )
    model = load_model(model_dir)
    name = vehicle or training_vehicle(model)
    if name is None:
        raise ControlError(
            f"sysid control: {model_dir} does not say which vehicle it was fitted on; "
            "give --vehicle NAME or a TOML file"
        )
    veh = load_vehicle(name)
    output = Path(output)
    runs_dir = output.with_name(output.stem + "_runs")
    runs_dir.mkdir(parents=True, exist_ok=True)
    settings = mpc or MpcSettings()
    results = ControlResults(
        settings={
            "model": str(model_dir),
            "family": getattr(model, "name", type(model).__name__),
            "vehicle": veh.name,
            "trajectory": trajectory,
            "duration_s": duration_s,
            "seed": seed,
            "rate_hz": rate_hz,
            "wind_profile": wind_profile,
            "settling_s": SETTLING_S,
            "weights": {
                "rule": "Bryson: weight = 1 / scale^2",
                "state_scale": BRYSON_STATE_SCALE.tolist(),
                "integral_scale_m_s": BRYSON_INTEGRAL_SCALE,
                "command_scale": BRYSON_COMMAND_SCALE,
            },
            "mpc": {
                "horizon_steps": settings.horizon_steps,
                "dt_s": settings.stride / rate_hz,
                "max_iter": settings.max_iter,
                "solver": settings.solver,
                "max_trials": settings.max_trials,
                "stride": settings.stride,
                "disturbance": settings.disturbance,
                "accel_walk_m_s2": settings.accel_walk_m_s2,
                "wind_walk_m_s": None
                if settings.wind_walk_m_s is None
                else np.asarray(settings.wind_walk_m_s, dtype=float).tolist(),
            },
        }
    )
    total = len(winds_m_s) * len(controllers)
    done = 0
    for i, speed in enumerate(winds_m_s):
        wind = WindConfig.of_speed(float(speed), profile=wind_profile)
        run_seed = int(np.random.SeedSequence([seed, i]).generate_state(1)[0])
        for ctrl in controllers:
            item = f"{ctrl} wind {speed:g} m/s"
            emit(progress, "control", item, "start", done, total)
            run, frame = fly(
                model, veh, ctrl, trajectory=trajectory, wind=wind, duration_s=duration_s,
                seed=run_seed, rate_hz=rate_hz, mpc=settings, noise=noise,
            )  # fmt: skip
            # the index keeps runs at speeds that print alike (or are repeated) apart
            file = runs_dir / f"{ctrl}_wind{speed:g}_{i}.parquet"
            with atomic_path(file) as tmp:
                frame.to_parquet(tmp, index=False)
            run.wind_m_s = float(speed)
            run.trajectory = str(file.relative_to(output.parent)) if file.is_relative_to(
                output.parent) else str(file)  # fmt: skip
            results.runs.append(run)
            done += 1
            emit(progress, "control", item, "ran", done, total, {"rmse_m": run.pos_rmse_m})
    results.wall_time_s = time.perf_counter() - started
    results.write(output)
    emit(progress, "control", "all", "done", done, total)
    return results


def fly(
    model: DynamicsModel,
    vehicle: Vehicle,
    controller: str,
    *,
    trajectory: str = "figure8",
    wind: WindConfig | None = None,
    duration_s: float = 20.0,
    seed: int = 0,
    rate_hz: float = 50.0,
    mpc: MpcSettings | None = None,
    noise: NoiseConfig | None = None,
    trajectory_params: dict[str, Any] | None = None,
) -> tuple[ControlRun, pd.DataFrame]:
    """One closed-loop run: its scores and its trajectory frame (`sysid.control.results`).

    Parameters
    ----------
    model
        The fitted model the controller is synthesised from.
    vehicle
        The plant's vehicle.
    controller
        A name of `CONTROLLERS`.
    trajectory, trajectory_params
        The reference (a simulator trajectory) and its keyword parameters.
    wind
        The wind; default calm air.
    duration_s, seed, rate_hz
        Time flown (s), seed of wind and noise, control rate (Hz).
    mpc
        MPC settings.
    noise
        Sensor noise; default the simulator's.
    """
    with _one_thread():
        return _fly(
            model, vehicle, controller, trajectory=trajectory, wind=wind,
            duration_s=duration_s, seed=seed, rate_hz=rate_hz, mpc=mpc, noise=noise,
            trajectory_params=trajectory_params,
        )  # fmt: skip


@contextlib.contextmanager
def _one_thread() -> Iterator[None]:
    """torch and BLAS on one thread while a controller flies: its problems are small (a
    15-step horizon, a network on 15 rows), and a second thread costs more than it saves (on
    2 cores, 50 ms of processor time per step of adaptive MPC on hybrid against 10 ms)."""
    import torch
    from threadpoolctl import threadpool_limits

    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with threadpool_limits(limits=1):
            yield
    finally:
        torch.set_num_threads(previous)


def _fly(
    model: DynamicsModel,
    vehicle: Vehicle,
    controller: str,
    *,
    trajectory: str,
    wind: WindConfig | None,
    duration_s: float,
    seed: int,
    rate_hz: float,
    mpc: MpcSettings | None,
    noise: NoiseConfig | None,
    trajectory_params: dict[str, Any] | None,
) -> tuple[ControlRun, pd.DataFrame]:
    """`fly` (its docstring), on the threads it set."""
    period_s = 1.0 / rate_hz
    n_steps = round(duration_s * rate_hz)
    settings = mpc or MpcSettings()
    lookahead = settings.horizon_steps * settings.stride + 1
    traj = make_trajectory(trajectory, duration_s, seed=seed, **(trajectory_params or {}))
    ref = traj.sample(np.arange(n_steps + lookahead) * period_s)
    ref_states = reference_states(ref)
    plant = StepPlant.start(
        vehicle, position_m=ref.pos_m[0], yaw_rad=float(ref.yaw_rad[0]),
        duration_s=duration_s + period_s, wind=wind, noise=noise, seed=seed,
    )  # fmt: skip
    commands = ModelCommands.of(model, vehicle)
    hover_state = ref_states[0].copy()
    hover_state[3:] = 0.0
    hover_state[8] = ref_states[0, 8]
    first = plant.measure()
    if controller == "lqr":
        ctrl: Any = LqrController(model, commands, ref_states, hover_state, first.vbat_v, period_s)
    else:
        u_hover = commands.hover(model, hover_state, first.vbat_v)
        ctrl = MpcController(
            model, commands, ref_states, u_hover, period_s,
            adaptive=controller == "adaptive-mpc", settings=settings,
        )  # fmt: skip
    keys = ("t", "true", "meas", "cmd", "wind", "west", "aest", "awind")
    rows: dict[str, list[Any]] = {k: [] for k in keys}
    drag = np.asarray(plant.config.drag_per_s, dtype=float)
    step_times: list[float] = []
    cpu_times: list[float] = []
    reason = ""
    measurement = first
    for j in range(n_steps):
        tic, cpu = time.perf_counter(), time.thread_time()
        u = ctrl.step(j, measurement)
        step_times.append(time.perf_counter() - tic)
        cpu_times.append(time.thread_time() - cpu)
        raw = commands.raw(u)
        rows["t"].append(j * period_s)
        rows["true"].append(list(plant.state))
        rows["meas"].append(measurement.state)
        rows["cmd"].append(raw)
        rows["wind"].append(plant.wind_now_m_s)
        rows["awind"].append(_wind_accel(plant.state, plant.wind_now_m_s, drag))
        implied = getattr(ctrl, "implied_wind_m_s", lambda: None)()
        rows["west"].append(np.full(3, np.nan) if implied is None else implied)
        accel = getattr(ctrl, "accel_estimate_m_s2", None)
        rows["aest"].append(np.full(3, np.nan) if accel is None else accel)
        reason = _crash(plant.state, ref.pos_m[j], j * period_s)
        if reason:
            break
        plant.advance(raw, period_s)
        measurement = plant.measure()
    frame = _frame(rows, ref.pos_m, vehicle.n_motors, controller == "adaptive-mpc")
    late = frame["t"].to_numpy() >= SETTLING_S
    err = frame["err_m"].to_numpy()
    scored = err[late] if late.any() else err
    wind_rmse = accel_rmse = None
    if controller == "adaptive-mpc":
        west = frame[["wind_est_x", "wind_est_y"]].to_numpy()[late]
        true = frame[["wind_x", "wind_y"]].to_numpy()[late]
        if len(west) and np.all(np.isfinite(west)):
            wind_rmse = float(np.sqrt(np.mean(np.sum((west - true) ** 2, axis=1))))
        aest = frame[["accel_est_x", "accel_est_y", "accel_est_z"]].to_numpy()[late]
        atrue = frame[["wind_accel_x", "wind_accel_y", "wind_accel_z"]].to_numpy()[late]
        if len(aest) and np.all(np.isfinite(aest)):
            accel_rmse = float(np.sqrt(np.mean(np.sum((aest - atrue) ** 2, axis=1))))
    times = np.asarray(step_times)
    run = ControlRun(
        controller=controller,
        wind_m_s=wind.mean_speed_m_s if wind else 0.0,
        # a run cut short by a non-finite state is scored on its finite part (and crashed)
        pos_rmse_m=float(np.sqrt(np.mean(scored[np.isfinite(scored)] ** 2)))
        if np.isfinite(scored).any()
        else float("inf"),
        max_err_m=float(np.nanmax(scored)) if np.isfinite(scored).any() else float("inf"),
        crashed=bool(reason),
        crash_reason=reason,
        control_period_s=period_s,
        step_time_median_s=float(np.median(times)),
        step_time_p95_s=float(np.percentile(times, 95)),
        step_cpu_median_s=float(np.median(cpu_times)),
        step_cpu_p95_s=float(np.percentile(cpu_times, 95)),
        trajectory="",
        wind_est_rmse_m_s=wind_rmse,
        accel_est_rmse_m_s2=accel_rmse,
    )
    return run, frame


def _crash(state: list[float], ref_pos: np.ndarray, t_s: float) -> str:
    """Why the run counts as crashed at this state, or ""."""
    err = math.dist(state[0:3], ref_pos.tolist())
    tilt = math.acos(max(-1.0, min(1.0, math.cos(state[6]) * math.cos(state[7]))))
    if not all(math.isfinite(v) for v in state):
        return f"state not finite at t = {t_s:.2f} s"
    if err > CRASH_ERROR_M:
        return f"position error {err:.2f} m above {CRASH_ERROR_M:g} m at t = {t_s:.2f} s"
    if state[2] > 0:
        return f"below the ground (z = {state[2]:.2f} m, NED) at t = {t_s:.2f} s"
    if tilt > CRASH_TILT_RAD:
        return f"tilt {math.degrees(tilt):.0f} deg above 90 deg at t = {t_s:.2f} s"
    return ""


def _wind_accel(state: list[float], wind_m_s: np.ndarray, drag_per_s: np.ndarray) -> np.ndarray:
    """The acceleration ``(3,)`` the true wind adds (m/s^2, NED): ``R diag(d) R^T w``."""
    rot = rotation_matrix(np.asarray(state[6:9], dtype=float)[None, :])[0]
    return rot @ (drag_per_s * (rot.T @ wind_m_s))


def _frame(
    rows: dict[str, list[Any]], ref_pos: np.ndarray, n_motors: int, adaptive: bool
) -> pd.DataFrame:
    """The run's trajectory table (`sysid.control.results`)."""
    n = len(rows["t"])
    true = np.asarray(rows["true"], dtype=float).reshape(n, 12)
    meas = np.asarray(rows["meas"], dtype=float).reshape(n, 12)
    frame = pd.DataFrame({"t": rows["t"]})
    for k, axis in enumerate("xyz"):
        frame[f"ref_{axis}"] = ref_pos[:n, k]
    for k, col in enumerate(STATE_COLUMNS):
        frame[col] = true[:, k]
    for k, col in enumerate(STATE_COLUMNS):
        frame[f"meas_{col}"] = meas[:, k]
    cmd = np.asarray(rows["cmd"], dtype=float).reshape(n, n_motors)
    for k, col in enumerate(motor_columns(n_motors)):
        frame[col] = cmd[:, k]
    frame["err_m"] = np.linalg.norm(true[:, 0:3] - ref_pos[:n], axis=1)
    wind = np.asarray(rows["wind"], dtype=float).reshape(n, 3)
    for k, axis in enumerate("xyz"):
        frame[f"wind_{axis}"] = wind[:, k]
    if adaptive:
        for key, prefix in (("west", "wind_est"), ("aest", "accel_est"), ("awind", "wind_accel")):
            values = np.asarray(rows[key], dtype=float).reshape(n, 3)
            for k, axis in enumerate("xyz"):
                frame[f"{prefix}_{axis}"] = values[:, k]
    return frame
