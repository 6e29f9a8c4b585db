"""The ftc controller as a fixed-point program (issue 4): structure, closed loop against the
float reference in each executor mode, the S7-1200 budget and the input stage."""

from __future__ import annotations

import json
import math

import pytest

from firmware_model.controllers import make_controller
from firmware_model.fixed.cost import program_cost
from firmware_model.fixed.dsl import ProgramBuilder
from firmware_model.fixed.ir import TableFormatError
from firmware_model.fixed.targets import LINT_TARGET, S7_1200, S7_1200_REAL
from firmware_model.interface import Measurement, Reference
from firmware_model.programs.registry import build_program, make_fixed_controller
from hil.cli import main
from hil.sim.runner import run
from hil.sim.scenarios import get_scenario

BLOCKS = ["InputLatch", "FaultIsolation", "GainSchedule", "TurningMoment",
          "ObserverHierarchy", "EfficiencyObserver", "RefDifferentiator", "RefHeading",
          "KinematicLaw", "CommandDifferentiator", "ControlledStop", "SlidingModeLaw",
          "Arming"]


@pytest.fixture(scope="module")
def prog():
    return build_program("ftc")


def test_blocks_mirror_the_reference_in_scan_order(prog):
    assert [b.name for b in prog.blocks] == BLOCKS
    for b in prog.blocks:
        assert b.source and b.equations, b.name
    assert prog.gains_hash and len(prog.gains_hash) == 16


def test_program_text_is_deterministic(prog):
    assert build_program("ftc").text() == prog.text()


def test_inputs_and_outputs_are_the_process_image(prog):
    names = [n.attrs["name"] for n in prog.inputs]
    assert names[:7] == ["GNSS_X", "GNSS_Y", "GNSS_THETA", "ENC_L", "ENC_R", "REF_X", "REF_Y"]
    assert names[7:] == ["VALID_X", "VALID_Y", "VALID_THETA", "VALID_L", "VALID_R"]
    outs = [name for name, _, _ in prog.outputs]
    assert outs[:3] == ["TAU_L", "TAU_R", "STATUS"]


def _closed_loop(name_or_ctrl, scenario="E1", duration=20.0, seed=0):
    ctrl = make_controller(name_or_ctrl) if isinstance(name_or_ctrl, str) else name_or_ctrl
    res = run(get_scenario(scenario), ctrl, seed=seed, duration=duration)
    return res.metrics, ctrl


@pytest.fixture(scope="module")
def float_e1():
    return _closed_loop("ftc")[0]


@pytest.mark.parametrize("mode", ["ideal", "real32"])
def test_ideal_and_real_modes_track_the_float_reference(mode, float_e1):
    """The program is the reference controller: evaluated in float64 (exact constants) or in
    IEEE single precision it gives the same closed loop within 5 mm, and no saturation site
    fires."""
    m, ctrl = _closed_loop(make_fixed_controller("ftc", mode=mode))
    assert abs(m["max_pos_err_ss_m"] - float_e1["max_pos_err_ss_m"]) < 0.005
    assert abs(m["rms_pos_err_ss_m"] - float_e1["rms_pos_err_ss_m"]) < 0.005
    assert ctrl.saturations() == []


def test_lint_target_fixed_point_is_close(float_e1):
    """With 64-bit products (LINT targets) the integer program stays within 2 mm (1.5 cm
    before the reference differentiators' prediction error had a declared range)."""
    m, ctrl = _closed_loop(make_fixed_controller("ftc", mode="fixed", target=LINT_TARGET))
    assert abs(m["max_pos_err_ss_m"] - float_e1["max_pos_err_ss_m"]) < 0.002
    assert abs(m["rms_pos_err_ss_m"] - float_e1["rms_pos_err_ss_m"]) < 0.002


def test_s7_1200_fixed_point_is_within_3_mm_of_the_float_controller_on_e1():
    """The DINT program over the whole of E1 (seed 0, steady window 30-120 s): max within 2 mm
    and RMS within 0.5 mm of the float ftc (measured: +0.9 and +0.2 mm; before `REF_JUMP`
    and `HEADING_JUMP` gave the reference differentiators' root a declared range: +11 and
    +7 mm, docs/firmware.md), and no saturation site fires."""
    m_f = run(get_scenario("E1"), make_controller("ftc"), seed=0).metrics
    ctrl = make_controller("ftc-fixed")
    m = run(get_scenario("E1"), ctrl, seed=0).metrics
    assert abs(m["max_pos_err_ss_m"] - m_f["max_pos_err_ss_m"]) < 0.002
    assert abs(m["rms_pos_err_ss_m"] - m_f["rms_pos_err_ss_m"]) < 0.0005
    assert ctrl.saturations() == []


def test_s7_1200_fixed_point_tracks_like_the_float_controller_on_e3():
    """The S7-1200 DINT program on E3 (seed 0, full length): RMS position error within 3 mm of
    the float ftc, the max below the E3 target 0.15 m, eta_hat at the motors' efficiency
    (right motor at 60 %), and no saturation site fires. (The max of one noisy run moves by a
    centimetre for perturbations of 1e-7, so it is compared against the target, not against
    the float run: docs/firmware.md gives seeds 0-4 of E2 and E3.)"""
    res_f = run(get_scenario("E3"), make_controller("ftc"), seed=0)
    ctrl = make_controller("ftc-fixed")
    res = run(get_scenario("E3"), ctrl, seed=0)
    m_f, m = res_f.metrics, res.metrics
    assert abs(m["rms_pos_err_ss_m"] - m_f["rms_pos_err_ss_m"]) < 0.003
    assert m["max_pos_err_ss_m"] < 0.15
    est = res.trace.estimates
    assert abs(est["eta_hat_0"][-1] - 1.0) < 0.03
    assert abs(est["eta_hat_1"][-1] - 0.6) < 0.03
    assert ctrl.saturations() == []


