"""The observer's structured turning moment (issue 19; docs/synthesis.md §4, "a structured
turning moment", tried; off by default: ``ObserverGains.turn_rate`` 0).

The shape against Wong's closed form, its slope, and the coefficient's convergence on a steady
truth circle, which fails without the term (c_hat stays 0 and d_hat_omega carries the moment).
About 5 s on one core.
"""

import dataclasses
import math

import numpy as np
import pytest

from firmware_model.controllers import make_controller
from firmware_model.params import DEFAULT
from firmware_model.reference.ftc import FTC
from firmware_model.reference.observers import ObserverGains, turning_shape
from hil.sim.runner import run
from hil.sim.scenarios import SCENARIOS
from hil.sim.truth import TRUTH, truth_forces

VEH = DEFAULT.vehicle


def test_the_term_is_off_by_default():
    assert ObserverGains().turn_rate == 0.0
    ctrl = make_controller("ftc")
    assert ctrl.obs.turning_accel() == 0.0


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
