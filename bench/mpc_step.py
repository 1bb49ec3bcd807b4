"""Benchmark: one MPC step of `sysid control` solved three ways, in the same run.

The problem: the simulator's true grey-box model of generic_x without motor lag
(`GreyBox.from_params`, so CasADi can write the same dynamics symbolically), flown by
sysid's MPC (`sysid.control.MpcController` with its default `MpcSettings`: 15 steps of 40 ms,
Bryson's weights) along a figure eight in an 8.5 m/s wind for `FLY_S`; the tracking problem
of the next step (from the measured state, the reference ahead, the controller's warm start)
is then solved:

(a) by sysid's SCP (`solve_tracking`) to convergence, from the warm start;
(b) by do-mpc (CasADi + IPOPT) on the same discrete (forward-Euler) model, horizon, bounds
    and cost (the previous command is an extra state, so that the rate term is the same),
    from the warm start's first command; ``make_step`` timed;
(c) by sysid's real-time step: one SCP iteration from the warm start, as the controller runs.

Every cost is re-evaluated by the model's rollout of that method's controls
(`TrackingProblem.cost`). Targets: (a) within 3x of (b)'s time at a cost within 1 % of (b)'s;
(c)'s cost gap to (b) is reported. Then adaptive MPC flies each network family
(`networks_in_flight`: nn-bansal, nn-deep, hybrid, nn-adaptive) with qp and with SLSQP
subproblems, fitted on the README's calm simulated flights, over `sysid control`'s default
20 s: the p95 step processor and wall time against the 20 ms period and the tracking error in
calm air and at 12.1 m/s, and whether issue 25's rule holds (printed, not in the exit code).
Exits 1 if a target is missed, 2 without do-mpc. Run as ``python bench/mpc_step.py``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

from scp import casadi_dynamics  # noqa: E402

from sysid.control import ModelCommands, MpcController, MpcSettings, reference_states  # noqa: E402
from sysid.models import GreyBox  # noqa: E402
from sysid.sim import StepPlant, simulate  # noqa: E402
from sysid.sim.trajectories import make_trajectory  # noqa: E402
from sysid.sim.truth import greybox_parameters  # noqa: E402
from sysid.sim.wind import WindConfig  # noqa: E402
from sysid.trajopt import TrackingProblem, solve_tracking  # noqa: E402
from sysid.vehicles import load_vehicle  # noqa: E402

RATE_HZ = 50.0
FLY_S = 4.0
REPEATS = 5
TARGET_TIME_RATIO = 3.0
COST_TOLERANCE = 0.01


def make_problem() -> tuple[GreyBox, TrackingProblem, MpcController]:
    """The true model, the MPC's problem after `FLY_S` of closed loop, and the controller."""
    params = simulate(duration_s=0.2, trajectory="hover", motor_lag=False).params
    model = GreyBox.from_params(**greybox_parameters(params))
    vehicle = load_vehicle("generic_x")
    period = 1.0 / RATE_HZ
    settings = MpcSettings()
    n = round(FLY_S * RATE_HZ)
    traj = make_trajectory("figure8", FLY_S + 2.0)
    ref = traj.sample(np.arange(n + settings.horizon_steps * settings.stride + 1) * period)
    states = reference_states(ref)
    plant = StepPlant.start(
        vehicle, position_m=ref.pos_m[0], duration_s=FLY_S + 1.0, motor_lag=False,
        wind=WindConfig.of_speed(8.5), seed=1,
    )  # fmt: skip
    commands = ModelCommands.of(model, vehicle)
    hover = states[0].copy()
    hover[3:] = 0.0
    measurement = plant.measure()
    u0 = commands.hover(model, hover, measurement.vbat_v)
    ctrl = MpcController(model, commands, states, u0, period, settings=settings)
    for j in range(n):
        plant.advance(commands.raw(ctrl.step(j, measurement)), period)
        measurement = plant.measure()
    return model, ctrl.problem(n, measurement), ctrl


def run_sysid(model: GreyBox, problem: TrackingProblem, warm: np.ndarray, max_iter: int) -> dict:
    times, result = [], None
    for _ in range(REPEATS):
        started = time.perf_counter()
        result = solve_tracking(
            problem.model, problem, initial_controls=warm, max_iter=max_iter, stall_tol=None,
            radius=1.0, ftol=1e-10 if max_iter > 1 else 1e-5,
        )  # fmt: skip
        times.append(time.perf_counter() - started)
    assert result is not None
    return {
        "time_s": statistics.median(times),
        "controls": result.controls,
        "note": f"{result.status.name}, {result.iterations} iteration(s)",
    }


