"""The executor of the fixed-point firmware model (``firmware_model.fixed.executor``).

(a) bit-exactness: the "fixed" mode computes exactly what the ``ir`` docstrings say, checked
    node by node against an independent evaluation written here (``reference_step``) on
    hypothesis inputs inside the declared ranges;
(b) saturation sites clamp and latch their flag; ``reset`` clears them;
(c) the analysis bound ``node.err`` holds: |fixed - ideal| <= err on every node;
(d) a step of the full ``ftc`` program allocates nothing that outlives it (issue 4);
(e) determinism and the source dump; (f) mode errors.
"""

from __future__ import annotations

import gc
import math
import sys
import tracemalloc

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
from firmware_model.fixed.executor import MODES, compile_program, python_source
from firmware_model.fixed.ir import Op, scale, trunc_div
from firmware_model.fixed.targets import LINT_TARGET, S7_1200
from firmware_model.reference.observers import ObserverGains

_REL = {"lt": lambda a, b: a < b, "le": lambda a, b: a <= b, "gt": lambda a, b: a > b,
        "ge": lambda a, b: a >= b, "eq": lambda a, b: a == b, "ne": lambda a, b: a != b}


# -- an independent evaluation of the ir docstrings ------------------------------------------
def reference_step(prog, inputs, states):
    """One scan of ``prog`` in the integer semantics of ``ir``, written from its docstrings.

    Returns (node values by id, set of latched sites, next state values)."""
    V = {}
    flags = set()

    def sat(n, x, lo, hi):
        if x > hi:
            flags.add(n.site)
            return hi
        if x < lo:
            flags.add(n.site)
            return lo
        return x

    def at(n, q):   # operand n brought to frac q
        return scale(V[n.id], q - n.type.frac)

    for n in prog.nodes:
        op, a = n.op, n.args
        q = n.type.frac
        if op is Op.CONST:
            x = n.attrs["value"]
        elif op is Op.INPUT:
            raw = inputs[prog.inputs.index(n)]
            x = bool(raw) if n.is_bool else raw
        elif op is Op.STATE:
            x = states[n.attrs["state"].index]
        elif op is Op.ADD:
            x = at(a[0], q) + at(a[1], q)
        elif op is Op.SUB:
            x = at(a[0], q) - at(a[1], q)
        elif op is Op.NEG:
            x = -at(a[0], q)
        elif op is Op.MUL:
            sa, sb = n.attrs["pre"]
            x = scale(scale(V[a[0].id], -sa) * scale(V[a[1].id], -sb), -n.attrs["post"])
        elif op is Op.DIV:
            assert n.attrs["den"] >= 0
            x = trunc_div(scale(V[a[0].id], n.attrs["num"]), scale(V[a[1].id], -n.attrs["den"]))
        elif op is Op.SQRT:
            assert n.attrs["pre"] == 2 * q - a[0].type.frac
            x = math.isqrt(scale(V[a[0].id], n.attrs["pre"]))
        elif op is Op.ABS:
            x = abs(at(a[0], q))
        elif op is Op.MIN:
            x = min(at(a[0], q), at(a[1], q))
        elif op is Op.MAX:
            x = max(at(a[0], q), at(a[1], q))
        elif op is Op.LIMIT:
            lo, hi = n.attrs["bounds"]
            x = min(max(at(a[0], q), lo), hi)
        elif op is Op.SEL:           # SEL(g, in0, in1): in1 when g
            x = at(a[2], q) if V[a[0].id] else at(a[1], q)
        elif op is Op.CMP:
            cq = n.attrs["q"]
            x = _REL[n.attrs["rel"]](at(a[0], cq), at(a[1], cq))
        elif op is Op.AND:
            x = V[a[0].id] and V[a[1].id]
        elif op is Op.OR:
            x = V[a[0].id] or V[a[1].id]
        elif op is Op.NOT:
            x = not V[a[0].id]
        elif op is Op.CAST:
            if "pre_limit" in n.attrs:
                plo, phi = n.attrs["pre_limit"]
                x = scale(sat(n, V[a[0].id], plo, phi), q - a[0].type.frac)
            else:
                x = at(a[0], q)
        elif op is Op.LOOKUP:
            x = n.attrs["table"].values[V[a[0].id]]
        elif op is Op.B2I:
            x = 1 if V[a[0].id] else 0
        else:  # pragma: no cover
            raise AssertionError(op)
        if n.site is not None and "pre_limit" not in n.attrs:
            x = sat(n, x, n.type.lo, n.type.hi)
        if not n.is_bool:
            # every value is a DINT inside its declared range
            assert n.type.lo <= x <= n.type.hi, (n.text(), x)
        V[n.id] = x
    nxt = [V[s.next.id] for s in prog.states]
    return V, flags, nxt


