"""The IR of the fixed-point firmware model (``firmware_model.fixed.ir``) and the DSL that
builds it: the arithmetic primitives against their definitions, ``QType``, the canonical text
form (a golden), and the build-time errors with their messages.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_model.fixed.dsl import (
    ProgramBuilder,
    as_bool_int,
    bound,
    divide,
    limit,
    maximum,
    minimum,
    select,
    sqrt,
    to_int,
)
from firmware_model.fixed.ir import (
    DINT_MAX,
    MAX_SHIFT,
    FixedPointError,
    Op,
    QType,
    RangeError,
    TableFormatError,
    scale,
    trunc_div,
)
from firmware_model.fixed.targets import S7_1200

DINT = st.integers(-DINT_MAX, DINT_MAX)
NONZERO_DINT = DINT.filter(lambda b: b != 0)
SHIFT = st.integers(-MAX_SHIFT, MAX_SHIFT)


# -- primitives ----------------------------------------------------------------------------
@given(DINT, NONZERO_DINT)
def test_trunc_div_truncates_toward_zero(a, b):
    q = trunc_div(a, b)
    r = a - q * b
    # the definition: a = q b + r with |r| < |b| and r of the sign of a (or zero)
    assert abs(r) < abs(b)
    assert r == 0 or (r > 0) == (a > 0)
    # the quotient is the real quotient truncated toward zero
    assert q == int(a / b) or abs(q - a / b) < 1.0
    assert abs(q) == abs(a) // abs(b)
    assert (q >= 0) == ((a >= 0) == (b > 0)) or q == 0


@pytest.mark.parametrize("a, b, q", [(7, 2, 3), (-7, 2, -3), (7, -2, -3), (-7, -2, 3),
                                     (1, 3, 0), (-1, 3, 0), (0, -5, 0),
                                     (-DINT_MAX, 1, -DINT_MAX), (DINT_MAX, -1, -DINT_MAX),
                                     (-DINT_MAX, DINT_MAX, -1)])
def test_trunc_div_examples(a, b, q):
    assert trunc_div(a, b) == q


@given(DINT, SHIFT)
def test_scale_against_its_definition(x, n):
    y = scale(x, n)
    if n >= 0:
        assert y == x * 2**n
    else:
        assert y == trunc_div(x, 2**-n)
        # truncation toward zero: |y| is |x| / 2**-n rounded down, with the sign of x
        assert abs(y) == abs(x) >> -n
        assert y == 0 or (y > 0) == (x > 0)


@given(DINT, st.integers(0, MAX_SHIFT))
def test_scale_down_then_up_never_grows(x, n):
    back = scale(scale(x, -n), n)
    assert abs(back) <= abs(x)
    assert abs(x - back) < 2**n


@pytest.mark.parametrize("x, n, y", [(-1, -1, 0), (-3, -1, -1), (3, -1, 1), (-4, -2, -1),
                                     (5, 2, 20), (-5, 0, -5)])
def test_scale_examples(x, n, y):
    assert scale(x, n) == y


# -- QType ---------------------------------------------------------------------------------
def test_qtype_from_real_picks_the_most_fraction_bits():
    t = QType.from_real(-1.0, 1.0)
    assert (t.frac, t.lo, t.hi) == (30, -2**30, 2**30)
    t = QType.from_real(-100.0, 100.0)
    assert t.frac == 24 and t.hi == 100 * 2**24 and t.lo == -100 * 2**24
    assert 100 * 2**25 > DINT_MAX
    assert t.real_lo == -100.0 and t.real_hi == 100.0
    assert t.mag == t.hi and t.lsb == 2.0**-24
    assert t.text() == f"q=24 lo={-100 * 2**24} hi={100 * 2**24}"


@given(st.floats(-1e6, 1e6), st.floats(0.0, 1e6), st.integers(-4, 20))
def test_qtype_from_real_rounds_outward(lo, width, frac):
    hi = lo + width
    try:
        t = QType.from_real(lo, hi, frac)
    except RangeError:
        assert max(abs(lo), abs(hi)) * 2.0**frac > DINT_MAX - 1
        return
    assert t.frac == frac
    assert t.real_lo <= lo and t.real_hi >= hi
    assert (t.lo, t.hi) == (math.floor(lo * 2.0**frac), math.ceil(hi * 2.0**frac))
    assert lo - t.real_lo <= t.lsb and t.real_hi - hi <= t.lsb


def test_qtype_from_real_errors():
    with pytest.raises(RangeError, match=r"^bad real range \[1\.0, 0\.0\]$"):
        QType.from_real(1.0, 0.0)
    with pytest.raises(RangeError, match=r"^bad real range \[nan, 1\.0\]$"):
        QType.from_real(math.nan, 1.0)
    with pytest.raises(RangeError, match=r"^\[-1\.0, 1\.0\] does not fit a DINT with 31 "):
        QType.from_real(-1.0, 1.0, 31)
    with pytest.raises(RangeError, match=r"^raw range \[0, 2147483648\] is not inside"):
        QType(0, 0, 2**31)
    with pytest.raises(RangeError, match=r"^raw range \[-2147483648, 0\] is not inside"):
        QType(0, -2**31, 0)


# -- canonical text (a golden) -------------------------------------------------------------
def build_golden():
    p = ProgramBuilder("golden", target=S7_1200)
    x = p.input("X", -100.0, 100.0, frac=20)
    y = p.input("Y", -8.0, 8.0, frac=24)
    g = p.bool_input("G")
    with p.block("B"):
        s = p.state("acc", -50.0, 50.0)
        d = x - y
        m = d * y
        lim = limit(-10.0, m, 10.0)
        c = y > p.const(0.0, frac=24)
        out = select(c & g, lim, s)
        s.next((s + out).clamp(-50.0, 50.0, frac=24))
    p.output("OUT", out)
    return p.finish()


# Checked by hand: X at q20 and Y at q24 are subtracted at q24 (|X - Y| <= 108 < 128); the
# product (|.| <= 864) is Q21 with 15 + 12 bits of pre-scaling (55296 * 32768 = 1811939328,
# a DINT); the limit's bounds +-10 are 10 * 2**21; the select brings the limit to the state's
# q24; the state's next value is a saturation site (site 2 after the inputs X, Y).
GOLDEN = """\
program golden target=s7-1200
input %0 X [q=20 lo=-104857600 hi=104857600]
input %1 Y [q=24 lo=-134217728 hi=134217728]
input %2 G [bool]
block B:
  state acc [q=24 lo=-838860800 hi=838860800 init=0] in B next %12
  %3 = state [q=24 lo=-838860800 hi=838860800 state=acc]
  %4 = sub %0, %1 [q=24 lo=-1811939328 hi=1811939328]
  %5 = mul %4, %1 [q=21 lo=-1811939328 hi=1811939328 post=0 pre=(15, 12)]
  %6 = limit %5 [q=21 lo=-20971520 hi=20971520 bounds=(-20971520, 20971520)]
  %7 = const [q=24 lo=0 hi=0 real=0.0 value=0]
  %8 = cmp %1, %7 [bool q=24 rel=gt]
  %9 = and %8, %2 [bool]
  %10 = sel %9, %3, %6 [q=24 lo=-838860800 hi=838860800]
  %11 = add %3, %10 [q=24 lo=-1677721600 hi=1677721600]
  %12 = cast %11 [q=24 lo=-838860800 hi=838860800 site=2]
