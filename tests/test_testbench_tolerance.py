"""The REAL test bench compares within a stated tolerance (issue 15; docs/codegen.md, "The
REAL test bench's tolerance"), and the tolerance is not vacuous.

* ``pid``, ``smc``, ``ftc`` on ``s7-1200-real``: the generated iec bench of E3 cycles replays
  through the ST interpreter with 0 mismatches; it prints the largest deviation.
* The bound is not vacuous: one REAL literal of the emitted text, a constant factor of an
  operation on ``TAU_L``'s dependency cone, moved by a few ULPs (4) still passes, and moved
  beyond the bound fails (``ftc``, ``pid``).
* DINT and BOOL outputs stay bit for bit; the fixed-point bench has no tolerance at all.

``TMV_FTC_TB_CYCLES=2000`` replays 2,000 cycles instead of CI's 400 and also runs the
conformance check (``codegen.conformance.check_files``) on the iec and scl files of every
controller (CI checks ``pid``'s here; tests/test_conformance.py checks every emitted file at
40 cycles):

    TMV_FTC_TB_CYCLES=2000 .venv/bin/python -m pytest -q -s tests/test_testbench_tolerance.py
"""

from __future__ import annotations

import math
import os
import random
import re
import time

import numpy as np
import pytest

from codegen.conformance import check_files
from codegen.dialects import emit, emit_iec
from codegen.emitter import IrEmitter, r32, real_literal
from codegen.interpreter import StProgram
from codegen.testbench import (
    DEFAULT_RANGE,
    DEFAULT_REL,
    RR_FACTOR,
    TOL_REL_DERIVED,
    TOL_WINDOW,
    Tolerance,
    _random_rounding,
    record_vectors,
)
from firmware_model.fixed.ir import Op

CYCLES = int(os.environ.get("TMV_FTC_TB_CYCLES", "400"))
#: The perturbation tests always use CI's length: the tolerance is a maximum over the
#: recorded cycles, so the ULP counts below are measured for this length.
PERTURB_CYCLES = 400
FULL = CYCLES >= 2000

_BENCH_VARS = ("Mismatches", "FirstMismatch", "CyclesRun", "Done", "MaxDeviation",
               "MaxDeviationOutput", "MaxDeviationCycle", "MaxDeviationShare")


def _real_program(name):
    from firmware_model.fixed.targets import get_target
    from firmware_model.programs.registry import build_program

    return build_program(name, target=get_target("s7-1200-real"))


_CACHE: dict = {}


def _recording(name, cycles):
    key = (name, cycles)
    if key not in _CACHE:
        from hil.sim.vectors import e3_input_rows

        prog = _real_program(name)
        t0 = time.perf_counter()
        vec = record_vectors(prog, e3_input_rows(name, cycles), "real32", seed=0)
        _CACHE[key] = (prog, vec, time.perf_counter() - t0)
    return _CACHE[key]


def _replay(text, name, cycles, tb=None):
    st = StProgram(text)
    tb = tb or f"TB_{name}"
    inst = st.new(tb)
    for _ in range(cycles):
        st.run(tb, inst)
    return {k: st.get(inst, k) for k in _BENCH_VARS}


