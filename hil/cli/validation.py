"""The CLI's input-validation layer: every rule once, run before any long work.

Two kinds of rule (docs/tutorial.md, "Bad input"):

- **one value**: argparse ``type=`` functions (``seed``, ``count(1)``, ``duration``,
  ``period_ms``, ``output_file(suffixes)``, ``choice(registry)``); a value they refuse exits
  2 with ``argument --x: ...`` before the command starts;
- **values together**: ``check_*`` functions that a command calls first, with what argparse
  cannot see: the scenario against the vehicle (``hil.sim.scenarios.check_reference``), the
  vehicle against the CAN message set and the fixed-point formats (``check_vehicle``), an
  output directory against its manifest (``hil.report.outputs.check_output_dir``), a committed data
  file that a command would change (``check_committed``).

Every check raises ``ValidationError`` (a ``ValueError``); ``hil.cli.main`` prints it as
``tmv-ftc: error: ...`` and returns 2. The choice lists are the registries' own
(``CONTROLLERS``, ``SCENARIOS``, ``TARGETS``, ``PROGRAMS``), looked up when the value is
checked, never copied.

Decisions (docs/tutorial.md):

- a seed is an integer in [0, 2**32 - 1] (what every numpy and scipy generator takes);
- a run is at most ``MAX_DURATION_S`` = 3600 s of simulated time (the experiments are 120 s;
  an hour at the 1 ms plant step is 3.6 million steps, beyond which a typo is likelier than
  an intention);
- a scan period is 1 ms to 60,000 ms, the range of the S7-1200's cyclic-interrupt OB
  (STEP 7 "Cyclic interrupt" OB properties);
- an output file must have one of the command's suffixes, must not be a directory, and its
  directory must exist and be writable.
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

from firmware_model.errors import UserError
from hil.report.outputs import unwritable
from hil.sim.scenarios import MAX_DURATION_S

__all__ = ["ValidationError", "MAX_DURATION_S", "MAX_SEED", "MAX_SEEDS", "MAX_CASES",
           "MAX_WORKERS", "PERIOD_MS_RANGE", "seed",
           "count", "duration", "period_ms", "positive_finite", "output_file", "choice",
           "check_output_file", "check_vehicle", "check_fixed_point", "check_committed",
           "committed_data_files", "add_plant_option"]

MAX_SEED = 2**32 - 1
#: Upper bounds of the counts (each a decision: far beyond any use, below where the lists a
#: command builds up front exhaust memory, as ``reproduce --seeds 4294967296`` did in the
#: fuzz test's discovery run): seeds of ``reproduce``, cases of ``campaign --random`` and
#: ``--batch-size``, worker processes.
MAX_SEEDS = 1000
MAX_CASES = 1_000_000
MAX_WORKERS = 256
PERIOD_MS_RANGE = (1.0, 60000.0)


class ValidationError(UserError, ValueError):
    """Bad input found before any work (exit status 2)."""


def _number(text: str, what: str) -> float:
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return v


def _integer(text: str, what: str) -> int:
    try:
        return int(str(text).strip(), 10)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None


def seed(text: str) -> int:
    """A seed: an integer in [0, 2**32 - 1]."""
    v = _integer(text, f"an integer seed in [0, {MAX_SEED}]")
    if not 0 <= v <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"expected an integer seed in [0, {MAX_SEED}], "
                                         f"got {text!r}")
    return v


def count(minimum: int = 1, maximum: int | None = None):
    """An integer >= ``minimum`` (and <= ``maximum``)."""
    what = f"an integer >= {minimum}" + (f" and <= {maximum}" if maximum is not None else "")

    def parse(text: str) -> int:
        v = _integer(text, what)
        if v < minimum or (maximum is not None and v > maximum):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return v

    parse.__name__ = "count"
    return parse


def positive_finite(text: str) -> float:
    """A finite number > 0."""
    v = _number(text, "a finite number > 0")
    if not v > 0:
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return v


def duration(text: str) -> float:
    """A run length [s]: > 0 and at most ``MAX_DURATION_S``."""
    what = f"a run length in seconds, > 0 and <= {MAX_DURATION_S:g}"
    v = _number(text, what)
    if not 0 < v <= MAX_DURATION_S:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return v


def period_ms(text: str) -> float:
    """A scan period [ms] in the S7-1200 cyclic-interrupt range."""
    lo, hi = PERIOD_MS_RANGE
    what = f"a scan period in ms within [{lo:g}, {hi:g}] (the S7-1200 cyclic interrupt)"
    v = _number(text, what)
    if not lo <= v <= hi:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return v


def check_output_file(path: str, suffixes: tuple[str, ...], option: str) -> str:
    """Refuse an output file the command could not write (before the run)."""
    p = Path(path)
    if p.is_dir():
        raise ValidationError(f"{option} {path!r} is a directory; expected a file name")
    if suffixes and p.suffix not in suffixes:  # exact: savez appends .npz to ".NPZ"
        raise ValidationError(f"{option} {path!r}: expected a file name ending in one of "
                              f"{list(suffixes)!r}")
    parent = p.absolute().parent
    if not parent.is_dir():
        raise ValidationError(f"{option} {path!r}: the directory {str(parent)!r} does not "
                              f"exist")
    if p.exists() and not os.access(p, os.W_OK):
        raise ValidationError(f"{option} {path!r} cannot be written: permission denied")
    problem = unwritable(parent)
    if problem:
        raise ValidationError(f"{option} {path!r} cannot be written: {problem}")
    return path


def output_file(*suffixes: str, option: str = "the output file"):
    """argparse type: an output file with one of ``suffixes`` (with the dot, case-sensitive)."""

    def parse(text: str) -> str:
        try:
            return check_output_file(text, suffixes, option)
        except ValidationError as exc:
            raise argparse.ArgumentTypeError(str(exc).removeprefix(f"{option} ")) from None

    parse.__name__ = "output file"
    return parse


def choice(lookup, what: str):
    """argparse type: a name of a registry (``lookup()`` returns it; read when checked)."""

    def parse(text: str) -> str:
        names = list(lookup())
        if text not in names:
            raise argparse.ArgumentTypeError(f"unknown {what} {text!r}; expected one of "
                                             f"{names!r}")
        return text

    parse.__name__ = what
    return parse


# ------------------------------------------------------------------------ values together
def _signal_range(name: str) -> tuple[float, float]:
    from hil.can.codec import load_codec

    for spec in load_codec().by_name.values():
        for sig, lo, hi in spec.ranges:
            if sig == name:
                return float(lo), float(hi)
    raise KeyError(name)  # pragma: no cover - the DBC defines it


def check_vehicle(params, where: str = "the vehicle") -> None:
    """The vehicle against the CAN message set and the PLC's fixed-point formats.

    - ``tau_max`` within the TAU_L/TAU_R signal range of the DBC (+-100 N m; a larger limit
      would be clamped on the bus, ``values_clamped``) and of the process image's TAU
      format (q = 16 in a DINT, +-32767 N m);
    - the encoder pulses of one scan at the speed envelope (``hil.sim.scenarios.SPEED_MAX``,
      ``TURN_RATE_MAX``) within the ENC_L/ENC_R range of the DBC and the process image.
    """
    from firmware_model.programs.process_image import ENC_RANGE
    from hil.sim.scenarios import SPEED_MAX, TURN_RATE_MAX

    veh, sen, tim = params.vehicle, params.sensors, params.timing
    lo, hi = _signal_range("TAU_L")
    lim = min(hi, -lo, (2**31 - 1) / 2**16)
    if veh.tau_max > lim:
        raise ValidationError(
            f"{where}: vehicle.tau_max = {veh.tau_max:g} N m is beyond the torque range of "
            f"the CAN message set (TAU_L/TAU_R in hil/can/tmv_ftc.dbc: [{lo:g}, {hi:g}] N m); "
            f"every command above {lim:g} N m would be clamped on the bus. Use at most "
            f"{lim:g} N m, or widen the signal in the DBC")
    wheel = (SPEED_MAX + 0.5 * veh.B * TURN_RATE_MAX) / veh.r  # rad/s
    pulses = wheel * tim.controller_period * sen.encoder_ppr / (2 * math.pi)
    elo, ehi = _signal_range("ENC_L")
    enc = min(ehi, -elo, ENC_RANGE)
    if pulses > enc:
        raise ValidationError(
            f"{where}: at the speed envelope ({SPEED_MAX:g} m/s, {TURN_RATE_MAX:g} rad/s) a "
            f"wheel turns {wheel:.4g} rad/s, {pulses:.4g} encoder pulses per "
            f"{1000 * tim.controller_period:g} ms scan, beyond the ENC_L/ENC_R range "
            f"(+-{enc:g} pulses); lower sensors.encoder_ppr or timing.controller_period, or "
            f"raise vehicle.r")
    check_fixed_point(params, where)


def check_fixed_point(params, where: str = "the vehicle") -> None:
    """Build the S7-1200 fixed-point ``ftc`` program for the vehicle (0.1 s), with the
    committed gain set standing in for the vehicle's own (which takes ~35 s to synthesise):
    a parameter set whose values leave the DINT formats (a ``RangeError`` of the DSL, e.g. a
    5 kg vehicle, whose friction division may reach zero) is refused before the synthesis.
    The program built after the synthesis can still fail on its own gains; the demo then
    reports a failed codegen check (exit status 1)."""
    from firmware_model.fixed.ir import FixedPointError
    from firmware_model.fixed.targets import S7_1200
    from firmware_model.gains import GainFileError, load_gains
    from firmware_model.params import DEFAULT
    from firmware_model.programs import ftc as ftc_program
    from firmware_model.programs.registry import program_gains

    try:
        gainset = load_gains(params=DEFAULT)
    except GainFileError:
        return  # the gain file's own check reports it
    try:
        ftc_program.build(params, program_gains("ftc"), S7_1200, gainset=gainset)
    except (FixedPointError, ArithmeticError, ValueError) as exc:  # a RangeError, an overflow
        raise ValidationError(f"{where}: the fixed-point ftc program cannot represent this "
                              f"vehicle ({type(exc).__name__}: {exc})") from None


def committed_data_files() -> list[Path]:
    """The data files of the repository that commands may write (gains, tuned gains)."""
    from firmware_model.controllers import TUNED_GAINS_FILE
    from firmware_model.gains import DEFAULT_GAINS_FILE

    return [DEFAULT_GAINS_FILE, TUNED_GAINS_FILE]


def check_committed(path, write: bool, command: str, option: str = "--out") -> None:
    """A command that would change a committed data file says so and needs ``--write``."""
    p = Path(path).absolute()
    if write:
        return
    for f in committed_data_files():
        if p == f.absolute():
            raise ValidationError(
                f"{command} would overwrite the committed data file {str(f)!r}; pass --write "
                f"to replace it, or {option} FILE to write elsewhere")


def add_plant_option(parser, default: str | None = None, note: str = "") -> None:
    """``--plant paper|truth`` (``hil.sim.plants.PLANTS``; argparse refuses another name with
    exit 2 before any work). ``default``: ``DEFAULT_PLANT`` (the truth plant) unless given;
    ``note`` ends the help (why this command's default is what it is)."""
    from hil.sim.plants import DEFAULT_PLANT, PLANTS

    default = DEFAULT_PLANT if default is None else default
    parser.add_argument("--plant", default=default, choices=tuple(PLANTS),
                        help="the simulated vehicle: paper (the paper's model, the design "
                        "model the controllers come from) or truth (turning resistance, "
                        f"traction and motor limits, docs/model.md); default {default}"
                        + (f". {note}" if note else ""))
