"""Names of the fixed-point programs, and the controllers that run them.

``build_program("ftc", target=S7_1200)`` builds the IR of a controller program with the
committed tuned gains (``firmware_model/data/tuned_gains.json``) and, for ``ftc``, the gain
file; ``make_fixed_controller("ftc", mode="fixed")`` wraps it as a ``Controller``.
Controller names in the registry of ``firmware_model.controllers``: ``<name>-fixed`` (the
S7-1200 fixed-point program) and ``<name>-real`` (the same program in REAL).
"""

from __future__ import annotations

import functools
import importlib

from firmware_model.catalog import gains_class, tuned_gains
from firmware_model.errors import UserError
from firmware_model.fixed.ir import Program
from firmware_model.fixed.targets import S7_1200, S7_1200_REAL, Target
from firmware_model.params import DEFAULT, Params
from firmware_model.programs.controller import FixedPointController

__all__ = ["PROGRAMS", "build_program", "make_fixed_controller", "program_gains",
           "UnknownProgramError"]

#: program name -> the dotted path of the module whose ``build`` makes its IR (imported on use)
PROGRAMS = {
    "pid": "firmware_model.programs.pid",
    "smc": "firmware_model.programs.smc",
    "ftc": "firmware_model.programs.ftc",
}


class UnknownProgramError(UserError, ValueError):
    pass


def _module(name: str):
    try:
        return importlib.import_module(PROGRAMS[name])
    except KeyError:
        raise UnknownProgramError(f"unknown program {name!r}; expected one of "
                                  f"{sorted(PROGRAMS)!r}") from None


def program_gains(name: str, overrides: dict | None = None):
    """The reference controller's gains dataclass with the committed tuned values."""
    cls = gains_class(name)
    values = dict(tuned_gains(name) or {})
    values.update(overrides or {})
    return cls(**values)


def build_program(name: str, target: Target = S7_1200, params: Params = DEFAULT,
                  gains=None) -> Program:
    mod = _module(name)
    if gains is None:
        gains = program_gains(name)
    return mod.build(params, gains, target)


def make_fixed_controller(name: str, params: Params = DEFAULT, gains=None,
                          mode: str = "fixed", target: Target | None = None,
                          backend: str | None = None, gainset=None):
    """The fixed-point (``mode="fixed"``) or REAL twin of a controller, running its program.
    ``gainset``: an explicit observer gain set (another vehicle's gain file) for a program
    whose ``build`` takes one (ftc); by default the program loads the committed one."""
    mod = _module(name)
    factory = mod.build if gainset is None else functools.partial(mod.build, gainset=gainset)
    if gains is None:
        gains = program_gains(name)
    if target is None:
        target = S7_1200_REAL if mode != "fixed" else S7_1200
    # the REAL profile is the same program built for the REAL target (no split multiplies:
    # they only serve 32-bit integer precision)
    build_target = target
    if mode == "fixed" and target.real:
        build_target = S7_1200
    ctrl = FixedPointController(params=params, gains=gains, target=build_target, mode=mode,
                                factory=factory, backend=backend)
    ctrl.name = f"{name}-fixed" if mode == "fixed" else f"{name}-real"
    ctrl.gain_source = "tuned_gains.json"
    return ctrl
