"""Reproduce the paper's experiments: every scenario x controller x seed, a results table in
Markdown and JSON, and figures in the style of the paper's figures 4, 7 and 9.

Runs are independent and deterministic (each takes its seed), so they can go to a process
pool; the table is the same whatever the worker count. Each plant (``hil.sim.plants``: the
paper's design model and the truth plant) gets a table of its own; the figures of a plant
other than ``paper`` carry its name (``E3_truth_tracking.png``).
"""

from __future__ import annotations

import json
import math
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from firmware_model.controllers import make_controller
from firmware_model.params import DEFAULT
from firmware_model.reference.differentiator import (
    FixedTimeDifferentiator,
    polyakov_bound,
    tight_bound,
)
from firmware_model.reference.efficiency import EfficiencyGains
from firmware_model.reference.observers import ObserverGains
from firmware_model.reference.tracking import TrackingGains
from hil.report.plots import plot_estimates, plot_tracking
from hil.sim.metrics import estimate_summary, feasible_run_metrics
from hil.sim.runner import run
from hil.sim.scenarios import get_scenario

__all__ = ["run_one", "reproduce", "results_markdown", "PAPER"]

#: What the paper reports (max position error, steady), per scenario and controller [m].
PAPER = {
    ("E1", "pid"): "≈ 0.07",
    ("E1", "smc"): "< PID",
    ("E1", "ftc"): "smallest",
    ("E2", "pid"): "> 0.4",
    ("E2", "smc"): "≈ 0.2",
    ("E2", "ftc"): "< 0.1",
    ("E3", "pid"): "> E2's",
    ("E3", "smc"): "≈ E2's",
    ("E3", "ftc"): "< 0.1",
    ("E4", "pid"): "≈ 4.5 (after the 6.8 start)",
    ("E4-paper", "pid"): "≈ 4.5 (after the 6.8 start)",
}


def run_one(job: tuple) -> dict:
    """One run's summary: the tracking metrics plus the estimate summary (eta_hat, flags).
    ``job``: (scenario, controller, seed) on the paper plant, or (..., plant)."""
    return _run(job)[0]


def _run(job: tuple, keep: bool = False):
    """(summary, RunResult if ``keep`` else None) of one grid point."""
    scenario, controller, seed = job[:3]
    plant = job[3] if len(job) > 3 else "paper"
    ctrl = make_controller(controller)
    sc = get_scenario(scenario)
    res = run(sc, ctrl, seed=seed, plant=plant)
    row = {"plant": plant, **res.summary(), **estimate_summary(res, ctrl)}
    if plant == "truth":  # the targets over the reference's feasible parts (issue 19)
        row.update(feasible_run_metrics(res, sc))
    return row, (res if keep else None)


def _run_keep(job_keep):
    return _run(*job_keep)


def reproduce(scenarios, controllers, seeds, out: Path | None = None, workers: int = 1,
              progress=None, figures: bool = True, plants=("paper",)) -> dict:
    """Run the grid on each of ``plants``, aggregate over seeds, write results.{json,md}
    (a table per plant) and figures into ``out``."""
    plants = tuple(plants)
    jobs = [(s, c, k, p) for p in plants for s in scenarios for c in controllers for k in seeds]
    # the first seed's runs are kept (traces included) for the figures, not run twice
    work = [(job, figures and out is not None and job[2] == seeds[0]) for job in jobs]
    rows: list[dict] = []
    kept = {}
    if workers > 1:
        pool = ProcessPoolExecutor(max_workers=workers)
        results = pool.map(_run_keep, work)
    else:
        pool = None
        results = map(_run_keep, work)
    try:
        for i, ((row, res), job) in enumerate(zip(results, jobs)):
            rows.append(row)
            if res is not None:
                kept[job] = res
            if progress:
                progress(i + 1, len(jobs))
    finally:
        if pool is not None:
            pool.shutdown()
    summary = aggregate(rows)
    result = {"seeds": list(seeds), "plants": list(plants), "runs": rows, "summary": summary,
              "convergence_bounds": convergence_bounds(rows)}
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "results.json").write_text(json.dumps(result, indent=1) + "\n")
        tables = [(f"## {p} plant\n\n" if len(plants) > 1 else "")
                  + results_markdown([r for r in summary if r["plant"] == p], seeds, p)
                  for p in plants]
        (out / "results.md").write_text("\n\n".join(tables) + "\n\n"
                                        + bounds_markdown(result["convergence_bounds"])
                                        + "\n")
        if figures:
            for p in plants:
                tag = "" if p == "paper" else f"_{p}"
                for s in scenarios:
                    runs = [kept[(s, c, seeds[0], p)] for c in controllers]
                    plot_tracking(runs, out / f"{s}{tag}_tracking.png",
                                  title=f"{s}: {get_scenario(s).description} ({p} plant)")
                    for r in runs:
                        if "eta_hat" in r.trace.estimates:
                            plot_estimates(r, out / f"{s}{tag}_{r.controller}_estimates.png")
    return result