# -- small programs, one or a few ops each ------------------------------------------------
def _p(name, target=S7_1200):
    return ProgramBuilder(name, target=target)


def prog_addsub():
    p = _p("addsub")
    x = p.input("X", -100.0, 100.0, frac=20)
    y = p.input("Y", -8.0, 8.0, frac=24)
    z = p.input("Z", -3.0, 5.0, frac=6)
    with p.block("B"):
        p.output("A", x + y)
        p.output("S", x - y)
        p.output("S2", z - x)
        p.output("C", y + 0.3)
        p.output("C2", p.const(1e-3) - z)
        p.output("N", -z + y)
    return p.finish()


def _prog_mul(target, name):
    p = _p(name, target)
    x = p.input("X", -100.0, 100.0, frac=20)
    y = p.input("Y", -8.0, 8.0, frac=24)
    z = p.input("Z", -0.01, 0.02, frac=30)
    with p.block("B"):
        p.output("XY", x * y)
        p.output("XC", x * 0.37)
        p.output("CY", p.const(-123.456) * y)
        p.output("XX", x * x)
        p.output("ZY", z * y)
        p.output("ZZX", (z * z) * x)
    return p.finish()


def prog_mul():
    return _prog_mul(S7_1200, "mul")


def prog_mul_lint():
    return _prog_mul(LINT_TARGET, "mul_lint")


def prog_div():
    p = _p("div")
    x = p.input("X", -100.0, 100.0, frac=20)
    d = p.input("D", 0.5, 4.0, frac=24)
    e = p.input("E", -300.0, -0.25, frac=16)
    with p.block("B"):
        p.output("Q", x / d)
        p.output("QE", d / e)
        p.output("QD", divide(x, d, -50.0, 50.0))
        p.output("QM", x / maximum(abs(x), 1.0))
    return p.finish()


def prog_sqrt():
    p = _p("sqrt")
    x = p.input("X", 0.0, 100.0, frac=20)
    y = p.input("Y", -8.0, 8.0, frac=24)
    with p.block("B"):
        p.output("R", sqrt(x))
        p.output("H", sqrt(x * x + y * y))
        p.output("A", sqrt(abs(y)))
        p.output("T", sqrt(maximum(y, 1e-3)))
    return p.finish()


def prog_pick():
    p = _p("pick")
    x = p.input("X", -100.0, 100.0, frac=20)
    y = p.input("Y", -8.0, 8.0, frac=24)
    g = p.bool_input("G")
    with p.block("B"):
        p.output("L", limit(-10.0, x, 10.0))
        p.output("LY", limit(-0.5, y * x, 2.0))
        p.output("BD", bound(x * 0.01, -0.5, 0.5))
        p.output("SEL", select(g, x, y))
        p.output("SELC", select(x > y, 3.0, y))
        p.output("MIN", minimum(x, y))
        p.output("MAX", maximum(y, -1.0))
        p.output("ABS", abs(y - x))
    return p.finish()


