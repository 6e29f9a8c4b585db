"""``tmv-ftc scenarios``: the named scenarios (or a scenario file) and whether the truth plant
can follow each reference, per motor efficiency of its schedule (``hil.sim.feasibility``;
docs/experiments.md, "Feasibility on the truth plant")."""

from __future__ import annotations

import json

from hil.cli.common import finite_json, print_table

__all__ = ["NAME", "HELP", "add_parser", "run"]

NAME = "scenarios"
HELP = "list the scenarios and where the truth plant cannot follow their reference"


def add_parser(sub):
    from hil.sim.scenarios import SCENARIOS

    s = sub.add_parser(NAME, help=HELP)
    s.add_argument("--scenario", action="append", default=None,
                   help=f"one of {', '.join(SCENARIOS)} or a scenario .toml/.json file "
                   "(repeatable; default: every named scenario)")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=run)
    return s


def _intervals(rep: dict) -> str:
    if not rep["infeasible"]:
        return "feasible"
    return "; ".join(f"{iv['t0']:g}-{iv['t1']:g} s" for iv in rep["infeasible"])


def run(args) -> int:
    from hil.sim.feasibility import feasibility
    from hil.sim.scenarios import SCENARIOS, check_reference, resolve_scenario

    names = args.scenario or list(SCENARIOS)
    scenarios = [resolve_scenario(n) for n in names]  # bad names: exit 2 before any work
    for sc in scenarios:
        check_reference(sc)
    reports = []
    for sc in scenarios:
        rep = feasibility(sc)
        rep["description"] = sc.description
        reports.append(rep)
    if args.json:
        print(json.dumps(finite_json({"plant": "truth", "scenarios": reports}),
                         allow_nan=False))
        return 0
    rows = [{"scenario": r["scenario"], "description": r["description"],
             "eta": ", ".join(f"({e[0]:g}, {e[1]:g})" for e in r["etas"]),
             "feasible": f"{100 * r['feasible_fraction']:.1f} %",
             "worst": r["worst_ratio"], "infeasible": _intervals(r)} for r in reports]
    print_table(rows, [("scenario", "scenario"), ("description", "description"),
                       ("eta", "η (L, R)"), ("feasible", "feasible samples"),
                       ("worst", "worst |τ|/limit"), ("infeasible", "infeasible [s]")],
                title="the scenarios on the truth plant (steady turns along the reference, "
                      "every 0.25 s)")
    for r in reports:
        for iv in r["infeasible"]:
            print(f"{r['scenario']} {iv['t0']:g}-{iv['t1']:g} s: worst at {iv['at']:g} s, "
                  f"{iv['why']}")
    return 0