def differentiator_convergence(tol_f=(0.01, 0.01), tol_df=0.05, t_end=10.0) -> dict:
    """Time for the differentiator, from a zero state at the controller period, to bring the
    X and Y channels of E1's reference within tol_f and their derivatives within tol_df for
    good (MODEL.md §4; the paper reports about 40 ms)."""
    traj = get_scenario("E1").trajectory
    T = DEFAULT.timing.controller_period
    diff = FixedTimeDifferentiator(T, channels=2)
    n = int(round(t_end / T)) + 1
    last_bad = [0.0, 0.0]
    for k in range(n):
        t = k * T
        x, y, dx, dy, _, _ = traj.pva(t)
        f, df = diff.update((x, y))
        for j, (v, dv) in enumerate(((x, dx), (y, dy))):
            if abs(f[j] - v) > tol_f[j] or abs(df[j] - dv) > tol_df:
                last_bad[j] = t + T
    return {"x": last_bad[0], "y": last_bad[1]}


def convergence_bounds(rows: list[dict]) -> list[dict]:
    """Fixed-time bounds of the chosen gains (Polyakov 2/a + 2/b and the tight pi/sqrt(ab),
    MODEL.md §7) beside what was measured."""
    tg, og, eg = TrackingGains(), ObserverGains(), EfficiencyGains()
    conv = differentiator_convergence()
    first = rows[0].get("plant", "paper") if rows else "paper"  # one plant's settling times
    ftc_settle = [r["settling_time_s"] for r in rows
                  if r["controller"] == "ftc" and r["scenario"] in ("E1", "E2", "E3")
                  and r.get("plant", "paper") == first]
    items = [
        ("fixed-time differentiator, first layer", 4.5, 5.0,
         f"E1 reference from zero: X {conv['x']:.2f} s, Y {conv['y']:.2f} s (paper ≈ 0.04 s)"),
        ("state observer sliding term (mu1, mu2)", og.mu1, og.mu2,
         "acts outside its dead zone only"),
        ("sliding surface s_c (k_c1, k_c2)", tg.k_c1, tg.k_c2,
         "tracking settling (< 0.1 m) on E1-E3: "
         + (", ".join("never" if v is None else f"{v:.1f} s" for v in ftc_settle)
            if ftc_settle else "not run")),
        ("efficiency observer (mu1, mu2)", eg.mu1, eg.mu2, "on the normalised innovation"),
    ]
    return [{"law": name, "alpha": a, "beta": b, "polyakov_s": polyakov_bound(a, b),
             "tight_s": tight_bound(a, b), "measured": meas} for name, a, b, meas in items]


def bounds_markdown(bounds: list[dict]) -> str:
    lines = ["Fixed-time bounds of V' <= -a V^1/2 - b V^3/2 for the chosen gains "
             "(MODEL.md §7):", "",
             "| law | a | b | Polyakov 2/a + 2/b [s] | tight π/√(ab) [s] | measured |",
             "|---|---|---|---|---|---|"]
    for b in bounds:
        lines.append(f"| {b['law']} | {b['alpha']:g} | {b['beta']:g} | {b['polyakov_s']:.3f} "
                     f"| {b['tight_s']:.3f} | {b['measured']} |")
    return "\n".join(lines)