def run_do_mpc(model: GreyBox, problem: TrackingProblem, warm: np.ndarray) -> dict:
    import casadi as ca
    import do_mpc

    f = casadi_dynamics(ca, model)
    n_h, m_c, dt = problem.steps, problem.n_controls, problem.dt_s
    exo = problem.inputs[0].copy()
    started = time.perf_counter()
    dm = do_mpc.model.Model("discrete")
    x = dm.set_variable("_x", "x", (12, 1))
    prev = dm.set_variable("_x", "prev", (m_c, 1))  # the previous command, for the rate term
    u = dm.set_variable("_u", "u", (m_c, 1))
    ref = dm.set_variable("_tvp", "ref", (12, 1))
    on = dm.set_variable("_tvp", "on", (1, 1))  # 0 at the first stage: J starts at n = 1
    u_full = ca.SX(ca.DM(exo))
    for j, col in enumerate(problem.control_index):
        u_full[int(col)] = u[j]
    dm.set_rhs("x", x + dt * f(x, u_full))
    dm.set_rhs("prev", u)
    dm.setup()
    mpc = do_mpc.controller.MPC(dm)
    mpc.settings.n_horizon = n_h
    mpc.settings.t_step = dt
    mpc.settings.store_full_solution = False
    mpc.settings.nlpsol_opts = {
        "ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-10,
    }  # fmt: skip
    w = ca.DM(1.0 / problem.state_scale)
    span = ca.DM(problem.span)
    # do-mpc's lterm at stage k sees x_k and u_k: the tracking term of x_k (k >= 1) and the
    # rate term of u_k - u_{k-1} (k >= 1), each /N as in J; mterm the last state's.
    track = ca.sumsqr((x - ref) * w) / n_h
    rate = problem.rate_weight * ca.sumsqr((u - prev) / span) / n_h
    mpc.set_objective(lterm=on * (track + rate), mterm=track)
    mpc.set_rterm(u=0.0)
    mpc.bounds["lower", "_u", "u"] = problem.lower
    mpc.bounds["upper", "_u", "u"] = problem.upper
    template = mpc.get_tvp_template()

    def tvp(_t_now: float):  # noqa: ANN202 - do-mpc's structure
        for k in range(n_h + 1):
            template["_tvp", k, "ref"] = problem.reference[k]
            template["_tvp", k, "on"] = 0.0 if k == 0 else 1.0
        return template

    mpc.set_tvp_fun(tvp)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mpc.setup()
    setup_s = time.perf_counter() - started
    x0 = np.concatenate([problem.initial_state, warm[0]])
    times = []
    for _ in range(REPEATS):
        mpc.reset_history()
        mpc.x0 = x0
        mpc.u0 = warm[0]
        mpc.set_initial_guess()
        started = time.perf_counter()
        mpc.make_step(x0)
        times.append(time.perf_counter() - started)
    controls = np.array([np.array(mpc.opt_x_num["_u", k, 0]).ravel() for k in range(n_h)])
    status = mpc.solver_stats
    return {
        "time_s": statistics.median(times),
        "controls": problem.clip(controls),
        "note": f"{status['return_status']}, {status['iter_count']} iterations; built in "
        f"{setup_s:.2f} s",
    }


def main() -> int:
    model, problem, ctrl = make_problem()
    warm = ctrl.plan.copy()
    try:
        import do_mpc  # noqa: F401
    except ImportError:
        print("do-mpc is not installed (pip install -e '.[bench]'): nothing to compare with")
        networks_in_flight()
        return 2
    rows = {
        "sysid converged": run_sysid(model, problem, warm, max_iter=50),
        "do-mpc (IPOPT)": run_do_mpc(model, problem, warm),
        "sysid real-time step": run_sysid(model, problem, warm, max_iter=1),
    }
    costs = {name: problem.cost(row["controls"]) for name, row in rows.items()}
    ref_cost, ref_time = costs["do-mpc (IPOPT)"], rows["do-mpc (IPOPT)"]["time_s"]
    print(
        f"MPC step: N = {problem.steps} steps of {problem.dt_s * 1e3:.0f} ms, "
        f"{problem.n_controls} commands, warm start cost {problem.cost(warm):.6g}"
    )
    print(f"{'method':22s} {'time (ms)':>10s} {'x do-mpc':>9s} {'cost J':>12s} {'gap':>9s}  note")
    for name, row in rows.items():
        gap = costs[name] / ref_cost - 1.0
        print(
            f"{name:22s} {row['time_s'] * 1e3:10.2f} {row['time_s'] / ref_time:9.2f} "
            f"{costs[name]:12.6g} {gap:+9.2%}  {row['note']}"
        )
    ratio = rows["sysid converged"]["time_s"] / ref_time
    gap = costs["sysid converged"] / ref_cost - 1.0
    ok = ratio <= TARGET_TIME_RATIO and gap <= COST_TOLERANCE
    print(
        f"target: sysid converged within {TARGET_TIME_RATIO:g}x do-mpc's time ({ratio:.2f}x) at "
        f"a cost within {COST_TOLERANCE:.0%} ({gap:+.2%}): {'met' if ok else 'MISSED'}"
    )
    rt_gap = costs["sysid real-time step"] / ref_cost - 1.0
    print(f"real-time step: cost gap {rt_gap:+.4%} to do-mpc's optimum")
    networks_in_flight()
    return 0 if ok else 1


