"""The stress campaign on the truth plant (issue 19), with the two figures a campaign's
verdicts do not give: lost vehicles and false isolations (docs/campaigns.md, "The stress
campaign on the truth plant").

    .venv/bin/python benchmarks/campaign_truth.py [--cases 1000] [--seed 0] [--plant truth]
        [--controller ftc-fixed] [--batch 100] [--out FILE.json]

The cases are ``tmv-ftc campaign --random N --seed S --envelope stress --plant truth``'s
(``hil.campaign.cases.random_cases``: 20 s runs), run in lockstep batches
(``hil.sim.batch.run_batch``, bit-identical to one by one), and per case it reduces, scan by
scan:

* **tracking**: the max position error over the steady window [10, 20] s (the campaign's);
* **lost vehicle**: the largest distance between the controller's position estimate
  (``DIAG_X_HAT_0/1``) and the true position over the scans at which no sensor fault of the
  case is active on any channel, from 1 s on (the estimate starts from the first sample);
  lost when it exceeds ``LOST_M`` = 0.5 m;
  also over the healthy scans before any fault has started (``lost_before_any_fault``);
* **false isolation**: a channel flag (status bit 2 + channel) raised while that channel has
  had no sensor fault yet (none started at or before that scan).

Every batch's figures go to ``--out`` as they come (a run stopped half-way keeps what it had).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from firmware_model.interface import CHANNELS  # noqa: E402
from firmware_model.params import DEFAULT  # noqa: E402
from hil.campaign.cases import random_cases  # noqa: E402
from hil.sim.batch import run_batch  # noqa: E402

LOST_M = 0.5
HEALTHY_FROM_S = 1.0


def _masks(cases, N: int, T: float):
    """(N, B) healthy (no sensor fault active, t >= HEALTHY_FROM_S) and, per channel, (N, B)
    'a fault has started on this channel by this scan'."""
    t = np.arange(N) * T
    healthy = np.repeat((t >= HEALTHY_FROM_S)[:, None], len(cases), axis=1)
    started = np.zeros((len(CHANNELS), N, len(cases)), dtype=bool)
    for j, c in enumerate(cases):
        for f in c.schedule.sensor:
            active = (t >= f.start) & ((t < f.end) if f.end is not None else True)
            healthy[:, j] &= ~active
            started[CHANNELS.index(f.channel), :, j] |= t >= f.start
    return healthy, started


def run_part(cases, plant: str) -> list[dict]:
    T = DEFAULT.timing.controller_period
    N = int(round(cases[0].duration / T)) + 1
    healthy, started = _masks(cases, N, T)
    before = healthy & ~started.any(axis=0)   # healthy, and no fault has started yet
    B = len(cases)
    est_err = np.zeros(B)
    est_err_before = np.zeros(B)
    false_iso = [dict() for _ in range(B)]
    ix = {}

    def observer(k, ctrl, u, x):
        if not ix:
            ix.update(X=ctrl._outputs["DIAG_X_HAT_0"], Y=ctrl._outputs["DIAG_X_HAT_1"],
                      S=ctrl._outputs["STATUS"])
        O = ctrl.exe.O
        ex = O[ix["X"]] * ctrl._fr[ix["X"]] - x[:, 0]
        ey = O[ix["Y"]] * ctrl._fr[ix["Y"]] - x[:, 1]
        d = np.hypot(ex, ey)
        d = np.where(np.isfinite(d), d, np.inf)
        np.maximum(est_err, np.where(healthy[k], d, 0.0), out=est_err)
        np.maximum(est_err_before, np.where(before[k], d, 0.0), out=est_err_before)
        s = O[ix["S"]]
        for i, ch in enumerate(CHANNELS):
            bad = (((s >> (i + 2)) & 1) == 1) & ~started[i, k]
            for j in np.flatnonzero(bad):
                false_iso[j].setdefault(ch, round(k * T, 3))

    res = run_batch([c.scenario() for c in cases], cases[0].controller,
                    [c.seed for c in cases], observer=observer, plant=plant)
    out = []
    for j, c in enumerate(cases):
        m = res.metrics[j]
        out.append({"index": c.index, "seed": c.seed,
                    "max_pos_err_ss_m": float(m["max_pos_err_ss_m"]),
                    "max_est_err_healthy_m": float(est_err[j]),
                    "lost": bool(est_err[j] > LOST_M),
                    "max_est_err_before_faults_m": float(est_err_before[j]),
                    "lost_before_faults": bool(est_err_before[j] > LOST_M),
                    "false_isolations": false_iso[j],
                    "sensor_faults": [f"{f.kind}@{f.channel}" for f in c.schedule.sensor],
                    "actuator_faults": [f"{f.side} eta {f.eta:g}"
                                        for f in c.schedule.actuator]})
    return out


def summary(rows: list[dict]) -> dict:
    e = np.array([r["max_pos_err_ss_m"] for r in rows])
    fin = e[np.isfinite(e)]
    q = (lambda p: float(np.percentile(fin, p))) if len(fin) else (lambda p: math.nan)
    lost = [r["index"] for r in rows if r["lost"]]
    fiso = [r["index"] for r in rows if r["false_isolations"]]
    lost_clean = [r["index"] for r in rows if r["lost"] and not r["sensor_faults"]]
    return {"cases": len(rows), "non_finite": int((~np.isfinite(e)).sum()),
            "max_pos_err_ss_m": {"p50": q(50), "p90": q(90), "p99": q(99),
                                 "max": float(fin.max()) if len(fin) else math.nan},
            "over_0.2_m": int((fin > 0.2).sum()), "over_1_m": int((fin > 1.0).sum()),
            "lost_vehicles": len(lost), "lost_without_sensor_faults": len(lost_clean),
            "lost_before_any_fault": sum(1 for r in rows if r.get("lost_before_faults")),
            "false_isolation_cases": len(fiso),
            "false_isolations_by_channel": {ch: sum(1 for r in rows
                                                    if ch in r["false_isolations"])
                                            for ch in CHANNELS},
            "lost_examples": lost[:10], "false_isolation_examples": fiso[:10]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--plant", default="truth", choices=("paper", "truth"))
    ap.add_argument("--controller", default="ftc-fixed")
    ap.add_argument("--batch", type=int, default=100)
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    if a.cases < 1 or a.batch < 1 or not a.controller.endswith("-fixed"):
        ap.error("--cases and --batch >= 1; a fixed-point controller (<name>-fixed)")
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                            capture_output=True, text=True).stdout.strip()
    dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--",
                            "firmware_model", "hil"], capture_output=True,
                           text=True).stdout.strip()
    cases = random_cases(a.cases, a.seed, "stress", [a.controller], plant=a.plant)
    rows: list[dict] = []
    t0 = time.perf_counter()
    for i in range(0, len(cases), a.batch):
        rows += run_part(cases[i:i + a.batch], a.plant)
        wall = time.perf_counter() - t0
        doc = {"command": " ".join(["benchmarks/campaign_truth.py", *(argv or sys.argv[1:])]),
               "commit": commit, "work_tree_dirty": bool(dirty), "plant": a.plant,
               "controller": a.controller, "seed": a.seed, "wall_s": round(wall, 1),
               "load": os.getloadavg()[0], "summary": summary(rows), "cases": rows}
        if a.out:
            Path(a.out).write_text(json.dumps(doc, indent=1) + "\n")
        print(f"{len(rows)}/{len(cases)} cases, {wall:.0f} s: "
              + json.dumps({k: v for k, v in doc["summary"].items()
                            if not k.endswith("examples")}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