def aggregate(rows: list[dict]) -> list[dict]:
    """Per (plant, scenario, controller): worst and mean over seeds of each metric."""
    groups: dict[tuple[str, str, str], list[dict]] = {}
    for r in rows:
        groups.setdefault((r.get("plant", "paper"), r["scenario"], r["controller"]),
                          []).append(r)
    out = []
    for (p, s, c), rs in groups.items():
        mx = np.array([r["max_pos_err_ss_m"] for r in rs])
        rms = np.array([r["rms_pos_err_ss_m"] for r in rs])
        hd = np.array([r["max_heading_err_ss_rad"] for r in rs])
        settle = [r["settling_time_s"] for r in rs]
        out.append({
            "plant": p, "scenario": s, "controller": c, "n": len(rs),
            "max_pos_err_ss_m_worst": float(mx.max()), "max_pos_err_ss_m_mean": float(mx.mean()),
            "rms_pos_err_ss_m_worst": float(rms.max()), "rms_pos_err_ss_m_mean": float(rms.mean()),
            "max_heading_err_ss_rad_worst": float(hd.max()),
            "max_pos_err_m_worst": float(max(r["max_pos_err_m"] for r in rs)),
            "settling_time_s_worst": (None if any(v is None for v in settle)
                                      else float(max(settle))),
            "paper": PAPER.get((s, c), ""),
            "window_s": rs[0].get("window_s"),
        })
        feas = [r.get("max_pos_err_feasible_m") for r in rs]
        if any(v is not None for v in feas):
            out[-1]["max_pos_err_feasible_m_worst"] = max(v for v in feas if v is not None)
            out[-1]["rms_pos_err_feasible_m_worst"] = max(
                r["rms_pos_err_feasible_m"] for r in rs if r["rms_pos_err_feasible_m"] is not None)
            out[-1]["feasible_share"] = min(r["feasible_share"] for r in rs)
    return out


def results_markdown(summary: list[dict], seeds, plant: str = "paper") -> str:
    """The results table. The heading error is in degrees (for people; ``results.json``
    keeps radians, ``*_rad``); the metric window is the runs' own (``window_s``)."""
    def f(v, nd=3):
        return "never" if v is None else f"{v:.{nd}f}"

    wins = {tuple(r["window_s"]) for r in summary if r.get("window_s")}
    win = (f"steady window {next(iter(wins))[0]:g}–{next(iter(wins))[1]:g} s" if len(wins) == 1
           else "steady window per scenario (window_s in results.json)" if wins
           else "steady window 30–120 s")
    feas = any("max_pos_err_feasible_m_worst" in r for r in summary)
    lines = [
        f"The {plant} plant; seeds {list(seeds)}; true plant state; {win}; worst over seeds "
        "(mean in brackets). Heading errors in degrees."
        + (" Feasible: over the window's samples outside the reference's infeasible "
           "intervals (`tmv-ftc scenarios`), with the share of the window they cover."
           if feas else ""),
        "",
        "| scenario | controller | max e_p [m] | RMS e_p [m] | max e_θ [deg] | settling [s] "
        "| max e_p incl. start [m] | " + ("max / RMS e_p feasible [m] (share) | " if feas
                                         else "") + "paper (max e_p) [m] |",
        "|---|---|---|---|---|---|---|" + ("---|" if feas else "") + "---|",
    ]
    for r in summary:
        fe = ""
        if feas:
            fe = (f"{f(r.get('max_pos_err_feasible_m_worst'))} / "
                  f"{f(r.get('rms_pos_err_feasible_m_worst'))} "
                  f"({100 * r.get('feasible_share', 0.0):.0f} %) | ")
        lines.append(
            f"| {r['scenario']} | {r['controller']} | {f(r['max_pos_err_ss_m_worst'])} "
            f"({f(r['max_pos_err_ss_m_mean'])}) | {f(r['rms_pos_err_ss_m_worst'])} "
            f"({f(r['rms_pos_err_ss_m_mean'])}) | "
            f"{f(math.degrees(r['max_heading_err_ss_rad_worst']), 2)} "
            f"| {f(r['settling_time_s_worst'], 1)} | {f(r['max_pos_err_m_worst'], 2)} | "
            f"{fe}{r['paper']} |")
    return "\n".join(lines)
