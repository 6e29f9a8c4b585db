"""``tmv-ftc campaign``: a fault campaign with a progress bar, a summary table, worst cases
written as replayable fault + scenario files, and plots (docs/campaigns.md)."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

__all__ = ["add_parser", "run"]


def add_parser(sub) -> None:
    c = sub.add_parser("campaign", help="run a fault campaign: a fault file, or N random "
                       "scenarios of an envelope; pass rates, worst cases, plots")
    g = c.add_mutually_exclusive_group(required=True)
    g.add_argument("--faults", help="fault schedule file (.toml/.json), run on --scenario")
    g.add_argument("--random", type=int, metavar="N", help="N random scenarios")
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--envelope", default="stress", choices=("assumption-2", "stress"))
    c.add_argument("--controller", default="ftc-fixed",
                   help="controller name(s), comma separated")
    c.add_argument("--scenario", default="E1", help="base scenario of --faults")
    c.add_argument("--duration", type=float, default=None, help="run length [s]")
    c.add_argument("--workers", type=int, default=1)
    c.add_argument("--executor", default="local", choices=("local", "dask", "batched"),
                   help="local: one case at a time per worker process; dask: a Dask "
                   "cluster; batched: fixed-point cases in lockstep numpy batches "
                   "(bit-identical results, several times faster)")
    c.add_argument("--batch-size", type=int, default=None,
                   help="scenarios per batch with --executor batched (default 1000)")
    c.add_argument("--scheduler", default=None, help="Dask scheduler address (tcp://host:port)")
    c.add_argument("--out", default=None, help="directory for summary, worst cases, plots")
    c.add_argument("--worst", type=int, default=5)
    c.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    c.set_defaults(func=run)


def run(args) -> int:
    from hil.campaign import (
        file_cases,
        plot_campaign,
        random_cases,
        run_campaign,
        summarise,
        write_worst_cases,
    )

    ctrls = [c.strip() for c in args.controller.split(",") if c.strip()]
    from firmware_model.controllers import make_controller

    for c in ctrls:
        make_controller(c)  # validates the name
    if args.faults:
        cases = file_cases(args.faults, args.seed, ctrls, args.envelope, args.scenario,
                           args.duration)
    else:
        cases = random_cases(args.random, args.seed, args.envelope, ctrls, args.duration)
    t0 = time.perf_counter()
    if args.json:
        verdicts = run_campaign(cases, args.workers, args.executor, args.scheduler,
                                batch_size=args.batch_size)
    else:
        from rich.progress import Progress

        with Progress(transient=False) as prog:
            task = prog.add_task(f"{len(cases)} cases", total=len(cases))
            verdicts = run_campaign(cases, args.workers, args.executor, args.scheduler,
                                    progress=lambda d, n: prog.update(task, completed=d),
                                    batch_size=args.batch_size)
    wall = time.perf_counter() - t0
    summary = summarise(verdicts, args.worst)
    extra = {"wall_time_s": round(wall, 3), "envelope": args.envelope, "seed": args.seed}
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        extra["worst_files"] = write_worst_cases(verdicts, out / "worst", args.worst)
        extra["plots"] = plot_campaign(verdicts, out)
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        with open(out / "verdicts.jsonl", "w") as fh:
            for v in verdicts:
                fh.write(json.dumps(v.to_dict()) + "\n")
    if args.json:
        print(json.dumps({**summary, **extra}))
        return 0
    from rich.console import Console
    from rich.table import Table

    con = Console()
    t = Table(title=f"campaign: {len(cases)} cases, envelope {args.envelope}, "
              f"{wall:.1f} s")
    for col in ("property", "checked", "passed", "rate"):
        t.add_column(col)
    for p, d in summary["properties"].items():
        t.add_row(p, str(d["checked"]), str(d["passed"]), f"{d['rate']:.3f}")
    con.print(t)
    t = Table(title="per controller")
    for col in ("controller", "cases", "all pass", "errors", "median max e_p", "p95",
                "max"):
        t.add_column(col)
    for n, d in summary["controllers"].items():
        def f(x):
            return "-" if x is None else f"{x:.3f}"
        t.add_row(n, str(d["cases"]), str(d["all_pass"]), str(d["errors"]),
                  f(d["max_err_median_m"]), f(d["max_err_p95_m"]), f(d["max_err_max_m"]))
    con.print(t)
    for w in extra.get("worst_files", []):
        print(f"worst {w['rank']}: case {w['index']} max e_p {w['max_pos_err_ss_m']}: "
              f"{w['replay']}")
    for p in extra.get("plots", []):
        print(f"plot: {p}")
    sys.stdout.flush()
    return 0
