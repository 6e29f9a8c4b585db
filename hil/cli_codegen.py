"""``tmv-ftc codegen``: write the Structured Text of a controller (and its test bench).

    tmv-ftc codegen --dialect iec|scl|plcopen [--target s7-1200|s7-1200-real|lint]
                    [--controller ftc|pid|smc] [--testbench N] --out DIR [--json]

The text comes from ``codegen`` (functions that return strings); this module is the file-IO
edge. It lives in ``hil`` because ``--testbench`` records its vectors from the closed-loop E3
run (``hil.vectors``), and codegen must not import hil. The files are written into a
temporary directory beside DIR and renamed into place, so a failure never leaves a
half-written DIR. Errors (unknown dialect, target or controller, a missing or stale gain
file, an unwritable DIR) are one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

__all__ = ["add_parser", "run", "TARGET_CHOICES", "write_atomically"]

TARGET_CHOICES = ("s7-1200", "s7-1200-real", "lint")
CONTROLLER_CHOICES = ("ftc", "pid", "smc")


def add_parser(subparsers) -> argparse.ArgumentParser:
    c = subparsers.add_parser("codegen", help="generate IEC 61131-3 / SCL / PLCopen XML "
                              "Structured Text from the fixed-point program")
    c.add_argument("--dialect", required=True, help="iec, scl or plcopen")
    c.add_argument("--target", default="s7-1200", help=", ".join(TARGET_CHOICES))
    c.add_argument("--controller", default="ftc", help=", ".join(CONTROLLER_CHOICES))
    c.add_argument("--testbench", type=int, default=0, metavar="N",
                   help="add a replay test bench of N closed-loop E3 cycles (iec, scl)")
    c.add_argument("--out", required=True, help="output directory (replaced as a whole)")
    c.add_argument("--json", action="store_true", help="print the manifest as one JSON object")
    c.set_defaults(func=run)
    return c


class _Usage(Exception):
    pass


def _target(name: str):
    from firmware_model.fixed.targets import LINT_TARGET, S7_1200, S7_1200_REAL

    if name == "s7-1200":
        return S7_1200, "fixed"
    if name == "s7-1200-real":
        return S7_1200_REAL, "real32"   # the program built for the REAL profile
    if name == "lint":
        return LINT_TARGET, "fixed"
    raise _Usage(f"unknown target {name!r}; expected one of {list(TARGET_CHOICES)!r}")


def write_atomically(out: Path, files: dict[str, str]) -> list[str]:
    """Write ``files`` into a temporary directory beside ``out``, then rename it to ``out``
    (an existing directory ``out`` is replaced only after every file was written)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise _Usage(f"--out {str(out)!r} exists and is not a directory")
    parent = out.resolve().parent
    if not parent.is_dir():
        raise _Usage(f"--out {str(out)!r}: the parent directory {str(parent)!r} does not exist")
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=parent))
    except OSError as exc:
        raise _Usage(f"--out {str(out)!r} cannot be written: {exc.strerror or exc}") from None
    old = None
    try:
        for name, text in files.items():
            (tmp / name).write_text(text, encoding="utf-8", newline="\n")
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o777 & ~umask)
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=parent))
            os.rmdir(old)
            os.rename(out, old)
        os.rename(tmp, out)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None and old.exists() and not out.exists():
            os.rename(old, out)
        raise _Usage(f"--out {str(out)!r} cannot be written: {exc.strerror or exc}") from None
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    return sorted(files)


def run(args) -> int:
    from codegen.dialects import DIALECTS, UnknownDialectError, emit
    from codegen.emitter import CodegenError, generator_version
    from codegen.testbench import record_vectors
    from firmware_model.gains import GainFileError
    from firmware_model.programs.registry import UnknownProgramError, build_program

    try:
        if args.dialect not in DIALECTS:
            raise _Usage(f"unknown dialect {args.dialect!r}; expected one of {list(DIALECTS)!r}")
        if args.controller not in CONTROLLER_CHOICES:
            raise _Usage(f"unknown controller {args.controller!r}; expected one of "
                         f"{list(CONTROLLER_CHOICES)!r}")
        target, mode = _target(args.target)
        n = int(args.testbench or 0)
        if n < 0:
            raise _Usage(f"--testbench must be >= 0, got {n}")
        if n and args.dialect == "plcopen":
            raise _Usage("--testbench is emitted for the iec and scl dialects only")
        prog = build_program(args.controller, target)
        vectors = None
        if n:
            from hil.vectors import e3_input_rows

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
        files["manifest.json"] = json.dumps(manifest, indent=2, sort_keys=True) + "\n"
        write_atomically(Path(args.out), files)
    except (_Usage, UnknownDialectError, CodegenError, GainFileError,
            UnknownProgramError) as exc:
        print(f"tmv-ftc codegen: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(manifest, sort_keys=True))
    else:
        print(f"wrote {len(manifest['files'])} files to {args.out} (gain hash "
              f"{prog.gains_hash or '(none)'}, test bench {n} cycles): "
              f"{', '.join(manifest['files'])}")
    return 0
