"""``hil.cli.main`` itself: a closed standard output and Ctrl-C end without a traceback (exit
141 and 130), and ``tmv-ftc --help`` builds only stand-ins, importing none of the heavy
libraries (``hil/cli/__init__.py``, "Imports" and "Interruptions")."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

import hil.cli
from hil.cli import EXIT_BROKEN_PIPE, EXIT_INTERRUPTED, build_parser, main

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("numpy", "scipy", "matplotlib", "can", "cantools", "cvxpy", "blark", "rich")


def _subcommands(parser) -> dict[str, str]:
    """name -> one-line help of the parser's subcommands."""
    action = next(a for a in parser._actions if a.dest == "command")
    return {c.dest: c.help for c in action._choices_actions}


def test_stand_ins_carry_the_same_names_and_help_as_the_full_parser():
    full, light = _subcommands(build_parser()), _subcommands(build_parser(""))
    assert list(full) == [m.NAME for m in hil.cli.SUBCOMMANDS]
    assert light == full
    assert all(light.values())


@pytest.mark.parametrize("exc, status, message", [
    (KeyboardInterrupt, EXIT_INTERRUPTED, "tmv-ftc: interrupted\n"),
    (BrokenPipeError, EXIT_BROKEN_PIPE, ""),
])
def test_interruptions_are_exit_statuses_not_tracebacks(monkeypatch, capsys, exc, status,
                                                        message):
    def interrupted(args):
        raise exc()

    monkeypatch.setattr(hil.cli.simulate, "run", interrupted)
    assert main(["simulate", "--duration", "1"]) == status
    err = capsys.readouterr().err
    assert err == message


def test_a_closed_pipe_is_exit_141_with_nothing_on_stderr():
    """``tmv-ftc budget --json | head -0``: a pipe whose reader is gone before the first
    write (``--help`` would not do: argparse swallows a failed write and exits 0)."""
    read, write = os.pipe()
    os.close(read)
    try:
        proc = subprocess.run([sys.executable, "-m", "hil.cli", "budget", "--controller", "pid",
                               "--json"], stdout=write,
                              stderr=subprocess.PIPE, cwd=ROOT, timeout=60)
    finally:
        os.close(write)
    assert proc.returncode == EXIT_BROKEN_PIPE, proc.stderr
    assert proc.stderr == b""


def test_help_imports_no_heavy_library():
    code = ("import sys\nfrom hil.cli import main\ntry:\n    main(['--help'])\n"
            "except SystemExit as exc:\n    assert exc.code == 0\n"
            f"print('heavy:' + ','.join(m for m in {HEAVY!r} if m in sys.modules))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=ROOT, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "usage: tmv-ftc" in proc.stdout
    assert proc.stdout.splitlines()[-1] == "heavy:", proc.stdout.splitlines()[-1]


def test_a_subcommand_gets_its_own_options_only():
    p = build_parser("budget")
    args = p.parse_args(["budget", "--target", "s7-1200-real"])
    assert args.target == "s7-1200-real" and args.func is hil.cli.budget.run
    with pytest.raises(SystemExit) as exc:
        build_parser("budget").parse_args(["simulate", "--duration", "1"])
    assert exc.value.code == 2  # simulate is a stand-in here: its options are unknown
