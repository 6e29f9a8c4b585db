"""Batched (hil.batch.run_batch) against one-by-one (hil.runner.run) closed loops, one core,
measured in the same run: ftc-fixed, E1-length (120 s) random stress scenarios.

    python benchmarks/bench_batch.py [--n 1000] [--single 20] [--duration 120]

The one-by-one figure is measured on ``--single`` scenarios of the same campaign and given
per scenario (1,000 one-by-one E1-length runs take about 2.5 h on this machine).
"""

from __future__ import annotations

import argparse
import json
import time

from firmware_model.controllers import make_controller
from hil.batch import run_batch
from hil.campaign import random_cases
from hil.runner import run


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--single", type=int, default=20)
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--controller", default="ftc-fixed")
    a = ap.parse_args(argv)
    cases = random_cases(a.n, 0, "stress", [a.controller], duration=a.duration)
    scen = [c.scenario() for c in cases]
    ctrl = make_controller(a.controller)
    t0 = time.perf_counter()
    singles = [run(scen[j], ctrl, seed=cases[j].seed) for j in range(a.single)]
    t_single = (time.perf_counter() - t0) / a.single
    t0 = time.perf_counter()
    res = run_batch(scen, a.controller, [c.seed for c in cases])
    t_batch = (time.perf_counter() - t0) / a.n
    same = all(singles[j].metrics == res.metrics[j] for j in range(a.single))
    out = {"scenarios": a.n, "duration_s": a.duration, "controller": a.controller,
           "one_by_one_s_per_scenario": round(t_single, 4),
           "batched_s_per_scenario": round(t_batch, 4),
           "speedup": round(t_single / t_batch, 2),
           "one_by_one_total_estimate_s": round(t_single * a.n, 1),
           "batched_total_s": round(t_batch * a.n, 1),
           "metrics_identical_on_single_subset": same}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