def prog_cmp():
    p = _p("cmp")
    x = p.input("X", -100.0, 100.0, frac=20)
    y = p.input("Y", -8.0, 8.0, frac=24)
    n = p.input("N", -5.0, 5.0, frac=0)
    with p.block("B"):
        conds = [x < y, x <= y, x > y, x >= y, n.eq(x), n.ne(y), y > 0.5, n >= 2.0]
        acc = p.const(0.0, frac=0)
        for k, c in enumerate(conds):
            acc = acc + as_bool_int(c) * float(2**k)
        p.output("BITS", acc)
        p.output("ANY", as_bool_int((conds[0] & ~conds[6]) | conds[7]))
    return p.finish()


def prog_cast():
    p = _p("cast")
    x = p.input("X", -100.0, 100.0, frac=20)
    y = p.input("Y", -8.0, 8.0, frac=24)
    with p.block("B"):
        p.output("CL", x.clamp(-10.0, 10.0))                  # up-scaling: pre_limit
        p.output("CL2", y.clamp(-1.0, 1.0, frac=20))          # down-scaling: after
        p.output("CL3", (x * y).clamp(-50.0, 20.0, frac=12))
        p.output("TO", x.to(4))
        p.output("TI", to_int(y * 3.0))
        p.output("UP", y.to(26))
    return p.finish()


def prog_lookup():
    p = _p("lookup")
    n = p.input("N", 0.0, 5.0, frac=0)
    x = p.input("X", -2.0, 7.0, frac=20)
    tab = p.table("T", [0.0, 0.25, -0.5, 1.0, 3.5, -2.0])
    with p.block("B"):
        p.output("TX", tab[n] * x)
        i = minimum(maximum(to_int(x), 0.0), 5.0).clamp(0.0, 5.0, frac=0)
        p.output("TI", tab[i])
    return p.finish()


def prog_state():
    p = _p("state")
    x = p.input("X", -1.0, 1.0, frac=24)
    en = p.bool_input("EN")
    hold = p.state("hold", -1.0, 1.0, program_level=True)
    hold.next(x)
    with p.block("B"):
        s = p.state("acc", -10.0, 10.0)
        flag = p.state("seen", boolean=True)
        with p.enabled(en):
            s.next((s + hold * 0.5).clamp(-10.0, 10.0))
        flag.next(flag | (x > 0.5))
        p.output("ACC", s)
        p.output("SEEN", as_bool_int(flag))
    return p.finish()


PROGRAMS = {f.__name__[5:]: f for f in (prog_addsub, prog_mul, prog_mul_lint, prog_div,
                                        prog_sqrt, prog_pick, prog_cmp, prog_cast,
                                        prog_lookup, prog_state)}
_BUILT = {}


def built(name):
    if name not in _BUILT:
        prog = PROGRAMS[name]()
        _BUILT[name] = (prog, compile_program(prog, "fixed", trace=True),
                        compile_program(prog, "ideal", trace=True))
    return _BUILT[name]


def draw_inputs(data, prog):
    out = []
    for n in prog.inputs:
        if n.is_bool:
            out.append(data.draw(st.integers(0, 1), label=n.attrs["name"]))
        else:
            out.append(data.draw(st.integers(n.type.lo, n.type.hi), label=n.attrs["name"]))
    return out


def draw_states(data, prog):
    """The whole state storage: the states, then the holds of the rated blocks."""
    out = []
    for s in prog.states:
        if s.type.is_bool:
            out.append(data.draw(st.booleans(), label=s.name))
        else:
            out.append(data.draw(st.integers(s.type.lo, s.type.hi), label=s.name))
    for h in prog.holds:
        t = h.node.type
        out.append(data.draw(st.booleans() if t.is_bool else st.integers(t.lo, t.hi),
                             label=f"hold %{h.node.id}"))
    return out


