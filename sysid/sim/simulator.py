"""Reference quadrotor simulator: the rigid-body model plus motors, wind, battery and sensors.

The plant is the rigid-body model of `sysid.rigid_body` (world NED, body FRD, states ordered
as `sysid.dataset.STATE_COLUMNS`) with, on top of it:

- per-motor thrust from the vehicle's polynomial map of the command (clipped to the command
  range; a motor at the bottom of the range is stopped), scaled by ``(V / V_nominal)^2``,
  through a first-order lag with the vehicle's motor time constant (switchable off);
- linear body-frame drag on the air-relative velocity, with wind = steady + Ornstein-Uhlenbeck
  gusts: a_drag = -R diag(d) R^T (v - w);
- a battery whose voltage falls with charge drawn and sags with load;
- a flat ground at z = 0 that holds the vehicle until the thrust lifts it;
- white sensor noise on the logged signals (the controller flies on the true state).

One loop integrates the 12 states by RK4 at ``internal_rate_hz`` with the commands held over
each step and the motor lag solved exactly within it (`_fly`, with the plant's constants in
`sysid.sim.dynamics.Plant` and the controller with its reference in `_Pilot`). The loop
evaluates the model's float-by-float form `sysid.rigid_body.rigid_body_row` for speed; the
derivatives reported in ``truth`` come from its vectorised form
`sysid.rigid_body.rigid_body_derivative`, so a test comparing them with differences of the
integrated states checks that the two agree.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation

from sysid.dataset import (
    EULER_COLUMNS,
    QUATERNION_COLUMNS,
    SPECIFIC_FORCE_COLUMNS,
    STATE_COLUMNS,
    FlightDataset,
    motor_columns,
)
from sysid.dataset_meta import DatasetMeta, SourceMeta
from sysid.frames import (
    GRAVITY_M_S2,
    canonical_sign,
    quat_to_euler,
)
from sysid.sim.config import (
    IDLE_THRUST_FRACTION,
    NoiseConfig,
    SimConfig,
    SimulationError,
    steps_per,
)
from sysid.sim.controller import CascadedController, ThrustMap
from sysid.sim.dynamics import Plant
from sysid.sim.setpoints import SETPOINT_COLUMNS
from sysid.sim.sidecar import controls_meta, sidecar_params, write_sidecar
from sysid.sim.trajectories import Reference, TakeoffLand, Trajectory, make_trajectory
from sysid.sim.truth import truth_frame_of_run
from sysid.sim.wind import airspeed_thrust_factor, wind_series
from sysid.vehicles import Vehicle, load_vehicle


@dataclass
class SimResult:
    """One simulated flight.

    Attributes
    ----------
    dataset
        What a log would hold, at ``rate_hz``: ``t``, the 12 states and ``qw..qz`` with sensor
        noise, motor commands ``m1..mN`` (control kind ``motors``), ``vbat`` (V),
        ``acc_x acc_y acc_z`` (IMU specific force, body FRD, m/s^2) and ``saturated``.
    truth
        The same columns without noise, plus the model's derivatives ``d_<state>``, the
        wrench ``u1..u4`` (N, N m, FRD) and per-motor thrust ``thrust_m1..`` (N) acting at
        each sample, the wind ``wind_x wind_y wind_z`` (NED, m/s) and ``airborne``.
    params
        JSON-serialisable ground truth: vehicle, thrust map, motor lag, drag, wind, battery,
        noise, controller, trajectory, seed (the sidecar).
    """

    dataset: FlightDataset
    truth: FlightDataset
    params: dict[str, Any]

    def write_sidecar(self, path: str | os.PathLike[str]) -> Path:
        """Write ``params`` as ``<path>.sim.json`` beside the output file ``path``.

        Parameters
        ----------
        path
            The simulated log's output file; the sidecar is `sidecar_path` of it.
        """
        return write_sidecar(self.params, path)


# -- simulation ----------------------------------------------------------------------------


def simulate(config: SimConfig | None = None, **overrides: Any) -> SimResult:
    """Fly one trajectory and return the logged signals, the truth and the parameters.

    Parameters
    ----------
    config
        Settings; default `SimConfig()`.
    **overrides
        Fields of `SimConfig` replacing those of ``config``.

    Returns
    -------
    SimResult
        ``dataset`` and ``truth`` at ``rate_hz``, ``params`` for the sidecar.
    """
    cfg = replace(config or SimConfig(), **overrides)
    vehicle = cfg.vehicle if isinstance(cfg.vehicle, Vehicle) else load_vehicle(cfg.vehicle)
    if cfg.esc is not None:
        vehicle = vehicle.with_esc(*cfg.esc)
    if cfg.duration_s <= 0:
        raise SimulationError(f"duration_s must be positive, got {cfg.duration_s}")
    if cfg.takeoff_land and not cfg.ground:
        raise SimulationError("takeoff_land needs the ground: set ground=True")
    loop_hz = None if cfg.rate_loop is None else cfg.rate_loop.tuned.setup.loop_rate_hz
    if loop_hz is not None and cfg.controller_rate_hz != loop_hz:
        raise SimulationError(
            f"the rate loop runs at {loop_hz:g} Hz: set controller_rate_hz to it (got "
            f"{cfg.controller_rate_hz:g})"
        )
    steps_per_out = steps_per(cfg.internal_rate_hz, cfg.rate_hz, "rate_hz")
    steps_per_ctrl = steps_per(cfg.internal_rate_hz, cfg.controller_rate_hz, "controller_rate_hz")
    h = 1.0 / cfg.internal_rate_hz
    n_steps = round(cfg.duration_s * cfg.internal_rate_hz)
    n_steps -= n_steps % steps_per_out

    wind_seq, traj_seq, noise_seq = np.random.SeedSequence(cfg.seed).spawn(3)
    traj_seed = int(traj_seq.generate_state(1)[0])
    trajectory = make_trajectory(
        cfg.trajectory,
        cfg.duration_s,
        seed=traj_seed,
        takeoff_land=cfg.takeoff_land,
        strike=cfg.ground_strike,
        **cfg.trajectory_params,
    )
    wind = wind_series(cfg.wind, n_steps + 1, h, np.random.default_rng(wind_seq))
    plant = Plant.build(cfg, vehicle, h)
    pilot = _Pilot.build(cfg, vehicle, trajectory, h, n_steps, steps_per_ctrl)
    records = _fly(cfg, plant, pilot, trajectory, wind, n_steps, (steps_per_ctrl, steps_per_out))

    truth_frame = truth_frame_of_run(vehicle, cfg.drag_per_s, **records.arrays())
    system_id = system_id_record(trajectory)
    if system_id is not None:
        truth_frame["sid_input"] = np.array(records.sid_input)
    measured = _measure(truth_frame, vehicle, cfg.noise, np.random.default_rng(noise_seq))
    params = sidecar_params(
        cfg, vehicle, plant.battery, trajectory.describe(), traj_seed, plant.lag_s
    )
    if cfg.rate_loop is not None:
        params["rate_loop"] = cfg.rate_loop.to_dict()
    if system_id is not None:
        params["system_id"] = system_id
    return _result(cfg, vehicle, trajectory.name, truth_frame, measured, params)


def system_id_record(trajectory: Trajectory) -> dict[str, Any] | None:
    """The chirp a trajectory flies as the metadata's ``system_id`` (`SystemIdMeta`): its
    settings and ``start_s``, the log time at which the SystemID mode starts; None for none.

    Parameters
    ----------
    trajectory
        The flown trajectory (a chirp flight, possibly wrapped in a take-off and landing).
    """
    flight = trajectory.flight if isinstance(trajectory, TakeoffLand) else trajectory
    sweep = getattr(flight, "chirp", None)
    if sweep is None:
        return None
    start_s = trajectory.flight_start_s if isinstance(trajectory, TakeoffLand) else 0.0
    return {**sweep.describe(), "start_s": start_s, "source": "sysid.sim"}


def _result(
    cfg: SimConfig,
    vehicle: Vehicle,
    trajectory_name: str,
    truth_frame: pd.DataFrame,
    measured: pd.DataFrame,
    params: dict[str, Any],
) -> SimResult:
    """The `SimResult` of one run: the frames with their metadata."""
    flight = cfg.flight or f"sim-{trajectory_name}-{cfg.seed}"
    meta = DatasetMeta(
        source=SourceMeta.from_json("sysid.sim"),  # a name, not a file: stored as the string
        format="sim",
        profile=None,
        vehicle=vehicle.name,
        flight=flight,
        segment=0,
        controls=controls_meta(vehicle),
        rate_hz=cfg.rate_hz,
        sim={"seed": cfg.seed, "trajectory": trajectory_name, "noise": asdict(cfg.noise)},
    )
    if "system_id" in params:
        meta = meta.replace(system_id=params["system_id"])
    truth_meta = meta.replace(
        flight=f"{flight}-truth",
        derivative={"method": "truth", "settings": {"source": "sysid.rigid_body"}},
    )
    return SimResult(
        dataset=FlightDataset(measured, meta),
        truth=FlightDataset(truth_frame, truth_meta),
        params=params,
    )


@dataclass
class _Pilot:
    """The controller with its reference, sampled at the controller's steps."""

    controller: CascadedController
    thrust_map: ThrustMap
    ref: Reference  # at the controller's steps
    # Python lists: indexing them per step is much cheaper than indexing numpy arrays.
    ref_rows: tuple[list[Any], ...]
    n_motors: int
    c_min: float
    c_max: float
    c_idle: float
    voltage_compensation: bool
    command_step: float
    # The chirp per controller step: body-rate offsets (rad/s, FRD) and collective offset (N).
    sid_rate_rad_s: list[tuple[float, float, float]] | None = None
    sid_thrust_n: list[float] | None = None

    @classmethod
    def build(
        cls,
        cfg: SimConfig,
        vehicle: Vehicle,
        trajectory: Trajectory,
        h: float,
        n_steps: int,
        steps_per_ctrl: int,
    ) -> _Pilot:
        t_ctrl = np.arange(0, n_steps + 1, steps_per_ctrl) * h
        ref = trajectory.sample(t_ctrl)
        thrust_map = ThrustMap(vehicle)
        hover_motor_n = vehicle.mass_kg * GRAVITY_M_S2 / vehicle.n_motors
        sid_rate, sid_thrust = _chirp_offsets(ref, thrust_map.thrust_max_n * vehicle.n_motors)
        return cls(
            controller=CascadedController(
                vehicle,
                steps_per_ctrl * h,
                cfg.gains,
                None if cfg.rate_loop is None else cfg.rate_loop.build(vehicle),
            ),
            thrust_map=thrust_map,
            ref=ref,
            ref_rows=(
                ref.pos_m.tolist(),
                ref.vel_m_s.tolist(),
                ref.acc_m_s2.tolist(),
                ref.yaw_rad.tolist(),
                ref.yaw_rate_rad_s.tolist(),
            ),
            n_motors=vehicle.n_motors,
            c_min=vehicle.command_min,
            c_max=vehicle.command_max,
            c_idle=float(thrust_map.command(IDLE_THRUST_FRACTION * hover_motor_n)),
            voltage_compensation=cfg.voltage_compensation,
            command_step=cfg.command_step,
            sid_rate_rad_s=sid_rate,
            sid_thrust_n=sid_thrust,
        )

    def sid_input(self, j: int) -> float:
        """The chirp's sample at controller step ``j`` (its own unit), 0 without one."""
        return 0.0 if self.ref.sid_input is None else float(self.ref.sid_input[j])

    def command(
        self, j: int, s: list[float], gain: float, landed: bool
    ) -> tuple[np.ndarray, bool, list[float]]:
        """Commands at controller step ``j``, whether saturated, and their nominal thrusts."""
        if landed or not self.ref.flying[j]:
            self.controller.reset()
            spin = 0.0 if landed else float(self.ref.spin[j])
            commands = np.full(self.n_motors, self.c_min + spin * (self.c_idle - self.c_min))
            clipped = False
        else:
            pos, vel, acc, yaw, yaw_rate = (rows[j] for rows in self.ref_rows)
            commands, clipped = self.controller.update(
                s,
                pos,
                vel,
                acc,
                yaw,
                yaw_rate,
                gain if self.voltage_compensation else 1.0,
                (0.0, 0.0, 0.0) if self.sid_rate_rad_s is None else self.sid_rate_rad_s[j],
                0.0 if self.sid_thrust_n is None else self.sid_thrust_n[j],
            )
            if self.command_step:
                steps = np.round((commands - self.c_min) / self.command_step)
                commands = self.c_min + steps * self.command_step
        saturated = clipped or bool(
            np.any(commands <= self.c_min) or np.any(commands >= self.c_max)
        )
        return commands, saturated, self.thrust_map.thrust_n(commands).tolist()


