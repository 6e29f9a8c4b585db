"""Torque smoothness (issue 19): mean and max |delta tau| per scan, with the tracking errors.

    python -m benchmarks.torque_rate --controllers ftc ftc-fixed --plants paper truth \
        --scenarios E1 E2 E3 E4 --seeds 0-4 [--workers 2] [--out rows.jsonl]

One JSON line per run (``hil.sim.metrics.torque_rate`` without the ``ONSET_WINDOW_S`` after
each fault's start or end, the steady-window max and RMS error, the fault flags, and for a
fixed-point program its saturation sites that fired), then one summary line per controller,
plant and scenario: the worst run's mean and max |delta tau| and max error. ``ftc-fixed`` runs
on the C back end when a compiler is found (the same bits as the Python executor).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor


def _seeds(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out.extend(range(int(lo), int(hi or lo) + 1))
    return out


def measure(job) -> dict:
    name, plant, scenario_name, seed = job
    from firmware_model.controllers import make_controller
    from hil.sim.metrics import fault_onsets, torque_rate
    from hil.sim.runner import run
    from hil.sim.scenarios import get_scenario

    scenario = get_scenario(scenario_name)
    ctrl = make_controller(name)
    res = run(scenario, ctrl, seed=seed, plant=plant)
    rate = torque_rate(res.trace.t, res.trace.tau_cmd, fault_onsets(scenario.faults_for(name)))
    raw = torque_rate(res.trace.t, res.trace.tau_cmd)
    row = {"controller": name, "plant": plant, "scenario": scenario_name, "seed": seed,
           "mean_dtau_Nm": round(rate["mean_dtau_Nm"], 3),
           "max_dtau_Nm": round(rate["max_dtau_Nm"], 2),
           "max_dtau_with_onset_Nm": round(raw["max_dtau_Nm"], 2),
           "max_pos_err_ss_m": round(res.metrics["max_pos_err_ss_m"], 4),
           "rms_pos_err_ss_m": round(res.metrics["rms_pos_err_ss_m"], 4),
           "flags": dict(getattr(ctrl, "flag_times", {}) or {})}
    if hasattr(ctrl, "saturations"):
        row["saturations"] = len(ctrl.saturations())
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controllers", nargs="+", default=["ftc", "ftc-fixed"])
    ap.add_argument("--plants", nargs="+", default=["paper"])
    ap.add_argument("--scenarios", nargs="+", default=["E1", "E2", "E3", "E4"])
    ap.add_argument("--seeds", default="0-4", help="e.g. 0-4 or 5-14 or 0,3")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=None, help="also write the rows here (JSON lines)")
    args = ap.parse_args(argv)
    os.environ.setdefault("TMV_FTC_EXECUTOR", "c")
    jobs = [(c, p, s, k) for p in args.plants for c in args.controllers
            for s in args.scenarios for k in _seeds(args.seeds)]
    rows = []
    out = open(args.out, "a") if args.out else None
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        for row in pool.map(measure, jobs):
            rows.append(row)
            line = json.dumps(row)
            print(line, flush=True)
            if out:
                out.write(line + "\n")
                out.flush()
    groups: dict[tuple, list] = {}
    for r in rows:
        groups.setdefault((r["controller"], r["plant"], r["scenario"]), []).append(r)
    for (c, p, s), rs in groups.items():
        print(json.dumps({"summary": [c, p, s], "seeds": args.seeds,
                          "worst_mean_dtau_Nm": max(r["mean_dtau_Nm"] for r in rs),
                          "worst_max_dtau_Nm": max(r["max_dtau_Nm"] for r in rs),
                          "worst_max_pos_err_ss_m": max(r["max_pos_err_ss_m"] for r in rs),
                          "worst_rms_pos_err_ss_m": max(r["rms_pos_err_ss_m"] for r in rs)}))
    if out:
        out.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
