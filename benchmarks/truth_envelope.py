"""The truth plant's envelope (docs/model.md §10): per motor efficiency, the top steady speed
and turn rate against the turning radius, and the steady E1 circle (R = 10 m, 1 m/s).

    python -m benchmarks.truth_envelope [--json]
"""

from __future__ import annotations

import argparse
import json
import math

from hil.sim.truth import envelope, steady_turn

CASES = {"both motors healthy": (1.0, 1.0), "right motor at 60 %": (1.0, 0.6)}


def measure() -> dict:
    out = {}
    for name, eta in CASES.items():
        env = envelope(eta=eta)
        e1 = steady_turn(1.0, 10.0, eta=eta)
        out[name] = {"eta": list(eta), "rows": env["rows"],
                     "E1": {k: e1[k] for k in ("tau_L", "tau_R", "v_y", "slip_L", "slip_R",
                                               "M_z", "limit_R", "feasible")}}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    res = measure()
    if args.json:
        print(json.dumps(res, indent=2, default=lambda v: None if v == math.inf else v))
        return 0
    for name, r in res.items():
        print(f"{name} (eta = {r['eta']}); left turns (the right motor is the outer one)")
        print("  | radius [m] | top speed [m/s] | turn rate [rad/s] |")
        print("  |---|---|---|")
        for row in r["rows"]:
            R = "straight" if math.isinf(row["R"]) else f"{row['R']:g}"
            print(f"  | {R} | {row['v_max']:.2f} | {row['omega_max']:.3f} |")
        e = r["E1"]
        print(f"  E1 circle: tau_L {e['tau_L']:.2f} N m, tau_R {e['tau_R']:.2f} N m "
              f"(difference {e['tau_R'] - e['tau_L']:.2f}), slips {e['slip_L']:.4f} / "
              f"{e['slip_R']:.4f}, turning moment {-e['M_z']:.1f} N m, feasible {e['feasible']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