NETWORKS = ("nn-bansal", "nn-deep", "hybrid", "nn-adaptive")
NETWORK_FLY_S = 20.0  # sysid control's default duration
PERIOD_S = 1.0 / RATE_HZ
GUSTY_M_S = 12.1
# the README's calm training flights (`sysid.sim.export.calm_training_requests`)
TRAIN_S = 40.0
MOTOR_LAG_S = 0.03  # generic_x's motor time constant, for the networks without physics


def calm_flights(folder: Path) -> list:
    """The README's calm training flights, simulated as CSV logs and ingested (as `sysid
    simulate` and `sysid ingest` do)."""
    from sysid.ingest import IngestOptions, ingest_log
    from sysid.sim.export import calm_training_requests, simulate_log

    requests = calm_training_requests(folder, TRAIN_S)
    return [ds for r in requests for ds in ingest_log(simulate_log(r), IngestOptions()).datasets]


def networks_in_flight() -> None:
    """Adaptive MPC on each network family in closed loop, qp against SLSQP subproblems:
    p95 step processor and wall time against the 20 ms period, and tracking in calm air and
    at 12.1 m/s with the default gusts, over `sysid control`'s default 20 s, with issue 25's
    rule (no crash, p95 processor time <= 20 ms, RMSE at 12.1 m/s <= max(2x calm, 10 cm)). The
    networks (default sizes, 60 epochs; nn-bansal and nn-deep with the motors' lag) are
    fitted on the README's calm flights (`calm_flights`; the test,
    ``tests/control/test_network_mpc.py``, flies the same for less time)."""
    import tempfile

    from sysid.control import fly
    from sysid.models import ALL_MODELS

    with tempfile.TemporaryDirectory() as folder:
        training = calm_flights(Path(folder))
    vehicle = load_vehicle("generic_x")
    print(
        f"adaptive MPC on the networks, figure eight for {NETWORK_FLY_S:g} s at 50 Hz "
        f"(period {PERIOD_S * 1e3:.0f} ms); p95 step times in ms"
    )
    print(
        f"  {'family':12s} {'wind':>5s} {'solver':>6s} {'cpu p95':>8s} {'wall p95':>9s} "
        f"{'pos RMSE m':>11s} {'crashed':>8s}"
    )
    for family in NETWORKS:
        params = {"max_epochs": 60, "n_threads": 1}
        if family in ("nn-bansal", "nn-deep"):
            params["input_lag_s"] = MOTOR_LAG_S
        model = ALL_MODELS[family](**params).fit(training)
        for solver in ("qp", "slsqp"):
            runs = {}
            for speed in (0.0, GUSTY_M_S):
                wind = WindConfig.of_speed(speed) if speed else None
                run, _ = fly(
                    model, vehicle, "adaptive-mpc", duration_s=NETWORK_FLY_S, wind=wind,
                    mpc=MpcSettings(solver=solver),
                )  # fmt: skip
                runs[speed] = run
                print(
                    f"  {family:12s} {speed:5.1f} {solver:>6s} {run.step_cpu_p95_s * 1e3:8.1f} "
                    f"{run.step_time_p95_s * 1e3:9.1f} {run.pos_rmse_m:11.4f} "
                    f"{'yes' if run.crashed else 'no':>8s}"
                )
            calm, gusty = runs[0.0], runs[GUSTY_M_S]
            ok = (
                not calm.crashed
                and not gusty.crashed
                and max(calm.step_cpu_p95_s, gusty.step_cpu_p95_s) <= PERIOD_S
                and gusty.pos_rmse_m <= max(2.0 * calm.pos_rmse_m, 0.10)
            )
            print(f"  {family:12s} {solver:>12s} issue 25's rule: {'met' if ok else 'MISSED'}")


if __name__ == "__main__":
    sys.exit(main())
