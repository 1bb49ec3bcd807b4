"""Rate-loop gains for PX4 and ArduPilot designed on a grey-box's angular dynamics.

Per axis the plant is the grey-box linearised at hover, seen from the rate controller's
output: ``w_dot = b lag(u)``, with ``b`` the angular acceleration per unit of normalised torque
through the autopilot's mixer and thrust linearisation (`sysid.autopilot.output`) and the
model's thrust map and moment gains, and ``lag`` the identified first-order motor lag. The
grey-box fits no pure delay, so the only delay is the loop's own sample hold. The plant is
discretised (zero-order hold) at the autopilot's loop rate and closed by the autopilot's law
(`sysid.autopilot.laws.axis_law`, the same functions the simulator flies).

The rule, per axis: the integral's zero at a quarter of the crossover, no feed-forward, and P
and D solved so that the loop crosses 0 dB at the target crossover with a 60 degree phase
margin (D = 0 where the margin needs none, and on yaw, as both autopilots' defaults). The
target crossover is ``1 / (2 tau)`` rad/s (tau the motor time constant; a first-order lag
keeps its phase loss to 27 degrees there), at most a twentieth of the loop rate, or the
`bandwidth_hz` asked; it is lowered in steps of 15 % until the loop has a 55 degree phase
margin and a 6 dB gain margin, and the result says so.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass, field
from typing import Any

import control
import numpy as np

from sysid.autopilot import (
    AXES,
    STEP_WINDOW_S,
    AxisGains,
    LoopSetup,
    TunedGains,
    axis_law,
    default_setup,
    step_metrics,
)
from sysid.autopilot.params import AP_EXPO_DEFAULT, AP_SPIN_MAX_DEFAULT, AP_SPIN_MIN_DEFAULT
from sysid.errors import SysidError
from sysid.models import DynamicsModel, GreyBox, GreyBoxWind

__all__ = ["AxisDesign", "TuneError", "TuneResult", "tune_model"]

PHASE_MARGIN_TARGET_DEG = 60.0
PHASE_MARGIN_MIN_DEG = 55.0
GAIN_MARGIN_MIN_DB = 6.0
INTEGRAL_ZERO_FRACTION = 0.25
BANDWIDTH_RULE = (
    "crossover 1/(2 tau) rad/s (tau the identified motor time constant), at most loop rate/20, "
    "lowered by 15 % steps until phase margin >= 55 deg and gain margin >= 6 dB; P and D put a "
    "60 deg phase margin at the crossover (no D on yaw), the integral zero at crossover/4, no "
    "feed-forward"
)
THRUST_CURVE_TOLERANCE = 0.05


class TuneError(SysidError, ValueError):
    """A model cannot give rate-loop gains (wrong family, unidentified moment gains...)."""


@dataclass(frozen=True)
class AxisDesign:
    """One axis's design and its predicted loop.

    Attributes
    ----------
    axis
        ``roll``, ``pitch`` or ``yaw``.
    gains
        The autopilot's gains.
    plant_gain_rad_s2
        ``b``: angular acceleration (rad/s^2) per unit of normalised torque at hover.
    lag_s, delay_s
        Motor time constant and pure delay (s) of the plant.
    crossover_hz, phase_margin_deg, gain_margin_db
        The loop's gain crossover and margins (inf dB: no phase crossover).
    rise_time_s, overshoot_pct, settling_time_s
        The predicted response of the rate to a setpoint step (10-90 % rise).
    bode
        ``freq_hz``, ``mag_db``, ``phase_deg`` of the open loop.
    step
        ``t_s``, ``rate_deg_s``: the predicted response to the stated step.
    notes
        What the rule changed (a lowered crossover...).
    """

    axis: str
    gains: AxisGains
    plant_gain_rad_s2: float
    lag_s: float
    delay_s: float
    crossover_hz: float
    phase_margin_deg: float
    gain_margin_db: float
    rise_time_s: float
    overshoot_pct: float
    settling_time_s: float
    bode: dict[str, list[float]]
    step: dict[str, list[float]]
    notes: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class TuneResult:
    """Gains for one autopilot with the predicted loop of each axis.

    Attributes
    ----------
    tuned
        The gains file's content.
    axes
        One `AxisDesign` per axis.
    step_deg_s
        The step of the predicted (and simulated) responses (deg/s).
    linearisation
        Per parameter: the value the model's thrust curve suggests, the autopilot's default,
        whether they differ, and why.
    notes
        Assumptions and findings.
    """

    tuned: TunedGains
    axes: tuple[AxisDesign, ...]
    step_deg_s: float
    linearisation: dict[str, dict[str, Any]]
    notes: list[str]

    def to_json(self) -> dict[str, Any]:
        """The JSON of ``sysid tune --json``."""
        return {
            "autopilot": self.tuned.autopilot,
            "loop_rate_hz": self.tuned.setup.loop_rate_hz,
            "bandwidth_rule": BANDWIDTH_RULE,
            "step_deg_s": self.step_deg_s,
            "parameters": self.tuned.parameters(),
            "linearisation": self.linearisation,
            # no phase crossover (an infinite gain margin), a step that never settles: null
            "axes": {a.axis: _finite_or_none(asdict(a)) for a in self.axes},
            "notes": self.notes,
        }


def _finite_or_none(value: Any) -> Any:
    """`value` with every non-finite float, at any depth, replaced by None (JSON null)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite_or_none(v) for v in value]
    return value


