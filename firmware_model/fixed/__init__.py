"""The fixed-point firmware model: DSL -> IR -> executor / analyses / (codegen) ST.

Public surface, grouped:

* IR and semantics: ``ir`` (``Program``, ``Node``, ``Op``, ``QType``, ``trunc_div``, ``scale``);
* building programs: ``dsl`` (``ProgramBuilder``, ``Sig``, ``select``, ``limit`` ...), ``mathlib``;
* running them: ``executor`` (``compile_program``);
* analysing them: ``analysis`` (ranges, saturation sites, error bounds), ``cost`` (budget);
* targets: ``targets`` (``S7_1200``, ``LINT_TARGET``, ``S7_1200_REAL``).
"""

from firmware_model.fixed.dsl import (
    ProgramBuilder,
    Sig,
    absolute,
    as_bool_int,
    limit,
    maximum,
    minimum,
    select,
    sqrt,
    to_int,
)
from firmware_model.fixed.executor import CompiledProgram, compile_program
from firmware_model.fixed.ir import (
    BOOL,
    FixedPointError,
    Node,
    Op,
    Program,
    QType,
    RangeError,
    TableFormatError,
    scale,
    trunc_div,
)
from firmware_model.fixed.targets import LINT_TARGET, S7_1200, S7_1200_REAL, TARGETS, get_target

__all__ = [
    # IR
    "Program", "Node", "Op", "QType", "BOOL", "scale", "trunc_div",
    "FixedPointError", "RangeError", "TableFormatError",
    # DSL
    "ProgramBuilder", "Sig", "select", "limit", "minimum", "maximum", "sqrt", "absolute",
    "to_int", "as_bool_int",
    # executor
    "compile_program", "CompiledProgram",
    # targets
    "S7_1200", "S7_1200_REAL", "LINT_TARGET", "TARGETS", "get_target",
]