def _chirp_offsets(
    ref: Reference, full_thrust_n: float
) -> tuple[list[tuple[float, float, float]] | None, list[float] | None]:
    """The chirp as the controller adds it: deg/s to rad/s on its rate axis, or throttle
    (a fraction of the full collective ``full_thrust_n``) to newtons of collective."""
    if ref.sid_input is None:
        return None, None
    sid = np.asarray(ref.sid_input, dtype=float)
    if ref.sid_axis == "thrust":
        return None, (sid * full_thrust_n).tolist()
    rates = np.zeros((len(sid), 3))
    rates[:, ("roll", "pitch", "yaw").index(ref.sid_axis)] = np.deg2rad(sid)
    return [tuple(row) for row in rates.tolist()], None


@dataclass
class _Records:
    """What the loop logs at each output sample."""

    t_s: list[float] = field(default_factory=list)
    states: list[list[float]] = field(default_factory=list)
    commands: list[np.ndarray] = field(default_factory=list)
    thrust_n: list[list[float]] = field(default_factory=list)
    vbat_v: list[float] = field(default_factory=list)
    grounded: list[bool] = field(default_factory=list)
    saturated: list[bool] = field(default_factory=list)
    wind_m_s: list[list[float]] = field(default_factory=list)
    sid_input: list[float] = field(default_factory=list)  # the chirp's sample in effect
    setpoints: list[Any] = field(default_factory=list)  # controller.last_setpoint

    def arrays(self) -> dict[str, Any]:
        """The records as arrays, keyed as `sysid.sim.truth.truth_frame_of_run` takes them
        (the chirp's samples left out)."""
        names = [f.name for f in fields(self)[:-1] if f.name != "sid_input"]
        out: dict[str, Any] = {name: np.array(getattr(self, name)) for name in names}
        out["setpoints"] = list(self.setpoints)
        out["grounded"] = np.array(self.grounded, dtype=bool)
        out["saturated"] = np.array(self.saturated, dtype=bool)
        return out