# -- the three controllers: the REAL bench passes, with the largest deviation printed -------
@pytest.mark.parametrize("name", ["pid", "smc", "ftc"])
def test_real_bench_replays_within_tolerance(name):
    prog, vec, t_rec = _recording(name, CYCLES)
    outs = [(o, n) for o, n, _ in prog.outputs]
    assert len(vec.tolerances) == len(outs)
    for (o, n), tol in zip(outs, vec.tolerances):
        if n.is_bool:
            assert tol is None, o
        else:
            assert tol.source == "derived" and all(map(math.isfinite, tol.abs)), (o, tol)
            assert tol.abs == tuple(RR_FACTOR * x for x in tol.spread), o
            assert list(tol.spread) == sorted(tol.spread), o  # the envelope never shrinks
            assert len(tol.abs) == -(-CYCLES // TOL_WINDOW) and tol.rel == TOL_REL_DERIVED
    scl = FULL or name == "pid"  # CI: one controller's SCL (emitting ftc's takes seconds)
    files = {**emit(prog, "iec", "real32", vec), **(emit(prog, "scl", "real32", vec)
                                                     if scl else {})}
    text = files[f"{name}.st"]
    for o, n in outs:  # every REAL output's tolerance is in both benches, with its comment
        if not n.is_bool:
            assert re.search(rf"TOL_ABS_{o} : ARRAY\[0\.\.\d+\] OF REAL := \[", text), o
            assert re.search(rf"\(\* {o}: absolute tolerance of cycles .*; derived per "
                             rf"{TOL_WINDOW}-cycle window.*\*\)", text), o
            assert not scl or re.search(rf"TOL_ABS_{o} : Array\[0\.\.\d+\] of Real := \[",
                                        files[f"TB_{name}.scl"]), o
    t0 = time.perf_counter()
    got = _replay(text, name, CYCLES)
    dt = time.perf_counter() - t0
    assert got["CyclesRun"] == CYCLES and got["Done"] is True
    assert got["Mismatches"] == 0, got
    k = got["MaxDeviationOutput"]
    which = outs[k - 1][0] if k else "-"
    print(f"\n{name} s7-1200-real, {CYCLES} E3 cycles: Mismatches {got['Mismatches']}, "
          f"MaxDeviation {got['MaxDeviation']:.3g} ({which}, cycle {got['MaxDeviationCycle']}),"
          f" {got['MaxDeviationShare']:.3g} of its tolerance; recording + tolerance analysis "
          f"{t_rec:.1f} s, replay {dt:.1f} s")
    for (o, n), tol in zip(outs, vec.tolerances):
        if tol is not None:
            print(f"  {o:<15} TOL_ABS {tol.abs[0]:.3g} (cycles 0-{TOL_WINDOW - 1}) .. "
                  f"{tol.abs[-1]:.3g} (the last window), declared range "
                  f"{n.type.real_hi - n.type.real_lo:g}")
    if scl:
        t0 = time.perf_counter()
        found = check_files(files)
        assert found == [], [str(v) for v in found]
        print(f"  conformance of {sorted(files)}: 0 violations ({time.perf_counter() - t0:.1f} s)")


# -- the bound is not vacuous -----------------------------------------------------------------
def _scaled_operation(prog, out_name, where=None):
    """The product by a constant (not 0 or +-1) nearest to the output, by breadth-first
    search over its dependency cone (``where``: (block, constant) it must be in and have)."""
    node = next(n for o, n, _ in prog.outputs if o == out_name)
    seen, frontier = {node.id}, [node]
    while frontier:
        nxt = []
        for n in frontier:
            consts = [float(a.attrs.get("real", 0.0)) for a in n.args if a.op is Op.CONST]
            if n.op is Op.MUL and any(r32(c) not in (0.0, 1.0, -1.0) for c in consts) and (
                    where is None or (n.block is not None and n.block.name == where[0]
                                      and any(abs(c - where[1]) < 1e-9 for c in consts))):
                return n
            for a in n.args:
                if a.id not in seen:
                    seen.add(a.id)
                    nxt.append(a)
        frontier = nxt
    raise AssertionError(f"no product by a constant on {out_name}'s cone")


def _perturb(text, prog, node, ulps):
    """The text with the constant of ``node``'s statement moved by ``ulps`` float32 ULPs
    (away from zero), and that statement before and after."""
    em = IrEmitter(prog, mode="real32")
    c = next(a for a in node.args if a.op is Op.CONST)
    f = np.float32(r32(float(c.attrs["real"])))
    lit = real_literal(float(f))
    new = real_literal(float((f.view(np.int32) + np.int32(ulps)).view(np.float32)))
    pat = re.compile(rf"^(\s*{re.escape(em.names[node.id])} := .*?)(?<![\w.])"
                     rf"{re.escape(lit)}(?![\w.])(.*;)", re.M)
    found = list(pat.finditer(text))
    assert len(found) == 1, (em.names[node.id], lit, len(found))
    m = found[0]
    line = m.group(1) + new + m.group(2)
    return text[:m.start()] + line + text[m.end():], m.group(0).strip(), line.strip()


#: (controller, ULPs that must pass, ULPs that must fail). Measured on 400 cycles
#: (docs/codegen.md): pid's bench fails from 256 ULPs (1.5e-5 relative) of the 0.025 in
#: TAU_L's cone (4 ULPs use 1.7 % of the tolerance), ftc's from about 4,000 ULPs (2.4e-4)
#: of the factor 5.0 (4 ULPs use 0.7 %): ftc's torques move by up to 1.3 N m within 400
#: cycles when every operation rounds the other way at random, so its bound is wider.
#: ftc's product is named, B_a^-1's 5.0 in its SlidingModeLaw (the one the search found
#: until the torque low-pass of f155d1b: since then the nearest product is the low-pass
#: increment x 0.25, whose 16,384 ULPs reach 0.47 of the tolerance only).
PERTURBATIONS = [("pid", 4, 1024, None), ("ftc", 4, 16384, ("SlidingModeLaw", 5.0))]


@pytest.mark.parametrize("name,small,large,where", PERTURBATIONS)
def test_tolerance_is_not_vacuous(name, small, large, where):
    prog, vec, _ = _recording(name, PERTURB_CYCLES)
    text = emit_iec(prog, vectors=vec)
    node = _scaled_operation(prog, "TAU_L", where)
    near, before, after = _perturb(text, prog, node, small)
    got = _replay(near, name, PERTURB_CYCLES)
    print(f"\n{name}: {before} -> {after}: {got}")
    assert got["Mismatches"] == 0, got
    assert got["MaxDeviation"] > 0.0  # the perturbation did reach the outputs
    far, before, after = _perturb(text, prog, node, large)
    got = _replay(far, name, PERTURB_CYCLES)
    print(f"{name}: {before} -> {after}: {got}")
    assert got["Mismatches"] > 0, got
    assert got["MaxDeviationShare"] > 1.0


# -- DINT and BOOL stay bit for bit -----------------------------------------------------------
def test_fixed_point_bench_is_bit_for_bit():
    from firmware_model.programs.registry import build_program
    from hil.sim.vectors import e3_input_rows

    prog = build_program("pid")
    vec = record_vectors(prog, e3_input_rows("pid", 5))
    assert vec.tolerances is None
    text = emit_iec(prog, vectors=vec)
    assert "TOL_" not in text and "MaxDeviation" not in text
    assert text.count(" <> ") == len(prog.outputs) + 1  # every output and OVERFLOW


def test_real_bench_compares_bool_outputs_bit_for_bit():
    from test_codegen_programs import all_ops_program

    prog = all_ops_program()
    rnd = random.Random(3)
    rows = [[rnd.randint(0, 1) if n.is_bool else rnd.randint(n.type.lo, n.type.hi)
             for n in prog.inputs] for _ in range(20)]
    vec = record_vectors(prog, rows, "real32")
    _, outs = IrEmitter(prog, mode="real32").io()  # the emitted names (NE is a function)
    bools = [o for o, t in outs if t == "BOOL"]
    reals = [o for o, t in outs if t != "BOOL"]
    assert bools and reals
    text = emit_iec(prog, mode="real32", vectors=vec)
    for o in bools + ["OVERFLOW"]:
        assert f"IF Ctrl.{o} <> EXP_{o}[CyclesRun] THEN" in text, o
        assert f"TOL_ABS_{o}" not in text
    for o in reals:
        assert f"TOL_ABS_{o} : ARRAY[0..0] OF REAL" in text and f"TOL_REL_{o} : REAL" in text
    got = _replay(text, prog.name, len(rows), IrEmitter(prog, mode="real32").pnames["(tb)"])
    assert got["Mismatches"] == 0 and got["Done"] is True


def test_a_wrong_expectation_is_a_mismatch():
    prog, vec, _ = _recording("pid", PERTURB_CYCLES)
    text = emit_iec(prog, vectors=vec)
    tol = vec.tolerances[0]
    exp = vec.outputs[7][0]
    # the first cycle's TAU_L expectation moved to just beyond its tolerance
    wrong = float(np.float32(exp + 1.5 * tol.bound(exp) + abs(exp) * 2**-20))
    m = re.search(r"EXP_TAU_L : ARRAY\[0\.\.\d+\] OF REAL := \[", text)
    head, rest = text[:m.end()], text[m.end():]
    items = rest.split(",", 8)
    assert float(items[7]) == float(np.float32(exp))
    items[7] = " " + real_literal(wrong)
    got = _replay(head + ",".join(items), "pid", PERTURB_CYCLES)
    assert got["Mismatches"] == 1 and got["FirstMismatch"] == 7, got
    assert got["MaxDeviationOutput"] == 1 and got["MaxDeviationCycle"] == 7
    assert got["MaxDeviationShare"] > 1.0


# -- the pieces ---------------------------------------------------------------------------------
def test_tolerance_rule():
    t = Tolerance((1e-3, 2e-3), 1e-5, "derived", (1.25e-4, 2.5e-4))
    assert not t.exceeded(100.0 + 1e-3 + 1e-3 * 0.99, 100.0)
    assert t.exceeded(100.0 + 1e-3 + 1e-3 * 1.01, 100.0)
    assert t.exceeded(100.0 + 1e-3 + 1e-3 * 1.01, 100.0, TOL_WINDOW - 1)
    assert not t.exceeded(100.0 + 1e-3 + 1e-3 * 1.01, 100.0, TOL_WINDOW)  # the next window
    assert t.abs_at(10**6) == 2e-3  # the last window covers any later cycle
    assert t.exceeded(float("nan"), 1.0)  # NOT (dev <= bound): a NaN is a mismatch


def test_default_tolerance_is_plc_coders():
    prog = _real_program("pid")
    from hil.sim.vectors import e3_input_rows

    vec = record_vectors(prog, e3_input_rows("pid", 3), "real32", tolerance="default")
    for (_, n, _), tol in zip(prog.outputs, vec.tolerances):
        assert tol.source == "default" and tol.rel == DEFAULT_REL
        assert tol.abs == (pytest.approx(DEFAULT_RANGE * (n.type.real_hi - n.type.real_lo)),)
    with pytest.raises(ValueError, match="unknown tolerance method 'tight'"):
        record_vectors(prog, e3_input_rows("pid", 3), "real32", tolerance="tight")


def test_random_rounding_returns_a_float32_neighbour():
    rr = _random_rounding(random.Random(5))
    rnd = random.Random(6)
    ups = 0
    for _ in range(4000):
        x = rnd.uniform(-1e3, 1e3) * 2.0 ** rnd.randint(-30, 30)
        y = rr(x)
        lo = np.nextafter(np.float32(x), np.float32(-np.inf))
        hi = np.nextafter(np.float32(x), np.float32(np.inf))
        near = np.float32(x)
        assert y in (float(near), float(lo), float(hi))
        assert float(np.float32(y)) == y
        assert abs(y - x) < abs(float(hi) - float(lo))  # one of the two around x
        ups += y > x
    assert 1700 < ups < 2300  # up or down about half the time
    assert rr(0.75) == 0.75 and rr(-3.0) == -3.0  # an exact value stays


def test_tolerances_are_deterministic():
    a = _recording("pid", PERTURB_CYCLES)[1]
    from hil.sim.vectors import e3_input_rows

    b = record_vectors(_real_program("pid"), e3_input_rows("pid", PERTURB_CYCLES), "real32",
                       seed=0)
    assert a.tolerances == b.tolerances


# -- other faithful evaluations stay inside the tolerance -------------------------------------
def _evaluation(prog, vec, r32):
    """The outputs of every recorded cycle with the executor's float32 rounding replaced."""
    from firmware_model.fixed.executor import compile_program

    exe = compile_program(prog, "real32")
    exe._step.__globals__["_r32"] = r32
    exe.reset()
    return [list(exe.step(row)) for row in vec.inputs]


def _worst_share(vec, got):
    worst = 0.0
    for t, (row, exp_row) in enumerate(zip(got, vec.outputs)):
        for tol, out, exp in zip(vec.tolerances, row, exp_row):
            if tol is None:
                assert out == exp, (t, out, exp)  # BOOL: bit for bit
            elif tol.exceeded(out, exp, t):
                return math.inf
            else:
                b = tol.bound(exp, t)
                worst = max(worst, abs(out - exp) / b if b > 0 else 0.0)
    return worst


@pytest.mark.parametrize("name", ["pid", "smc", "ftc"])
def test_other_faithful_evaluations_pass(name):
    """Runs the tolerance was not derived from: random rounding with other seeds, and a
    compiler that keeps every REAL temporary in double precision (x87-like). Measured on
    400 and 2,000 cycles, the worst of them uses 23 % (ftc) of its tolerance. The graded
    anti-windup hold is what keeps ftc inside it (docs/codegen.md): with the all-or-nothing
    hold, random rounding flipped the hold on E3's weak motor at cycle 193 and tau_L went
    0.14 N m off, beyond its 0.157 N m tolerance; graded, the worst share is 0.18."""
    prog, vec, _ = _recording(name, CYCLES)
    shares = {"float64 temporaries": _worst_share(vec, _evaluation(prog, vec, float))}
    for seed in (101, 202):
        got = _evaluation(prog, vec, _random_rounding(random.Random(10**6 + seed)))
        shares[f"random rounding, seed {10**6 + seed}"] = _worst_share(vec, got)
    print(f"\n{name}: share of the tolerance used: "
          + ", ".join(f"{k} {v:.3g}" for k, v in shares.items()))
    assert all(v <= 0.5 for v in shares.values()), shares