def _greybox(model: DynamicsModel, source: str) -> GreyBox:
    """The grey-box inside `model`, checked: motors, moment gains identified."""
    if isinstance(model, GreyBoxWind):
        model = model.base_
    if not isinstance(model, GreyBox):
        raise TuneError(
            f"{source}: sysid tune designs on a grey-box's moment gains and motor lag; "
            f"{model.name} is another family: fit one with `sysid fit DATA -o DIR --model "
            "greybox` (or greybox-wind)"
        )
    if model.control_kind_ != "motors":
        raise TuneError(
            f"{source}: a grey-box on {model.control_kind_} controls holds no motor moments; "
            "fit it on a log with motor commands (controls kind motors)"
        )
    ident = model.identification_ or {}
    bad = [m for m in ident.get("not_identified", []) if "moment_gain" in m]
    se = np.asarray(model.params_.stderr.get("moment_gain", np.zeros(3)), dtype=float)
    gain = np.asarray(model.params_.moment_gain, dtype=float)
    for k, axis in enumerate(AXES):
        if not np.isfinite(se[k]) or gain[k] == 0:
            bad.append(f"moment_gain[{k}] ({axis}): no finite standard error")
    if bad:
        raise TuneError(
            f"{source}: the moment gains are not identified ({'; '.join(dict.fromkeys(bad))}); "
            "refit on flights that excite every axis, e.g. `sysid simulate --trajectory chirp "
            "--axis roll` (pitch, yaw) or a log with stick inputs on each axis"
        )
    return model


def _thrust_per_command(model: GreyBox, c: np.ndarray) -> np.ndarray:
    """The model's per-motor specific thrust at normalised commands (vbat at its reference)."""
    k0, k1, k2 = (float(v) for v in model.params_.thrust_coef)
    return k0 + k1 * c + k2 * c * c


def _linearisation(model: GreyBox, autopilot: str) -> dict[str, dict[str, Any]]:
    """The thrust-curve parameter the model suggests, beside the autopilot's default."""
    if autopilot == "px4":
        x = np.linspace(0.0, 1.0, 101)
        y = _thrust_per_command(model, x) / _thrust_per_command(model, np.array(1.0))
        name, default, lo = "THR_MDL_FAC", 0.0, 0.0
        extra: dict[str, dict[str, Any]] = {}
    else:
        # MOT_SPIN_MIN is where thrust starts: where the model's map leaves zero (at most
        # 0.3, ArduPilot's "high"); MOT_SPIN_MAX, where thrust saturates, a polynomial map
        # cannot tell, so it keeps its default.
        grid = np.linspace(0.0, 0.3, 301)
        off = grid[_thrust_per_command(model, grid) <= 0.0]
        spin_min = float(off.max()) if off.size else 0.0
        x = np.linspace(0.0, 1.0, 101)
        c = spin_min + (AP_SPIN_MAX_DEFAULT - spin_min) * x
        top = _thrust_per_command(model, np.array(AP_SPIN_MAX_DEFAULT))
        y = _thrust_per_command(model, c) / top
        name, default, lo = "MOT_THST_EXPO", AP_EXPO_DEFAULT, -1.0
        spin_differs = abs(spin_min - AP_SPIN_MIN_DEFAULT) > THRUST_CURVE_TOLERANCE
        extra = {
            "MOT_SPIN_MIN": {
                "value": round(spin_min, 3),
                "default": AP_SPIN_MIN_DEFAULT,
                "differs": spin_differs,
                "why": f"the model's thrust starts at output {spin_min:.2f}; the default "
                f"MOT_SPIN_MIN {AP_SPIN_MIN_DEFAULT:g} "
                + ("differs: set it to the value written" if spin_differs else "agrees"),
            },
            "MOT_SPIN_MAX": {
                "value": AP_SPIN_MAX_DEFAULT,
                "default": AP_SPIN_MAX_DEFAULT,
                "differs": False,
                "why": "MOT_SPIN_MAX kept at the default: the model's map does not show where "
                "the thrust saturates",
            },
        }
    # least squares of y = (1 - f) x + f x^2 in f
    basis = x * x - x
    value = float(np.clip(np.sum((y - x) * basis) / np.sum(basis * basis), lo, 1.0))
    differs = abs(value - default) > THRUST_CURVE_TOLERANCE
    why = (
        f"the model's thrust curve fits {name} = {value:.2f} (relative thrust "
        f"(1 - e) x + e x^2 over the output range); the default {default:g} "
        + ("differs: set it to the value written" if differs else "agrees")
    )
    entry = {"value": round(value, 3), "default": default, "differs": differs, "why": why}
    return {name: entry} | extra


