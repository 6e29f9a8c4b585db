"""The H2 observer design's intensities against the E1-E4 errors of ``ftc``, on both plants.

For each design (a set of ``H2Spec`` overrides), the controller tables L_x, L_d, L_w are
re-solved on the committed grid (``synthesis_h2.h2_tables``; about 10 s), and ``ftc`` runs the
scenarios on the given seeds with those tables and the committed tuned gains. It prints, per
design, plant and scenario, the worst and mean max position error and the worst RMS over the
steady window, the worst position estimation error, and the slowest mode of the interpolated
tables. This is the measurement behind the decisions in docs/synthesis.md §4.

    python -m benchmarks.sweep_h2 [--design "q_disturbance=0.3,0.03,0.3;leak_disturbance=0,0,0"]...
        [--q 0.1,0.03] [--leak L] [--seeds 0-4] [--scenarios E1,E2,E3,E4]
        [--plants paper,truth] [--workers 2] [--json]

``--design`` may be repeated; each is a ``;``-separated list of ``field=v1,v2,...`` overrides of
``H2Spec`` (a tuple field takes its full tuple). ``--q`` is a shortcut: one design per value of
the lateral (v_y) disturbance intensity, with ``--leak`` as the lateral leak. With neither, the
committed design is measured. ``--seeds A-B`` (inclusive) or ``A``, as ``tmv-ftc tune
--evaluate`` reads them: tune and choose on 0-4, report the held-out 5-14 too
(docs/experiments.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import pickle
import tempfile
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from hil.cli.tune import seed_range


def parse_design(text: str) -> dict:
    """``"q_disturbance=0.3,0.03,0.3;leak_disturbance=0,0,0"`` -> H2Spec overrides."""
    from firmware_model.synthesis_h2 import H2Spec

    base = H2Spec()
    out = {}
    for part in filter(None, (p.strip() for p in text.split(";"))):
        key, _, value = part.partition("=")
        key = key.strip()
        if not hasattr(base, key):
            raise SystemExit(f"sweep_h2: H2Spec has no field {key!r}")
        vals = tuple(float(v) for v in value.split(","))
        cur = getattr(base, key)
        if isinstance(cur, tuple):
            if len(vals) != len(cur):
                raise SystemExit(f"sweep_h2: {key} takes {len(cur)} values, got {len(vals)}")
            out[key] = vals
        else:
            out[key] = vals[0]
    return out


def design_tables(overrides: dict):
    """The committed gain set with its H2 tables re-solved for ``overrides``."""
    from firmware_model.gains import load_gains
    from firmware_model.params import DEFAULT
    from firmware_model.synthesis_h2 import H2Spec, h2_tables

    gs = load_gains()
    spec = dataclasses.replace(H2Spec(), **overrides)
    tabs, rep = h2_tables(DEFAULT, spec, gs.vx_axis, gs.omega_axis)
    h2 = {**gs.spec.get("h2", {}), **spec.to_dict()}
    return dataclasses.replace(gs, tables={**gs.tables, **tabs},
                               spec={**gs.spec, "h2": h2}), rep


def _run(job):
    path, scenario, seed, plant = job
    from firmware_model.controllers import make_controller
    from firmware_model.reference.ftc import FTC
    from hil.sim.metrics import estimate_summary
    from hil.sim.runner import run
    from hil.sim.scenarios import get_scenario

    with open(path, "rb") as fh:
        gs = pickle.load(fh)
    base = make_controller("ftc")  # the committed tuned gains
    # everything else (leak, K_eta, sliced and rated schedule) is wired from the gain set as
    # for the committed file
    ctrl = FTC(params=base.params, gains=base.gains, gainset=gs)
    res = run(get_scenario(scenario), ctrl, seed=seed, plant=plant)
    return scenario, seed, {**res.metrics, **estimate_summary(res, ctrl)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--design", action="append", default=[])
    ap.add_argument("--q", default=None)
    ap.add_argument("--leak", type=float, default=None)
    ap.add_argument("--seeds", default="0-4", type=seed_range)
    ap.add_argument("--scenarios", default="E1,E2,E3,E4")
    ap.add_argument("--plants", default="paper,truth")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    designs = [(d, parse_design(d)) for d in a.design]
    for q in (a.q.split(",") if a.q else []):
        text = f"q_disturbance=0.3,{q},0.3"
        if a.leak is not None:
            text += f";leak_disturbance=0,{a.leak},0"
        designs.append((text, parse_design(text)))
    if not designs:
        designs = [("committed", {})]
    scenarios = a.scenarios.split(",")
    plants = a.plants.split(",")
    seeds = list(a.seeds)
    rows = []
    with tempfile.TemporaryDirectory() as tmp, ProcessPoolExecutor(a.workers) as pool:
        for n, (label, over) in enumerate(designs):
            gs, rep = design_tables(over)
            path = os.path.join(tmp, f"gains_{n}.pkl")
            with open(path, "wb") as fh:
                pickle.dump(gs, fh)
            groups = [(p, s) for p in plants for s in scenarios]
            jobs = [(path, s, k, p) for p, s in groups for k in seeds]
            out = list(pool.map(_run, jobs))  # in the order of jobs: a group's seeds together
            for g, (p, s) in enumerate(groups):
                m = [r for _, _, r in out[g * len(seeds):(g + 1) * len(seeds)]]
                mx = [r["max_pos_err_ss_m"] for r in m]
                rows.append({
                    "design": label, "plant": p, "scenario": s,
                    "seeds": f"{seeds[0]}-{seeds[-1]}",
                    "max_worst_m": max(mx), "max_mean_m": float(np.mean(mx)),
                    "rms_worst_m": max(r["rms_pos_err_ss_m"] for r in m),
                    "est_max_worst_m": max(r.get("max_est_err_ss_m", float("nan")) for r in m),
                    "slowest_mode_interior_per_s": rep["min_decay_rate_interior_per_s"],
                })
    if a.json:
        print(json.dumps(rows, indent=1))
        return 0
    print(f"seeds {seeds[0]}-{seeds[-1]}; ftc with the committed tuned gains")
    print(f"{'plant':>5} {'scen':>4} {'max worst':>9} {'max mean':>8} {'rms worst':>9} "
          f"{'est max':>7} {'slowest [1/s]':>13}  design")
    for r in rows:
        print(f"{r['plant']:>5} {r['scenario']:>4} {r['max_worst_m']:>9.3f} "
              f"{r['max_mean_m']:>8.3f} {r['rms_worst_m']:>9.3f} {r['est_max_worst_m']:>7.3f} "
              f"{r['slowest_mode_interior_per_s']:>13.3g}  {r['design']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
