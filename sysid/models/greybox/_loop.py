"""The grey-box's model of the closed inner loop of ``attitude_thrust`` flights: `AttitudeLoop`.

Its equations are in `sysid.models.greybox._attitude`, which fits it (`fit_loop`); the fitted
loop is part of the grey-box's parameter record (`sysid.models.greybox._state.GreyBoxParams`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sysid.errors import FitError
from sysid.frames import GRAVITY_M_S2
from sysid.models.attitude_loop import attitude_error, from_json_stderr, json_stderr
from sysid.models.base import coefficient
from sysid.rigid_body import rigid_body_derivative, rigid_body_partials

ATTITUDE_KIND = "attitude_thrust"


@dataclass
class AttitudeLoop:
    """The fitted loop: thrust map, per-axis gains, drag and external acceleration."""

    thrust_coef: np.ndarray  # (3,) k0 k1 k2, m/s^2 at u1 in [0, 1]
    kp: np.ndarray  # (3,) 1/s^2
    kd: np.ndarray  # (3,) 1/s
    kff: np.ndarray  # (3,) 1/s (0 without body-rate setpoints)
    bias: np.ndarray  # (3,) rad/s^2
    drag: np.ndarray  # (3,) 1/s, body FRD
    drag_quadratic: np.ndarray  # (3,) 1/m
    accel_ext: np.ndarray  # (3,) m/s^2 NED, the mean over the training flights
    has_rates: bool
    stderr: dict[str, Any] = field(default_factory=dict)

    # -- the model ---------------------------------------------------------------------
    def input_map(
        self, s: np.ndarray, u: np.ndarray, partials: bool
    ) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray] | None]:
        """Specific thrust ``(n,)``, alpha ``(n, 3)`` and, if asked, their partials."""
        u1 = u[:, 0]
        k0, k1, k2 = self.thrust_coef
        thrust = k0 + k1 * u1 + k2 * u1**2
        e, de_ds, de_dq = attitude_error(s[:, 6:9], u[:, 1:5], partials)
        alpha = self.kp * e - self.kd * s[:, 9:12] + self.bias
        if self.has_rates:
            alpha = alpha + self.kff * u[:, 5:8]
        if not partials:
            return thrust, alpha, None
        n, m = u.shape
        d_thrust = np.zeros((n, m))
        d_thrust[:, 0] = k1 + 2.0 * k2 * u1
        dalpha_ds = np.zeros((n, 3, 12))
        dalpha_ds[:, :, 6:9] = self.kp[None, :, None] * de_ds
        dalpha_ds[:, [0, 1, 2], [9, 10, 11]] = -self.kd
        dalpha_du = np.zeros((n, 3, m))
        dalpha_du[:, :, 1:5] = self.kp[None, :, None] * de_dq
        if self.has_rates:
            dalpha_du[:, [0, 1, 2], [5, 6, 7]] = self.kff
        return thrust, alpha, {"thrust": d_thrust, "alpha_s": dalpha_ds, "alpha_u": dalpha_du}

    def _body(self) -> dict[str, Any]:
        return {
            "inertia_kg_m2": np.ones(3),  # isotropic: no gyroscopic term
            "drag_per_s": self.drag,
            "drag_quadratic_per_m": self.drag_quadratic,
            "accel_ext_m_s2": self.accel_ext,
        }

    def derivative(self, s: np.ndarray, u: np.ndarray) -> np.ndarray:
        """State derivative ``(n, 12)`` of states ``(n, 12)`` and lagged inputs ``(n, m)``."""
        thrust, alpha, _ = self.input_map(s, u, partials=False)
        return rigid_body_derivative(s, thrust, alpha, **self._body())

    def jacobians(self, s: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Analytic ``A`` ``(n, 12, 12)`` and ``B`` ``(n, 12, m)``."""
        thrust, alpha, d = self.input_map(s, u, partials=True)
        assert d is not None
        terms = rigid_body_partials(s, thrust, alpha, **self._body())
        a = terms.df_ds + terms.df_dalpha @ d["alpha_s"]
        b = terms.df_dA[:, :, None] * d["thrust"][:, None, :] + terms.df_dalpha @ d["alpha_u"]
        return a, b

    def hover_input(self, m: int) -> np.ndarray:
        """Lagged input ``(m,)`` of a level hover at yaw 0: the thrust that holds the weight."""
        u = np.zeros(m)
        k0, k1, k2 = self.thrust_coef
        target = GRAVITY_M_S2 - self.accel_ext[2]
        if not (k1 or k2):
            raise FitError(
                "greybox: the fitted thrust map of the setpoint's thrust is flat (k1 = k2 = 0), "
                "so no thrust holds a hover; fit on flights whose thrust setpoint varies"
            )
        roots = np.roots([k2, k1, k0 - target]) if k2 else np.array([(target - k0) / k1])
        real = roots[np.isreal(roots)].real
        u[0] = real[real >= 0].min() if (real >= 0).any() else real.max()
        u[1] = 1.0
        return u

    # -- storage -----------------------------------------------------------------------
    def to_state(self) -> dict[str, Any]:
        """The fitted values for model.json's ``state``."""
        return {
            "thrust_coef": self.thrust_coef,
            "kp": self.kp,
            "kd": self.kd,
            "kff": self.kff,
            "bias": self.bias,
            "drag": self.drag,
            "drag_quadratic": self.drag_quadratic,
            "accel_ext": self.accel_ext,
            "has_rates": self.has_rates,
            "stderr": {k: json_stderr(v) for k, v in self.stderr.items()},
        }

    @classmethod
    def from_state(cls, st: dict[str, Any]) -> AttitudeLoop:
        """The loop from `to_state`'s dict (read back from JSON)."""
        vec = {k: np.asarray(st[k], dtype=float) for k in st if k not in ("has_rates", "stderr")}
        stderr = {k: from_json_stderr(v) for k, v in st["stderr"].items()}
        return cls(**vec, has_rates=bool(st["has_rates"]), stderr=stderr)

    def coefficients(self, lags: tuple[float, float]) -> dict[str, Any]:
        """model.json coefficients of the loop, with standard errors."""
        se = self.stderr
        out = {
            f"thrust_k{j}_m_s2": coefficient(
                self.thrust_coef[j],
                None if se.get("thrust_coef") is None else se["thrust_coef"][j],
                f"m/s^2 at collective thrust u1 normalised to [0, 1] (u1^{j})",
            )
            for j in range(3)
        }
        units = {"kp": "1/s^2", "kd": "1/s", "kff": "1/s", "bias": "rad/s^2"}
        for name, unit in units.items():
            out[f"loop_{name}"] = coefficient(
                getattr(self, name), json_stderr(se.get(name)), f"{unit}, per axis roll, pitch, yaw"
            )
        out["thrust_lag_s"] = coefficient(lags[0], None, "s (first-order lag of u1)")
        out["setpoint_lag_s"] = coefficient(lags[1], None, "s (first-order lag of qsp, wsp)")
        out["drag_per_s"] = coefficient(self.drag, se.get("drag"), "1/s, body FRD")
        out["drag_quadratic_per_m"] = coefficient(
            self.drag_quadratic, se.get("drag_quadratic"), "1/m, body FRD"
        )
        out["accel_ext_m_s2"] = coefficient(self.accel_ext, None, "m/s^2 NED, mean of flights")
        return out
