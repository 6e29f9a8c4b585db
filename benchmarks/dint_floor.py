"""A lower bound of the S7-1200 DINT scan time of a program, from its REAL build.

    python -m benchmarks.dint_floor [--controller ftc] [--json]

The REAL build (``s7-1200-real``) is the same dataflow graph with no fixed-point work at all:
no operand scalings, no ratio or split products, a square root in one instruction. The DINT
build has to execute at least those operations, each as a word instruction (1.7 us on the
CPU 1214C, against 2.3 us for a floating-point one), plus two things no choice of formats
removes while every signal keeps more than 16 significant bits:

* the integer square root: ``cost.ISQRT_WORD_OPS`` word instructions instead of one;
* a product of two signals: at least one pre-shift, since two operands of more than 16 bits
  cannot be multiplied in 32 bits (the DINT build's own count of such products is used).

The floor is that sum times the word time. It is what the DINT program would cost with every
other fixed-point overhead (alignment of add operands, saturation sites, casts) gone; the
measured DINT figure (``tmv-ftc budget --target s7-1200``) is printed next to it.

It is the floor of a *single-rate* build, every block on every scan: the REAL counts are summed
over all blocks, and the measured figure it is compared with is ``all_blocks_us`` (every block
once). The multi-rate program (docs/firmware.md, "The multi-rate program") runs the slow
blocks in slots of a 40 ms frame, so its worst scan (``dint_worst_scan_us``) is below it.
"""

from __future__ import annotations

import argparse
import json

from firmware_model.fixed.cost import ISQRT_WORD_OPS, program_cost
from firmware_model.fixed.ir import Op
from firmware_model.fixed.targets import S7_1200, S7_1200_REAL
from firmware_model.programs.registry import build_program


def dint_floor(controller: str = "ftc") -> dict:
    real = build_program(controller, S7_1200_REAL)
    dint = build_program(controller, S7_1200)
    rc = program_cost(real, S7_1200_REAL)
    dc = program_cost(dint, S7_1200)
    ins: dict[str, int] = {}
    for b in rc.blocks:
        for k, v in b.instructions.items():
            ins[k] = ins.get(k, 0) + v
    n_sqrt = sum(1 for n in real.nodes if n.op is Op.SQRT)
    n_vv = sum(1 for n in dint.nodes if n.op is Op.MUL
               and all(a.op is not Op.CONST for a in n.args) and n.attrs["pre"] != (0, 0))
    t = S7_1200.us_per_instruction
    words = ins.get("word", 0) + ins.get("real", 0) + n_sqrt * (ISQRT_WORD_OPS - 1) + n_vv
    floor_us = words * t["word"] + ins.get("bit", 0) * t["bit"]
    period_us = S7_1200.default_period_ms * 1000.0
    return {
        "controller": controller,
        "real_build": {"word": ins.get("word", 0), "real": ins.get("real", 0),
                       "bit": ins.get("bit", 0), "total_us": round(rc.total_us, 1)},
        "square_roots": n_sqrt,
        "signal_products_with_a_pre_shift": n_vv,
        "floor_word_instructions": words,
        "floor_us": round(floor_us, 1),
        "floor_share_of_10ms": round(floor_us / period_us, 4),
        "dint_measured_us": round(dc.all_blocks_us, 1),
        "dint_measured_share": round(dc.all_blocks_us / period_us, 4),
        "dint_worst_scan_us": round(dc.total_us, 1),
        "dint_worst_scan_share": round(dc.share, 4),
        "max_share": S7_1200.max_share,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.dint_floor", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--controller", default="ftc", choices=("ftc", "pid", "smc"))
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    r = dint_floor(args.controller)
    if args.json:
        print(json.dumps(r, indent=2))
        return 0
    rb = r["real_build"]
    print(f"{r['controller']}: REAL build {rb['word']} word + {rb['real']} floating-point "
          f"+ {rb['bit']} bit instructions ({rb['total_us']:.0f} us)")
    print(f"  + {r['square_roots']} square roots x {ISQRT_WORD_OPS - 1} more, "
          f"+ {r['signal_products_with_a_pre_shift']} pre-shifts of signal products")
    print(f"  DINT floor: {r['floor_word_instructions']} word instructions = "
          f"{r['floor_us']:.0f} us = {100 * r['floor_share_of_10ms']:.1f} % of 10 ms "
          f"(budget {100 * r['max_share']:.0f} %)")
    print(f"  DINT measured, every block once (all_blocks_us of tmv-ftc budget --target "
          f"s7-1200): {r['dint_measured_us']:.0f} us = {100 * r['dint_measured_share']:.1f} %")
    print(f"  DINT multi-rate worst scan: {r['dint_worst_scan_us']:.0f} us = "
          f"{100 * r['dint_worst_scan_share']:.1f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
