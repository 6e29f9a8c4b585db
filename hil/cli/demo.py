"""``tmv-ftc demo``: the whole chain in one command (``hil.report.demo``).

    tmv-ftc demo [--out DIR] [--force] [--quick] [--params FILE] [--scenario S] [--seed N]
                 [--workers N] [--json]

Progress goes to stderr; the S7-1200 budget table, the HIL table and the summary table (or,
with ``--json``, one JSON object) to stdout. Exit status 0 when every check of the demo
passed, 1 when one failed (the summary names it), 2 on bad input: every input is checked
first (``validate``), before the synthesis or any run. DIR is managed by ``hil.report.outputs``: a
run replaces only the files of the previous demo run (``DIR/manifest.json``), and a DIR
holding other files is refused unless ``--force`` (they are then kept).
"""

from __future__ import annotations

import argparse
import json

__all__ = ["NAME", "HELP", "add_parser", "run"]

NAME = "demo"
HELP = ("the whole chain: gains, ST generation and verification, S7-1200 budget, E3 over the "
        "CAN bus with ftc-fixed/pid/smc, and a report")


def add_parser(subparsers) -> argparse.ArgumentParser:
    d = subparsers.add_parser(NAME, help=HELP)
    from hil.cli import validation as V
    from hil.sim.scenarios import SCENARIOS

    d.add_argument("--out", default="demo-out",
                   help="output directory (default: demo-out); only the files of the previous "
                   "demo run are replaced, a directory with other files is refused")
    d.add_argument("--force", action="store_true",
                   help="write into an --out directory that holds other files (they are kept)")
    d.add_argument("--quick", action="store_true",
                   help="a 40 s E3 run and a 300-scan test bench instead of 120 s and 2000")
    d.add_argument("--params", default=None, metavar="FILE",
                   help="vehicle parameter override file (.toml/.json, docs/tutorial.md); "
                        "its gain file is DIR/gains.json")
    d.add_argument("--scenario", default="E3",
                   help=f"{', '.join(SCENARIOS)} or a scenario .toml/.json file (default E3)")
    d.add_argument("--seed", type=V.seed, default=0)
    d.add_argument("--workers", type=V.count(1, V.MAX_WORKERS), default=None,
                   help="processes for the HIL runs (default: min(2, CPUs))")
    d.add_argument("--json", action="store_true", help="print one JSON object")
    V.add_plant_option(d, note="The HIL runs' vehicle")
    d.set_defaults(func=run)
    return d


def validate(args):
    """Every input of the demo, before any work (exit status 2 on the first problem): the
    parameter file and the vehicle against the CAN message set and the fixed-point formats,
    the scenario against the vehicle's envelope, the output directory, the gain file."""
    from pathlib import Path

    from firmware_model.params import DEFAULT
    from firmware_model.params_file import load_params
    from hil.cli import validation as V
    from hil.report.demo import QUICK, check_gain_file
    from hil.report.outputs import check_output_dir
    from hil.sim.scenarios import check_reference, resolve_scenario

    params = load_params(args.params) if args.params else DEFAULT
    V.check_vehicle(params, where=args.params or "the vehicle")
    scenario = resolve_scenario(args.scenario)
    check_reference(scenario, params, min(QUICK["duration"], scenario.duration)
                    if args.quick else None)
    out = check_output_dir(Path(args.out), force=args.force)
    check_gain_file(params, out)
    return out


def run(args) -> int:
    from hil.report.demo import DemoConfig, default_workers, report_tables, run_demo

    workers = default_workers() if args.workers is None else args.workers
    out = validate(args)
    cfg = DemoConfig(out=out, quick=args.quick, scenario=args.scenario,
                     params_file=args.params, seed=args.seed, workers=workers,
                     force=args.force, plant=args.plant)
    res = run_demo(cfg)
    if args.json:
        print(json.dumps(res.to_json(), default=str))
        return 0 if res.ok else 1
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    console = Console()
    tables = report_tables(res)

    def show(key, title):  # hil.cli.print_table: headers wrap, numbers are never cut
        from hil.cli.common import print_table

        head, rows = tables[key]
        if rows:
            print_table([dict(enumerate(r)) for r in rows], list(enumerate(head)), title=title,
                        console=console)

    b = res.budget
    if b:
        show("budget", f"ftc on S7-1200, {b['period_ms']:g} ms scan, "
                       f"{b['clock_hz'] / 1e6:g} MHz")
        real = b.get("real_share_of_period")
        verdict = "within" if b["within_budget"] else (
            "OVER (not met in DINT; the REAL profile takes "
            f"{100 * real:.1f} %; docs/firmware.md)" if real else "OVER (not met)")
        console.print(f"state {b['state_bytes']} B + tables {b['const_bytes']} B = "
                      f"{b['memory_bytes']} B of {b['memory_budget_bytes']} B; "
                      f"{100 * b['share_of_period']:.1f} % of the scan (limit "
                      f"{100 * b['max_share']:.0f} %): {verdict} budget")
    show("hil", f"HIL {res.info['scenario']}, lockstep over the virtual bus, "
                f"{res.info.get('plant', 'paper')} plant")
    show("bus", "bus statistics")
    head, rows = tables["summary"]
    t = Table(title=f"tmv-ftc demo: {'all checks passed' if res.ok else 'FAILED'} "
                    f"in {res.wall_time_s:.1f} s")
    for h in head:  # escaped: "[s]" is a unit, not rich markup
        t.add_column(escape(h), justify="right" if h == "time [s]" else "left")
    style = {"pass": "green", "FAIL": "bold red", "not met (reported only)": "yellow"}
    for r in rows:
        s = style.get(r[1], "")
        t.add_row(r[0], f"[{s}]{r[1]}[/{s}]" if s else r[1], r[2], r[3])
    console.print(t)
    if res.files:
        console.print(f"report: {res.files.get('html')} and {res.files.get('markdown')}")
    if not res.ok:
        console.print(f"[bold red]failed checks: {', '.join(res.failed)}[/bold red]")
    return 0 if res.ok else 1
