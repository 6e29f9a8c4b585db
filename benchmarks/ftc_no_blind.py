"""Issue 19's measurement of the FTC's fault isolation on both plants (docs/ftc.md §4):
per (plant, scenario, seed) the steady max and RMS tracking error, the sensor channels
flagged, the final mode (2: controlled stop) and the worst position-estimate error from 1 s and
from 10 s, one JSON line each.

    TMV_FTC_EXECUTOR=c python -m benchmarks.ftc_no_blind --controller ftc-fixed \\
        --plants paper,truth --seeds 0-14 --out runs.jsonl
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from firmware_model.controllers import make_controller
from firmware_model.interface import CHANNELS
from hil.sim.metrics import position_error
from hil.sim.runner import run
from hil.sim.scenarios import SCENARIOS


def _seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(s) for s in text.split(",")]


def measure(ctrl_name: str, plant: str, scenario: str, seed: int) -> dict:
    t0 = time.perf_counter()
    c = make_controller(ctrl_name)
    r = run(SCENARIOS[scenario], c, seed=seed, plant=plant)
    tr, est = r.trace, r.trace.estimates
    xh = est["x_hat"] if "x_hat" in est else np.stack([est[f"x_hat_{i}"] for i in range(6)], 1)
    e = position_error(xh, tr.state)  # the estimate against the true position
    if hasattr(c, "exe"):
        st = int(c.exe.O[c._outputs["STATUS"]])
        flags = [ch for i, ch in enumerate(CHANNELS) if st >> (i + 2) & 1]
    else:
        flags = sorted(c.flag_times)
    i60 = min(int(np.searchsorted(tr.t, 60.0)), len(tr.t) - 1)

    def at(key, k, col=None):
        """An estimate at sample k (rounded), or None for a controller without it."""
        if key not in est:
            return None
        v = np.asarray(est[key])[k]
        return round(float(v[col]), 3) if col is not None else [round(float(x), 3) for x in v]
    return {"ctrl": ctrl_name, "plant": plant, "sc": scenario, "seed": seed,
            "max_ss": r.metrics["max_pos_err_ss_m"], "rms_ss": r.metrics["rms_pos_err_ss_m"],
            "est_max_1s": float(e[tr.t >= 1.0].max()), "est_max_10s": float(e[tr.t >= 10.0].max()),
            "eta_60s": at("eta_hat", i60), "eta_end": at("eta_hat", -1),
            "d_hat_v_60s": at("d_hat", i60, 3), "d_hat_v_end": at("d_hat", -1, 3),
            "flags": flags, "mode_end": float(np.asarray(est["mode"])[-1]),
            "wall": round(time.perf_counter() - t0, 1)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="ftc-fixed")
    ap.add_argument("--plants", default="paper,truth")
    ap.add_argument("--scenarios", default="E1,E2,E3,E4")
    ap.add_argument("--seeds", default="0-4")
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    for plant in a.plants.split(","):
        for sc in a.scenarios.split(","):
            for seed in _seeds(a.seeds):
                with open(a.out, "a") as f:
                    f.write(json.dumps(measure(a.controller, plant, sc, seed)) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
