"""The simulator as a plant to close a loop around, one command at a time.

`simulate` flies its own cascaded controller; `StepPlant` exposes the same physics to an
outside controller: the rigid body with the vehicle's thrust map, motor lag, battery, linear
drag on the air-relative velocity and the wind profiles of `sysid.sim.wind`, integrated by
RK4 at ``internal_rate_hz`` with each command held for the time asked (the pieces of
`sysid.sim.dynamics`: `Plant` for the step, the battery and the thrust). `measure` returns
what the sensors give, the states with the simulator's white noise (`NoiseConfig`); the true
state, the wind and the parameters stay inside.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from sysid.frames import GRAVITY_M_S2, canonical_sign, euler_to_quat, quat_to_euler
from sysid.sim.config import NoiseConfig, SimConfig, SimulationError, steps_per
from sysid.sim.controller import ThrustMap
from sysid.sim.dynamics import Plant
from sysid.sim.wind import WindConfig, airspeed_thrust_factor, wind_series
from sysid.vehicles import Vehicle, load_vehicle

__all__ = ["Measurement", "StepPlant"]


@dataclass(frozen=True)
class Measurement:
    """What the sensors report at one instant.

    Attributes
    ----------
    state
        The 12 states (`sysid.dataset.STATE_COLUMNS`) with sensor noise.
    vbat_v
        Battery voltage (V) with its noise.
    """

    state: np.ndarray
    vbat_v: float


@dataclass
class StepPlant:
    """One flight of the simulator's plant, advanced by an outside controller.

    Build it with `StepPlant.start`; then alternate `measure` and `advance`.

    Attributes
    ----------
    vehicle
        The simulated vehicle (its command range is the raw command's).
    config
        The simulator settings in force (wind, noise, battery, drag, motor lag, seed).
    plant, thrust_map
        The simulator's plant constants and the vehicle's thrust map.
    wind_m_s
        The wind ``(n + 1, 3)`` at each internal step (m/s, NED).
    rng
        The sensor noise's random generator.
    state
        The true 12 states (never shown to a controller).
    thrust_n, soc, vbat_v
        Motor thrusts (N), battery charge (0-1) and terminal voltage (V) now.
    t_s, k
        Time since the start (s) and internal steps done.
    """

    vehicle: Vehicle
    config: SimConfig
    plant: Plant
    thrust_map: ThrustMap
    wind_m_s: np.ndarray  # (n + 1, 3) at the internal steps
    rng: np.random.Generator
    state: list[float]
    thrust_n: list[float]
    soc: float
    vbat_v: float
    t_s: float = 0.0
    k: int = 0
    _airspeed_gains: tuple[float, float] = field(default=(0.0, 0.0))

    @classmethod
    def start(
        cls,
        vehicle: str | Vehicle,
        *,
        position_m: np.ndarray,
        yaw_rad: float = 0.0,
        duration_s: float,
        wind: WindConfig | None = None,
        noise: NoiseConfig | None = None,
        seed: int = 0,
        **config: Any,
    ) -> StepPlant:
        """A plant hovering level at rest at `position_m`, each motor at its hover thrust.

        Parameters
        ----------
        vehicle
            Built-in name, TOML path or a `Vehicle`.
        position_m
            Start position ``(3,)`` (m, world NED).
        yaw_rad
            Start heading (rad).
        duration_s
            Longest time the plant will be flown (s): the wind is drawn for it.
        wind, noise
            Wind and sensor noise; default calm air and the simulator's default noise.
        seed
            Seeds the wind and the sensor noise (independent streams, as in `simulate`).
        **config
            Other fields of `SimConfig` (``internal_rate_hz``, ``motor_lag``, ``drag_per_s``,
            ``battery``, ``airspeed_thrust_gain_s_m``); the ground is off (a controller's
            run ends when the vehicle falls below it).
        """
        veh = vehicle if isinstance(vehicle, Vehicle) else load_vehicle(vehicle)
        cfg = replace(
            SimConfig(),
            vehicle=veh,
            wind=wind or WindConfig(),
            noise=noise or NoiseConfig(),
            seed=seed,
            ground=False,
            takeoff_land=False,
            duration_s=duration_s,
            **config,
        )
        if duration_s <= 0:
            raise SimulationError(f"duration_s must be positive, got {duration_s}")
        h = 1.0 / cfg.internal_rate_hz
        wind_seq, _, noise_seq = np.random.SeedSequence(seed).spawn(3)
        n = math.ceil(duration_s * cfg.internal_rate_hz) + 1
        winds = wind_series(cfg.wind, n + 1, h, np.random.default_rng(wind_seq))
        plant = Plant.build(cfg, veh, h)
        s = [0.0] * 12
        s[0:3] = [float(v) for v in np.asarray(position_m, dtype=float).reshape(3)]
        s[8] = float(yaw_rad)
        hover_n = veh.mass_kg * GRAVITY_M_S2 / veh.n_motors
        battery = plant.battery
        soc = battery.initial_soc
        volt = plant.voltage(soc, plant.hover_current_a) if battery.enabled else battery.v_nominal_v
        return cls(
            vehicle=veh,
            config=cfg,
            plant=plant,
            thrust_map=ThrustMap(veh),
            wind_m_s=winds,
            rng=np.random.default_rng(noise_seq),
            state=s,
            thrust_n=[hover_n] * veh.n_motors,
            soc=soc,
            vbat_v=volt,
            _airspeed_gains=tuple(float(g) for g in cfg.airspeed_thrust_gain_s_m),
        )

    @property
    def wind_now_m_s(self) -> np.ndarray:
        """The true wind ``(3,)`` (m/s, NED) now: for the record, never for a controller."""
        return self.wind_m_s[min(self.k, len(self.wind_m_s) - 1)].copy()

    def measure(self) -> Measurement:
        """The states and battery voltage as the sensors report them now."""
        noise = self.config.noise
        s = np.array(self.state)
        draws = self.rng.standard_normal((4, 3))
        s[0:3] += noise.position_m * draws[0]
        s[3:6] += noise.velocity_m_s * draws[1]
        s[9:12] += noise.gyro_rad_s * draws[3]
        if noise.attitude_rad > 0:
            q = euler_to_quat(s[None, 6:9])
            rot = Rotation.from_quat(q, scalar_first=True) * Rotation.from_rotvec(
                noise.attitude_rad * draws[2][None, :]
            )
            s[6:9] = quat_to_euler(canonical_sign(rot.as_quat(scalar_first=True)))[0]
        vbat = self.vbat_v + noise.vbat_v * float(self.rng.standard_normal())
        return Measurement(s, vbat)

    def advance(self, commands: np.ndarray, duration_s: float) -> None:
        """Hold raw motor `commands` for `duration_s` (a whole number of internal steps).

        Parameters
        ----------
        commands
            ``(n_motors,)`` in the vehicle's command units, clipped to its range.
        duration_s
            How long to hold them (s).
        """
        plant, battery = self.plant, self.plant.battery
        steps = steps_per(self.config.internal_rate_hz, 1.0 / duration_s, "the control rate")
        c = np.clip(np.asarray(commands, dtype=float), self.vehicle.command_min,
                    self.vehicle.command_max)  # fmt: skip
        nominal = self.thrust_map.thrust_n(c).tolist()
        for _ in range(steps):
            gain = (self.vbat_v / battery.v_nominal_v) ** 2 if battery.enabled else 1.0
            w = self.wind_m_s[min(self.k, len(self.wind_m_s) - 1)].tolist()
            if self._airspeed_gains != (0.0, 0.0):
                gain *= airspeed_thrust_factor(self.state, w, self._airspeed_gains)
            target = [gain * t for t in nominal]
            if plant.lag_s <= 0:
                self.thrust_n = target
            self.state, self.thrust_n, _ = plant.step(self.state, self.thrust_n, target, w, False)
            if battery.enabled:
                self.soc, self.vbat_v = plant.drain(self.soc, self.thrust_n)
            self.k += 1
        self.t_s = self.k * plant.h