def test_the_small_programs_cover_the_ops():
    used = set()
    for name in PROGRAMS:
        prog = built(name)[0]
        used |= {n.op for n in prog.nodes}
    assert used == set(Op)
    mul_lint = built("mul_lint")[0]
    assert any(n.op is Op.MUL and n.attrs["post"] > 0 for n in mul_lint.nodes)
    assert all(n.attrs["pre"] == (0, 0) for n in mul_lint.nodes if n.op is Op.MUL)
    mul = built("mul")[0]
    assert any(n.op is Op.MUL and n.attrs["pre"] != (0, 0) for n in mul.nodes)
    assert all(n.attrs["post"] == 0 for n in mul.nodes if n.op is Op.MUL)
    cast = built("cast")[0]
    assert any("pre_limit" in n.attrs for n in cast.nodes)
    assert any(n.op is Op.CAST and n.site is not None and "pre_limit" not in n.attrs
               for n in cast.nodes)
    assert any(n.op is Op.DIV and n.site is not None for n in built("div")[0].nodes)


# -- (a) bit-exactness ----------------------------------------------------------------------
@pytest.mark.parametrize("name", list(PROGRAMS))
@given(data=st.data())
def test_fixed_mode_is_the_ir_semantics(name, data):
    prog, exe, _ = built(name)
    inputs = draw_inputs(data, prog)
    states = draw_states(data, prog)
    exe.reset()
    exe.S[:] = states
    out = list(exe.step(inputs))
    V, flags, nxt = reference_step(prog, inputs, states)
    for n in prog.nodes:
        assert exe.V[n.id] == V[n.id], n.text()
        if not n.is_bool:
            assert type(exe.V[n.id]) is int, n.text()
    assert out == [V[n.id] for _, n, _ in prog.outputs]
    assert exe.S == nxt
    assert {n.site for n in exe.flagged_sites()} == flags
    assert not flags & {n.site for n in prog.inputs if not n.is_bool}, \
        "an input inside its declared range is not clamped"


def test_the_untraced_executor_gives_the_same_outputs():
    for name in PROGRAMS:
        prog, traced, _ = built(name)
        plain = compile_program(prog, "fixed")
        inputs = [n.type.hi if not n.is_bool else 1 for n in prog.inputs]
        traced.reset()
        assert list(plain.step(inputs)) == list(traced.step(inputs))
        assert plain.S == traced.S


# -- (b) saturation -------------------------------------------------------------------------
def test_out_of_range_input_clamps_and_latches():
    prog, _, _ = built("addsub")
    exe = compile_program(prog, "fixed", trace=True)
    x = prog.inputs[0]
    assert x.site is not None and not exe.flagged_sites()
    exe.step([x.type.hi + 12345, 0, 0])
    assert exe.V[x.id] == x.type.hi
    assert exe.F[x.site] == 1 and exe.flagged_sites() == [x]
    # latched: an in-range scan does not clear it
    exe.step([0, 0, 0])
    assert exe.V[x.id] == 0 and exe.flagged_sites() == [x]
    exe.reset()
    assert not any(exe.F) and exe.flagged_sites() == []
    exe.step([-(x.type.hi + 1), 0, 0])
    assert exe.V[x.id] == x.type.lo and exe.flagged_sites() == [x]


def test_clamp_site_saturates_and_latches_in_every_mode():
    p = _p("sat")
    x = p.input("X", -100.0, 100.0, frac=20)
    with p.block("B"):
        c = x.clamp(-10.0, 10.0)
        c2 = (x * 0.5).clamp(-5.0, 5.0, frac=16)
        p.output("C", c)
        p.output("C2", c2)
    prog = p.finish()
    sites = [n for n in prog.sites if n.op is Op.CAST]
    assert len(sites) == 2 and "pre_limit" in sites[0].attrs and "pre_limit" not in \
        sites[1].attrs
    for mode in MODES:
        exe = compile_program(prog, mode)
        exe.step([50 * 2**20])
        assert exe.output_real(0) == pytest.approx(10.0, abs=1e-6)
        assert exe.output_real(1) == pytest.approx(5.0, abs=1e-6)
        assert exe.flagged_sites() == sites, mode
        exe.step([3 * 2**20])
        assert exe.output_real(0) == pytest.approx(3.0, abs=1e-6)
        assert exe.flagged_sites() == sites, mode
        exe.reset()
        assert exe.flagged_sites() == []
        exe.step([-50 * 2**20])
        assert exe.output_real(0) == pytest.approx(-10.0, abs=1e-6)
        assert exe.flagged_sites() == sites