def _start(cfg: SimConfig, trajectory: Trajectory) -> tuple[list[float], bool]:
    """Initial state: at rest on the ground below the start, or hovering at the start."""
    start = trajectory.sample(np.array([0.0]))
    s = [0.0] * 12
    s[0:3] = start.pos_m[0].tolist()
    s[8] = float(start.yaw_rad[0])
    grounded = cfg.takeoff_land
    if grounded:
        s[2] = 0.0
    return s, grounded


def _fly(
    cfg: SimConfig,
    plant: Plant,
    pilot: _Pilot,
    trajectory: Trajectory,
    wind: np.ndarray,
    n_steps: int,
    steps_per: tuple[int, int],
) -> _Records:
    """The integration loop: controller, motor lag, RK4 and battery, logged at the output rate.

    ``steps_per`` is the number of internal steps per controller step and per output sample.
    """
    steps_per_ctrl, steps_per_out = steps_per
    s, grounded = _start(cfg, trajectory)
    battery = plant.battery
    hover_motor_n = plant.mass_kg * GRAVITY_M_S2 / pilot.n_motors
    thrust = [0.0 if grounded else hover_motor_n] * pilot.n_motors
    soc = battery.initial_soc
    if battery.enabled:
        volt = plant.voltage(soc, 0.0 if grounded else plant.hover_current_a)
    else:
        volt = battery.v_nominal_v
    landed = saturated = False
    sid = 0.0
    commands = np.full(pilot.n_motors, pilot.c_min)
    nominal_thrust: list[float] = [0.0] * pilot.n_motors
    rec = _Records()
    airspeed_gains = tuple(float(g) for g in cfg.airspeed_thrust_gain_s_m)
    for k in range(n_steps + 1):
        gain = (volt / battery.v_nominal_v) ** 2 if battery.enabled else 1.0
        if k % steps_per_ctrl == 0:
            j = k // steps_per_ctrl
            landed = pilot.ref.flying[j] and (landed or (grounded and pilot.ref.landing[j]))
            commands, saturated, nominal_thrust = pilot.command(j, s, gain, landed)
            sid = pilot.sid_input(j)
        w = wind[k].tolist()
        if airspeed_gains != (0.0, 0.0):
            gain *= airspeed_thrust_factor(s, w, airspeed_gains)
        target = [gain * t for t in nominal_thrust]
        if plant.lag_s <= 0:
            thrust = target
        if k % steps_per_out == 0:
            rec.t_s.append(k * plant.h)
            rec.states.append(list(s))
            rec.commands.append(commands)
            rec.thrust_n.append(list(thrust))
            rec.vbat_v.append(volt)
            rec.grounded.append(grounded)
            rec.saturated.append(saturated)
            rec.wind_m_s.append(w)
            rec.setpoints.append(pilot.controller.last_setpoint)
            rec.sid_input.append(sid)
        if k == n_steps:
            break
        s, thrust, grounded = plant.step(s, thrust, target, w, grounded)
        if battery.enabled:
            soc, volt = plant.drain(soc, thrust)
    return rec


