"""``tmv-ftc reproduce``: the paper's experiments for every controller and seed
(docs/experiments.md)."""

from __future__ import annotations

import json
import math

from hil.cli.common import UsageError, print_table, progress_bar, split_names

__all__ = ["NAME", "HELP", "add_parser", "run"]

NAME = "reproduce"
HELP = ("run the paper's experiments for every controller and seed; write a results table "
        "and figures")


def add_parser(sub):
    from firmware_model.controllers import BASE_CONTROLLERS
    from hil.cli import validation as V
    from hil.sim.plants import PLANTS
    from hil.sim.scenarios import SCENARIOS

    r = sub.add_parser(NAME, help=HELP)
    r.add_argument("--scenarios", default=",".join(SCENARIOS))
    r.add_argument("--controllers", default=",".join(BASE_CONTROLLERS))
    r.add_argument("--seeds", type=V.count(1, V.MAX_SEEDS), default=5,
                   help=f"seeds 0..N-1, N <= {V.MAX_SEEDS}")
    r.add_argument("--out", default=None, help="directory for results.md/json and figures")
    r.add_argument("--workers", type=V.count(1, V.MAX_WORKERS), default=1)
    r.add_argument("--no-figures", action="store_true")
    r.add_argument("--plant", default="both", choices=("both", *PLANTS),
                   help="the simulated vehicle: both (default: a table per plant), paper (the "
                   "design model) or truth (docs/model.md)")
    r.add_argument("--json", action="store_true")
    r.set_defaults(func=run)
    return r


def run(args) -> int:
    from firmware_model.controllers import CONTROLLERS
    from hil.report.outputs import check_output_dir
    from hil.report.reproduce import reproduce  # lazy: the process pool and matplotlib
    from hil.sim.plants import PLANTS
    from hil.sim.scenarios import SCENARIOS

    scenarios = split_names(args.scenarios, SCENARIOS, "scenario")
    controllers = split_names(args.controllers, CONTROLLERS, "controller")
    if not scenarios or not controllers:
        raise UsageError("--scenarios and --controllers need at least one name each")
    if args.out:
        check_output_dir(args.out, force=True)
    prog, update = progress_bar("reproduce")
    with prog:
        result = reproduce(scenarios, controllers, list(range(args.seeds)), out=args.out,
                           workers=args.workers, progress=update, figures=not args.no_figures,
                           plants=tuple(PLANTS) if args.plant == "both" else (args.plant,))
    if args.json:
        print(json.dumps(result["summary"]))
    else:
        cols = [("scenario", "scenario"), ("controller", "controller"),
                ("max_pos_err_ss_m_worst", "max e_p [m] {window}"), ("rms_pos_err_ss_m_worst",
                "RMS e_p [m] {window}"), ("max_heading_err_ss_rad_worst",
                "max e_θ [deg] {window}", math.degrees),
                ("settling_time_s_worst", "settle [s]"), ("paper", "paper max e_p [m]")]
        for p in result["plants"]:  # a table per plant
            print_table([r for r in result["summary"] if r["plant"] == p], cols,
                        title=f"{p} plant: worst over seeds 0..{args.seeds - 1}")
        if args.out:
            print(f"written: {args.out}/results.md, results.json, *_tracking.png")
    return 0
