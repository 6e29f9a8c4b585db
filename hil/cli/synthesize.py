"""``tmv-ftc synthesize``: solve the observer LMIs and write the gain file (docs/synthesis.md)."""

from __future__ import annotations

import json
from pathlib import Path

from firmware_model.errors import UserError

__all__ = ["NAME", "HELP", "add_parser", "run"]

NAME = "synthesize"
HELP = "solve the observer LMIs and write the gain file"


def add_parser(sub):
    from hil.cli import validation as V

    y = sub.add_parser(NAME, help=HELP)
    y.add_argument("--out", type=V.output_file(".json", option="--out"), default=None,
                   help="gain file to write (without it: the committed one, with --write)")
    y.add_argument("--write", action="store_true",
                   help="replace the committed firmware_model/data/gains.json")
    y.add_argument("--json", action="store_true")
    y.set_defaults(func=run)
    return y


def run(args) -> int:
    """Writes ``--out`` (default: the committed gain file, which needs ``--write``; checked
    before the synthesis), prints a short table or the JSON report. An infeasible LMI or a
    file that cannot be written is bad input (exit 2)."""
    from firmware_model import gains  # lazy: cvxpy and Clarabel
    from hil.cli import validation as V

    if args.out is None:
        V.check_committed(V.committed_data_files()[0], args.write, "synthesize")
    path = Path(args.out) if args.out else gains.DEFAULT_GAINS_FILE
    try:
        gs = gains.synthesize()
    except gains.InfeasibleLMIError as exc:
        raise UserError(str(exc)) from None
    try:
        gs.save(path)
    except OSError as exc:
        raise UserError(f"cannot write {str(path)!r}: {exc.strerror or exc}") from None
    rep = gains.synthesis_report(gs)
    if args.json:
        print(json.dumps({**rep, "path": str(path)}, indent=1, sort_keys=True))
    else:
        print(gains.report_text(rep, path))
    return 0
