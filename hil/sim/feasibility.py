"""Can the truth plant follow a scenario's reference? (issue 19; docs/experiments.md,
"Feasibility on the truth plant").

Along the reference, sampled every ``step`` seconds, the speed v and the curvature (turn
rate omega, radius R = v / omega) come from the trajectory's ``pva``, and the motor
efficiencies from the scenario's actuator schedule (``FaultSchedule.eta``). At each sample
:func:`hil.sim.truth.steady_turn` solves the truth model's balance of forces for the two
torques of the steady circle of that v and R, and the reference's own accelerations add their
torques (quasi-steady: the tangential ``(M + 2 J / r^2) dv/dt`` shared by the tracks, the yaw
``(I + J B^2 / (2 r^2)) domega/dt`` as a torque difference). A sample is **infeasible** when a
torque exceeds what its motor can give at its wheel speed times its efficiency
(:func:`hil.sim.truth.motor_limit`: current limit, voltage line, rated power) or the
traction limit ``mu_peak W/2 r``; consecutive infeasible samples make one interval.

What this does not check: the transient from the initial pose to the reference (a controller
may need more torque to catch up than to follow), and the controllers' own speed and turn-rate
limits (``hil.sim.scenarios.check_reference`` refuses those before a run).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from firmware_model.params import DEFAULT, Params
from hil.sim.plants import truth_of
from hil.sim.truth import TRUTH, TruthParams, motor_limit, steady_turn

__all__ = ["feasibility", "feasible_mask", "STEP_S", "STRAIGHT_RADIUS_M"]

#: Sampling step of the reference [s].
STEP_S = 0.25
#: A turn radius beyond which the sample is taken as straight [m].
STRAIGHT_RADIUS_M = 1e4
#: Step of the central differences for the reference's accelerations [s].
_DT = 1e-3


@lru_cache(maxsize=4096)
def _turn(v: float, R: float, eta: tuple[float, float], params: Params,
          truth: TruthParams) -> dict:
    return steady_turn(v, R, params, truth, eta)


def _sample(traj, t: float, eta, params: Params, truth: TruthParams) -> dict:
    veh = params.vehicle
    v, w = traj.speed_and_yaw_rate(t)
    R = math.inf if abs(w) < 1e-12 or abs(v / w) > STRAIGHT_RADIUS_M else v / w
    # rounded so that a circle's samples hit the cache (1e-9 m/s, 1e-9 m: far below anything
    # the balance of forces resolves)
    st = _turn(round(v, 9), R if math.isinf(R) else round(R, 9),
               (float(eta[0]), float(eta[1])), params, truth)
    t0, t1 = max(0.0, t - _DT), t + _DT
    (v0, w0), (v1, w1) = traj.speed_and_yaw_rate(t0), traj.speed_and_yaw_rate(t1)
    dv, dw = (v1 - v0) / (t1 - t0), (w1 - w0) / (t1 - t0)
    J, r, hB = truth.J_drive, veh.r, 0.5 * veh.B
    common = 0.5 * (veh.M + 2.0 * J / r**2) * dv * r
    diff = (veh.I + 2.0 * J * hB**2 / r**2) * dw * r / (2.0 * hB)
    tau = (st["tau_L"] + common - diff, st["tau_R"] + common + diff)
    lims = tuple(motor_limit(st[f"Omega_{s}"], tq, params, truth) * e
                 for s, tq, e in (("L", tau[0], eta[0]), ("R", tau[1], eta[1])))
    trac = st["traction_limit"]
    why = []
    for side, tq, lim in (("left", tau[0], lims[0]), ("right", tau[1], lims[1])):
        if abs(tq) > trac:
            why.append(f"{side} torque {tq:.1f} N m above the traction limit {trac:.1f}")
        elif abs(tq) > lim:
            why.append(f"{side} torque {tq:.1f} N m above its motor's {lim:.1f} (eta "
                       f"{eta[0 if side == 'left' else 1]:g})")
    if st["residual"] >= 1e-6:
        why.append("no steady turn of this speed and radius")
    ratio = max(abs(tau[0]) / max(min(lims[0], trac), 1e-12),
                abs(tau[1]) / max(min(lims[1], trac), 1e-12))
    return {"t": t, "v": v, "R": R, "eta": tuple(eta), "tau": tau, "limit": lims,
            "ratio": ratio, "feasible": not why, "why": why}


def feasibility(scenario, params: Params = DEFAULT, truth: TruthParams = TRUTH,
                step: float = STEP_S, duration: float | None = None) -> dict:
    """The truth plant's feasibility of ``scenario``'s reference over [0, duration] (default
    the scenario's): ``infeasible`` (intervals ``[t0, t1]`` [s] with the reason at their
    worst sample and the worst torque-to-limit ratio), ``feasible_fraction`` of the samples,
    ``worst_ratio`` (the largest |tau| / limit; > 1 is infeasible), ``samples``."""
    truth = truth_of(scenario, truth)
    t_end = float(scenario.duration if duration is None else duration)
    n = max(2, int(math.floor(t_end / step + 1e-9)) + 1)
    ts = [min(k * step, t_end) for k in range(n)]
    sched = scenario.faults
    rows = [_sample(scenario.trajectory, t, sched.eta(t), params, truth) for t in ts]
    intervals: list[dict] = []
    for r in rows:
        if r["feasible"]:
            continue
        last = intervals[-1] if intervals else None
        if last is not None and abs(last["t1"] - (r["t"] - step)) < 1e-9:
            last["t1"] = r["t"]
            if r["ratio"] > last["worst_ratio"]:
                last.update(worst_ratio=r["ratio"], at=r["t"], why="; ".join(r["why"]))
        else:
            intervals.append({"t0": r["t"], "t1": r["t"], "worst_ratio": r["ratio"],
                              "at": r["t"], "why": "; ".join(r["why"])})
    etas = sorted({tuple(r["eta"]) for r in rows})
    return {"scenario": scenario.name, "step_s": step, "duration_s": t_end,
            "samples": len(rows), "etas": [list(e) for e in etas],
            "feasible_fraction": sum(r["feasible"] for r in rows) / len(rows),
            "worst_ratio": max(r["ratio"] for r in rows),
            "infeasible": [{k: (round(v, 6) if isinstance(v, float) else v)
                            for k, v in iv.items()} for iv in intervals]}


def feasible_mask(t, report: dict, margin: float | None = None) -> np.ndarray:
    """True at the times ``t`` that lie outside every infeasible interval of ``report``
    (:func:`feasibility`), each widened by ``margin`` [s] on both sides (default: one
    sampling step, the resolution of the intervals)."""
    t = np.asarray(t, dtype=float)
    m = report["step_s"] if margin is None else margin
    ok = np.ones(t.shape, dtype=bool)
    for iv in report["infeasible"]:
        ok &= ~((t >= iv["t0"] - m) & (t <= iv["t1"] + m))
    return ok
