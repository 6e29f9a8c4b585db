"""The multi-rate program (issue 20; ``ir`` module docstring, "Rates"; docs/firmware.md, "The
multi-rate program"): rated blocks run in phase slots of one task, bit for bit alike in the
executor, the C and numpy back ends and the generated ST; the budget is the worst scan; the
float reference ``ftc`` has the same rate structure as the PLC program."""

from __future__ import annotations

import random
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from support.program_tee import torque_gap  # noqa: E402,I001
from test_codegen_interpreter import _Pair, _rows  # noqa: E402,I001

from firmware_model.fixed.backends.numpy import BatchedProgram, NumpyProgram  # noqa: E402
from firmware_model.fixed.cost import program_cost  # noqa: E402
from firmware_model.fixed.dsl import ProgramBuilder, select  # noqa: E402
from firmware_model.fixed.executor import compile_program  # noqa: E402
from firmware_model.fixed.ir import FixedPointError  # noqa: E402
from firmware_model.fixed.targets import S7_1200  # noqa: E402


def rated_program(enable_input: bool = True):
    """A fast accumulator, a slow filter every 4 scans (slot 1) that the top level and a
    second slow block (every 5 scans, slot 3, inside an enabled section) read, a scan
    counter in a slow block (its own state), and a held value with a declared start."""
    p = ProgramBuilder("mr", S7_1200)
    x = p.input("X", -10.0, 10.0, frac=16)
    en = p.bool_input("EN") if enable_input else None
    with p.block("Fast"):
        s = p.state("acc", -100.0, 100.0)
        y = (s * p.const(0.9) + x).clamp(-100.0, 100.0)
        s.next(y)
    with p.block("Slow", period=4, phase=1) as slow:
        t = p.state("slow_acc", -100.0, 100.0)
        z = (t * p.const(0.5) + y * p.const(0.25)).clamp(-100.0, 100.0)
        t.next(z)
        w = p.initial_hold(z + p.const(1.5), 1.5)
        n = p.state("runs", 0.0, 1000.0, frac=0)
        n_next = (n + p.const(1.0, frac=0)).clamp(0.0, 1000.0, frac=0)
        n.next(n_next)
    with p.enabled(en if en is not None else x > p.const(-20.0)):
        with p.block("Slow2", period=5, phase=3):
            u = p.state("u", -100.0, 100.0)
            v = (u * p.const(0.5) + w * p.const(0.25)).clamp(-100.0, 100.0)
            u.next(v)
    q = select(p.ran(slow), z, p.const(0.0))
    p.output("OUT", w + y)
    p.output("OUT2", v)
    p.output("OUT3", q)
    p.output("RUNS", n_next)
    return p.finish()


@pytest.fixture(scope="module")
def prog():
    return rated_program()


def test_rates_are_in_the_ir_and_its_text(prog):
    slow = {b.name: b for b in prog.blocks}
    assert (slow["Slow"].period, slow["Slow"].phase) == (4, 1)
    assert (slow["Slow2"].period, slow["Slow2"].phase) == (5, 3)
    assert not slow["Fast"].rated and slow["Fast"].run is None
    assert prog.hyperperiod == 20
    text = prog.text()
    assert "block Slow period=4 phase=1 run=%" in text
    assert "state slot_40ms [q=0 lo=0 hi=3 init=0] in program" in text
    assert "state slot_50ms [q=0 lo=0 hi=4 init=0] in program" in text
    # the slow block's values read outside it are its holds; w starts at 1.5 (declared)
    held = {h.node.name or h.node.id: h for h in prog.holds}
    w = next(h for h in prog.holds if h.init == round(1.5 * 2**h.node.type.frac))
    assert w.node.block.name == "Slow"
    assert all(h.index >= len(prog.states) for h in held.values())
    assert prog.storage_size == len(prog.states) + len(prog.holds)


