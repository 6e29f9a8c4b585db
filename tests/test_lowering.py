"""How the ST lowers the IR (``firmware_model.fixed.lowering``) and the ratio form of constant
products (``ProgramBuilder._ratio_mul``): the emitted text does what the cost model counts,
and the ratio products are exact to their last bit."""

from __future__ import annotations

import re
from collections import Counter

import pytest
from hypothesis import given
from hypothesis import strategies as st

from codegen.emitter import IrEmitter
from firmware_model.fixed.dsl import RATIO_MIN_BITS, ProgramBuilder, _ratio_of
from firmware_model.fixed.executor import compile_program
from firmware_model.fixed.ir import Op, trunc_div
from firmware_model.fixed.lowering import aliases, shared_scalings, state_reads_in_place
from firmware_model.fixed.targets import S7_1200
from firmware_model.programs.registry import build_program


@pytest.mark.parametrize("c, expected", [
    (0.01, (1, 25, -2)), (0.99, (99, 25, -2)), (1 / 21, (1, 21, 0)), (0.3, (3, 5, -1)),
    (-2 / 21, (-1, 21, 1)), (1000 / 157, (125, 157, 3)), (0.0005, (1, 125, -4)),
    (294.3, None),            # N = 2943: 19 bits kept, below RATIO_MIN_BITS
    (3.141592653589793, None), (0.25, None), (1.0, None), (0.0, None),
    (13.9012732, None),       # not a ratio of small integers
])
def test_ratio_of(c, expected):
    assert _ratio_of(c) == expected
    if expected is not None:
        n, d, p = expected
        assert n / d * 2.0**p == c
        assert min(31 - abs(n).bit_length(), 31 - (d.bit_length() - 1)) >= RATIO_MIN_BITS


def _ratio_program(c: float):
    p = ProgramBuilder("ratio", target=S7_1200)
    p.split_const_products = True
    x = p.input("X", -1000.0, 1000.0, frac=21)
    with p.block("B"):
        y = x * p.const(c)
        p.output("Y", y)
    return p.finish(), y.node


@pytest.mark.parametrize("c", [0.01, 0.99, 1 / 21, 0.3, 1000 / 157])
def test_a_ratio_constant_product_is_a_division_by_the_denominator(c):
    prog, y = _ratio_program(c)
    assert y.op is Op.DIV
    n, d, p = _ratio_of(c)
    assert y.args[1].op is Op.CONST and y.args[1].attrs["value"] == d
    if n != 1:
        assert y.args[0].op is Op.MUL


@given(st.integers(-1000 * 2**21, 1000 * 2**21),
       st.sampled_from([0.01, 0.99, 1 / 21, 0.3, 1000 / 157]))
def test_ratio_products_are_exact_to_the_last_bit(raw, c):
    """The result is the truncated exact product trunc(x * N * 2**m / D) of the operand as
    the MUL by N saw it: no error but the two truncations, and within the node's bound of
    the real product."""
    prog, y = _ratio_program(c)
    exe = compile_program(prog, "fixed")
    out = list(exe.step([raw]))[0]
    n, d, _p = _ratio_of(c)
    m = y.attrs["num"]
    a = y.args[0]
    if a.op is Op.MUL:
        sa = a.attrs["pre"][0]
        t = trunc_div(raw, 2**sa) * n
    else:
        t = raw
    assert out == trunc_div(t * 2**m, d)
    real = raw * 2.0**-21 * c
    assert abs(out * 2.0**-y.type.frac - real) <= y.err * (1 + 1e-9)


@pytest.fixture(scope="module")
def ftc():
    prog = build_program("ftc", S7_1200)
    em = IrEmitter(prog)
    pous = {p.name: p for p in em.pous()}
    return prog, em, pous


def _assignments(lines):
    """Variables assigned by the statements of a POU body (a block call's parameter list,
    ``fbX(`` ... ``);``, is not an assignment)."""
    out = Counter()
    in_call = False
    for ln in lines:
        if in_call:
            in_call = not ln.rstrip().endswith(");")
            continue
        if ln.rstrip().endswith("("):
            in_call = True
            continue
        m = re.match(r"\s*([#\w.]+) := ", ln)
        if m:
            out[m.group(1).lstrip("#")] += 1
    return out


def test_every_shared_scaling_is_computed_once_in_its_pou(ftc):
    prog, em, pous = ftc
    shared = shared_scalings(prog)
    assert len(shared) > 100
    per_pou = Counter(k[0] for k in shared)
    for blk_name, count in per_pou.items():
        pou = pous[em.pnames[blk_name if blk_name is not None else "(top)"]]
        temps = [v.name for s in pou.sections if s.kind == "temp" for v in s.vars
                 if "shared by its users" in v.comment]
        assert len(temps) == count, blk_name
        assigned = _assignments(pou.body)
        for t in temps:
            assert assigned[t] == 1, (blk_name, t)


def test_state_reads_in_place_are_not_copied_and_aliases_have_no_statement(ftc):
    prog, em, pous = ftc
    in_place, al = state_reads_in_place(prog), aliases(prog)
    assert len(in_place) > 100 and len(al) > 10
    assigned = Counter()
    for pou in pous.values():
        assigned.update(_assignments(pou.body))
    for n in prog.nodes:
        if n.id in in_place or n.id in al:
            assert assigned[em.names[n.id]] == 0, n.text()
    # and the emitted program still computes what the executor computes: the ST
    # interpreter comparison of ``tests/test_codegen_interpreter.py`` runs this program


def test_the_dint_floor_is_below_the_measured_dint_cost():
    """``benchmarks/dint_floor.py`` (the bound docs/firmware.md cites) runs, and its floor is
    a floor: below what the DINT build costs, above what the REAL build's instruction count
    alone would cost at the word time."""
    from benchmarks.dint_floor import dint_floor

    r = dint_floor("ftc")
    rb = r["real_build"]
    assert (rb["word"] + rb["real"]) * 1.7 < r["floor_us"] < r["dint_measured_us"]