def _plant_gain(model: GreyBox, tuned: TunedGains, axis: int) -> float:
    """``b``: d(angular acceleration)/d(normalised torque) at hover through the output stage."""
    stage = tuned.output_stage(model.params_.vehicle.mixer())
    hover = np.array(model.hover_input(), dtype=float)
    n = model.params_.vehicle.n_motors
    collective = stage.thrust(float(np.mean(hover[:n])))
    s = np.zeros((2, 12))
    u = np.tile(hover, (2, 1))
    delta = 0.01
    for row, sign in enumerate((1.0, -1.0)):
        torque = np.zeros(3)
        torque[axis] = sign * delta
        u[row, :n] = stage.commands(collective, torque)
    d = model.derivative(s, u)
    return float((d[0, 9 + axis] - d[1, 9 + axis]) / (2 * delta))


def _plant(b: float, lag_s: float, dt_s: float) -> control.TransferFunction:
    """``b / (s (lag s + 1))`` held over each loop step (zero-order hold)."""
    return control.c2d(control.tf([b], [lag_s, 1.0, 0.0]), dt_s, "zoh")


def _solve(
    setup: LoopSetup, axis: int, plant: control.TransferFunction, wc: float
) -> AxisGains | None:
    """P, I, D putting the phase margin target at crossover `wc` (rad/s); None if none can."""
    z = np.exp(1j * wc * setup.dt_s)
    fb = [axis_law(setup, axis, AxisGains(*unit))[1](z) for unit in np.eye(3)]
    pz = plant(z)
    ratio = INTEGRAL_ZERO_FRACTION * wc
    x, y = (fb[0] + ratio * fb[1]) * pz, fb[2] * pz
    w = np.exp(1j * (math.radians(PHASE_MARGIN_TARGET_DEG) - math.pi))
    p, d = np.linalg.solve([[x.real, y.real], [x.imag, y.imag]], [w.real, w.imag])
    if d < 0 or axis == 2:  # no D on yaw, as both autopilots' defaults
        p, d = 1.0 / abs(x), 0.0
    if p <= 0:
        return None
    return AxisGains(float(p), float(ratio * p), float(d), 0.0)


def _loop(
    setup: LoopSetup, axis: int, gains: AxisGains, plant: control.TransferFunction
) -> tuple[control.TransferFunction, control.TransferFunction]:
    """Open loop ``P C_fb`` and closed loop from the rate setpoint to the rate."""
    c_sp, c_fb = axis_law(setup, axis, gains)
    return plant * c_fb, control.feedback(plant, c_fb) * c_sp


