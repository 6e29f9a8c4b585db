"""The sliced gain schedule (firmware_model.gain_schedule): one layout for the float reference
and the PLC program, every entry refreshed once per n scans, and the program in step with the
reference."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_model.controllers import make_controller
from firmware_model.gain_schedule import (
    SlicedGainSchedule,
    entry_peak,
    schedule_slices,
    scheduled_entries,
)
from firmware_model.gains import load_gains
from firmware_model.programs.registry import make_fixed_controller
from hil.sim.runner import run
from hil.sim.scenarios import get_scenario


@pytest.fixture(scope="module")
def gs():
    return load_gains()


@pytest.mark.parametrize("n", [1, 2, 5, 7])
def test_every_scheduled_entry_is_in_exactly_one_slice(gs, n):
    positions = schedule_slices(gs, n)
    flat = [e for pos in positions for e in pos]
    assert sorted(flat) == sorted(scheduled_entries(gs))
    assert len(flat) == len(set(flat)) == 55
    assert all(1 <= len(pos) <= n for pos in positions)
    # sorted by peak: a position's entries share one table format
    peaks = [entry_peak(gs, e) for e in flat]
    assert peaks == sorted(peaks, reverse=True)


def test_one_slice_is_the_plain_interpolation(gs):
    sched = SlicedGainSchedule(gs, 1)
    for vx, w in [(0.3, -0.2), (1.7, 0.9), (-2.5, 0.0)]:
        got, want = sched(vx, w), gs.interpolate(vx, w)
        for name in ("L_x", "L_d", "L_w"):
            np.testing.assert_array_equal(got[name], want[name])


def test_slice_k_is_refreshed_on_the_kth_call_and_the_rest_hold(gs):
    n = 5
    sched = SlicedGainSchedule(gs, n)
    rest = gs.interpolate(0.0, 0.0)
    for name in ("L_x", "L_d", "L_w"):
        np.testing.assert_array_equal(sched.current[name], rest[name])
    positions = schedule_slices(gs, n)
    points = [(1.0, 0.2), (1.2, -0.4), (-0.7, 0.5), (0.4, 0.1), (1.9, -0.9), (0.8, 0.3)]
    for k, (vx, w) in enumerate(points):
        before = {t: sched.current[t].copy() for t in ("L_x", "L_d", "L_w")}
        assert sched.slot == k % n
        out = sched(vx, w)
        fresh = gs.interpolate(vx, w)
        for pos in positions:
            for j, (t, r, c) in enumerate(pos):
                want = fresh[t][r, c] if j == k % n else before[t][r, c]
                assert out[t][r, c] == want
    sched.reset()
    assert sched.slot == 0
    np.testing.assert_array_equal(sched.current["L_x"], rest["L_x"])


def test_the_program_refreshes_the_same_slices_as_the_reference():
    """E1 for 20 s with the program in ideal mode (float64, exact constants): a reference
    ``SlicedGainSchedule`` in the multi-rate slot of the GainSchedule block
    (``RatedGainSchedule``, every 4th scan) fed the program's own (v_x, omega) estimate at the
    start of each scan the observer runs ends on the same slot with the same held gains (to
    rounding)."""
    from firmware_model.gain_schedule import RatedGainSchedule
    from firmware_model.reference.ftc import RATES

    ctrl = make_fixed_controller("ftc", mode="ideal")
    exe = ctrl.exe
    inner = SlicedGainSchedule(load_gains(), 5)
    sched = RatedGainSchedule(inner, *RATES["GainSchedule"])
    step = exe.step
    scans = [0]

    def traced(inputs):
        sched.tick = scans[0]
        scans[0] += 1
        if exe.state_real("started"):
            sched(exe.state_real("x_hat_3"), exe.state_real("x_hat_5"))
        return step(inputs)

    exe.step = traced
    run(get_scenario("E1"), ctrl, seed=0, duration=20.0)
    assert inner.k > 1900 // RATES["GainSchedule"][0]
    assert exe.state_real("sched_slot") == inner.slot
    gs = inner.gainset
    for t, r, c in scheduled_entries(gs):
        peak = entry_peak(gs, (t, r, c))
        got = exe.state_real(f"g_{t.replace('_', '')}_{r}_{c}")
        assert got == pytest.approx(inner.current[t][r, c], abs=1e-12 + 1e-9 * peak)
    # and the float controller runs the same schedule
    f = make_controller("ftc")
    assert isinstance(f.obs.gain, RatedGainSchedule) and f.obs.gain.inner.n == 5
    assert (f.obs.gain.period, f.obs.gain.phase) == RATES["GainSchedule"]


@pytest.mark.parametrize("slices", [1, 5])
def test_the_block_interpolates_like_the_gain_file(gs, slices):
    """The GainSchedule block alone (ideal mode): with one slice it is ``GainSet.interpolate``
    on every scan; with five, after five scans at one operating point every entry is (to the
    tables' quantisation, below 1e-8: the ideal mode reads the tables as stored)."""
    from firmware_model.fixed.dsl import ProgramBuilder
    from firmware_model.fixed.executor import compile_program
    from firmware_model.fixed.targets import S7_1200
    from firmware_model.programs.observers import gain_schedule_block

    p = ProgramBuilder("sched", target=S7_1200)
    vx = p.input("VX", -5.0, 5.0, frac=24)
    w = p.input("W", -5.0, 5.0, frac=24)
    g = gain_schedule_block(p, gs, vx, w, slices)
    entries = scheduled_entries(gs)
    for t, r, c in entries:
        p.output(f"{t}_{r}_{c}", g[t][r][c])
    prog = p.finish()
    exe = compile_program(prog, "ideal")
    for v, om in [(0.8, 0.3), (-1.3, -0.7), (2.6, 1.4)]:
        raw = [round(v * 2**24), round(om * 2**24)]
        for _ in range(slices):
            exe.step(raw)
        want = gs.interpolate(raw[0] * 2.0**-24, raw[1] * 2.0**-24)
        for k, (t, r, c) in enumerate(entries):
            assert exe.output_real(k) == pytest.approx(want[t][r, c], abs=1e-8), (t, r, c)
