"""``tmv-ftc codegen``: write the Structured Text of a controller (and its test bench).

    tmv-ftc codegen --dialect iec|scl|plcopen [--target s7-1200|s7-1200-real|lint]
                    [--controller ftc|pid|smc] [--testbench N] --out DIR [--json]

The text comes from ``codegen`` (functions that return strings); this module is the file-IO
edge. It lives in ``hil`` because ``--testbench`` records its vectors from the closed-loop E3
run (``hil.sim.vectors``), and codegen must not import hil. The files are written into a
temporary directory beside DIR and renamed into place, so a failure never leaves a
half-written DIR. Errors (unknown dialect, target or controller, a missing or stale gain
file, an unwritable DIR) are one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from firmware_model.errors import UsageError, UserError

__all__ = ["NAME", "HELP", "add_parser", "run"]

NAME = "codegen"
HELP = "generate IEC 61131-3 / SCL / PLCopen XML Structured Text from the fixed-point program"


def add_parser(subparsers) -> argparse.ArgumentParser:
    # the registries' names, not copies
    from codegen.dialects import DIALECTS
    from firmware_model.fixed.targets import TARGETS
    from firmware_model.programs.registry import PROGRAMS

    c = subparsers.add_parser(NAME, help=HELP)
    c.add_argument("--dialect", required=True, help=", ".join(DIALECTS))
    c.add_argument("--target", default="s7-1200", help=", ".join(TARGETS))
    c.add_argument("--controller", default="ftc", help=", ".join(PROGRAMS))
    c.add_argument("--testbench", type=int, default=0, metavar="N",
                   help="add a replay test bench of N closed-loop E3 cycles (iec, scl)")
    c.add_argument("--out", required=True,
                   help="output directory; only the files of its previous run (its "
                   "manifest.json) are replaced, and a directory holding other files is "
                   "refused (docs/tutorial.md)")
    c.add_argument("--force", action="store_true",
                   help="write into an --out directory that holds other files (they are kept)")
    c.add_argument("--json", action="store_true", help="print the manifest as one JSON object")
    c.set_defaults(func=run, error_prefix="tmv-ftc codegen")
    return c


def _target(name: str):
    """The registry's target and the program profile built for it (REAL or fixed point)."""
    from firmware_model.fixed.targets import TARGETS

    if name not in TARGETS:
        raise UsageError(f"unknown target {name!r}; expected one of {list(TARGETS)!r}")
    target = TARGETS[name]
    return target, ("real32" if target.real else "fixed")


def _warn_testbench_size(prog, target, n: int) -> None:
    """A warning on stderr when N cycles of vectors and the controller's own data exceed
    the target CPU's work memory, with the number of cycles that fit."""
    from codegen.testbench import vector_bytes
    from firmware_model.fixed.cost import program_cost

    work = target.work_memory_bytes
    if work is None:
        return
    used = program_cost(prog, target).memory_bytes
    need = vector_bytes(prog, n)
    if used + need <= work:
        return
    per = vector_bytes(prog, 1)
    fit = max((work - used) // per, 0)
    print(f"tmv-ftc codegen: warning: {n} test-bench cycles take {need / 1024:.0f} KB of "
          f"vectors; with the controller's {used / 1024:.0f} KB that exceeds the "
          f"{work // 1024} KB work memory of the {target.description.split(',')[0]}. "
          f"{fit} cycles fit (--testbench {fit}); the full count runs on PLCSIM.",
          file=sys.stderr)


def run(args) -> int:
    from codegen.conformance import check_files
    from codegen.dialects import DIALECTS, emit
    from codegen.emitter import CodegenError, generator_version
    from codegen.testbench import record_vectors
    from firmware_model.programs.registry import PROGRAMS, build_program
    from hil.report.outputs import check_output_dir, write_files

    try:
        if args.dialect not in DIALECTS:
            raise UsageError(f"unknown dialect {args.dialect!r}; expected one of "
                             f"{list(DIALECTS)!r}")
        if args.controller not in PROGRAMS:
            raise UsageError(f"unknown controller {args.controller!r}; expected one of "
                             f"{list(PROGRAMS)!r}")
        target, mode = _target(args.target)
        check_output_dir(args.out, force=args.force)  # before any work
        n = int(args.testbench or 0)
        if n < 0:
            raise UsageError(f"--testbench must be >= 0, got {n}")
        if n and args.dialect == "plcopen":
            raise UsageError("--testbench is emitted for the iec and scl dialects only")
        prog = build_program(args.controller, target)
        vectors = None
        if n:
            from hil.sim.vectors import e3_input_rows

            vectors = record_vectors(prog, e3_input_rows(args.controller, n), mode)
        files = emit(prog, args.dialect, mode, vectors)
        manifest = {
            "dialect": args.dialect,
            "controller": args.controller,
            "target": args.target,
            "profile": "REAL" if mode == "real32" else "fixed point",
            "gain_hash": prog.gains_hash,
            "generator_version": generator_version(),
            "testbench_cycles": n,
            "files": sorted([*files, "manifest.json"]),
            "out": str(args.out),
        }
        found = check_files(files, allow_lint=bool(target.allow_lint))
        if found:
            for v in found[:20]:
                print(f"tmv-ftc codegen: conformance: {v}", file=sys.stderr)
            print(f"tmv-ftc codegen: internal error: the generated code breaks {len(found)} "
                  f"conformance rule(s) (docs/codegen.md, 'Conformance'); nothing was "
                  f"written. Please report it.", file=sys.stderr)
            return 1
        if n:
            _warn_testbench_size(prog, target, n)
        meta = {k: v for k, v in manifest.items() if k != "files"}
        manifest["files"] = write_files(Path(args.out), files, written_by="tmv-ftc codegen",
                                        meta=meta, force=args.force)
        manifest["written_by"] = "tmv-ftc codegen"
    except CodegenError as exc:  # the IR cannot be emitted for this target: bad input here
        raise UserError(str(exc)) from None
    if args.json:
        print(json.dumps(manifest, sort_keys=True))
    else:
        print(f"wrote {len(manifest['files'])} files to {args.out} (gain hash "
              f"{prog.gains_hash or '(none)'}, test bench {n} cycles): "
              f"{', '.join(manifest['files'])}")
    return 0
