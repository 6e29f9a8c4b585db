"""``tmv-ftc budget``: operation counts, S7-1200 scan time and memory of a program
(docs/firmware.md)."""

from __future__ import annotations

import json

from hil.cli.common import print_table

__all__ = ["NAME", "HELP", "add_parser", "run"]

NAME = "budget"
HELP = "operation counts, S7-1200 scan time and memory of a fixed-point controller program"


def add_parser(sub):
    from firmware_model.fixed.targets import TARGETS
    from firmware_model.programs.registry import PROGRAMS
    from hil.cli import validation as V

    b = sub.add_parser(NAME, help=HELP)
    b.add_argument("--target", default="s7-1200", help=", ".join(TARGETS))
    b.add_argument("--controller", default="ftc", help=", ".join(PROGRAMS))
    b.add_argument("--period-ms", type=V.period_ms, default=None,
                   help=f"scan period [ms], {V.PERIOD_MS_RANGE[0]:g} to "
                        f"{V.PERIOD_MS_RANGE[1]:g} (default 10)")
    b.add_argument("--json", action="store_true")
    b.set_defaults(func=run)
    return b


def run(args) -> int:
    """``tmv-ftc budget``: per block, operation counts, time at 16 MHz and memory; exit 1
    when the program exceeds the target's share of the scan period or its memory budget."""
    from firmware_model.fixed import cost as fixed_cost  # program_cost: tests replace it
    from firmware_model.fixed.targets import get_target
    from firmware_model.programs.registry import build_program

    target = get_target(args.target)  # UnknownTargetError, UnknownProgramError: exit 2
    prog = build_program(args.controller, target=target)
    cost = fixed_cost.program_cost(prog, target, args.period_ms)
    out = cost.to_json()
    out["controller"] = args.controller
    out["gains_hash"] = prog.gains_hash
    out["saturation_sites"] = len(prog.sites)
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        rows = []
        for blk in out["blocks"]:
            ins = blk["instructions"]
            rate = "every scan" if blk["period_scans"] == 1 else \
                f"{blk['period_ms']:g} ms, slot {blk['phase']}"
            rows.append({"block": blk["name"], "rate": rate, "word": ins.get("word", 0),
                         "real": ins.get("real", 0), "bit": ins.get("bit", 0),
                         "ops": sum(blk["ops"].values()), "us": blk["time_us"],
                         "share": f"{100 * blk['share_of_period']:.1f} %",
                         "bytes": blk["state_bytes"]})
        rows.append({"block": "worst scan", "rate": f"tick {out['worst_tick']['tick']}",
                     "us": out["total_us"],
                     "share": f"{100 * out['share_of_period']:.1f} %",
                     "bytes": out["state_bytes"]})
        print_table(rows, [("block", "block"), ("rate", "rate"), ("ops", "IR ops"),
                           ("word", "word ins"), ("real", "real ins"), ("bit", "bit ins"),
                           ("us", "time [us]"),
                           ("share", "of scan"), ("bytes", "state [B]")],
                    title=f"{args.controller} on {target.name}, {cost.period_ms:g} ms scan, "
                          f"{target.clock_hz / 1e6:g} MHz")
        if out["hyperperiod_scans"] > 1:
            print(f"multi-rate schedule, {out['hyperperiod_scans']} scans per frame "
                  f"(phase slots in one task; the budget is the worst scan):")
            for sl in out["slots"]:
                names = ", ".join(sl["rated_blocks"]) or "(fast blocks only)"
                print(f"  scan {sl['tick']} (+{sl['offset_ms']:g} ms): {sl['time_us']:.0f} us, "
                      f"{100 * sl['share_of_period']:.1f} %: {names}")
            print(f"every block once (single-rate): {out['all_blocks_us']:.0f} us")
        verdict = "within" if cost.within_budget else "OVER"
        print(f"state {out['state_bytes']} B + tables {out['const_bytes']} B = "
              f"{out['memory_bytes']} B of {out['memory_budget_bytes']} B; "
              f"{100 * out['share_of_period']:.1f} % of the scan (limit "
              f"{100 * target.max_share:.0f} %): {verdict} budget")
        print(f"instruction times: {target.source}")
    return 0 if cost.within_budget else 1
