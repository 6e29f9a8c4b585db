"""``tmv-ftc simulate``: one scenario in the direct (busless) closed loop (docs/cli.md)."""

from __future__ import annotations

import json
import sys

from hil.cli.common import SIM_COLUMNS, finite_json, print_table, validate_run

__all__ = ["NAME", "HELP", "add_parser", "run"]

NAME = "simulate"
HELP = "run one scenario in the direct (busless) closed loop"


def add_parser(sub):
    from firmware_model.controllers import CONTROLLERS
    from hil.cli import validation as V
    from hil.sim.scenarios import SCENARIOS

    s = sub.add_parser(NAME, help=HELP)
    s.add_argument("--scenario", default="E1",
                   help=f"one of {', '.join(SCENARIOS)} or a scenario .toml/.json file")
    s.add_argument("--controller", default="pid", help="one of: " + ", ".join(CONTROLLERS))
    s.add_argument("--seed", type=V.seed, default=0, help="0 .. 2**32-1")
    s.add_argument("--duration", type=V.duration, default=None,
                   help=f"override [s], > 0 and <= {V.MAX_DURATION_S:g}")
    s.add_argument("--faults", help="fault schedule file (.toml/.json) replacing the "
                   "scenario's faults")
    V.add_plant_option(s)
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.add_argument("--plot", type=V.output_file(".png", ".pdf", ".svg", option="--plot"),
                   help="save the trajectory/error figure (.png, .pdf or .svg)")
    s.add_argument("--trace", type=V.output_file(".npz", ".csv", option="--trace"),
                   help="save the trace (.npz or .csv)")
    s.set_defaults(func=run)
    return s


def run(args) -> int:
    from hil.sim import runner  # runner.run: looked up at the call (tests replace it)
    from hil.sim.metrics import estimate_summary, feasible_run_metrics

    scenario, ctrl = validate_run(args.scenario, args.controller, args.faults, args.duration)
    res = runner.run(scenario, ctrl, seed=args.seed, duration=args.duration, plant=args.plant)
    summary = res.summary()
    summary["plant"] = args.plant
    if args.plant == "truth":  # the issue 19 targets over the reference's feasible parts
        summary.update(feasible_run_metrics(res, scenario))
    summary["gain_source"] = getattr(ctrl, "gain_source", "defaults")
    summary.update(estimate_summary(res, ctrl))
    if args.trace:
        res.trace.save(args.trace)
    if args.plot:
        from hil.report.plots import plot_tracking  # lazy: matplotlib

        plot_tracking(res, args.plot)
    bad: list[str] = []
    summary = finite_json(summary, bad=bad)
    if args.json:
        print(json.dumps(summary, allow_nan=False))
    else:
        print_table([summary], SIM_COLUMNS, title=f"{scenario.name}: {scenario.description} "
                    f"({args.plant} plant)")
        if args.plot:
            print(f"plot: {args.plot}")
        if args.trace:
            print(f"trace: {args.trace}")
    if bad:
        print(f"tmv-ftc: error: the run diverged: non-finite {', '.join(bad)} (null in the "
              f"JSON)", file=sys.stderr)
        return 1
    return 0
