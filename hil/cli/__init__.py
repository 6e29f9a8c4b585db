"""The ``tmv-ftc`` command line.

Every subcommand that reports numbers prints a table for people and, with ``--json``, exactly
one JSON object on stdout for scripts (never ``NaN`` or ``Infinity``: a non-finite number is
``null``). Bad input (unknown scenario, controller or option, a malformed file, a seed, a
duration or a path that cannot be used, a scenario the vehicle cannot follow) is reported on
stderr with exit status 2, before any long work: the rules are in ``hil.cli.validation`` (one
value: argparse ``type=`` functions; values together: each command's ``_validate_*`` step),
the output directories' in ``hil.report.outputs``. Exit status 1: a check failed or the run
diverged (the message says which).

Layout (docs/architecture.md): this package is the top layer and may import every other one.
Each subcommand is one module with ``add_parser(subparsers)`` and ``run(args)``
(``SUBCOMMANDS``); ``common`` holds the tables and the run check, ``validation`` the value
checks, ``nodes`` the ``hil --nodes`` split. Errors: a subcommand raises a
``firmware_model.errors.UserError`` and ``main`` alone prints it (``tmv-ftc: error: ...``;
``error_prefix`` in a subparser's defaults changes the prefix: codegen) and returns 2.
Imports: a subcommand module imports at module level only what is light (the standard
library, ``firmware_model.errors``, ``hil.cli.common``) and its work inside ``add_parser``,
``run`` and its checks (lazy), so that ``tmv-ftc --help`` and bad input stay fast; it calls the
long entry points through their module (``runner.run``, ``tuning.tune``,
``gains.synthesize``) so a test can replace them. ``main`` builds the options of the one
subcommand on its command line only (``build_parser(command)``); the others are stand-ins
with their one-line ``HELP``, so ``tmv-ftc --help`` imports no numpy (about 0.1 s;
docs/cli.md).

Interruptions: ``main`` alone turns a closed standard output (``tmv-ftc ... | head``) into
exit status 141 (128 + SIGPIPE, what a shell reports for a program the pipe stopped) with
nothing on stderr, and Ctrl-C (``KeyboardInterrupt``) into ``tmv-ftc: interrupted`` and exit
status 130 (128 + SIGINT); neither shows a traceback.
"""

from __future__ import annotations

import argparse
import os
import sys

from firmware_model.errors import UserError
from hil.cli import (
    budget,
    campaign,
    codegen,
    demo,
    hil,
    reproduce,
    scenarios,
    simulate,
    synthesize,
    tune,
)
from hil.cli.common import SIM_COLUMNS, UsageError, finite_json, print_table, version

__all__ = ["main", "build_parser", "version", "UsageError", "UserError", "print_table",
           "SIM_COLUMNS", "finite_json", "SUBCOMMANDS", "EXIT_INTERRUPTED", "EXIT_BROKEN_PIPE"]

#: the subcommands in the order of ``tmv-ftc --help``; each module has add_parser and run,
#: and NAME and HELP (its name and one-line help) for a stand-in
SUBCOMMANDS = (simulate, synthesize, tune, reproduce, budget, codegen, hil, campaign, demo,
               scenarios)
#: exit status after Ctrl-C (128 + SIGINT)
EXIT_INTERRUPTED = 130
#: exit status when standard output was closed under us (128 + SIGPIPE)
EXIT_BROKEN_PIPE = 141


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # exit 2 with a one-line reason, as argparse does, plus a hint
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``tmv-ftc`` parser. ``command``: build the options of that subcommand only (the
    others are stand-ins that carry their ``HELP``, enough for ``tmv-ftc --help`` and for
    an unknown name); None builds every subcommand's options."""
    p = _Parser(prog="tmv-ftc", description="Fault-tolerant trajectory control for tracked "
                "vehicles: simulation, synthesis, PLC code generation and CAN HIL.")
    p.add_argument("--version", action="version", version=f"tmv-ftc {version()}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for module in SUBCOMMANDS:
        name, help_ = getattr(module, "NAME", None), getattr(module, "HELP", None)
        if command is None or name == command or help_ is None:
            module.add_parser(sub)  # a module without NAME and HELP is always built in full
        else:
            sub.add_parser(name, help=help_)
    return p


def _command(argv) -> str:
    """The subcommand named on the command line: its first word that is not an option
    ("" when there is none; an unknown word gets only the stand-ins and argparse's error)."""
    args = sys.argv[1:] if argv is None else argv
    return next((a for a in args if not a.startswith("-")), "")


def _run(argv) -> int:
    args = build_parser(_command(argv)).parse_args(argv)
    try:
        return args.func(args)
    except UserError as exc:
        print(f"{getattr(args, 'error_prefix', 'tmv-ftc')}: error: {exc}", file=sys.stderr)
        return 2


def _drop_stdout() -> None:
    """Point the standard output's descriptor at /dev/null, so that the interpreter's last
    flush finds no closed pipe (the recipe of the Python documentation, "Note on SIGPIPE")."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):  # no real descriptor (a test's capture)
        pass


def main(argv=None) -> int:
    """Parse, run the subcommand; every ``UserError`` is one line on stderr and exit 2, a
    closed standard output exit 141, Ctrl-C exit 130 (``hil.cli``, "Interruptions")."""
    try:
        try:
            return _run(argv)
        finally:  # a closed pipe shows here, not in the interpreter's flush at exit
            sys.stdout.flush()
    except BrokenPipeError:
        _drop_stdout()
        return EXIT_BROKEN_PIPE
    except KeyboardInterrupt:
        print("tmv-ftc: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