output OUT = %10"""


def test_canonical_text_golden():
    assert build_golden().text() == GOLDEN


def test_canonical_text_is_stable_across_builds():
    a, b = build_golden(), build_golden()
    assert a.text() == b.text()
    assert [n.text() for n in a.nodes] == [n.text() for n in b.nodes]


def test_golden_structure():
    prog = build_golden()
    assert [n.attrs["name"] for n in prog.inputs] == ["X", "Y", "G"]
    assert [n.id for n in prog.sites] == [0, 1, 12]
    assert [n.id for n in prog.nodes] == list(range(len(prog.nodes)))
    (blk,) = prog.blocks
    assert [n.id for n in blk.nodes] == list(range(3, 13))
    assert prog.states[0].next is prog.nodes[12]


# -- errors --------------------------------------------------------------------------------
def _builder():
    p = ProgramBuilder("errs", target=S7_1200)
    x = p.input("X", -10.0, 10.0, frac=20)
    return p, x


def test_division_by_a_range_containing_zero():
    p, x = _builder()
    with pytest.raises(RangeError, match=r"^division by a signal whose range \[-10, 10\] "
                                         r"contains zero \(%0 = input .*\); guard it"):
        x / x
    with pytest.raises(RangeError, match=r"^division by a signal whose range"):
        divide(x, x + 1.0, -1.0, 1.0)


def test_sqrt_of_a_possibly_negative_value():
    p, x = _builder()
    with pytest.raises(RangeError, match=r"^square root of a signal whose range reaches "
                                         r"-10 < 0 \(%0 = input .*\); use maximum\(x, 0\)$"):
        sqrt(x)
    sqrt(maximum(x, 0.0))  # guarded: fine


def test_table_entry_outside_its_declared_range():
    p, _ = _builder()
    with pytest.raises(TableFormatError, match=r"^table 'GAINS': entry 2 = 1\.5 is outside "
                                               r"its declared range \[0\.0, 1\.0\]$"):
        p.table("GAINS", [0.0, 0.5, 1.5], lo=0.0, hi=1.0)
    with pytest.raises(TableFormatError, match=r"^table 'BAD': entry 1 is nan$"):
        p.table("BAD", [0.0, math.nan])
    with pytest.raises(TableFormatError, match=r"^table 'WIDE': entry 0 = 1\.0 does not fit "
                                               r"Q40 "):
        p.table("WIDE", [1.0], frac=40)
    with pytest.raises(TableFormatError, match=r"^table 'EMPTY' is empty$"):
        p.table("EMPTY", [])


def test_table_index_must_be_an_integer_inside_the_table():
    p, x = _builder()
    t = p.table("T", [0.0, 1.0, 2.0])
    with pytest.raises(FixedPointError, match=r"^table 'T': the index must be an integer "):
        with p.block("B"):
            t[x]
    p2, x2 = _builder()
    t2 = p2.table("T", [0.0, 1.0, 2.0])
    with pytest.raises(RangeError, match=r"^table 'T': index range \[-10, 10\] is not inside "
                                         r"\[0, 2\]$"):
        t2[to_int(x2)]


@pytest.mark.parametrize("value, text", [(math.nan, "nan"), (math.inf, "inf"),
                                         (-math.inf, "-inf")])
def test_non_finite_constant(value, text):
    p, _ = _builder()
    with pytest.raises(RangeError, match=rf"^constant {text} is not finite$"):
        p.const(value)


def test_constant_that_does_not_fit():
    p, _ = _builder()
    with pytest.raises(RangeError, match=r"^constant 4\.0 does not fit a DINT at frac 30$"):
        p.const(4.0, frac=30)


def test_state_without_next_value():
    p, x = _builder()
    with p.block("B"):
        s = p.state("acc", -1.0, 1.0)
        p.output("OUT", s + x)
    with pytest.raises(FixedPointError, match=r"^state 'acc' has no next value$"):
        p.finish()


def test_state_next_set_twice_and_outside_a_block():
    p, x = _builder()
    with pytest.raises(FixedPointError, match=r"^state 'free': declare it inside a block or "
                                              r"with program_level=True$"):
        p.state("free", -1.0, 1.0)
    with p.block("B"):
        s = p.state("acc", -1.0, 1.0)
        s.next(s)
        with pytest.raises(FixedPointError, match=r"^state 'acc': next value set twice$"):
            s.next(s)
    with pytest.raises(RangeError, match=r"^state 'st': init 2\.0 outside \[-1\.0, 1\.0\]$"):
        p.state("st", -1.0, 1.0, init=2.0, program_level=True)


def test_block_opened_twice():
    p, x = _builder()
    with p.block("B"):
        pass
    with pytest.raises(FixedPointError, match=r"^block 'B' is already closed; a block is "
                                              r"written once$"):
        with p.block("B"):
            pass
    with pytest.raises(FixedPointError, match=r"^block 'C' opened inside block 'D'$"):
        with p.block("D"):
            with p.block("C"):
                pass


def test_other_build_errors():
    p, x = _builder()
    with pytest.raises(FixedPointError, match=r"^name 'X' used twice$"):
        p.input("X", 0.0, 1.0)
    g = p.bool_input("G")
    with pytest.raises(FixedPointError, match=r"^numeric operation on a BOOL: %1 = input "):
        g + x
    with pytest.raises(FixedPointError, match=r"^a Sig has no Python truth value"):
        bool(x > 0.0)
    with pytest.raises(FixedPointError, match=r"^select: the condition must be BOOL"):
        select(x, x, x)
    with pytest.raises(FixedPointError, match=r"^a program needs outputs$"):
        p.finish()
    with pytest.raises(FixedPointError, match=r"^inputs are declared outside blocks$"):
        with p.block("B"):
            p.input("Z", 0.0, 1.0)


# -- every op ------------------------------------------------------------------------------
def build_every_op():
    p = ProgramBuilder("every", target=S7_1200)
    x = p.input("X", -10.0, 10.0, frac=20)
    n = p.input("N", 0.0, 3.0, frac=0)
    g = p.bool_input("G")
    tab = p.table("T", [0.0, 0.25, -0.5, 1.0])
    with p.block("B"):
        s = p.state("acc", -4.0, 4.0)                             # STATE
        a = x + s                                                 # ADD
        b = x - p.const(1.5)                                      # SUB, CONST
        c = -a                                                    # NEG
        d = a * b                                                 # MUL
        e = x / maximum(abs(b), 0.5)                              # DIV, MAX, ABS
        f = sqrt(abs(x))                                          # SQRT
        h = minimum(e, f)                                         # MIN
        lim = limit(-2.0, h, 2.0)                                 # LIMIT
        cond = (x > s) & g | ~g                                   # CMP, AND, OR, NOT
        sel = select(cond, lim, c)                                # SEL
        look = tab[n]                                             # LOOKUP
        cnt = as_bool_int(g)                                      # B2I
        s.next((sel + look * d + cnt).clamp(-4.0, 4.0))           # CAST
    p.output("OUT", s + p.const(0.0))
    return p.finish()


def test_a_program_using_every_op_builds():
    prog = build_every_op()
    used = {n.op for n in prog.nodes}
    assert used == set(Op)
    text = prog.text()
    for op in Op:
        if op is Op.INPUT:
            assert "input %0 X" in text
        else:
            assert f" = {op.value}" in text, op
    assert "table T [" in text
    assert text.count(" site=") == sum(1 for n in prog.sites if n.op is not Op.INPUT)


def test_every_op_program_sites_and_derived_ranges():
    prog = build_every_op()
    # the two numeric inputs are saturation sites; so is the clamp of the state's next
    # value (a Q28 clamp, saturating before its up-scaling, then cast to the state's Q27)
    assert [n.op for n in prog.sites] == [Op.INPUT, Op.INPUT, Op.CAST]
    nxt = prog.states[0].next
    assert nxt.op is Op.CAST and nxt.args[0] is prog.sites[2]
    assert prog.sites[2].attrs["pre_limit"] == (-(2**25), 2**25)
    for node in prog.nodes:  # (a numeric range inside DINT: QType.__post_init__ enforces it)
        if not node.is_bool:
            assert node.err >= 0.0
        if node.site is None and not node.is_bool and node.op is not Op.CONST:
            # a derived node's range is its analysed interval
            assert (node.type.lo, node.type.hi) == node.interval, node.text()


def test_bound_is_not_a_saturation_site_even_when_its_limit_rounds_outward():
    """bound(x, lo, hi) rounds its limits into x's format (to nearest); the following clamp
    takes those rounded limits, so a state in a finer format fed from it, with a range a
    little wider than hi, is not a saturation site. (Before, the clamp floored hi in its own
    finer format and the rounded-up LIMIT bound exceeded it by one unit: a site that fired
    whenever x reached its bound, found in the sliced gain schedule.)"""
    hi = 2.990978e-4  # rounds up at q37: round(hi * 2**37) > hi * 2**37
    assert round(hi * 2**37) > hi * 2**37
    p = ProgramBuilder("b", target=S7_1200)
    x = p.input("X", -0.01, 0.01, frac=37)
    with p.block("B"):
        y = bound(x, -hi, hi)      # the LIMIT at q37, the clamp at a finer format
        assert y.frac > 37
        st = p.state("s", -hi * (1 + 2.0**-12), hi * (1 + 2.0**-12))
        st.next(y)
        p.output("Y", st)
    prog = p.finish()
    assert [n for n in prog.sites if n.block is not None and n.block.name == "B"] == []
