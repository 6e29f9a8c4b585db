"""Closed-loop and plant speed on scenario E1 (a benchmark: it prints figures, it asserts nothing).

1. Closed loop: ``hil.sim.runner.run(SCENARIOS["E1"], make_controller("pid"), seed=0)``, simulated
   seconds per wall second, best and median of ``--repeats`` runs (default 3).
2. Plant alone, in the same process: ``hil.sim.plant.Plant.advance`` replaying the effective
   torques ``trace.tau_eff`` of the first run, held per controller period (RK4 at the plant
   step), against ``scipy.integrate.solve_ivp`` (RK45, rtol 1e-6, atol 1e-9) integrating the
   same 8-state right-hand side ``hil.sim.plant.rhs`` piecewise per period with the same held
   torques (``rhs`` recomputes the torque-dependent slip). Printed: the speed ratio and the
   difference of the two final states (position [m], heading [rad]).

3. The truth plant (issue 19) beside the paper plant in the same run: the closed loop
   (``run(..., plant="truth")``) and each plant alone (``step_command`` replaying its own
   closed loop's torque commands and efficiencies, held per period), with the ratios truth /
   paper of the wall times (the issue's target: at most 2).

Single-threaded on one core: the BLAS/OpenMP thread counts are set to 1 before numpy is
imported and the process is pinned to one CPU (``--no-pin`` to skip).

Run from the repository root::

    python -m benchmarks.bench_closed_loop [--json] [--repeats N] [--no-pin] [--reference]
    python benchmarks/bench_closed_loop.py [--json]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
             "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402 - the thread variables must be set before numpy loads
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import scipy  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

from firmware_model.controllers import make_controller  # noqa: E402
from firmware_model.params import DEFAULT  # noqa: E402
from hil.sim.plant import Plant, rhs  # noqa: E402
from hil.sim.plants import make_plant  # noqa: E402
from hil.sim.runner import run  # noqa: E402
from hil.sim.scenarios import SCENARIOS  # noqa: E402

SCENARIO = "E1"
CONTROLLER = "pid"
RTOL = 1e-6
ATOL = 1e-9
REF_RTOL = 1e-11
REF_ATOL = 1e-13


def pin_to_one_cpu() -> int | None:
    """Restrict this process to the first CPU it may use; returns that CPU (None if n/a)."""
    if not hasattr(os, "sched_setaffinity"):
        return None
    cpu = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpu})
    return cpu


def bench_closed_loop(repeats: int, plant: str = "paper"):
    """Simulated seconds per wall second of the E1/pid closed loop on ``plant``; returns
    figures and trace."""
    scenario = SCENARIOS[SCENARIO]
    period = DEFAULT.timing.controller_period
    rates, walls = [], []
    first = None
    for _ in range(repeats):
        controller = make_controller(CONTROLLER)
        t0 = time.perf_counter()
        result = run(scenario, controller, seed=0, plant=plant)
        wall = time.perf_counter() - t0
        sim = len(result.trace.t) * period  # every recorded period is integrated once
        walls.append(wall)
        rates.append(sim / wall)
        if first is None:
            first = result
    figures = {
        "scenario": SCENARIO,
        "controller": CONTROLLER,
        "plant": plant,
        "gain_source": getattr(make_controller(CONTROLLER), "gain_source", None),
        "periods": len(first.trace.t),
        "sim_time_s": len(first.trace.t) * period,
        "wall_s": walls,
        "sim_per_wall_best": max(rates),
        "sim_per_wall_median": statistics.median(rates),
        "max_pos_err_ss_m": first.metrics.get("max_pos_err_ss_m"),
    }
    return figures, first.trace


def bench_plant(trace, repeats: int):
    """Replay trace.tau_eff through Plant.advance, held per period; best of ``repeats``."""
    params = DEFAULT
    n_sub = params.timing.substeps
    x0 = [float(v) for v in trace.state[0]]  # Python floats, as the runner's plant has
    tau = [(float(a), float(b)) for a, b in trace.tau_eff]
    walls = []
    for _ in range(repeats):
        plant = Plant(params, x0[:6])
        plant.x = list(x0)  # all 8 states, wheel angles included
        t0 = time.perf_counter()
        for tau_l, tau_r in tau:
            plant.advance(tau_l, tau_r, n_sub)
        walls.append(time.perf_counter() - t0)
    # The replay must retrace the closed loop exactly (same operations in the same order).
    plant = Plant(params, x0[:6])
    plant.x = list(x0)
    identical = True
    for k, (tau_l, tau_r) in enumerate(tau):
        if k and plant.x != list(trace.state[k]):
            identical = False
            break
        plant.advance(tau_l, tau_r, n_sub)
    return min(walls), walls, np.array(plant.x), identical


def bench_step_command(kind: str, trace, repeats: int):
    """``make_plant(kind).step_command`` replaying ``trace``'s commands and efficiencies,
    held per period; best wall time of ``repeats``."""
    params = DEFAULT
    n_sub = params.timing.substeps
    x0 = [float(v) for v in trace.state[0]]
    cmd = [(float(a), float(b), float(c), float(d))
           for (a, b), (c, d) in zip(trace.tau_cmd, trace.eta)]
    walls = []
    for _ in range(repeats):
        plant = make_plant(kind, params, x0[:6])
        t0 = time.perf_counter()
        for a, b, c, d in cmd:
            plant.step_command(a, b, c, d, n_sub)
        walls.append(time.perf_counter() - t0)
    return min(walls)


def bench_truth(repeats: int, paper_closed: dict, paper_trace) -> dict:
    """The truth plant beside the paper plant: closed loop and plant alone, and the ratios."""
    truth_closed, truth_trace = bench_closed_loop(repeats, plant="truth")
    paper_alone = bench_step_command("paper", paper_trace, repeats)
    truth_alone = bench_step_command("truth", truth_trace, repeats)
    best = lambda c: min(c["wall_s"])  # noqa: E731
    return {"closed_loop": truth_closed,
            "closed_loop_wall_ratio_truth_over_paper": best(truth_closed) / best(paper_closed),
            "plant_alone_paper_wall_s": paper_alone, "plant_alone_truth_wall_s": truth_alone,
            "plant_alone_wall_ratio_truth_over_paper": truth_alone / paper_alone}


def bench_ivp(trace, rtol: float = RTOL, atol: float = ATOL):
    """solve_ivp (RK45) over the same held torques, one call per controller period."""
    params = DEFAULT
    veh = params.vehicle
    period = params.timing.controller_period
    x = np.array(trace.state[0], dtype=float)
    nfev = 0
    states = np.empty((len(trace.tau_eff), 8))
    t0 = time.perf_counter()
    for k, (tau_l, tau_r) in enumerate(trace.tau_eff):
        states[k] = x
        tau_l = float(tau_l)
        tau_r = float(tau_r)
        sol = solve_ivp(lambda _t, y, a=tau_l, b=tau_r: rhs(veh, y, a, b),
                        (k * period, (k + 1) * period), x, method="RK45", rtol=rtol, atol=atol)
        if not sol.success:
            raise RuntimeError(f"solve_ivp failed in period {k}: {sol.message}")
        nfev += sol.nfev
        x = sol.y[:, -1]
    wall = time.perf_counter() - t0
    # Cost of one right-hand-side call, to say how much of the time is the RHS itself.
    y = np.array(trace.state[len(trace.state) // 2], dtype=float)
    n_calls = 20000
    t1 = time.perf_counter()
    for _ in range(n_calls):
        rhs(veh, y, 10.0, 12.0)
    rhs_call = (time.perf_counter() - t1) / n_calls
    return wall, x, nfev, rhs_call, states


def pose_difference(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    dpos = math.hypot(a[0] - b[0], a[1] - b[1])
    dth = abs(math.remainder(a[2] - b[2], 2.0 * math.pi))
    return dpos, dth


def measure(repeats: int, pin: bool, reference: bool = False) -> dict:
    cpu = pin_to_one_cpu() if pin else None
    closed, trace = bench_closed_loop(repeats)
    truth = bench_truth(repeats, closed, trace)
    period = DEFAULT.timing.controller_period
    sim = len(trace.tau_eff) * period
    plant_wall, plant_walls, x_plant, identical = bench_plant(trace, repeats)
    ivp_wall, x_ivp, nfev, rhs_call, ivp_states = bench_ivp(trace)
    dpos, dth = pose_difference(x_plant, x_ivp)
    max_dpos = max(pose_difference(trace.state[k], ivp_states[k])[0]
                   for k in range(len(ivp_states)))
    accuracy = None
    if reference:
        # Which of the two is nearer the exact solution: a tight solve_ivp as the yardstick.
        ref_wall, x_ref, ref_nfev, _, _ = bench_ivp(trace, rtol=REF_RTOL, atol=REF_ATOL)
        accuracy = {
            "ref_rtol": REF_RTOL,
            "ref_atol": REF_ATOL,
            "ref_wall_s": ref_wall,
            "ref_nfev": ref_nfev,
            "rk4_pos_err_m": pose_difference(x_plant, x_ref)[0],
            "rk4_heading_err_rad": pose_difference(x_plant, x_ref)[1],
            "ivp_pos_err_m": pose_difference(x_ivp, x_ref)[0],
            "ivp_heading_err_rad": pose_difference(x_ivp, x_ref)[1],
        }
    return {
        "machine": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "scipy": scipy.__version__,
            "platform": platform.platform(),
            "cpu_count": os.cpu_count(),
            "pinned_cpu": cpu,
            "threads_env": os.environ["OMP_NUM_THREADS"],
        },
        "closed_loop": closed,
        "plant": {
            "sim_time_s": sim,
            "plant_step_s": DEFAULT.timing.plant_step,
            "rk4_wall_s_best": plant_wall,
            "rk4_wall_s": plant_walls,
            "rk4_sim_per_wall": sim / plant_wall,
            "rk4_replay_identical_to_closed_loop": identical,
            "ivp_method": "RK45",
            "ivp_rtol": RTOL,
            "ivp_atol": ATOL,
            "ivp_wall_s": ivp_wall,
            "ivp_sim_per_wall": sim / ivp_wall,
            "ivp_nfev": nfev,
            "rhs_call_us": rhs_call * 1e6,
            "ivp_rhs_share": nfev * rhs_call / ivp_wall,
            "speed_ratio_rk4_over_ivp": ivp_wall / plant_wall,
            "final_pos_diff_m": dpos,
            "final_heading_diff_rad": dth,
            "max_pos_diff_m": max_dpos,
        },
        "reference": accuracy,
        "truth": truth,
    }


def table(r: dict) -> str:
    c, p, m = r["closed_loop"], r["plant"], r["machine"]
    rows = [
        f"machine: Python {m['python']}, numpy {m['numpy']}, scipy {m['scipy']}, "
        f"{m['cpu_count']} CPUs, pinned to {m['pinned_cpu']}, threads {m['threads_env']}",
        "",
        f"closed loop {c['scenario']}/{c['controller']} ({c['gain_source']}), "
        f"{c['sim_time_s']:.2f} s simulated, {len(c['wall_s'])} runs",
        f"  {'best':<34s}{c['sim_per_wall_best']:10.1f} x real time",
        f"  {'median':<34s}{c['sim_per_wall_median']:10.1f} x real time",
        f"  {'wall per run [s]':<34s}" + " ".join(f"{w:.3f}" for w in c["wall_s"]),
        "",
        f"plant alone, {p['sim_time_s']:.2f} s of recorded torques held per period",
        f"  {'Plant.advance RK4 1 ms, best':<34s}{p['rk4_wall_s_best']:10.3f} s "
        f"{p['rk4_sim_per_wall']:10.1f} x real time",
        f"  {'solve_ivp RK45 rtol 1e-6':<34s}{p['ivp_wall_s']:10.3f} s "
        f"{p['ivp_sim_per_wall']:10.1f} x real time",
        f"  {'speed ratio RK4 / solve_ivp':<34s}{p['speed_ratio_rk4_over_ivp']:10.1f}",
        f"  {'solve_ivp rhs calls':<34s}{p['ivp_nfev']:10d}   ({p['rhs_call_us']:.1f} us each, "
        f"{100 * p['ivp_rhs_share']:.0f} % of its time)",
        f"  {'final position difference [m]':<34s}{p['final_pos_diff_m']:10.2e}",
        f"  {'final heading difference [rad]':<34s}{p['final_heading_diff_rad']:10.2e}",
        f"  {'max position difference [m]':<34s}{p['max_pos_diff_m']:10.2e}",
        f"  {'RK4 replay == closed loop':<34s}{p['rk4_replay_identical_to_closed_loop']!s:>10s}",
    ]
    t = r.get("truth")
    if t is not None:
        tc = t["closed_loop"]
        rows += [
            "",
            f"truth plant beside the paper plant (same run, {tc['scenario']}/"
            f"{tc['controller']}, best of {len(tc['wall_s'])})",
            f"  {'closed loop truth':<34s}{tc['sim_per_wall_best']:10.1f} x real time",
            f"  {'closed loop wall truth / paper':<34s}"
            f"{t['closed_loop_wall_ratio_truth_over_paper']:10.2f}   (target <= 2)",
            f"  {'plant alone, step_command paper':<34s}{t['plant_alone_paper_wall_s']:10.3f} s",
            f"  {'plant alone, step_command truth':<34s}{t['plant_alone_truth_wall_s']:10.3f} s",
            f"  {'plant alone wall truth / paper':<34s}"
            f"{t['plant_alone_wall_ratio_truth_over_paper']:10.2f}",
            f"  {'max e_p truth [m]':<34s}{tc['max_pos_err_ss_m']:10.4f}",
        ]
    a = r.get("reference")
    if a is not None:
        rows += [
            "",
            f"against solve_ivp rtol {a['ref_rtol']:g} ({a['ref_wall_s']:.1f} s, "
            f"{a['ref_nfev']} rhs calls), final pose error",
            f"  {'Plant.advance RK4 1 ms':<34s}{a['rk4_pos_err_m']:10.2e} m "
            f"{a['rk4_heading_err_rad']:10.2e} rad",
            f"  {'solve_ivp RK45 rtol 1e-6':<34s}{a['ivp_pos_err_m']:10.2e} m "
            f"{a['ivp_heading_err_rad']:10.2e} rad",
        ]
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object only")
    parser.add_argument("--repeats", type=int, default=3, help="closed-loop and plant runs")
    parser.add_argument("--no-pin", action="store_true", help="do not pin to one CPU")
    parser.add_argument("--reference", action="store_true",
                        help="also integrate with solve_ivp at rtol 1e-11 (about 10 s) to say "
                             "which integrator is nearer the exact solution")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error(f"--repeats must be >= 1, got {args.repeats}")
    result = measure(args.repeats, pin=not args.no_pin, reference=args.reference)
    if args.json:
        print(json.dumps(result))
    else:
        print(table(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
