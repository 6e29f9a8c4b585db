"""The observer's structured turning moment (issue 19; docs/synthesis.md §4, "a structured
turning moment"; on by default: ``ObserverGains.turn_rate`` 0.5, in the slow TurningMoment
block of ``reference.ftc.RATES``).

The shape against Wong's closed form, its slope, the slow block's held outputs, the
coefficient's convergence on a steady truth circle, which fails without the term (c_hat stays
0 and d_hat_omega carries the moment), and the fixed-point program's mirror of it. About 10 s
on one core.
"""

import dataclasses
import math

import numpy as np
import pytest
from support.program_tee import torque_gap

from firmware_model.controllers import make_controller
from firmware_model.params import DEFAULT
from firmware_model.reference.ftc import FTC, RATES
from firmware_model.reference.observers import ObserverGains, turning_shape
from hil.sim.runner import run
from hil.sim.scenarios import SCENARIOS
from hil.sim.truth import TRUTH, truth_forces

VEH = DEFAULT.vehicle


def test_the_term_is_on_by_default_in_a_slow_slot():
    assert ObserverGains().turn_rate == 0.5
    assert RATES["TurningMoment"] == (5, 3)
    ctrl = make_controller("ftc")
    assert ctrl.gains.turn_feedforward
    assert ctrl.obs.turning_accel() == 0.0   # c_hat starts at the paper model's 0


def test_the_slow_block_runs_in_its_slot_and_holds_between():
    """On the truth circle the TurningMoment block's outputs change only on the scans of its
    slot (k - 1 = 3 mod 5) and hold in between; c_hat moves only there."""
    ctrl = make_controller("ftc")
    runs = []
    inner = ctrl.obs.turning_moment

    def spy(h):
        runs.append((ctrl.k, h))
        inner(h)

    ctrl.obs.turning_moment = spy
    seen = []
    step = ctrl.step

    def rec(meas, ref):
        u = step(meas, ref)
        seen.append((ctrl.k, ctrl.obs.turn_m, ctrl.obs.c_turn))
        return u

    ctrl.step = rec
    run(SCENARIOS["E1"], ctrl, seed=0, plant="truth", duration=10.0)
    assert runs and all((k - 1) % 5 == 3 and h == pytest.approx(0.05) for k, h in runs)
    changed = [k for (k, m, c), (_, m0, c0) in zip(seen[1:], seen) if m != m0 or c != c0]
    assert changed and all((k - 1) % 5 == 3 for k in changed)
    assert seen[-1][2] > 100.0   # c_hat [N m] is learning


def test_the_program_mirrors_the_slow_block():
    """The ideal-mode program (float64, exact constants) fed the float controller's own inputs
    on 20 s of the truth circle, where c_hat grows to about 380 N m: the torques agree to
    0.5 N m (measured 0.04), so the program's TurningMoment block, its holds and the law's
    feed-forward are the reference's."""
    worst, ref = torque_gap(seconds=20.0, plant="truth")
    assert ref.obs.c_turn > 200.0
    assert worst < 0.5, worst


@pytest.mark.parametrize("v, w", [(1.0, 0.1), (0.7, 0.22), (2.0, -0.05), (0.3, 0.8)])
def test_shape_is_wongs_kitano_kuma_moment(v, w):
    """c s(v, omega) with w_eps -> 0 is mu_t(R) W L / 4, mu_t = mu_max / (0.925 + 0.15 R/B),
    R = v / |omega| (Wong, steering of tracked vehicles), signed by omega; the slope matches
    central differences."""
    g = ObserverGains(turn_rate=1.0, turn_w_eps=1e-9)
    s, _ = turning_shape(VEH, g, v, w)
    R = v / abs(w)
    mu_max = 0.5
    M = mu_max / (0.925 + 0.15 * R / VEH.B) * VEH.M * VEH.g * VEH.L / 4.0
    c = mu_max * VEH.M * VEH.g * VEH.L / 4.0
    assert c * s == pytest.approx(math.copysign(M, w), rel=1e-6)
    g = ObserverGains(turn_rate=1.0)
    _, ds = turning_shape(VEH, g, v, w)
    h = 1e-6
    fd = (turning_shape(VEH, g, v, w + h)[0] - turning_shape(VEH, g, v, w - h)[0]) / (2 * h)
    assert ds == pytest.approx(fd, rel=1e-5)


def _e1_truth(turn_rate: float):
    base = make_controller("ftc")
    ctrl = FTC(params=base.params, gains=base.gains,
               observer_gains=dataclasses.replace(ObserverGains(), turn_rate=turn_rate))
    res = run(SCENARIOS["E1"], ctrl, seed=0, plant="truth", duration=40.0)
    tr, E = res.trace, res.trace.estimates
    m = tr.t >= 30.0
    # the truth plant's turning moment along the run, as a yaw acceleration
    Mz = np.array([truth_forces(VEH, TRUTH, list(s[:8]) + list(te))["M_z"]
                   for s, te in zip(tr.state[m], tr.tau_eff[m])]) / VEH.I
    g = ctrl.obs.g
    model = np.array([-c * turning_shape(VEH, g, x[3], x[5])[0] / VEH.I
                      for c, x in zip(E["c_turn"][m], E["x_hat"][m])])
    return float(np.mean(Mz)), float(np.mean(model)), float(np.mean(E["d_hat"][m, 5]))


def test_turning_moment_converges_on_a_steady_truth_circle():
    """E1 on the truth plant, 30-40 s: the structured moment -c_hat s(x_hat) / I is within
    10 % of the truth plant's M_z / I (about -2 rad/s^2: 126 N m), and d_hat_omega keeps
    less than a tenth of it. Without the term the structured part is 0 (the first assertion
    fails) and d_hat_omega carries all of it."""
    mz, model, d_w = _e1_truth(0.5)
    assert mz < -1.5
    assert model == pytest.approx(mz, rel=0.1)
    assert abs(d_w) < 0.1 * abs(mz)
    mz0, model0, d_w0 = _e1_truth(0.0)
    assert model0 == 0.0 and abs(d_w0) > 0.5 * abs(mz0)
