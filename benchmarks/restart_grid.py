"""Restarts after a sensor-group silence in E1's start-up (docs/ftc.md §5, "Restart"): the
position error 8 s and 12 s after the operator's acknowledge, over the HIL (``run_hil``).

    python -m benchmarks.restart_grid --controllers ftc ftc-fixed [--workers 2] [--out rows.jsonl]

The grid is the corners of ``test_sensor_group_loss_ends_in_safe_state_and_recovers_after_ack``
(tests/test_properties_hil.py): both groups (gnss, wheels), silences from 1.5 / 2.0 / 2.5 s,
0.4 / 0.6 / 0.8 s long, acknowledged 0.05 / 0.2 / 0.4 s after, plus the regression case of
``test_regression_ftc_recovers_from_a_long_gnss_silence_in_its_start_up`` (gnss, 1.50 s,
0.79 s, 0.30 s): 55 runs per controller, E1 seed 1. One JSON line per run, then one summary
line per controller (the worst errors and how many runs are above RECOVER_M = 0.2 m at 12 s).
"""

from __future__ import annotations

import argparse
import itertools
import json
from concurrent.futures import ProcessPoolExecutor

#: (group, silence start [s], length [s], ack after the silence [s])
CASES = [("gnss", 1.5, 0.79, 0.3)] + list(itertools.product(
    ("gnss", "wheels"), (1.5, 2.0, 2.5), (0.4, 0.6, 0.8), (0.05, 0.2, 0.4)))
RECOVER_M = 0.2


def _silence(messages, on):
    def hook(nodes):
        for m in messages:
            (nodes["plant"].silence.add if on else nodes["plant"].silence.discard)(m)
    return hook


def measure(job) -> dict:
    name, (group, t0, length, ack_after) = job
    import numpy as np

    from firmware_model.controllers import make_controller
    from hil.can.harness import HilConfig, run_hil
    from hil.can.nodes import GROUPS
    from hil.sim.scenarios import get_scenario

    t1 = t0 + length
    t_ack = t1 + ack_after
    msgs = GROUPS[group][0]
    ev = ((t0, _silence(msgs, True)), (t1, _silence(msgs, False)))
    res = run_hil(get_scenario("E1"), make_controller(name), seed=1, duration=t_ack + 12.0,
                  config=HilConfig(events=ev, acks=(t_ack,)))
    tr = res.run.trace
    e = np.hypot(tr.state[:, 0] - tr.ref[:, 0], tr.state[:, 1] - tr.ref[:, 1])
    k8 = int(np.argmin(np.abs(tr.t - (t_ack + 8.0))))
    return {"controller": name, "group": group, "start": t0, "length": length,
            "ack_after": ack_after, "err_8s_m": round(float(e[k8]), 4),
            "err_12s_m": round(float(e[-1]), 4), "acks": res.bus["acks"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controllers", nargs="+", default=["ftc", "ftc-fixed"])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=None, help="also write the rows here (JSON lines)")
    args = ap.parse_args(argv)
    jobs = [(c, case) for c in args.controllers for case in CASES]
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        rows = list(pool.map(measure, jobs))
    out = open(args.out, "w") if args.out else None
    try:
        for row in rows:
            line = json.dumps(row)
            print(line, flush=True)
            if out:
                out.write(line + "\n")
    finally:
        if out:
            out.close()
    for c in args.controllers:
        mine = [r for r in rows if r["controller"] == c]
        print(json.dumps({"summary": c, "runs": len(mine),
                          "worst_err_8s_m": max(r["err_8s_m"] for r in mine),
                          "worst_err_12s_m": max(r["err_12s_m"] for r in mine),
                          "over_recover_m": sum(r["err_12s_m"] > RECOVER_M for r in mine)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