def _design_axis(
    model: GreyBox, tuned: TunedGains, axis: int, bandwidth_hz: float | None, step_deg_s: float
) -> AxisDesign:
    setup = tuned.setup
    n = model.params_.vehicle.n_motors
    lag_s = float(np.mean(np.asarray(model.input_lag_s_, dtype=float)[:n]))
    b = _plant_gain(model, tuned, axis)
    if b <= 0:
        raise TuneError(
            f"the model's {AXES[axis]} acceleration per unit torque is {b:.3g} rad/s^2, not "
            "positive: the model's motor order or spin directions disagree with the vehicle"
        )
    plant = _plant(b, lag_s, setup.dt_s)
    cap = 2 * math.pi * setup.loop_rate_hz / 20
    wc = 2 * math.pi * bandwidth_hz if bandwidth_hz else min(0.5 / max(lag_s, 1e-3), cap)
    asked, notes = wc, []
    for _ in range(30):
        gains = _solve(setup, axis, plant, wc)
        if gains is not None:
            open_loop, closed = _loop(setup, axis, gains, plant)
            with warnings.catch_warnings():  # python-control falls back to its 'frd' method
                warnings.simplefilter("ignore", UserWarning)
                gm, pm, _, wgc = control.margin(open_loop)
            gm_db = math.inf if not np.isfinite(gm) else 20 * math.log10(gm)
            stable = bool(np.all(np.abs(control.poles(closed)) < 1.0))
            if stable and pm >= PHASE_MARGIN_MIN_DEG and gm_db >= GAIN_MARGIN_MIN_DB:
                break
        wc *= 0.85
    else:
        raise TuneError(
            f"{AXES[axis]}: no crossover down to {wc / 2 / math.pi:.2f} Hz gives a 55 deg phase "
            "margin with this autopilot's filters; check the model's motor lag"
        )
    if wc < asked * 0.999:
        notes.append(
            f"crossover lowered from {asked / 2 / math.pi:.2f} Hz to {wc / 2 / math.pi:.2f} Hz "
            "for the margins"
        )
    t = np.arange(0.0, STEP_WINDOW_S, setup.dt_s)  # the window the simulator's step measures
    _, y = control.step_response(closed, T=t)
    y = np.asarray(y).ravel() * step_deg_s
    metrics = step_metrics(t, y, step_deg_s)
    freq_hz = np.logspace(-1, math.log10(0.45 * setup.loop_rate_hz), 160)
    resp = open_loop(np.exp(2j * math.pi * freq_hz * setup.dt_s))
    return AxisDesign(
        axis=AXES[axis],
        gains=gains,
        plant_gain_rad_s2=b,
        lag_s=lag_s,
        delay_s=0.0,
        crossover_hz=float(wgc) / (2 * math.pi),
        phase_margin_deg=float(pm),
        gain_margin_db=gm_db,
        rise_time_s=metrics.rise_time_s,
        overshoot_pct=metrics.overshoot_pct,
        settling_time_s=metrics.settling_time_s,
        bode={
            "freq_hz": freq_hz.tolist(),
            "mag_db": (20 * np.log10(np.abs(resp))).tolist(),
            "phase_deg": np.degrees(np.unwrap(np.angle(resp))).tolist(),
        },
        step={"t_s": t[::4].tolist(), "rate_deg_s": y[::4].tolist()},
        notes=notes,
    )


def tune_model(
    model: DynamicsModel,
    autopilot: str,
    *,
    bandwidth_hz: float | None = None,
    step_deg_s: float = 20.0,
    loop_rate_hz: float = 400.0,
    source: str = "the model",
) -> TuneResult:
    """Rate-loop gains for `autopilot` from a grey-box's identified angular dynamics.

    Parameters
    ----------
    model
        A fitted ``greybox`` or ``greybox-wind`` on motor commands.
    autopilot
        ``px4`` or ``ardupilot``.
    bandwidth_hz
        Target crossover (Hz); None for the rule (`BANDWIDTH_RULE`).
    step_deg_s
        Size of the predicted step response (deg/s).
    loop_rate_hz
        The autopilot's rate-loop rate (Hz).
    source
        How errors name the model (its folder).
    """
    grey = _greybox(model, source)
    setup = default_setup(autopilot, loop_rate_hz)
    lin = _linearisation(grey, autopilot)
    unit = AxisGains(0.0, 0.0, 0.0)
    tuned = TunedGains(setup, (unit, unit, unit), {k: v["value"] for k, v in lin.items()})
    axes = tuple(_design_axis(grey, tuned, k, bandwidth_hz, step_deg_s) for k in range(3))
    tuned = TunedGains(setup, tuple(a.gains for a in axes), tuned.linearisation)  # type: ignore[arg-type]
    notes = [
        "the plant is the grey-box at hover: moment per unit torque through the autopilot's "
        "mixer and thrust curve, the identified motor lag; the grey-box fits no pure delay",
        "the autopilot's outputs are taken to span the vehicle's command range",
        *(v["why"] for v in lin.values() if v["differs"]),
    ]
    damping = np.asarray(grey.params_.rate_damping_per_s, dtype=float)
    if np.any(damping) or np.any(grey.params_.moment_offset):
        # effective terms of the grey-box's half-second prediction (ARCHITECTURE.md, "Grey-box:
        # output error"), not rotor physics: a rate loop's integrator takes the offset
        notes.append(
            "left out of the plant: the output-error fit's rate damping "
            f"({', '.join(f'{d:.3g}' for d in damping)} /s) and moment offset"
        )
    if autopilot == "px4":
        notes.append("MC_*RATE_K = 1: P, I and D are the parallel gains")
    return TuneResult(tuned, axes, step_deg_s, lin, notes)