def test_reset_restores_initial_states():
    prog, _, _ = built("state")
    exe = compile_program(prog, "fixed")
    for _ in range(5):
        exe.step([2**24 - 1, 1])
    assert exe.state_real("acc") > 0.0 and exe.state_real("seen") == 1.0
    exe.reset()
    assert exe.state_real("acc") == 0.0 and exe.state_real("seen") == 0.0
    assert exe.state_real("hold") == 0.0


def test_enabled_section_holds_its_states():
    prog, _, _ = built("state")
    exe = compile_program(prog, "fixed")
    exe.step([2**23, 1])          # hold := 0.5
    exe.step([2**23, 1])          # acc := 0 + 0.5 * 0.5
    acc = exe.state_real("acc")
    assert acc == pytest.approx(0.25, abs=1e-6)
    for _ in range(3):
        exe.step([2**23, 0])      # disabled: acc is held
    assert exe.state_real("acc") == acc


# -- (c) error bounds -----------------------------------------------------------------------
def _real(n, raw):
    return float(raw) if n.is_bool else raw * 2.0**-n.type.frac


def _one_step_bound_check(prog, fx, ideal, states, inputs):
    """Step the fixed and the ideal program once from the same states and inputs. None when a
    comparison decides differently in the two modes (another branch: the caller skips the
    case); else the nodes that disagree: a BOOL that differs, or a value farther from the
    ideal one than its error bound (a node without a finite bound is not checked)."""
    fx.reset()
    ideal.reset()
    fx.S[:] = states
    for s in prog.states:
        ideal.S[s.index] = states[s.index] if s.type.is_bool else _real(s.read, states[s.index])
    for h in prog.holds:            # a rated block's held values (ir docstring, "Rates")
        ideal.S[h.index] = states[h.index] if h.node.is_bool else _real(h.node, states[h.index])
    fx.step(inputs)
    ideal.step(inputs)
    if any(bool(fx.V[n.id]) != bool(ideal.V[n.id]) for n in prog.nodes if n.op is Op.CMP):
        return None
    bad = []
    for n in prog.nodes:
        if n.is_bool:
            if bool(fx.V[n.id]) != bool(ideal.V[n.id]):
                bad.append((n.text(), bool(fx.V[n.id]), bool(ideal.V[n.id])))
            continue
        if not math.isfinite(n.err):
            continue
        got, want = _real(n, fx.V[n.id]), float(ideal.V[n.id])
        slack = 1e-12 * max(1.0, abs(want))       # float64 rounding of the ideal run
        if abs(got - want) > n.err + slack:
            bad.append((n.text(), got, want, n.err))
    return bad


@pytest.mark.parametrize("name", list(PROGRAMS))
@given(data=st.data())
def test_fixed_is_within_the_error_bound_of_ideal(name, data):
    prog, fx, ideal = built(name)
    bad = _one_step_bound_check(prog, fx, ideal, draw_states(data, prog),
                                draw_inputs(data, prog))
    assert not bad, bad[:3]
    # the small programs' bounds are all finite: every node was checked
    assert all(math.isfinite(n.err) for n in prog.nodes if not n.is_bool)


