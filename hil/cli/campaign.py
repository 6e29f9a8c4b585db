"""``tmv-ftc campaign``: a fault campaign with a progress bar, a summary table, worst cases
written as replayable fault + scenario files, and plots (docs/campaigns.md)."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

__all__ = ["NAME", "HELP", "add_parser", "run"]

NAME = "campaign"
HELP = ("run a fault campaign: a fault file, or N random scenarios of an envelope; pass "
        "rates, worst cases, plots")


def add_parser(sub) -> None:
    from hil.campaign.envelopes import ENVELOPES
    from hil.campaign.run import EXECUTORS
    from hil.cli import validation as V

    c = sub.add_parser(NAME, help=HELP)
    g = c.add_mutually_exclusive_group(required=True)
    g.add_argument("--faults", help="fault schedule file (.toml/.json), run on --scenario")
    g.add_argument("--random", type=V.count(1, V.MAX_CASES), metavar="N",
                   help=f"N random scenarios (N <= {V.MAX_CASES:,})")
    c.add_argument("--seed", type=V.seed, default=0)
    c.add_argument("--envelope", default="stress", choices=tuple(ENVELOPES))
    c.add_argument("--controller", default="ftc-fixed",
                   help="controller name(s), comma separated")
    c.add_argument("--scenario", default="E1", help="base scenario of --faults")
    c.add_argument("--duration", type=V.duration, default=None, help="run length [s]")
    c.add_argument("--workers", type=V.count(1, V.MAX_WORKERS), default=1)
    c.add_argument("--executor", default="local", choices=EXECUTORS,
                   help="local: one case at a time per worker process; dask: a Dask "
                   "cluster; batched: fixed-point cases in lockstep numpy batches "
                   "(bit-identical results, several times faster)")
    c.add_argument("--batch-size", type=V.count(1, V.MAX_CASES), default=None,
                   help="scenarios per batch with --executor batched (default 1000)")
    c.add_argument("--scheduler", default=None, help="Dask scheduler address (tcp://host:port)")
    c.add_argument("--out", default=None, help="directory for summary, worst cases, plots; "
                   "only the files of its previous campaign are replaced, a directory with "
                   "other files is refused")
    c.add_argument("--force", action="store_true",
                   help="write into an --out directory that holds other files (they are kept)")
    c.add_argument("--worst", type=V.count(0), default=5)
    V.add_plant_option(c)
    c.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    c.set_defaults(func=run)


def _json(obj, **kw) -> str:
    """Standard JSON: a non-finite number (a diverged case's error) is null."""
    from hil.cli.common import finite_json

    return json.dumps(finite_json(obj), allow_nan=False, **kw)


def validate(args):
    """Every input of the campaign before a case runs (exit status 2): the controllers, the
    executor's extra, the base scenario, the output directory. Returns (OutputDir or None,
    controller names)."""
    import importlib.util

    from firmware_model.controllers import make_controller
    from hil.cli.common import UsageError
    from hil.report.outputs import OutputDir
    from hil.sim.scenarios import check_reference, resolve_scenario

    ctrls = [c.strip() for c in args.controller.split(",") if c.strip()]
    if not ctrls:
        raise UsageError(f"--controller {args.controller!r}: expected one or more names")
    for c in ctrls:
        make_controller(c)  # validates the name against the registry
    if args.executor == "dask":
        try:
            found = importlib.util.find_spec("dask.distributed") is not None
        except (ImportError, ValueError):
            found = False
        if not found:
            raise UsageError("--executor dask needs the optional extra tmv-ftc[dask]: "
                             "pip install 'tmv-ftc[dask]' (or use --executor local or batched)")
    if args.batch_size is not None and args.executor != "batched":
        raise UsageError("--batch-size applies to --executor batched only")
    if args.faults:
        check_reference(resolve_scenario(args.scenario), duration=args.duration)
    out_dir = None
    if args.out:
        out_dir = OutputDir(args.out, written_by="tmv-ftc campaign", force=args.force)
    return out_dir, ctrls


def run(args) -> int:
    from hil.campaign.cases import (
        file_cases,
        plot_campaign,
        random_cases,
        summarise,
        write_worst_cases,
    )
    from hil.campaign.run import run_campaign

    out_dir, ctrls = validate(args)
    if args.faults:
        cases = file_cases(args.faults, args.seed, ctrls, args.envelope, args.scenario,
                           args.duration, plant=args.plant)
    else:
        cases = random_cases(args.random, args.seed, args.envelope, ctrls, args.duration,
                             plant=args.plant)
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
    label = _label(args)
    extra = {"wall_time_s": round(wall, 3), "envelope": args.envelope, "seed": args.seed,
             "plant": args.plant}
    if out_dir is not None:
        out = out_dir.root
        for k in range(1, min(args.worst, len(verdicts)) + 1):  # claimed before written
            out_dir.path(f"worst/worst_{k}_faults.toml")
            out_dir.path(f"worst/worst_{k}_scenario.toml")
        extra["worst_files"] = write_worst_cases(verdicts, out / "worst", args.worst)
        extra["plots"] = plot_campaign(verdicts, out, label)
        for p in extra["plots"]:
            if Path(p).resolve().is_relative_to(out.resolve()):
                out_dir.path(Path(p).resolve().relative_to(out.resolve()).as_posix())
        out_dir.write_text("summary.json", _json(summary, indent=2) + "\n")
        out_dir.write_text("verdicts.jsonl", "".join(_json(v.to_dict()) + "\n" for v in verdicts))
        out_dir.finish()
    errors = sum(1 for v in verdicts if getattr(v, "error", None))
    if verdicts and errors == len(verdicts):
        print(f"tmv-ftc campaign: error: every one of the {errors} cases ended in an error "
              f"(see {'verdicts.jsonl' if args.out else '--json'})", file=sys.stderr)
    status = 1 if verdicts and errors == len(verdicts) else 0
    if args.json:
        print(_json({**summary, **extra}))
        return status
    print_summary(summary, extra, label, ctrls, args.envelope, wall)
    sys.stdout.flush()
    return status


def _label(args) -> str:
    if args.faults:
        return f"--faults {args.faults} on {args.scenario}, seed {args.seed}, {args.plant} plant"
    return f"--random {args.random} --seed {args.seed}, {args.plant} plant"


def print_summary(summary: dict, extra: dict, label: str, ctrls, envelope: str, wall: float,
                  console=None) -> None:
    """The campaign's tables: each property's verdict next to the max e_p distribution of
    the cases it covers; per controller the case verdicts (pass, unbounded by the envelope,
    FAIL) next to the same distribution; the worst cases with what no property bounds."""
    from hil.campaign.cases import UNBOUNDED
    from hil.cli.common import print_table

    def say(text=""):
        if console is None:
            print(text)
        else:
            console.print(text, markup=False, highlight=False, soft_wrap=True)

    tr = summary["tracking"]
    win = {"window_s": tr["window_s"]}
    wtxt = "" if not tr["window_s"] else f" over {tr['window_s'][0]:g}-{tr['window_s'][1]:g} s"
    dist_cols = [("p50", "p50 [m]"), ("p90", "p90 [m]"), ("max", "max [m]")]
    rows = []
    for p, d in summary["properties"].items():
        m = d["max_err_m"]
        unb = d["verdict"] == UNBOUNDED
        rows.append({**win, "property": p, "claim": d["claim"],
                     "held": "-" if unb else f"{d['passed']}/{d['checked']}",
                     "verdict": UNBOUNDED.upper() if unb else d["verdict"],
                     "p50": m["p50"], "p90": m["p90"], "max": m["max"]})
    print_table(rows, [("property", "property"), ("claim", "claim"), ("held", "held"),
                       ("verdict", "verdict"), *dist_cols],
                title=f"campaign: {summary['cases']} cases, envelope {envelope}, {label}, "
                      f"{', '.join(ctrls)}, {wall:.1f} s; max e_p{wtxt} of the cases "
                      "each property checked", console=console)
    n = summary["verdicts"]
    if any(d["verdict"] == UNBOUNDED for d in summary["properties"].values()):
        say(f"{UNBOUNDED.upper()}: no property of the envelope bounds the tracking error "
            "(its row: every case).")
    say(f"case verdicts: {n['pass']} pass, {n[UNBOUNDED]} unbounded by the envelope, "
        f"{n['FAIL']} FAIL, of {summary['cases']}. A pass needs every check to hold and the "
        "envelope to bound the tracking error"
        + (f" (max e_p <= {tr['bound_m']:g} m)." if tr["bounded"] else
           "; this envelope bounds none, so no case passes."))
    rows = [{**win, "controller": c, "cases": d["cases"], "pass": d["pass"],
             "unbounded": d["unbounded"], "FAIL": d["fail"],
             "p50": d["max_err_p50_m"], "p90": d["max_err_p90_m"], "max": d["max_err_max_m"]}
            for c, d in summary["controllers"].items()]
    print_table(rows, [("controller", "controller"), ("cases", "cases"), ("pass", "pass"),
                       ("unbounded", "unbounded"), ("FAIL", "FAIL"), *dist_cols],
                title=f"per controller: case verdicts, max e_p{wtxt} (FAIL includes runs "
                      "that raised)", console=console)
    files = {w["index"]: w for w in extra.get("worst_files", [])}
    for k, w in enumerate(summary["worst"], 1):
        e = w["max_pos_err_ss_m"]
        head = (f"worst {k}: case {w['index']} ({w['controller']}, seed {w['seed']}), max e_p "
                + ("-" if e is None else f"{e:.3f} m") + wtxt + ": ")
        if w["verdict"] == "FAIL":
            head += "FAIL (" + ", ".join(w["failed"] or ["raised"]) + ")" + (
                f": {w['error']}" if w.get("error") else "")
        elif w["verdict"] == UNBOUNDED:
            head += "unbounded by the envelope"
        else:
            head += "pass"
        say(head)
        for u in w.get("unpromised", []):
            say(f"    bounded by no property: {u}")
        if w["index"] in files:
            say(f"    replay: {files[w['index']]['replay']}")
    for p in extra.get("plots", []):
        say(f"plot: {p}")