def test_torque_does_not_chatter_on_e1():
    """docs/ftc.md §5: omega_r is low-passed, so the reference point's quantisation (Q20 in the
    process image) and the 15-bit atan2 no longer reach the torque differentiated three times.
    Scan-to-scan standard deviation of the torque over 10-30 s of E1 (measured: 26 N m
    without the filter)."""
    import numpy as np

    res = run(get_scenario("E1"), make_controller("ftc-fixed"), seed=0, duration=30.0)
    w = res.trace.t >= 10.0
    assert float(np.std(np.diff(res.trace.tau_cmd[w], axis=0))) < 6.0


def test_budget_json_and_exit_status(capsys):
    rc = main(["budget", "--target", "s7-1200", "--json"])
    out = json.loads(capsys.readouterr().out)
    for key in ("target", "period_ms", "total_us", "share_of_period", "state_bytes",
                "const_bytes", "blocks"):
        assert key in out
    assert [b["name"] for b in out["blocks"]][1:] == BLOCKS
    assert out["state_bytes"] + out["const_bytes"] <= 64 * 1024
    # the scan-time budget is not met yet (issue 4 open): the command says so by its status
    assert rc == (0 if out["share_of_period"] <= 0.5 else 1)


def test_budget_rejects_unknown_target(capsys):
    assert main(["budget", "--target", "s7-300"]) == 2
    assert "unknown target 's7-300'" in capsys.readouterr().err


def test_real_profile_is_cheaper_than_fixed_on_the_s7_1200(prog):
    fixed = program_cost(prog, S7_1200)
    real = program_cost(prog, S7_1200_REAL)
    assert real.total_us < fixed.total_us
    assert program_cost(prog, S7_1200, 5.0).share == pytest.approx(2 * fixed.share)


def test_gain_table_outside_its_format_is_refused():
    p = ProgramBuilder("t", S7_1200)
    with pytest.raises(TableFormatError, match=r"^table 'L_x_0_0': entry 3 = 7\.5 is outside"):
        p.table("L_x_0_0", [0.1, 0.2, 0.3, 7.5], lo=-2.0, hi=2.0)
    with pytest.raises(TableFormatError,
                       match=r"^table 'big': entry 1 = 1000000000000\.0 does not fit Q0"):
        p.table("big", [0.0, 1e12], frac=0, lo=-1e13, hi=1e13)


def test_nan_and_out_of_range_inputs_never_reach_the_program():
    ctrl = make_controller("ftc-fixed")
    ref = Reference(10.0, 0.0)
    good = Measurement(10.0, 0.0, math.pi / 2, 0, 0)
    for _ in range(5):
        ctrl.step(good, ref)
    bad = Measurement(math.nan, 1e9, math.inf, 0, 0)
    for _ in range(5):
        tau = ctrl.step(bad, ref)
        assert all(math.isfinite(t) and abs(t) <= 40.0 for t in tau)
    assert ctrl.stage.rejected == 10   # x and theta, five scans
    assert ctrl.stage.clamped == 5     # y beyond +-1000 m, clamped (and not valid: y stays)


def _differentiator_program(jump):
    from firmware_model.fixed.executor import compile_program
    from firmware_model.programs.differentiator import DifferentiatorGains, differentiator_channel

    p = ProgramBuilder("diff", target=S7_1200)
    f = p.input("F", -1000.0, 1000.0, frac=20)
    first = p.bool_input("FIRST")
    with p.block("D"):
        f_hat, df = differentiator_channel(p, "ch", f, first, DifferentiatorGains(0.01),
                                           -1000.0, 1000.0, 5.0, jump=jump)
    p.output("F_HAT", f_hat)
    p.output("DF", df)
    prog = p.finish()
    return prog, compile_program(prog, "fixed")


def _ramp_error(exe, f0=10.0, rate=0.7, n=300):
    """Worst |df - rate| over the second half of a ramp, accelerating smoothly to ``rate``."""
    q = 2**20
    exe.reset()
    worst = 0.0
    f = f0
    for k in range(n):
        t = k * 0.01
        f = f0 + rate * (t - 0.5 * (1.0 - math.exp(-2.0 * t)))
        exe.step([round(f * q), int(k == 0)])
        if k > n // 2:
            worst = max(worst, abs(exe.output_real(1) - rate * (1.0 - math.exp(-2.0 * t))))
    return worst, f


def test_differentiator_jump_is_a_declared_range_and_a_saturation_site():
    """With ``jump`` the root's formats come from [0, jump]: a smooth ramp is followed with no
    saturation and its derivative within 3e-4 m/s (measured 2.7e-4; without the declared range
    6.2e-3); a 5 m step in one scan latches the site, and the estimate still reaches the
    sample."""
    prog, exe = _differentiator_program(1.0)
    prog0, exe0 = _differentiator_program(None)
    assert len(prog.sites) == len(prog0.sites) + 1
    err, f_last = _ramp_error(exe)
    err0, _ = _ramp_error(exe0)
    assert not any(exe.F)
    assert err < 3e-4 and err0 > 10 * err, (err, err0)
    q = 2**20
    for _ in range(200):
        out = exe.step([round((f_last + 5.0) * q), 0])
    assert any(exe.F)                        # the jump beyond 1 m is flagged
    assert out[0] * 2.0**-prog.outputs[0][1].type.frac == pytest.approx(f_last + 5.0, abs=1e-5)