@pytest.fixture(scope="module")
def ftc_traced():
    from firmware_model.programs.registry import build_program

    prog = build_program("ftc")
    return prog, compile_program(prog, "fixed", trace=True), compile_program(prog, "ideal",
                                                                              trace=True)


def test_ftc_nodes_are_within_their_error_bounds_on_recorded_e3(ftc_traced):
    """Issue 4's per-block check on the whole ftc program: the scans of a DINT closed-loop
    E3 run (60 s, seed 0) are replayed one at a time from the recorded states and process
    image through the fixed and the ideal program; every node whose analysed error bound is
    finite is within it. (The analysis bounds 66 % of the numeric nodes; nine divisions have
    a divisor whose bound reaches its smallest magnitude, and what depends on them, the
    torques included, has no finite bound: docs/firmware.md.)"""
    from firmware_model.programs.registry import make_fixed_controller
    from hil.sim.runner import run
    from hil.sim.scenarios import get_scenario

    prog, fx, ideal = ftc_traced
    ctrl = make_fixed_controller("ftc", mode="fixed", backend="python")
    assert ctrl.program.text() == prog.text()
    rec = []
    step = ctrl.exe.step

    def recording(inputs):
        rec.append((list(ctrl.exe.S), list(inputs)))
        return step(inputs)

    ctrl.exe.step = recording
    run(get_scenario("E3"), ctrl, seed=0, duration=60.0)
    numeric = [n for n in prog.nodes if not n.is_bool]
    assert sum(math.isfinite(n.err) for n in numeric) > 0.6 * len(numeric)
    compared = 0
    for k in range(5, len(rec), 20):
        bad = _one_step_bound_check(prog, fx, ideal, *rec[k])
        if bad is None:
            continue
        compared += 1
        assert bad == [], (k, bad[:3])
    assert compared > 0.7 * len(range(5, len(rec), 20))


@given(data=st.data())
def test_ftc_nodes_are_within_their_error_bounds_on_random_states_and_inputs(ftc_traced,
                                                                             data):
    """The same check from hypothesis-drawn states and process images anywhere inside their
    declared ranges."""
    prog, fx, ideal = ftc_traced
    bad = _one_step_bound_check(prog, fx, ideal, draw_states(data, prog),
                                draw_inputs(data, prog))
    assert not bad, bad[:3]


def test_error_bounds_are_not_vacuous():
    """The bounds are of the order of the formats' resolution, not arbitrarily large."""
    for name in PROGRAMS:
        prog = built(name)[0]
        for _, n, _ in prog.outputs:
            if not n.is_bool:
                assert math.isfinite(n.err) and n.err < 0.05 * max(1.0, n.type.mag *
                                                                     2.0**-n.type.frac), \
                    (name, n.text(), n.err)


# -- (d) no allocation per step (issue 4) ---------------------------------------------------
@pytest.fixture(scope="module")
def ftc_fixed():
    from firmware_model.programs.registry import build_program

    prog = build_program("ftc")
    return prog, compile_program(prog, "fixed")


def ftc_images(prog, n=50):
    """A valid process-image sequence: the vehicle driving slowly along x, the reference
    0.3 m ahead, every channel valid; built before any measurement and reused."""
    names = [node.attrs["name"] for node in prog.inputs]
    assert names == ["GNSS_X", "GNSS_Y", "GNSS_THETA", "ENC_L", "ENC_R", "REF_X", "REF_Y",
                     "VALID_X", "VALID_Y", "VALID_THETA", "VALID_L", "VALID_R"]
    images = []
    for k in range(n):
        x = 1.0 + 0.004 * k
        y = 0.5 + 0.001 * math.sin(0.3 * k)
        th = 0.01 * math.cos(0.2 * k)
        images.append([round(x * 2**20), round(y * 2**20), round(th * 2**28), 7 + k % 2,
                       7 + (k + 1) % 2, round((x + 0.3) * 2**20), round(0.5 * 2**20),
                       1, 1, 1, 1, 1])
    for img, node in zip(zip(*images), prog.inputs):
        if not node.is_bool:
            assert node.type.lo <= min(img) and max(img) <= node.type.hi
    return images


