"""The plant of one run: rigid body, mixer, motor lag, battery and ground, stepped by RK4.

`sysid.sim.simulator` flies it under its controller; `sysid.sim.plant.StepPlant` steps it for an
outside controller.
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass

from sysid.frames import (
    GRAVITY_M_S2,
)
from sysid.rigid_body import rigid_body_row
from sysid.sim.config import (
    STRIKE_MIN_SPEED_M_S,
    STRIKE_RESTITUTION,
    BatteryConfig,
    SimConfig,
)
from sysid.vehicles import Vehicle


@dataclass(frozen=True)
class Plant:
    """The constants of one run's plant: rigid body, mixer, motor lag, battery, ground."""

    h: float  # internal step (s)
    mass_kg: float
    inertia: tuple[float, float, float]
    drag: tuple[float, float, float]
    mix_rows: list[tuple[float, ...]]
    lag_s: float
    e_half: float  # motor-lag decay over half a step and a full step
    e_full: float
    ground: bool
    battery: BatteryConfig
    hover_current_a: float
    resistance_ohm: float
    capacity_as: float
    hover_power: float  # n T_hover^1.5, momentum-theory power at hover
    restitution: float = 0.0  # of the vertical speed at a strike; 0: every touch-down stops

    @classmethod
    def build(cls, cfg: SimConfig, vehicle: Vehicle, h: float) -> Plant:
        battery = cfg.battery.resolve(vehicle)
        lag_s = vehicle.motor_time_constant_s if cfg.motor_lag else 0.0
        e_half = math.exp(-0.5 * h / lag_s) if lag_s > 0 else 0.0
        hover_motor_n = vehicle.mass_kg * GRAVITY_M_S2 / vehicle.n_motors
        jx, jy, jz = (float(v) for v in vehicle.inertia_kg_m2)
        dx, dy, dz = (float(v) for v in cfg.drag_per_s)
        return cls(
            h=h,
            mass_kg=vehicle.mass_kg,
            inertia=(jx, jy, jz),
            drag=(dx, dy, dz),
            mix_rows=[tuple(float(v) for v in row) for row in vehicle.mixer()],
            lag_s=lag_s,
            e_half=e_half,
            e_full=e_half * e_half,
            ground=cfg.ground,
            battery=battery,
            hover_current_a=float(battery.hover_current_a or 0.0),
            resistance_ohm=float(battery.internal_resistance_ohm or 0.0),
            capacity_as=3600.0 * float(battery.capacity_ah or 0.0),
            hover_power=vehicle.n_motors * hover_motor_n**1.5,
            restitution=STRIKE_RESTITUTION if cfg.ground_strike else 0.0,
        )

    def derivative(self, s: list[float], u: list[float], w: list[float]) -> list[float]:
        """`sysid.rigid_body.rigid_body_row` of wrench ``u`` (N, N m), drag on ``v - w``."""
        jx, jy, jz = self.inertia
        return rigid_body_row(
            s,
            u[0] / self.mass_kg,
            (u[1] / jx, u[2] / jy, u[3] / jz),
            inertia_kg_m2=self.inertia,
            drag_per_s=self.drag,
            wind_m_s=w,
        )

    def wrench(self, thrust: list[float]) -> list[float]:
        return [sum(map(operator.mul, row, thrust)) for row in self.mix_rows]

    def step(
        self,
        s: list[float],
        thrust: list[float],
        target: list[float],
        w: list[float],
        grounded: bool,
    ) -> tuple[list[float], list[float], bool]:
        """One RK4 step: the new state, the motor thrusts at its end and whether grounded."""
        h = self.h
        # Thrust over the step: exact solution of the lag with the target held (the wrench
        # is linear in the thrusts, so it follows the same exponential).
        u0 = self.wrench(thrust)
        if self.lag_s > 0:
            u_target = self.wrench(target)
            u_mid = [b + (a - b) * self.e_half for a, b in zip(u0, u_target, strict=True)]
            u_end = [b + (a - b) * self.e_full for a, b in zip(u0, u_target, strict=True)]
            end = [b + (a - b) * self.e_full for a, b in zip(thrust, target, strict=True)]
        else:
            u_mid = u_end = u0
            end = thrust
        k1 = self.derivative(s, u0, w)
        if grounded and k1[5] < 0:
            grounded = False  # the thrust lifts the vehicle off
        if not grounded:
            k2 = self.derivative([a + 0.5 * h * b for a, b in zip(s, k1, strict=True)], u_mid, w)
            k3 = self.derivative([a + 0.5 * h * b for a, b in zip(s, k2, strict=True)], u_mid, w)
            k4 = self.derivative([a + h * b for a, b in zip(s, k3, strict=True)], u_end, w)
            s = [
                a + h / 6 * (b1 + 2 * b2 + 2 * b3 + b4)
                for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4, strict=True)
            ]
            if self.ground and s[2] > 0 and self.restitution and s[5] > STRIKE_MIN_SPEED_M_S:
                # A strike: the gear throws the vehicle back up and friction slows it.
                s = [s[0], s[1], 0.0, 0.5 * s[3], 0.5 * s[4], -self.restitution * s[5], *s[6:]]
            elif self.ground and s[2] > 0:
                # Touch-down: the ground stops the vehicle and levels it.
                s = [s[0], s[1], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, s[8], 0.0, 0.0, 0.0]
                grounded = True
        return s, end, grounded

    def voltage(self, soc: float, current_a: float) -> float:
        """Terminal voltage (V): open circuit at charge ``soc`` less the sag R I."""
        return self.battery.open_circuit_v(soc) - self.resistance_ohm * current_a

    def drain(self, soc: float, thrust: list[float]) -> tuple[float, float]:
        """Charge left and terminal voltage after one step drawing the current of ``thrust``."""
        current_a = self.hover_current_a * sum(t**1.5 for t in thrust) / self.hover_power
        soc -= current_a * self.h / self.capacity_as
        return soc, self.voltage(soc, current_a)
