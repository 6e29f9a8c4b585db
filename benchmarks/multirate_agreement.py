"""``ftc-fixed`` against the multi-rate float ``ftc`` (issue 20, docs/firmware.md "The
multi-rate program"): E1-E4 over seeds, max and RMS position error over the steady window,
saturation sites, and the fault flags of the GNSS step and the encoder scale fault.

    python -m benchmarks.multirate_agreement --seeds 0-14 [--plant paper] [--workers 2]
        [--json out.json]

Each run is ``hil.sim.runner.run(scenario, controller, seed, plant=...)``, what
``tmv-ftc simulate --plant P --scenario S --controller ftc|ftc-fixed --seed N --json`` runs;
the fixed controller on the C back end (the same bits as the executor). The flag checks are those of
``tests/test_ftc.py`` (E1 with a 1 m GNSS step on X at 60 s: flagged within 0.5 s; a 1.2
encoder scale fault on the left wheel at 60 s: within 2 s), for both controllers, seed 0.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor

CHANNELS = ("x", "y", "theta", "omega_l", "omega_r")


class _FlagTimes:
    """The first time each fault bit of ftc-fixed's STATUS word is set (bits 2-6)."""

    def __init__(self, ctrl, period: float):
        self.ctrl, self.T, self.k = ctrl, period, 0
        self.flag_times: dict[str, float] = {}
        self._step = ctrl.step
        ctrl.step = self.step

    def step(self, meas, ref):
        out = self._step(meas, ref)
        self.k += 1
        status = int(round(self.ctrl.output("STATUS")))
        for i, ch in enumerate(CHANNELS):
            if status >> (2 + i) & 1 and ch not in self.flag_times:
                self.flag_times[ch] = round(self.k * self.T, 6)
        return out


def _controller(name: str):
    from firmware_model.controllers import make_controller
    from firmware_model.programs.registry import make_fixed_controller

    if name == "ftc-fixed":
        return make_fixed_controller("ftc", backend="c")
    return make_controller(name)


def one(job):
    """(scenario, controller, seed, plant, fault) -> a row of figures."""
    from firmware_model.params import DEFAULT
    from hil.sim.runner import run
    from hil.sim.scenarios import SCENARIOS, get_scenario

    scenario, name, seed, plant, fault = job
    ctrl = _controller(name)
    sc = get_scenario(scenario)
    if fault is not None:
        from hil.sim.faults import FaultSchedule, SensorFault

        sc = SCENARIOS[scenario].with_faults(FaultSchedule(sensor=(SensorFault(**fault),)))
    tracker = _FlagTimes(ctrl, DEFAULT.timing.controller_period) if name == "ftc-fixed" \
        else None
    t0 = time.perf_counter()
    res = run(sc, ctrl, seed=seed, plant=plant)
    m = res.metrics
    flags = dict(tracker.flag_times) if tracker is not None else dict(ctrl.flag_times)
    sat = ctrl.saturations() if hasattr(ctrl, "saturations") else []
    return {"scenario": scenario, "controller": name, "seed": seed, "plant": plant,
            "fault": fault, "max": m["max_pos_err_ss_m"], "rms": m["rms_pos_err_ss_m"],
            "flags": flags, "saturations": sat, "wall_s": round(time.perf_counter() - t0, 1)}


def _seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(s) for s in text.split(",")]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-4")
    ap.add_argument("--scenarios", default="E1,E2,E3,E4")
    ap.add_argument("--plant", default="paper")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--no-flags", action="store_true")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    try:
        seeds = _seeds(a.seeds)
    except ValueError:
        print(f"multirate_agreement: bad --seeds {a.seeds!r} (0-14 or 0,3,5)", file=sys.stderr)
        return 2
    jobs = [(s, c, n, a.plant, None) for s in a.scenarios.split(",") for n in seeds
            for c in ("ftc", "ftc-fixed")]
    if not a.no_flags:
        for c in ("ftc", "ftc-fixed"):
            jobs.append(("E1", c, 0, a.plant, {"kind": "bias", "channel": "x", "start": 60.0,
                                               "value": 1.0}))
            jobs.append(("E1", c, 0, a.plant, {"kind": "scale", "channel": "omega_l",
                                               "start": 60.0, "gain": 1.2}))
    rows = []
    with ProcessPoolExecutor(max_workers=max(1, a.workers)) as pool:
        for r in pool.map(one, jobs):   # in order, as they finish: progress on stderr
            rows.append(r)
            print(f"  {r['scenario']} {r['controller']} seed {r['seed']}: max {r['max']:.4f} "
                  f"rms {r['rms']:.4f} flags {r['flags']} sat {r['saturations']}",
                  file=sys.stderr, flush=True)
    by = {(r["scenario"], r["controller"], r["seed"]): r for r in rows if r["fault"] is None}
    print(f"plant {a.plant}: max [m] (RMS) over the steady window; diff = ftc-fixed - ftc")
    worst = 0.0
    for s in a.scenarios.split(","):
        for n in seeds:
            f, x = by[(s, "ftc", n)], by[(s, "ftc-fixed", n)]
            d = 1000 * (x["max"] - f["max"])
            if s in ("E2", "E3"):
                worst = max(worst, abs(d))
            print(f"{s} seed {n:2d}: ftc {f['max']:.4f} ({f['rms']:.4f})  ftc-fixed "
                  f"{x['max']:.4f} ({x['rms']:.4f})  diff {d:+.1f} mm  sat {x['saturations']}")
    print(f"largest |diff| on E2/E3: {worst:.1f} mm")
    for r in rows:
        if r["fault"] is not None:
            print(f"flags {r['controller']} {r['fault']['kind']} {r['fault']['channel']}: "
                  f"{r['flags']}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
