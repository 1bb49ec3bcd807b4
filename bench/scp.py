"""Benchmark: eq. 11 tracking by sysid's SCP against two full transcriptions of the same problem.

One tracking problem: a grey-box model fitted on one simulated flight (no motor lag, default
sensor noise, rts derivative targets, linear drag, no fitted lag), a window of N_H = 50 steps
(dt 0.01 s) of another flight (figure 8, no noise), 12 states, 4 motor commands as decision
variables (``vbat`` at its logged values), the bounds and weights of
`TrackingProblem.from_flight`, and every method starting from the logged commands (the
default of `solve_tracking`, as `scp_across_log` runs it; states: their rollout). The same
cost ``J`` (squared weighted tracking error plus the control-rate term, see
`sysid.trajopt`) is minimised three ways:

(a) `sysid.trajopt.solve_tracking` with its default ``qp`` subproblems (interior point plus
    projected-Newton polish, `sysid.trajopt.boxqp`), and (a') with SLSQP subproblems, the
    reference (median wall time of `REPEATS` each);
(b) SLSQP on the full nonlinear transcription (states and controls as variables, the Euler
    dynamics as equality constraints) with scipy's finite-difference constraint Jacobians and
    the exact gradient of the quadratic objective (once: it takes about a minute);
(c) CasADi + IPOPT on the same transcription, with the grey-box dynamics written symbolically
    (checked against ``model.derivative`` first) and exact sparse derivatives (median of
    `REPEATS` solves; building the NLP is timed separately).

Every final cost is re-evaluated by the nonlinear rollout of that method's controls
(`TrackingProblem.cost`), so the costs compare directly. Targets: (a) at least 20x faster than
(b) at an equal or lower cost, and at most (c)'s time (issue 25) at a cost within 1 % of (c)'s.
Then network windows (`network_windows`): nn-bansal, nn-deep and hybrid fitted (40 epochs, as
``bench/validate.py``) on the training flights of ``pipelines/nanobench-split.toml`` from the
shared NanoBench flights, 50-step windows every 500 samples of two held-out flights, solved
each alone with qp and with SLSQP subproblems and by CasADi + IPOPT (first `IPOPT_WINDOWS`
windows): times, qp's time over IPOPT's on the same windows (target at most 1x, qp's cost at
most 1 % above IPOPT's: a network's cost has many local minima), convergence, cost gaps. The
run exits 1 if a target is missed; without casadi it says so, skips (c) and judges (a)
against (b) only. A second, harder start from hover commands is solved by (a) and (c) and
printed beside them, without a target.

BLAS is limited to one thread (``OPENBLAS_NUM_THREADS=1`` unless set): these are small dense
problems, and on a loaded machine multi-threaded OpenBLAS makes a 200 x 200 Cholesky factor
take 0.3 s instead of 0.2 ms. Run as ``python bench/scp.py`` (``--greybox-only``: the grey-box
window alone, without the network windows).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy.optimize import minimize  # noqa: E402

from sysid.frames import GRAVITY_M_S2  # noqa: E402
from sysid.models import GreyBox  # noqa: E402
from sysid.models.greybox import motor_geometry as _geometry  # noqa: E402
from sysid.prep.derivatives import with_derivative_targets  # noqa: E402
from sysid.sim import NoiseConfig, simulate  # noqa: E402
from sysid.trajopt import TrackingProblem, solve_tracking  # noqa: E402

STEPS = 50
START = 150
REPEATS = 5
SLSQP_MAXITER = 300
TARGET_VS_SLSQP = 20.0
TARGET_VS_IPOPT = 1.0  # issue 25: the structured solver at most IPOPT's time
COST_TOLERANCE = 0.01


def make_problem() -> tuple[GreyBox, TrackingProblem]:
    train = simulate(trajectory="random_waypoints", duration_s=30.0, motor_lag=False, seed=11)
    model = GreyBox(input_lag="none", drag="linear").fit([with_derivative_targets(train.dataset)])
    test = simulate(
        trajectory="figure8", duration_s=6.0, noise=NoiseConfig.zero(), motor_lag=False, seed=5
    )
    return model, TrackingProblem.from_flight(model, test.dataset, START, STEPS)


def guesses(model: GreyBox, problem: TrackingProblem) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Initial controls and their rollout: the logged commands, and hover."""
    hover = np.tile(model.hover_input()[problem.control_index], (problem.steps, 1))
    out = {}
    for name, controls in (("logged", problem.logged_controls), ("hover", hover)):
        controls = problem.clip(controls)
        out[name] = (controls, problem.rollout(controls)[0])
    return out


