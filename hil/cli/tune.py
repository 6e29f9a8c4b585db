"""``tmv-ftc tune``: a controller's free gains by the one fair procedure (E1 + E2, the cascade
bounds, a fixed budget; docs/experiments.md §8, docs/cli.md); ``--evaluate SEEDS`` checks the
tuned gains on other seeds (the held-out 5-14) without tuning."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

__all__ = ["NAME", "HELP", "add_parser", "run", "seed_range"]

NAME = "tune"
HELP = "tune a controller's free gains (E1 + E2, cascade bounds, fixed budget)"

#: The scenarios ``--evaluate`` reports.
EVALUATE_SCENARIOS = ("E1", "E2", "E3", "E4", "E4-paper")


def seed_range(text: str) -> range:
    """argparse type: seeds ``A-B`` (both included) or one seed ``A``."""
    from hil.cli import validation as V

    a, sep, b = str(text).partition("-")
    try:
        lo = V.seed(a)
        hi = V.seed(b) if sep else lo
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(
            f"expected seeds A-B (integers, A <= B, at most {V.MAX_SEEDS}), got {text!r}"
        ) from None
    if hi < lo or hi - lo + 1 > V.MAX_SEEDS:
        raise argparse.ArgumentTypeError(
            f"expected seeds A-B (integers, A <= B, at most {V.MAX_SEEDS}), got {text!r}")
    return range(lo, hi + 1)


def add_parser(sub):
    from firmware_model.controllers import BASE_CONTROLLERS
    from hil.campaign import tuning
    from hil.cli import validation as V

    t = sub.add_parser(NAME, help=HELP)
    t.add_argument("--controller", default="all",
                   type=V.choice(lambda: ("all", *BASE_CONTROLLERS), "controller"),
                   help="all, or one of: " + ", ".join(BASE_CONTROLLERS))
    t.add_argument("--budget", type=V.count(1), default=tuning.DEFAULT_BUDGET,
                   help=f"cost evaluations per controller (default {tuning.DEFAULT_BUDGET})")
    t.add_argument("--seed", type=V.seed, default=0, help="the optimiser's seed")
    w = t.add_mutually_exclusive_group()
    w.add_argument("--dry-run", action="store_true", help="do not write the gains")
    w.add_argument("--write", action="store_true",
                   help="merge the gains into the committed firmware_model/data/tuned_gains.json")
    w.add_argument("--out", type=V.output_file(".json", option="--out"), default=None,
                   help="merge the gains into this file instead")
    t.add_argument("--evaluate", type=seed_range, default=None, metavar="SEEDS",
                   help="do not tune: the worst and mean steady max error of the committed "
                        "tuned gains over these seeds (A-B), on " + ", ".join(EVALUATE_SCENARIOS))
    t.add_argument("--gains", default=None, metavar="FILE",
                   help="with --evaluate: a tuned-gains file to evaluate instead of the "
                        "committed one")
    t.add_argument("--workers", type=V.count(1, V.MAX_WORKERS), default=1,
                   help="processes for --evaluate")
    t.add_argument("--json", action="store_true")
    V.add_plant_option(t, default=tuning.TUNING_PLANT,
                       note="The controllers are designed on the paper model (the LPV model, "
                       "the observers and the gains come from it), so they are tuned on it too")
    t.set_defaults(func=run)
    return t


def _validate_tune(args) -> tuple[list[str], object]:
    """Names, and where the gains go (None: nowhere), before the long run."""
    from firmware_model.controllers import BASE_CONTROLLERS, TUNED_GAINS_FILE, make_controller
    from hil.campaign import tuning
    from hil.cli import validation as V

    names = list(BASE_CONTROLLERS) if args.controller == "all" else [args.controller]
    if args.evaluate is not None:
        if args.write or args.out is not None:
            raise V.ValidationError("--evaluate writes no gains; drop --write/--out")
        if args.gains is not None:
            args.gains_data = _read_gains_file(args.gains, "--gains")
            missing = [n for n in names if n not in args.gains_data["controllers"]]
            if missing:
                raise V.ValidationError(f"--gains {args.gains!r}: no gains for {missing!r}")
        for name in names:
            make_controller(name)
        return names, None
    if args.gains is not None:
        raise V.ValidationError("--gains goes with --evaluate only")
    for name in names:
        make_controller(name)
        if args.budget < tuning.min_budget(name):
            raise V.ValidationError(
                f"--budget {args.budget}: {name} needs at least {tuning.min_budget(name)} cost "
                f"evaluations (two generations of its population); a smaller budget would "
                f"only return the start point")
    if args.dry_run:
        return names, None
    if args.out is None:
        V.check_committed(TUNED_GAINS_FILE, args.write, "tune")
        return names, TUNED_GAINS_FILE
    out = Path(args.out)
    if out.exists():
        _read_gains_file(out, "--out", "exists and ")
    return names, out


def _read_gains_file(path, option: str, exists: str = "") -> dict:
    from hil.cli import validation as V

    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise V.ValidationError(f"{option} {str(path)!r}: {exists}is not a tuned-gains "
                                f"JSON file ({exc})") from None
    if not isinstance(data, dict) or not isinstance(data.get("controllers", {}), dict):
        raise V.ValidationError(f"{option} {str(path)!r}: {exists}is not a tuned-gains "
                                f"file (expected an object with 'controllers')")
    data.setdefault("controllers", {})
    return data


def _decided(name: str, path) -> tuple[dict, dict]:
    """The gains that the gain file marks as decided for ``name`` (its ``decided`` entry:
    gain -> reason) and their values: the tuning leaves them as they are."""
    from hil.cli import validation as V

    path = Path(path)
    if not path.exists():
        return {}, {}
    entry = _read_gains_file(path, "the gain file")["controllers"].get(name, {})
    reasons = entry.get("decided", {}) if isinstance(entry, dict) else None
    gains = entry.get("gains", {}) if isinstance(entry, dict) else None
    if not (isinstance(reasons, dict) and isinstance(gains, dict)):
        raise V.ValidationError(f"{str(path)!r}: the entry of {name!r} is not an object with "
                                f"'gains' and 'decided' objects")
    return dict(reasons), {k: gains[k] for k in reasons if k in gains}


def _evaluate(names, seeds, args) -> int:
    from hil.campaign import tuning  # tuning.evaluate: looked up at the call (tests replace it)

    data = getattr(args, "gains_data", None)
    kw = {} if args.plant == tuning.TUNING_PLANT else {"plant": args.plant}
    results = {name: tuning.evaluate(name, EVALUATE_SCENARIOS, seeds, workers=args.workers,
                                     gains=None if data is None
                                     else data["controllers"][name]["gains"], **kw)
               for name in names}
    if args.json:
        print(json.dumps({"seeds": [seeds.start, seeds.stop - 1], "max_pos_err_ss_m": results}))
        return 0
    print(f"steady max position error [m], worst (mean) over seeds {seeds.start}-"
          f"{seeds.stop - 1}")
    print("controller  " + "  ".join(f"{sc:>15s}" for sc in EVALUATE_SCENARIOS))
    for name, res in results.items():
        cells = [f"{res[sc]['worst']:.3f} ({res[sc]['mean']:.3f})" for sc in EVALUATE_SCENARIOS]
        print(f"{name:10s}  " + "  ".join(f"{c:>15s}" for c in cells))
    return 0


def run(args) -> int:
    from firmware_model.controllers import TUNED_GAINS_FILE
    from hil.campaign import tuning  # tuning.tune: looked up at the call (tests replace it)

    names, path = _validate_tune(args)
    if args.evaluate is not None:
        return _evaluate(names, args.evaluate, args)
    decisions = {name: _decided(name, path or TUNED_GAINS_FILE) for name in names}  # all first
    results = {}
    for name in names:

        def progress(k, n, best, name=name):
            if k % 10 == 0 or k == n:
                print(f"\r{name}: {k}/{n} evaluations, best J = {best:.4f}", end="",
                      file=sys.stderr, flush=True)

        kw = {} if args.plant == tuning.TUNING_PLANT else {"plant": args.plant}
        reasons, decided = decisions[name]
        res = tuning.tune(name, budget=args.budget, seed=args.seed, progress=progress,
                          decided=decided, **kw)
        if reasons:
            res["decided"] = reasons
        print(file=sys.stderr)
        results[name] = res
        if path is not None:
            where = "--write" if path == TUNED_GAINS_FILE else f"--out {path}"
            tuning.save_tuned(name, res,
                              command=f"tmv-ftc tune --controller {name} --budget "
                                      f"{args.budget} --seed {args.seed} {where}"
                                      + (f" --plant {args.plant}" if kw else ""), path=path)
    if args.json:
        print(json.dumps(results))
    else:
        for name, res in results.items():
            print(f"{name}: J = {res['cost']:.4f} after {res['evaluations']} evaluations")
            for k, v in res["gains"].items():
                print(f"  {k:10s} {v:.6g}" if isinstance(v, float) else f"  {k:10s} {v}")
    return 0
