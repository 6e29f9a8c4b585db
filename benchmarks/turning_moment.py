"""The observer's structured turning moment (issue 19; docs/synthesis.md §4, "a structured
turning moment"): ``ftc`` with observer and FTC gain overrides against E1-E4 on both plants.

    python -m benchmarks.turning_moment [--obs turn_rate=0,turn_shape=tanh] \\
        [--ftc turn_feedforward=0] [--plants paper,truth] [--scenarios E1,E2,E3,E4] \\
        [--seeds 0-4] [--out rows.jsonl]

Per run (one JSON line): the steady-window max and RMS position error, the position-estimate
error (max |x_hat - x| from 10 s and over the steady window), the sensor channels flagged,
the mean and max |delta tau| per scan (``hil.sim.metrics.torque_rate``, without fault onsets)
and the final turning-moment coefficient c_hat; then per plant and scenario the worst seed.
``--obs`` overrides ``ObserverGains`` fields (the term is on by default; turn_rate 0 is the
observer without it), ``--ftc`` ``FTCGains`` fields over the committed tuned gains. One
process (the machine is shared); a run of E4 takes about 7 s.
"""

from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np


def _overrides(text: str, cls) -> dict:
    out = {}
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for part in filter(None, (p.strip() for p in (text or "").split(","))):
        key, _, value = part.partition("=")
        if key not in fields:
            raise SystemExit(f"turning_moment: {cls.__name__} has no field {key!r}")
        cur = getattr(cls(), key)
        if isinstance(cur, bool):
            out[key] = value.strip().lower() in ("1", "true", "yes")
        elif isinstance(cur, (int, float)):
            out[key] = type(cur)(float(value))
        else:
            out[key] = value.strip()
    return out


def make(obs: dict, ftc: dict):
    from firmware_model.controllers import make_controller
    from firmware_model.reference.ftc import FTC
    from firmware_model.reference.observers import ObserverGains

    base = make_controller("ftc")  # the committed tuned gains
    return FTC(params=base.params, gains=dataclasses.replace(base.gains, **ftc),
               observer_gains=dataclasses.replace(ObserverGains(), **obs))


def measure(obs: dict, ftc: dict, plant: str, scenario: str, seed: int) -> dict:
    from hil.sim.metrics import fault_onsets, position_error, torque_rate
    from hil.sim.runner import run
    from hil.sim.scenarios import get_scenario

    sc = get_scenario(scenario)
    c = make(obs, ftc)
    r = run(sc, c, seed=seed, plant=plant)
    tr, est = r.trace, r.trace.estimates
    xh = est["x_hat"]
    e = position_error(xh, tr.state)  # the estimate against the true position
    lo, hi = r.metrics["window_s"]
    rate = torque_rate(tr.t, tr.tau_cmd, fault_onsets(sc.faults_for("ftc")))
    return {"plant": plant, "sc": scenario, "seed": seed,
            "max_ss": r.metrics["max_pos_err_ss_m"], "rms_ss": r.metrics["rms_pos_err_ss_m"],
            "est_max_10s": float(e[tr.t >= 10.0].max()),
            "est_max_ss": float(e[(tr.t >= lo - 1e-9) & (tr.t <= hi + 1e-9)].max()),
            "flags": sorted(c.flag_times), "mean_dtau": rate["mean_dtau_Nm"],
            "max_dtau": rate["max_dtau_Nm"],
            "c_turn_end": float(np.asarray(est["c_turn"])[-1]) if "c_turn" in est else None}


def main(argv=None) -> int:
    from firmware_model.reference.ftc import FTCGains
    from firmware_model.reference.observers import ObserverGains
    from hil.cli.tune import seed_range

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--obs", default="")
    ap.add_argument("--ftc", default="")
    ap.add_argument("--plants", default="paper,truth")
    ap.add_argument("--scenarios", default="E1,E2,E3,E4")
    ap.add_argument("--seeds", default="0-4", type=seed_range)
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    obs = _overrides(a.obs, ObserverGains)
    ftc = _overrides(a.ftc, FTCGains)
    rows = []
    for p in a.plants.split(","):
        for s in a.scenarios.split(","):
            for k in a.seeds:
                row = {"obs": a.obs, "ftc": a.ftc, **measure(obs, ftc, p, s, k)}
                rows.append(row)
                if a.out:
                    with open(a.out, "a") as fh:
                        fh.write(json.dumps(row) + "\n")
    print(f"obs: {a.obs or '-'}  ftc: {a.ftc or '-'}  seeds {a.seeds[0]}-{a.seeds[-1]}, "
          "worst seed")
    print(f"{'plant':>5} {'scen':>4} {'max':>7} {'rms':>6} {'est10s':>6} {'est ss':>6} "
          f"{'dtau mean':>9} {'dtau max':>8} {'c_hat':>6}  flags")
    for p in a.plants.split(","):
        for s in a.scenarios.split(","):
            g = [r for r in rows if r["plant"] == p and r["sc"] == s]
            flags = sorted({f"{ch}@{r['seed']}" for r in g for ch in r["flags"]})
            cs = [r["c_turn_end"] for r in g if r["c_turn_end"] is not None]
            print(f"{p:>5} {s:>4} {max(r['max_ss'] for r in g):7.3f} "
                  f"{max(r['rms_ss'] for r in g):6.3f} {max(r['est_max_10s'] for r in g):6.3f} "
                  f"{max(r['est_max_ss'] for r in g):6.3f} {max(r['mean_dtau'] for r in g):9.2f} "
                  f"{max(r['max_dtau'] for r in g):8.2f} "
                  f"{(np.mean(cs) if cs else float('nan')):6.0f}  {' '.join(flags) or '-'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