# -- (a) sysid's SCP --------------------------------------------------------------------------


def run_scp(
    model: GreyBox, problem: TrackingProblem, guess: np.ndarray, solver: str = "qp"
) -> dict:
    times, res = [], None
    for _ in range(REPEATS):
        res = solve_tracking(model, problem, initial_controls=guess, solver=solver)
        times.append(res.wall_time_s)
    return {
        "time_s": statistics.median(times),
        "controls": res.controls,
        "note": f"{res.status.name}, {res.iterations} iterations, {res.rejected} rejected, "
        f"{res.subproblem_iterations} {solver} subproblem iterations",
    }


# -- the full transcription -------------------------------------------------------------------


class Transcription:
    """Variables ``[s(1..N) (N x 12), u(0..N-1) (N x m_c)]``; ``s(0)`` fixed."""

    def __init__(self, problem: TrackingProblem) -> None:
        self.p = problem
        self.n_s = problem.steps * 12
        self.n_u = problem.steps * problem.n_controls

    def split(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = self.p
        states = np.vstack([p.initial_state, v[: self.n_s].reshape(p.steps, 12)])
        return states, v[self.n_s :].reshape(p.steps, p.n_controls)

    def pack(self, states: np.ndarray, controls: np.ndarray) -> np.ndarray:
        return np.concatenate([states[1:].ravel(), controls.ravel()])

    def objective(self, v: np.ndarray) -> tuple[float, np.ndarray]:
        p = self.p
        states, controls = self.split(v)
        w2 = 1.0 / p.state_scale**2
        e = states[1:] - p.reference[1:]
        d = np.diff(controls, axis=0) / p.span
        value = float(np.sum(e * e * w2)) / p.steps + p.rate_weight * float(np.sum(d * d)) / (
            p.steps
        )
        grad_s = 2.0 * e * w2 / p.steps
        grad_u = np.zeros_like(controls)
        dd = 2.0 * p.rate_weight * d / p.span / p.steps
        grad_u[1:] += dd
        grad_u[:-1] -= dd
        return value, np.concatenate([grad_s.ravel(), grad_u.ravel()])

    def defects(self, v: np.ndarray) -> np.ndarray:
        p = self.p
        states, controls = self.split(v)
        model_u = p.inputs.copy()
        model_u[:, p.control_index] = controls
        f = p.model.derivative(states[:-1], model_u)
        return (states[1:] - states[:-1] - p.dt_s * f).ravel()


def run_slsqp(problem: TrackingProblem, guess_u: np.ndarray, guess_s: np.ndarray) -> dict:
    tr = Transcription(problem)
    box = list(zip(problem.lower, problem.upper, strict=True))
    bounds = [(None, None)] * tr.n_s + box * problem.steps
    started = time.perf_counter()
    res = minimize(
        tr.objective,
        tr.pack(guess_s, guess_u),
        jac=True,
        method="SLSQP",
        bounds=bounds,
        constraints=[{"type": "eq", "fun": tr.defects}],  # Jacobian by finite differences
        options={"maxiter": SLSQP_MAXITER, "ftol": 1e-12},
    )
    elapsed = time.perf_counter() - started
    _, controls = tr.split(res.x)
    return {
        "time_s": elapsed,
        "controls": problem.clip(controls),
        "note": f"{res.message} ({res.nit} iterations, max defect "
        f"{np.max(np.abs(tr.defects(res.x))):.1e})",
    }


# -- (c) CasADi + IPOPT -----------------------------------------------------------------------


def casadi_dynamics(ca, model: GreyBox):  # noqa: ANN001, ANN201 - casadi is optional
    """``f(s, u)`` of the grey-box model as a CasADi Function (motor controls)."""
    s = ca.SX.sym("s", 12)
    u = ca.SX.sym("u", len(model.input_columns))
    vehicle = model.vehicle_
    n_mot = vehicle.n_motors
    span = vehicle.command_max - vehicle.command_min
    k0, k1, k2 = (float(k) for k in model.thrust_coef_)
    c = (u[:n_mot] - vehicle.command_min) / span
    gain = ca.DM(getattr(model, "motor_gain_", np.ones(n_mot)))
    a = gain * (k0 + k1 * c + k2 * c**2)
    if "vbat" in model.input_columns:
        vbat = u[model.input_columns.index("vbat")]
        mode = getattr(model, "vbat_mode_", "power")
        if mode == "power":
            a = a * (vbat / model.vbat_ref_v_) ** model.vbat_exponent_
        elif mode == "offset":
            a = a + model.vbat_offset_ * (vbat - model.vbat_ref_v_)
    geometry = ca.DM(_geometry(vehicle))
    thrust = ca.sum1(a)
    v, w = s[3:6], s[9:12]
    # the output-error fit's terms, as sysid.models.greybox._predict.derivative adds them
    alpha = (
        ca.DM(model.moment_gain_) * (geometry @ a)
        + ca.DM(model.moment_offset_)
        - ca.DM(model.rate_damping_per_s_) * w
    )
    roll, pitch, yaw = s[6], s[7], s[8]
    cr, sr, cp, sp, cy, sy = (
        ca.cos(roll),
        ca.sin(roll),
        ca.cos(pitch),
        ca.sin(pitch),
        ca.cos(yaw),
        ca.sin(yaw),
    )
    rot = ca.vertcat(
        ca.horzcat(cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
        ca.horzcat(sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
        ca.horzcat(-sp, cp * sr, cp * cr),
    )
    vb = rot.T @ v
    q = ca.DM(model.drag_per_s_) * vb
    if np.any(model.drag_quadratic_per_m_):
        q = q + ca.DM(model.drag_quadratic_per_m_) * ca.fabs(vb) * vb
    tilt = ca.DM([*getattr(model, "thrust_tilt_", np.zeros(2)), 1.0])  # thrust along -R t
    accel = -thrust * (rot @ tilt) - rot @ q + ca.DM(model.accel_ext_m_s2_)
    accel[2] += GRAVITY_M_S2
    tp = sp / cp
    e_mat = ca.vertcat(
        ca.horzcat(1, sr * tp, cr * tp), ca.horzcat(0, cr, -sr), ca.horzcat(0, sr / cp, cr / cp)
    )
    inertia = ca.DM(model.inertia_kg_m2_)
    w_dot = alpha - ca.cross(w, inertia * w) / inertia
    return ca.Function("f", [s, u], [ca.vertcat(v, accel, e_mat @ w, w_dot)])


def run_ipopt(
    ca,  # noqa: ANN001 - casadi is optional
    model: GreyBox,
    problem: TrackingProblem,
    guess_u: np.ndarray,
    guess_s: np.ndarray,
) -> dict:
    f = casadi_dynamics(ca, model)
    rng = np.random.default_rng(3)
    s_test = problem.reference[:-1] + rng.normal(0.0, 0.05, (problem.steps, 12))
    u_test = problem.inputs.copy()
    u_test[:, problem.control_index] += rng.normal(0.0, 0.02, guess_u.shape)
    symbolic = np.array(f.map(problem.steps)(s_test.T, u_test.T)).T
    mismatch = float(np.max(np.abs(symbolic - model.derivative(s_test, u_test))))
    if mismatch > 1e-9:
        raise SystemExit(f"CasADi dynamics differ from model.derivative by {mismatch:.2e}")

    started = time.perf_counter()
    n_h, m_c = problem.steps, problem.n_controls
    x = ca.SX.sym("x", 12, n_h)
    uc = ca.SX.sym("u", m_c, n_h)
    exo = ca.DM(problem.inputs.T)
    u_full = ca.SX(exo)
    for j, col in enumerate(problem.control_index):
        u_full[int(col), :] = uc[j, :]
    prev = ca.horzcat(ca.DM(problem.initial_state), x[:, :-1])
    defects = x - prev - problem.dt_s * f.map(n_h)(prev, u_full)
    w = ca.DM(1.0 / problem.state_scale)
    e = (x - ca.DM(problem.reference[1:].T)) * ca.repmat(w, 1, n_h)
    d = (uc[:, 1:] - uc[:, :-1]) / ca.repmat(ca.DM(problem.span), 1, n_h - 1)
    cost = (ca.sumsqr(e) + problem.rate_weight * ca.sumsqr(d)) / n_h
    nlp = {"x": ca.vertcat(ca.vec(x), ca.vec(uc)), "f": cost, "g": ca.vec(defects)}
    solver = ca.nlpsol(
        "tracking", "ipopt", nlp, {"print_time": False, "ipopt": {"print_level": 0, "tol": 1e-10}}
    )
    n_x = 12 * n_h
    lbx = np.concatenate([np.full(n_x, -np.inf), np.tile(problem.lower, n_h)])
    ubx = np.concatenate([np.full(n_x, np.inf), np.tile(problem.upper, n_h)])
    x0 = np.concatenate([guess_s[1:].ravel(), guess_u.ravel()])  # column-major = row-major .T
    setup_s = time.perf_counter() - started
    times, sol = [], None
    for _ in range(REPEATS):
        started = time.perf_counter()
        sol = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=0.0, ubg=0.0)
        times.append(time.perf_counter() - started)
    stats = solver.stats()
    controls = np.array(sol["x"][n_x:]).reshape(n_h, m_c)
    return {
        "time_s": statistics.median(times),
        "controls": problem.clip(controls),
        "note": f"{stats['return_status']}, {stats['iter_count']} iterations; NLP built in "
        f"{setup_s:.3f} s; f matches model.derivative to {mismatch:.1e}",
    }


# -- network windows on NanoBench ------------------------------------------------------------

NANOBENCH = Path(__file__).resolve().parents[2] / "shared" / "data" / "nanobench"
NETWORKS = ("nn-bansal", "nn-deep", "hybrid")
NETWORK_EPOCHS = 40  # as bench/validate.py fits them
NETWORK_FLIGHTS = 2  # held-out flights of pipelines/nanobench-split.toml, windows every 500
# IPOPT through Python callbacks with a limited-memory Hessian takes 2-3 minutes per network
# window (hundreds of iterations): it is run on the first windows of each family only.
IPOPT_WINDOWS = 2


def network_windows() -> bool:
    """qp against SLSQP subproblems and CasADi + IPOPT on network windows of held-out NanoBench
    flights, the networks fitted on the split's training flights; same windows, same starts.
    True where qp meets its target against IPOPT on every network (or IPOPT is missing)."""
    if not NANOBENCH.is_dir():
        print(f"network windows: {NANOBENCH} not found, skipped")
        return True
    import tempfile

    import torch

    from sysid.fit import fit_models, read_split
    from sysid.ingest import IngestOptions, ingest_log
    from sysid.models import load_model
    from sysid.validate.scp import _window_starts

    torch.set_num_threads(1)
    logs = sorted(NANOBENCH.glob("*.csv"))
    data = [ds for log in logs for ds in ingest_log(log, IngestOptions(deriv="savgol")).datasets]
    split = Path(__file__).resolve().parents[1] / "pipelines" / "nanobench-split.toml"
    chosen = read_split(split).select(data, [str(p) for p in logs])
    held = chosen.val[:NETWORK_FLIGHTS]
    epochs = {name: {"max_epochs": NETWORK_EPOCHS} for name in NETWORKS}
    with tempfile.TemporaryDirectory() as tmp:
        for name in NETWORKS:
            fit_models(chosen.train, chosen.val, name, f"{tmp}/{name}", params=epochs)
        models = {name: load_model(f"{tmp}/{name}") for name in NETWORKS}
    try:
        import casadi as ca
    except ImportError:
        ca = None
    print(
        f"network windows: NanoBench, {len(chosen.train)} training flights, 50-step windows "
        f"every 500 samples of {len(held)} held-out flights, each solved alone from the logged "
        f"commands: sysid SCP with qp and with SLSQP subproblems, and CasADi + IPOPT on the "
        "full transcription (the network through a callback with its exact Jacobians, "
        f"limited-memory Hessian, first {IPOPT_WINDOWS} windows); median time per window and "
        "cost gaps of qp"
    )
    print(f"  {'family':10s} {'windows':>7s} {'qp s':>7s} {'SLSQP s':>8s} {'IPOPT s':>8s} "
          f"{'qp/IPOPT':>9s} {'conv qp':>8s} {'gap to SLSQP':>13s} "
          f"{'gap to IPOPT med/max':>21s}")  # fmt: skip
    ok = True
    for name, model in models.items():
        problems = [
            TrackingProblem.from_flight(model, ds, int(s), STEPS)
            for ds in held
            for s in _window_starts(ds.n_samples, STEPS, 500)
        ]
        rows = {"qp": [], "slsqp": [], "ipopt": []}
        for k, problem in enumerate(problems):
            for solver in ("qp", "slsqp"):
                res = solve_tracking(model, problem, solver=solver)
                rows[solver].append((res.wall_time_s, res.cost, res.success))
            if ca is not None and k < IPOPT_WINDOWS:
                r = run_ipopt_network(ca, problem)
                rows["ipopt"].append((r["time_s"], problem.cost(r["controls"]), True))
        med = {k: statistics.median([t for t, _, _ in v]) if v else float("nan")
               for k, v in rows.items()}  # fmt: skip
        qp_costs = np.array([c for _, c, _ in rows["qp"]])
        gap_sl = np.median(qp_costs / np.array([c for _, c, _ in rows["slsqp"]]) - 1.0)
        ratio = float("nan")
        if rows["ipopt"]:
            gaps = qp_costs[:IPOPT_WINDOWS] / np.array([c for _, c, _ in rows["ipopt"]]) - 1.0
            ipopt_gap = f"{np.median(gaps):+.2%} / {np.max(gaps):+.2%}"
            # the same windows on both sides: qp's median over those IPOPT solved
            ratio = statistics.median([t for t, _, _ in rows["qp"][:IPOPT_WINDOWS]]) / med["ipopt"]
            # a network's cost has many local minima: qp may end lower, not more than 1 % higher
            ok &= ratio <= TARGET_VS_IPOPT and np.max(gaps) <= COST_TOLERANCE
        else:
            ipopt_gap = "casadi missing"
        conv = np.mean([success for _, _, success in rows["qp"]])
        print(
            f"  {name:10s} {len(problems):7d} {med['qp']:7.3f} {med['slsqp']:8.3f} "
            f"{med['ipopt']:8.3f} {ratio:8.2f}x {conv:8.2f} {gap_sl:+13.2%} {ipopt_gap:>21s}"
        )
    print(
        f"  qp/IPOPT: qp's median time over IPOPT's on the same windows (target <= "
        f"{TARGET_VS_IPOPT:g}x, qp's cost at most {COST_TOLERANCE:.0%} above IPOPT's)"
    )
    return ok


def run_ipopt_network(ca, problem: TrackingProblem) -> dict:  # noqa: ANN001 - casadi optional
    """CasADi + IPOPT on the full transcription of a network window: the dynamics through a
    `casadi.Callback` of ``model.derivative`` with the exact (piecewise-constant) Jacobians of
    ``model.jacobians`` as its derivative, and a limited-memory Hessian; the input lag as
    linear states. Timed without building the NLP."""
    n_h, m_c = problem.steps, problem.n_controls
    dynamics = _NetworkDynamics(ca, problem)
    x = ca.MX.sym("x", 12, n_h)
    uc = ca.MX.sym("u", m_c, n_h)
    rows = []
    lag = ca.DM(problem.lag_state0)
    poles = ca.DM(problem.poles)
    for n in range(n_h):
        seen = ca.vertcat(*[lag[j] if problem.lagged[j] else uc[j, n] for j in range(m_c)])
        rows.append(seen)
        lag = poles * lag + (1.0 - poles) * uc[:, n]
    inputs = ca.MX(ca.DM(problem.inputs.T))
    full = [inputs[i, :] for i in range(inputs.shape[0])]
    seen_all = ca.horzcat(*rows)
    for j, col in enumerate(problem.control_index):
        full[int(col)] = seen_all[j, :]
    u_full = ca.vertcat(*full)
    prev = ca.horzcat(ca.DM(problem.initial_state), x[:, :-1])
    defects = x - prev - problem.dt_s * dynamics(prev, u_full)
    w = ca.DM(1.0 / problem.state_scale)
    e = (x - ca.DM(problem.reference[1:].T)) * ca.repmat(w, 1, n_h)
    d = (uc[:, 1:] - uc[:, :-1]) / ca.repmat(ca.DM(problem.span), 1, n_h - 1)
    cost = (ca.sumsqr(e) + problem.rate_weight * ca.sumsqr(d)) / n_h
    nlp = {"x": ca.vertcat(ca.vec(x), ca.vec(uc)), "f": cost, "g": ca.vec(defects)}
    options = {"print_time": False, "ipopt": {
        "print_level": 0, "tol": 1e-8, "hessian_approximation": "limited-memory",
        "max_iter": 500,
    }}  # fmt: skip
    solver = ca.nlpsol("tracking", "ipopt", nlp, options)
    guess_u = problem.clip(problem.logged_controls)
    guess_s = problem.rollout(guess_u)[0]
    n_x = 12 * n_h
    lbx = np.concatenate([np.full(n_x, -np.inf), np.tile(problem.lower, n_h)])
    ubx = np.concatenate([np.full(n_x, np.inf), np.tile(problem.upper, n_h)])
    x0 = np.concatenate([guess_s[1:].ravel(), guess_u.ravel()])
    started = time.perf_counter()
    sol = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=0.0, ubg=0.0)
    elapsed = time.perf_counter() - started
    controls = np.array(sol["x"][n_x:]).reshape(n_h, m_c)
    return {"time_s": elapsed, "controls": problem.clip(controls)}


def _NetworkDynamics(ca, problem: TrackingProblem):  # noqa: ANN001, ANN202, N802
    """``F(S, U) = f`` of the model column by column (``12 x N``, ``m x N``) as a CasADi
    callback, with its Jacobian callback (block diagonal: step n's rows depend on step n)."""
    model, n_h = problem.model, problem.steps
    m = len(model.input_columns)

    def block_sparsity(width: int):  # noqa: ANN202
        rows = [n * 12 + i for n in range(n_h) for j in range(width) for i in range(12)]
        cols = [n * width + j for n in range(n_h) for j in range(width) for i in range(12)]
        return ca.Sparsity.triplet(12 * n_h, width * n_h, rows, cols)

    class Jacobian(ca.Callback):
        def __init__(self, name: str, opts: dict) -> None:
            ca.Callback.__init__(self)
            self.construct(name, opts)

        def get_n_in(self) -> int:
            return 3

        def get_n_out(self) -> int:
            return 2

        def get_sparsity_in(self, i: int):  # noqa: ANN201
            return ca.Sparsity.dense(12 if i != 1 else m, n_h)

        def get_sparsity_out(self, i: int):  # noqa: ANN201
            return block_sparsity(12 if i == 0 else m)

        def eval(self, arg: list) -> list:
            a, b = model.jacobians(np.array(arg[0]).T, np.array(arg[1]).T)
            return [
                ca.DM(block_sparsity(12), a.transpose(0, 2, 1).ravel()),
                ca.DM(block_sparsity(m), b.transpose(0, 2, 1).ravel()),
            ]

    class Dynamics(ca.Callback):
        def __init__(self, name: str, opts: dict) -> None:
            ca.Callback.__init__(self)
            self.construct(name, opts)

        def get_n_in(self) -> int:
            return 2

        def get_n_out(self) -> int:
            return 1

        def get_sparsity_in(self, i: int):  # noqa: ANN201
            return ca.Sparsity.dense(12 if i == 0 else m, n_h)

        def get_sparsity_out(self, i: int):  # noqa: ANN201
            return ca.Sparsity.dense(12, n_h)

        def eval(self, arg: list) -> list:
            return [ca.DM(model.derivative(np.array(arg[0]).T, np.array(arg[1]).T).T)]

        def has_jacobian(self) -> bool:
            return True

        def get_jacobian(self, name: str, inames, onames, opts: dict):  # noqa: ANN001, ANN201
            self.jacobian_callback = Jacobian(name, opts)  # CasADi keeps no reference
            return self.jacobian_callback

    callback = Dynamics("network", {"enable_fd": False})
    _KEEP.append(callback)
    return callback


_KEEP: list = []  # the callbacks must outlive the NLPs that call them


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description="eq. 11 tracking: sysid's SCP against full transcriptions (module docstring)"
    )
    parser.add_argument(
        "--greybox-only",
        action="store_true",
        help="only the grey-box window (skip the network windows)",
    )
    args = parser.parse_args(argv)
    model, problem = make_problem()
    starts = guesses(model, problem)
    guess_u, guess_s = starts["logged"]
    print(
        f"tracking problem: N_H = {problem.steps}, 12 states, {problem.n_controls} controls "
        f"({', '.join(problem.control_columns)}), dt {problem.dt_s:g} s, grey-box model; "
        f"start from the logged commands (cost {problem.cost(guess_u):.4g}); "
        f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}, {os.cpu_count()} cores"
    )
    try:
        import casadi as ca
    except ImportError:
        ca = None
        print("casadi is not installed (pip install casadi): skipping (c) CasADi + IPOPT")
    results = {
        "(a) sysid SCP, qp subproblems": run_scp(model, problem, guess_u),
        "(a') sysid SCP, SLSQP subproblems": run_scp(model, problem, guess_u, "slsqp"),
    }
    if ca is not None:
        results["(c) CasADi + IPOPT"] = run_ipopt(ca, model, problem, guess_u, guess_s)
    results["(b) SLSQP full transcription, FD Jacobians"] = run_slsqp(problem, guess_u, guess_s)
    for name, r in results.items():
        r["cost"] = problem.cost(r["controls"])
        print(f"{name:45s} {r['time_s']:9.3f} s   cost {r['cost']:.6g}   {r['note']}")
    hover_u, hover_s = starts["hover"]
    print(f"from hover commands (cost {problem.cost(hover_u):.4g}), no target:")
    extra = {"(a) sysid SCP, qp subproblems": run_scp(model, problem, hover_u)}
    if ca is not None:
        extra["(c) CasADi + IPOPT"] = run_ipopt(ca, model, problem, hover_u, hover_s)
    for name, r in extra.items():
        cost = problem.cost(r["controls"])
        print(f"  {name:43s} {r['time_s']:9.3f} s   cost {cost:.6g}   {r['note']}")

    a = results["(a) sysid SCP, qp subproblems"]
    a_slsqp = results["(a') sysid SCP, SLSQP subproblems"]
    print(
        f"(a') / (a) time: {a_slsqp['time_s'] / a['time_s']:.2f}x, cost (a) / (a') - 1: "
        f"{a['cost'] / a_slsqp['cost'] - 1.0:+.2e}"
    )
    b = results["(b) SLSQP full transcription, FD Jacobians"]
    ok = True
    speedup = b["time_s"] / a["time_s"]
    cost_ok = a["cost"] <= b["cost"] * (1.0 + 1e-9)
    print(
        f"(b) / (a) time: {speedup:.1f}x (target >= {TARGET_VS_SLSQP:g}x), cost (a) / (b) "
        f"{a['cost'] / b['cost']:.4f} (target <= 1)"
    )
    ok &= speedup >= TARGET_VS_SLSQP and cost_ok
    if ca is not None:
        c = results["(c) CasADi + IPOPT"]
        ratio = a["time_s"] / c["time_s"]
        rel = a["cost"] / c["cost"] - 1.0
        print(
            f"(a) / (c) time: {ratio:.2f}x (target <= {TARGET_VS_IPOPT:g}x), cost (a) / (c) - 1: "
            f"{rel:+.2%} (target within {COST_TOLERANCE:.0%})"
        )
        ok &= ratio <= TARGET_VS_IPOPT and abs(rel) <= COST_TOLERANCE
    if not args.greybox_only:
        ok &= network_windows()
    print("all targets met" if ok else "TARGET MISSED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