def test_block_rate_errors_name_the_block():
    p = ProgramBuilder("bad", S7_1200)
    with pytest.raises(FixedPointError, match=r"^block 'B': period must be an integer >= 1"):
        with p.block("B", period=0):
            pass
    with pytest.raises(FixedPointError, match=r"^block 'C': phase must be an integer in "
                                              r"\[0, 3\], got 4"):
        with p.block("C", period=4, phase=4):
            pass
    with p.block("D"):
        pass
    with pytest.raises(FixedPointError, match=r"^block 'D' runs on every scan"):
        p.ran(p.prog.blocks[-1])


def test_slow_blocks_run_in_their_slots_and_hold_between(prog):
    exe = compile_program(prog)
    rnd = random.Random(5)
    names = [n for n, _, _ in prog.outputs]
    runs = 0
    for k in range(41):
        out = dict(zip(names, exe.step([rnd.randint(1, 655360), 1])))
        ran = k % 4 == 1
        runs += ran
        # RUNS is a value of the slow block: the count of its runs, held in between
        assert out["RUNS"] == runs, k
        # OUT3 = z on the scans the block runs (z > 0 here), 0 on the others
        assert (out["OUT3"] > 0) == ran, k
    # before the slow block first runs (scan 0) its held w is the declared 1.5
    exe.reset()
    o = dict(zip(names, exe.step([0, 1])))
    w_frac = next(h for h in prog.holds if h.init).node.type.frac
    assert o["RUNS"] == 0 and o["OUT"] >= round(1.5 * 2**w_frac) // 2


def test_an_enabled_rated_block_runs_only_while_enabled(prog):
    exe = compile_program(prog)
    st = next(s for s in prog.states if s.name == "u")
    # EN is FALSE on scan 3 (Slow2's slot): u keeps its value; TRUE on scan 8: it moves
    for k in range(10):
        before = exe.S[st.index]
        exe.step([655360, 0 if k == 3 else 1])
        if k == 3:
            assert exe.S[st.index] == before == 0
        if k == 8:
            assert exe.S[st.index] != before


def test_backends_agree_bit_for_bit_over_several_frames(prog):
    """Python, C and numpy, 5 hyperperiods (100 scans) of random rows, every output and every
    state and hold after every scan."""
    from firmware_model.fixed.c_backend import CBackendUnavailable, compile_c

    exe = compile_program(prog)
    num = NumpyProgram(prog)
    try:
        cpr = compile_c(prog)
    except CBackendUnavailable as e:  # pragma: no cover - CI has a compiler
        pytest.skip(str(e))
    rnd = random.Random(11)
    for row in _rows(prog, rnd, 100):
        a = list(exe.step(row))
        b = [int(v) for v in num.step(row)]
        c = list(cpr.step(row))
        assert a == b == c, row
        size = prog.storage_size
        assert list(exe.S[:size]) == [int(v) for v in list(num.S)[:size]] == \
            list(cpr.S[:size])
        assert [bool(f) for f in exe.F] == [bool(f) for f in num.F] == \
            [bool(f) for f in cpr.F[:len(exe.F)]]


def test_a_batch_runs_each_instance_in_its_own_slot(prog):
    """The numpy batch: instances whose rated blocks run on different scans (an enable that
    differs, a slot counter that is ahead) compute what each would compute alone."""
    B = 3
    batch = BatchedProgram(prog, B)
    exes = [compile_program(prog) for _ in range(B)]
    slot = next(s for s in prog.states if s.name == "slot_40ms")
    batch.S[slot.index][1] = 2            # instance 1 two scans ahead
    exes[1].S[slot.index] = 2
    rnd = random.Random(7)
    for k in range(60):
        rows = [[rnd.randint(-655360, 655360), (k + b) % 3 != 0] for b in range(B)]
        out = batch.step([[r[0] for r in rows], [int(r[1]) for r in rows]])
        for b in range(B):
            want = exes[b].step([rows[b][0], int(rows[b][1])])
            assert [int(o[b]) for o in out] == list(want), (k, b)
            assert [bool(f) for f in batch.F[:, b]] == [bool(f) for f in exes[b].F]
            assert [int(batch.S[i][b]) for i in range(prog.storage_size)] == \
                [int(v) for v in exes[b].S[:prog.storage_size]]