def _run(exe, images, steps):
    step = exe.step
    n = len(images)
    for k in range(steps):
        step(images[k % n])


def _held(exe, images):
    """The heap blocks that values held across steps (states, outputs, flags) own: a Python
    int outside the small-int cache [-5, 256] is one block, unless it is a constant of the
    step function or an element of an input image (shared, allocated beforehand)."""
    shared = {id(v) for img in images for v in img}
    code = getattr(getattr(exe, "_step", None), "__code__", None)
    if code is not None:
        shared |= {id(c) for c in code.co_consts}
    return len({id(v) for lst in (exe.S, exe.O, exe.F) for v in lst
                if not (type(v) is bool or (type(v) is int and -5 <= v <= 256))
                and id(v) not in shared})


def _blocks_over(exe, images, steps):
    """Allocated blocks after ``steps`` steps minus before, net of the held values that
    moved into or out of the small-int cache (``_held``).

    One step runs after ``gc.collect()`` and before the first count: a full collection
    empties the interpreter's free lists, and the first step after it puts back, for good,
    the 2-tuple that ``min(a, b)``/``max(a, b)`` take their arguments in (a constant one
    block, seen with tracemalloc, not a per-step allocation)."""
    gc.collect()
    gc.disable()
    try:
        _run(exe, images, 1)
        held = _held(exe, images)
        before = sys.getallocatedblocks()
        _run(exe, images, steps)
        after = sys.getallocatedblocks()
        held = _held(exe, images) - held
    finally:
        gc.enable()
    return after - before - held


def test_ftc_step_allocates_nothing(ftc_fixed):
    prog, exe = ftc_fixed
    images = ftc_images(prog)
    exe.reset()
    _run(exe, images, 200)                       # warm-up
    # the measurement's own cost: the int ``before`` exists at the second count only
    baseline = _blocks_over(exe, images, 0)
    assert baseline == 1
    assert _blocks_over(exe, images, 10_000) == baseline
    assert not exe.flagged_sites()


def test_the_allocation_measurement_sees_a_leak(ftc_fixed):
    """The same measurement on a step that keeps one object every 100 steps."""
    prog, exe = ftc_fixed
    kept = []

    class Leaky:
        S, O, F = exe.S, exe.O, exe.F
        n = 0

        def step(self, inputs):
            self.n += 1
            if self.n % 100 == 0:
                kept.append([self.n])
            return exe.O

    assert _blocks_over(Leaky(), ftc_images(prog), 1000) - 1 >= 10


def test_small_program_steps_traced_memory_does_not_grow():
    """tracemalloc over 10 000 steps of each small program."""
    for name in PROGRAMS:
        prog = built(name)[0]
        exe = compile_program(prog, "fixed")
        images = [[n.type.lo + (n.type.hi - n.type.lo) * k // 7 if not n.is_bool else k % 2
                   for n in prog.inputs] for k in range(8)]
        _run(exe, images, 200)
        gc.collect()
        tracemalloc.start()
        try:
            _run(exe, images, 50)
            base, _ = tracemalloc.get_traced_memory()
            _run(exe, images, 10_000)
            cur, _ = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        assert cur - base <= 200, f"{name}: traced memory grew by {cur - base} bytes"


