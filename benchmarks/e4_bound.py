"""What an omniscient open-loop optimiser achieves around one infeasible interval of E4 on the
truth plant (issue 19: is 0.15 m over E4's feasible parts reachable by any controller?).

Measured: the two torque commands over [t0, t0 + horizon] are optimised as piecewise-linear
profiles (knots every ``--knot`` s, within the +-tau_max command limit; the plant applies
eta = (1, 0.6) and its own motor envelope and lag) to minimise the largest position error
|p(t) - p_r(t)| over the feasible samples of the horizon: those outside E4's infeasible
intervals (``hil.sim.feasibility``) widened by one 0.25 s step each side, the mask of
``hil.sim.metrics.feasible_error_metrics``. The optimiser knows the plant exactly, has no noise
and no estimator: its result is an ACHIEVABLE value (an upper bound on the best any controller
can do there), not a lower bound.

Two starts at t0:

* ``realistic``: the truth plant's full 10-state (pose, velocities, wheel angles, delivered
  torques) after the ``ftc`` controller's closed loop (``hil.sim.runner.run``'s loop, copied)
  has run E4 with ``--seed`` to t0;
* ``favourable``: on the reference at t0, heading along it, with the reference's speed and yaw
  rate and the steady-turn torques of that speed and radius (``hil.sim.truth.steady_turn``).

Both are seeded with the torque command ``ftc`` applied over the horizon (its trace, sampled at
the knots), or with a previous run's optimum (``--init``, e.g. a coarse-knot run refined on
finer knots). Cost (``--method minimax``, default): the max itself in epigraph form, minimise
s subject to e_i <= s at every second feasible sample, plus a small terminal term (position
and heading error at the horizon's end, so the optimum does not buy its figure by leaving the
vehicle in a hopeless state), solved by SLSQP; ``--method lbfgs``: L-BFGS-B on an L_p soft max
(p = ``--p``). Reported: the true max over every feasible 10 ms sample. Gradients and the
constraint Jacobian are by forward differences, all perturbations simulated in one batch
(``hil.sim.truth.BatchedTruthPlant``, the same bits as the scalar plant: one batch of ~100
12-s runs costs ~8 s here). The optimisation stops at the wall budget, not at convergence: the
figure is the best point found so far.

Run (from the repository root)::

    python -m benchmarks.e4_bound --t0 50 --horizon 12 --knot 0.5 --budget 780 \
        --starts favourable --out fav1.json
    python -m benchmarks.e4_bound --knot 0.25 --budget 540 --starts favourable \
        --init fav1.json --out fav2.json
    python -m benchmarks.e4_bound --knot 0.5 --budget 480 --starts realistic --out real.json

``--budget`` is the wall-time budget [s] of each start's optimisation; ``--starts`` chooses
which starts to run (default both).
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import time

import numpy as np
from scipy.optimize import minimize

from firmware_model.controllers import make_controller
from firmware_model.interface import Reference
from firmware_model.params import DEFAULT
from hil.sim.feasibility import feasibility, feasible_mask
from hil.sim.plants import make_plant, truth_of
from hil.sim.scenarios import SCENARIOS
from hil.sim.sensors import SensorSuite
from hil.sim.truth import BatchedTruthPlant, steady_turn

SC = SCENARIOS["E4"]
P = DEFAULT
T = P.timing.controller_period
NSUB = P.timing.substeps
TAU_MAX = P.vehicle.tau_max


def ftc_closed_loop(seed: int, t0: float, t_end: float):
    """The ftc closed loop on the truth plant (runner.run's loop, copied) to ``t_end``;
    returns (deep copy of the plant at t0, t, positions (N, 2), ref (N, 2), tau_cmd (N, 2))."""
    ctrl = make_controller("ftc")
    faults = SC.faults_for(ctrl.name)
    plant = make_plant("truth", P, (*SC.initial_pose, 0.0, 0.0, 0.0), truth_of(SC))
    sensors = SensorSuite(P, faults, SC.channel_scales(P), seed)
    traj = SC.trajectory
    ctrl.reset()
    N = int(round(t_end / T)) + 1
    k0 = int(round(t0 / T))
    pos, ref, tau = np.empty((N, 2)), np.empty((N, 2)), np.empty((N, 2))
    saved = None
    for k in range(N):
        tk = k * T
        if k == k0:
            saved = copy.deepcopy(plant)
        x = plant.x
        pos[k] = x[:2]
        m = sensors.sample(tk, x)
        xr, yr, _, _, _, _ = traj.pva(tk)
        ref[k] = (xr, yr)
        u = ctrl.step(m, Reference(xr, yr))
        tau[k] = u
        e = faults.eta(tk)
        plant.step_command(u[0], u[1], e[0], e[1], NSUB)
    return saved, np.arange(N) * T, pos, ref, tau


def favourable_state(t0: float) -> list:
    """On the reference at t0 with its speed, yaw rate and steady-turn torques."""
    xr, yr, dx, dy, _, _ = SC.trajectory.pva(t0)
    v, w = SC.trajectory.speed_and_yaw_rate(t0)
    th = math.atan2(dy, dx)
    R = math.inf if abs(w) < 1e-9 else v / w
    st = steady_turn(v, R, P, truth_of(SC), SC.faults.eta(t0))
    return [xr, yr, th, v, st["v_y"], w, 0.0, 0.0, st["tau_L"], st["tau_R"]]


class Problem:
    """Piecewise-linear torque commands over the horizon; batched simulation and cost."""

    def __init__(self, state10, t0, horizon, knot, p, w_term):
        self.s0 = [float(v) for v in state10]
        self.t0, self.N = t0, int(round(horizon / T))
        self.tk = t0 + np.arange(self.N + 1) * T          # sample times (error at each)
        self.knots = t0 + np.arange(0.0, horizon + 1e-9, knot)
        if self.knots[-1] < self.tk[-2] - 1e-9:
            self.knots = np.append(self.knots, self.tk[-2])
        self.K = len(self.knots)
        ref = np.array([SC.trajectory.pva(t) for t in self.tk])
        self.ref = ref[:, :2]
        self.ref_th = np.arctan2(ref[:, 3], ref[:, 2])
        rep = feasibility(SC, P, duration=float(SC.duration))
        self.mask = feasible_mask(self.tk, rep)
        self.infeasible = [(iv["t0"], iv["t1"]) for iv in rep["infeasible"]]
        self.eta = np.array([SC.faults.eta(t) for t in self.tk[:-1]])
        # interpolation matrix: commands at the N periods from the K knots
        tc = self.tk[:-1]
        A = np.zeros((self.N, self.K))
        j = np.clip(np.searchsorted(self.knots, tc, side="right") - 1, 0, self.K - 2)
        f = np.clip((tc - self.knots[j]) / (self.knots[j + 1] - self.knots[j]), 0.0, 1.0)
        A[np.arange(self.N), j] = 1.0 - f
        A[np.arange(self.N), j + 1] = f
        self.A = A
        self.p, self.w_term = p, w_term
        self.nfev = 0

    def commands(self, z):
        """z (B, 2K) -> per-period commands (B, N, 2)."""
        z = np.atleast_2d(z)
        zl, zr = z[:, :self.K], z[:, self.K:]
        return np.stack([zl @ self.A.T, zr @ self.A.T], axis=2)

    def simulate(self, z):
        """Errors (B, N+1) at the sample times and the final states (10, B)."""
        u = self.commands(z)
        B = u.shape[0]
        x0 = np.tile(np.array(self.s0)[None, :], (B, 1))
        plant = BatchedTruthPlant(P, x0[:, :8], truth_of(SC))
        plant.s = [x0[:, i].copy() for i in range(10)]
        err = np.empty((B, self.N + 1))
        self.last_traj = np.empty((self.N + 1, 10, B)) if B == 1 else None
        for k in range(self.N):
            X, Y = plant.s[0], plant.s[1]
            if B == 1:
                self.last_traj[k] = np.array(plant.s)
            err[:, k] = np.hypot(X - self.ref[k, 0], Y - self.ref[k, 1])
            plant.step_command(u[:, k, 0], u[:, k, 1], self.eta[k, 0], self.eta[k, 1], NSUB)
        err[:, -1] = np.hypot(plant.s[0] - self.ref[-1, 0], plant.s[1] - self.ref[-1, 1])
        if B == 1:
            self.last_traj[-1] = np.array(plant.s)
        self.nfev += B
        return err, np.array(plant.s)

    def cost_of(self, err, s):
        e = err[:, self.mask]
        m = e.max(axis=1, keepdims=True)
        soft = m[:, 0] * np.mean((e / m) ** self.p, axis=1) ** (1.0 / self.p)
        dth = (s[2] - self.ref_th[-1] + np.pi) % (2 * np.pi) - np.pi
        return soft + self.w_term * (err[:, -1] + 0.5 * np.abs(dth))

    def report(self, z):
        err, s = self.simulate(z)
        err = err[0]
        return summarise(self.tk, err, self.mask, self.infeasible, t0=self.t0)


def summarise(t, err, mask, infeasible, t0):
    inside = np.zeros(len(t), dtype=bool)
    for a, b in infeasible:
        inside |= (t >= a) & (t <= b)
    i = int(np.argmax(np.where(mask, err, -1.0)))
    return {"max_err_feasible_m": float(err[mask].max()),
            "t_of_max_s": float(t[i]),
            "rms_err_feasible_m": float(np.sqrt(np.mean(err[mask] ** 2))),
            "max_err_inside_interval_m": float(err[inside].max()) if inside.any() else None,
            "err_at_t0_m": float(err[0]), "err_at_end_m": float(err[-1]),
            "err_after_loop_m": float(err[mask & (t > t0 + 2.0)].max())
            if (mask & (t > t0 + 2.0)).any() else None}


def optimise(prob: Problem, z0, budget_s, h=0.05, log=print):
    """L-BFGS-B on the soft max, forward differences in one batch, within a wall budget."""
    t_start = time.perf_counter()
    best = {"c": math.inf, "z": np.array(z0, dtype=float)}
    n = len(z0)

    class Stop(Exception):
        pass

    def fg(z):
        if time.perf_counter() - t_start > budget_s:
            raise Stop
        # forward step inward from a bound
        steps = np.where(z + h > TAU_MAX, -h, h)
        Z = np.vstack([z[None, :], z[None, :] + np.diag(steps)])
        err, s = prob.simulate(Z)
        c = prob.cost_of(err, s)
        g = (c[1:] - c[0]) / steps
        if c[0] < best["c"]:
            best.update(c=float(c[0]), z=z.copy())
        log(f"  [{time.perf_counter() - t_start:6.0f} s] cost {c[0]:.4f}  "
            f"max {err[0, prob.mask].max():.4f} m  |g| {np.linalg.norm(g):.3g}")
        return float(c[0]), g

    bounds = [(-TAU_MAX, TAU_MAX)] * n
    try:
        minimize(fg, np.clip(z0, -TAU_MAX, TAU_MAX), jac=True, method="L-BFGS-B",
                 bounds=bounds, options={"maxiter": 10_000, "maxcor": 20})
    except Stop:
        pass
    return best["z"], time.perf_counter() - t_start


def optimise_minimax(prob: Problem, z0, budget_s, h=0.05, every=2, log=print):
    """The max itself, in epigraph form: minimise s + terminal term subject to
    e_i(z) <= s at every ``every``-th feasible sample (SLSQP); the constraint Jacobian comes
    from the same batch of forward differences."""
    t_start = time.perf_counter()
    n = len(z0)
    idx = np.nonzero(prob.mask)[0][::every]
    cache = {}
    best = {"c": math.inf, "z": np.array(z0, dtype=float)}

    class Stop(Exception):
        pass

    def evaluate(x):
        key = x.tobytes()
        if key in cache:
            return cache[key]
        if time.perf_counter() - t_start > budget_s:
            raise Stop
        z = x[:n]
        steps = np.where(z + h > TAU_MAX, -h, h)
        Z = np.vstack([z[None, :], z[None, :] + np.diag(steps)])
        err, s = prob.simulate(Z)
        dth = (s[2] - prob.ref_th[-1] + np.pi) % (2 * np.pi) - np.pi
        term = prob.w_term * (err[:, -1] + 0.5 * np.abs(dth))
        e = err[:, idx]
        J = (e[1:] - e[0]).T / steps                 # (m, n)
        gt = (term[1:] - term[0]) / steps
        mx = float(err[0, prob.mask].max())
        if mx + term[0] < best["c"]:
            best.update(c=mx + float(term[0]), z=z.copy())
        log(f"  [{time.perf_counter() - t_start:6.0f} s] max {mx:.4f} m  term {term[0]:.4f}  "
            f"s {x[n]:.4f}")
        cache.clear()
        cache[key] = (e[0], J, float(term[0]), gt)
        return cache[key]

    def fun(x):
        return x[n] + evaluate(x)[2]

    def jac(x):
        g = np.zeros(n + 1)
        g[:n] = evaluate(x)[3]
        g[n] = 1.0
        return g

    def cons(x):
        return x[n] - evaluate(x)[0]

    def cons_jac(x):
        _, J, _, _ = evaluate(x)
        return np.hstack([-J, np.ones((J.shape[0], 1))])

    z0 = np.clip(np.asarray(z0, dtype=float), -TAU_MAX, TAU_MAX)
    x0 = np.append(z0, 0.0)
    x0[n] = float(evaluate(x0)[0].max())
    bounds = [(-TAU_MAX, TAU_MAX)] * n + [(0.0, None)]
    try:
        minimize(fun, x0, jac=jac, method="SLSQP", bounds=bounds,
                 constraints=[{"type": "ineq", "fun": cons, "jac": cons_jac}],
                 options={"maxiter": 10_000, "ftol": 1e-6})
    except Stop:
        pass
    return best["z"], time.perf_counter() - t_start


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--t0", type=float, default=50.0)
    ap.add_argument("--horizon", type=float, default=12.0)
    ap.add_argument("--knot", type=float, default=0.5)
    ap.add_argument("--budget", type=float, default=600.0, help="wall seconds per start")
    ap.add_argument("--p", type=float, default=16.0, help="L_p soft-max exponent")
    ap.add_argument("--w-term", type=float, default=0.05, help="terminal weight")
    ap.add_argument("--h", type=float, default=0.05, help="finite-difference step [N m]")
    ap.add_argument("--starts", default="favourable,realistic")
    ap.add_argument("--method", choices=("minimax", "lbfgs"), default="minimax",
                    help="SLSQP on the max in epigraph form, or L-BFGS-B on the L_p soft max")
    ap.add_argument("--out", default=None)
    ap.add_argument("--init", default=None,
                    help="a previous --out JSON: seed each start with its optimum instead "
                         "(interpolated onto this run's knots)")
    a = ap.parse_args(argv)
    t_wall = time.perf_counter()

    saved, t, pos, ref, tau = ftc_closed_loop(a.seed, a.t0, a.t0 + a.horizon)
    k0 = int(round(a.t0 / T))
    print(f"ftc closed loop to {a.t0 + a.horizon:g} s: {time.perf_counter() - t_wall:.0f} s")
    out = {"args": vars(a), "starts": {}}
    states = {"realistic": list(saved.s), "favourable": favourable_state(a.t0)}
    for name in a.starts.split(","):
        prob = Problem(states[name], a.t0, a.horizon, a.knot, a.p, a.w_term)
        if "ftc" not in out:
            e_ftc = np.hypot(*(pos[k0:] - ref[k0:]).T)
            out["ftc"] = summarise(prob.tk, e_ftc, prob.mask, prob.infeasible, a.t0)
            print("ftc:", json.dumps(out["ftc"]))
        tc = tau[k0:k0 + prob.N]
        z0 = np.concatenate([np.interp(prob.knots, prob.tk[:-1], tc[:, 0]),
                             np.interp(prob.knots, prob.tk[:-1], tc[:, 1])])
        if a.init:
            with open(a.init) as f:
                prev = json.load(f)["starts"].get(name)
            if prev is not None:
                z0 = np.concatenate([np.interp(prob.knots, prev["knots_s"], prev["tau_L_knots"]),
                                     np.interp(prob.knots, prev["knots_s"], prev["tau_R_knots"])])
        seed_rep = prob.report(z0)
        print(f"{name}: seed:", json.dumps(seed_rep))
        if a.method == "minimax":
            z, wall = optimise_minimax(prob, z0, a.budget, a.h)
        else:
            z, wall = optimise(prob, z0, a.budget, a.h)
        best = prob.report(z)
        err, s = prob.simulate(z)
        print(f"{name}: optimum:", json.dumps(best))
        u = prob.commands(z)[0]
        out["starts"][name] = {
            "state_t0": [float(v) for v in states[name]], "seed": seed_rep, "best": best,
            "wall_s": wall, "sim_runs": prob.nfev, "knots_s": prob.knots.tolist(),
            "tau_L_knots": z[:prob.K].tolist(), "tau_R_knots": z[prob.K:].tolist(),
            "err_every_0.25s": err[0, ::25].tolist(),
            "final_state": s[:, 0].tolist(),
            "traj_every_0.25s": {k: prob.last_traj[::25, i, 0].tolist() for k, i in
                                 (("X", 0), ("Y", 1), ("theta", 2), ("v_x", 3), ("omega", 5),
                                  ("tau_L", 8), ("tau_R", 9))},
            "ref_every_0.25s": prob.ref[::25].tolist(), "mean_cmd_L_R": u.mean(axis=0).tolist()}
    out["wall_s"] = time.perf_counter() - t_wall
    if a.out:
        with open(a.out, "w") as f:
            json.dump(out, f, indent=1)
    print(f"wall {out['wall_s']:.0f} s")


if __name__ == "__main__":
    main()