def test_generated_st_shows_the_slots_and_replays_bit_for_bit(prog):
    from codegen.dialects import emit_iec, emit_scl

    iec = emit_iec(prog, version="t")
    assert "IF slot_40ms_is_1 THEN" in iec
    assert "(* slot 1 of 4: runs every 40 ms, at 10 ms into the frame" in iec
    assert "IF run_Slow2 THEN" in iec
    scl = "\n".join(str(v) for v in emit_scl(prog, version="t").values())
    assert "IF #slot_40ms_is_1 THEN" in scl
    pair = _Pair(prog)
    for row in _rows(prog, random.Random(3), 120):   # 6 hyperperiods
        pair.check(row)
    from codegen.conformance import check

    assert check(iec, "iec") == []
    for name, text in emit_scl(prog, version="t").items():
        assert check(text, "scl") == [], name


def test_budget_is_the_worst_scan(prog):
    cost = program_cost(prog, S7_1200)
    ticks = [cost.tick_us(t) for t in range(prog.hyperperiod)]
    assert cost.total_us == max(ticks)
    # scan 13 runs both slow blocks (13 mod 4 = 1, 13 mod 5 = 3): every block once
    assert cost.all_blocks_us == pytest.approx(ticks[13])
    assert min(ticks) < cost.total_us
    j = cost.to_json()
    assert j["hyperperiod_scans"] == 20 and len(j["slots"]) == 20
    assert j["worst_tick"]["time_us"] == pytest.approx(max(ticks), abs=1e-3)
    assert j["share_of_period"] == pytest.approx(max(ticks) / 10000.0, abs=1e-5)
    # scan 1 runs Slow, scan 3 Slow2, scan 13 both
    assert j["slots"][1]["rated_blocks"] == ["Slow"]
    assert j["slots"][3]["rated_blocks"] == ["Slow2"]
    assert j["slots"][13]["rated_blocks"] == ["Slow", "Slow2"]
    assert j["worst_tick"]["tick"] == 13
    per = {b["name"]: b for b in j["blocks"]}
    assert (per["Slow"]["period_ms"], per["Slow"]["phase"]) == (40.0, 1)


# -- the ftc program and its float reference -------------------------------------------------
def test_ftc_blocks_carry_the_reference_rates():
    from firmware_model.programs.registry import build_program
    from firmware_model.reference.ftc import RATES

    prog = build_program("ftc")
    got = {b.name: (b.period, b.phase) for b in prog.blocks if b.rated}
    assert got == RATES
    cost = program_cost(prog, S7_1200).to_json()
    assert cost["share_of_period"] <= 0.50          # issue 20: the worst 10 ms scan
    assert cost["memory_bytes"] <= 64 * 1024
    assert cost["meets_target"] is True
    assert program_cost(prog, S7_1200, 5.0).share == pytest.approx(2 * cost["share_of_period"],
                                                                   abs=1e-4)


def test_the_float_reference_and_the_program_run_the_same_schedule():
    """Block for block, slot for slot: the ideal-mode program (float64, exact constants) fed
    the float controller's own inputs computes its torques to within its approximations
    (polynomials to 2e-7; measured 0.094 N m over 6 s of E1, where the single-rate program
    and reference of main differed by 0.19 N m); the single-rate program against the same
    multi-rate reference is 48 N m off (so the check can fail)."""
    same, _ = torque_gap(rated_program=True)
    other, _ = torque_gap(rated_program=False)
    assert same < 0.5, same
    assert other > 10.0, (same, other)