def _measure(
    truth: pd.DataFrame, vehicle: Vehicle, noise: NoiseConfig, rng: np.random.Generator
) -> pd.DataFrame:
    """The logged signals: the truth's dataset columns with white sensor noise."""
    n = len(truth)
    columns = [
        "t",
        *STATE_COLUMNS,
        *QUATERNION_COLUMNS,
        *motor_columns(vehicle.n_motors),
        "vbat",
        *SPECIFIC_FORCE_COLUMNS,
        "saturated",
        *SETPOINT_COLUMNS,  # commands: no noise
        *(["sid_input"] if "sid_input" in truth.columns else []),  # the injected chirp
    ]
    frame = truth.loc[:, columns].copy()
    # One draw per signal in a fixed order, so a zero std leaves the others' noise unchanged.
    draws = {name: rng.standard_normal((n, 3)) for name in ("pos", "vel", "att", "gyro", "acc")}
    draws["vbat"] = rng.standard_normal(n)
    for cols, key, std in (
        (("x", "y", "z"), "pos", noise.position_m),
        (("vx", "vy", "vz"), "vel", noise.velocity_m_s),
        (("wx", "wy", "wz"), "gyro", noise.gyro_rad_s),
        (SPECIFIC_FORCE_COLUMNS, "acc", noise.accel_m_s2),
    ):
        frame.loc[:, list(cols)] += std * draws[key]
    frame["vbat"] += noise.vbat_v * draws["vbat"]
    if noise.attitude_rad > 0:
        q = truth.loc[:, list(QUATERNION_COLUMNS)].to_numpy()
        rot = Rotation.from_quat(q, scalar_first=True) * Rotation.from_rotvec(
            noise.attitude_rad * draws["att"]
        )
        q_noisy = canonical_sign(rot.as_quat(scalar_first=True))
        frame.loc[:, list(QUATERNION_COLUMNS)] = q_noisy
        frame.loc[:, list(EULER_COLUMNS)] = quat_to_euler(q_noisy)
    return frame