def test_ftc_step_traced_memory_does_not_grow(ftc_fixed):
    """tracemalloc on the full program: only a few steps. tracemalloc looks up the line
    number of every allocation, a linear scan of the line table of the step function (5600
    lines for ftc), so a traced step is about 1000 times slower; the 10 000-step check is
    the getallocatedblocks one above. The gain schedule refreshes each gain state once per
    cycle of ``gain_slices`` scans and holds the same int object in between, so the traced
    warm-up and the measurement are whole cycles of it and of the multi-rate frame (the slow
    blocks' holds are replaced once per frame). Measured: the growth falls with the length of
    the traced warm-up, 1,120 / 708 / 416 / 64 bytes at 5 / 10 / 20 / 40 scans (objects first
    replaced under tracing), so both are 8 frames long."""
    prog, exe = ftc_fixed
    cycle = 8 * math.lcm(ObserverGains().gain_slices, prog.hyperperiod)
    images = ftc_images(prog)
    exe.reset()
    _run(exe, images, 200)
    gc.collect()
    tracemalloc.start()
    try:
        _run(exe, images, cycle)
        base, _ = tracemalloc.get_traced_memory()
        _run(exe, images, cycle)
        cur, _ = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert cur - base <= 300, f"traced memory grew by {cur - base} bytes over {cycle} steps"


# -- (e) determinism, source dump -----------------------------------------------------------
def test_two_instances_give_identical_sequences(ftc_fixed):
    prog, _ = ftc_fixed
    images = ftc_images(prog, 20)
    a, b = compile_program(prog, "fixed"), compile_program(prog, "fixed")
    seq_a, seq_b = [], []
    for k in range(300):
        seq_a.append(list(a.step(images[k % 20])))
        seq_b.append(list(b.step(images[k % 20])))
    assert seq_a == seq_b
    assert a.S == b.S and a.F == b.F
    assert len({tuple(o) for o in seq_a}) > 1           # the program did something


def test_float_modes_are_deterministic_too():
    prog = built("mul")[0]
    for mode in ("real32", "ideal"):
        a, b = compile_program(prog, mode), compile_program(prog, mode)
        inputs = [12345678, -2345678, 1234567]
        assert list(a.step(inputs)) == list(b.step(inputs))


def test_source_dump(monkeypatch, tmp_path):
    prog = built("addsub")[0]
    target = tmp_path / "dump"
    monkeypatch.setenv("TMV_FTC_DUMP_EXECUTOR", str(target))
    exe = compile_program(prog, "fixed")
    path = target / "addsub_fixed.py"
    assert path.read_text() == exe.source == python_source(prog, "fixed")
    assert exe.source.startswith("# generated by firmware_model.fixed.executor: program "
                                 "'addsub', mode 'fixed'\ndef step(I):\n")
    assert exe._step.__code__.co_filename == str(path)
    compile_program(prog, "real32")
    assert (target / "addsub_real32.py").exists()


def test_no_dump_without_the_variable(monkeypatch, tmp_path):
    monkeypatch.delenv("TMV_FTC_DUMP_EXECUTOR", raising=False)
    monkeypatch.chdir(tmp_path)
    exe = compile_program(built("addsub")[0], "fixed")
    assert exe._step.__code__.co_filename == "<tmv-ftc addsub fixed>"
    assert list(tmp_path.iterdir()) == []


# -- (f) modes ------------------------------------------------------------------------------
@pytest.mark.parametrize("mode", ["float", "", "FIXED", "real64"])
def test_unknown_mode(mode):
    prog = built("addsub")[0]
    with pytest.raises(ValueError, match=r"^unknown executor mode "):
        compile_program(prog, mode)
    with pytest.raises(ValueError, match=r"^unknown executor mode "):
        python_source(prog, mode)


def test_modes_agree_roughly():
    prog = built("pick")[0]
    inputs = [3 * 2**20 + 12345, -2**23, 1]
    outs = {}
    for mode in MODES:
        exe = compile_program(prog, mode)
        exe.step(inputs)
        outs[mode] = [exe.output_real(k) for k in range(len(prog.outputs))]
    for k, (_, n, _) in enumerate(prog.outputs):
        assert abs(outs["fixed"][k] - outs["ideal"][k]) <= n.err + 1e-12
        assert outs["real32"][k] == pytest.approx(outs["ideal"][k], rel=1e-6, abs=1e-6)
