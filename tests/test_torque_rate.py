"""Smooth torque (issue 19): the torque command's scan-to-scan change.

Target: mean |delta tau| per scan <= 2 N m and max <= 10 N m on E1-E4, except within
``ONSET_WINDOW_S`` after a fault starts (docs/ftc.md §5, "Smooth torque"). Before the torque
filter and the wider boundary layer, ``ftc`` and ``ftc-fixed`` on E3 changed their torque by
7.5 N m per scan on average and up to 69 N m (seed 0, 120 s). Here: E3, one seed, 20 s.
"""

from __future__ import annotations

import numpy as np
import pytest

from firmware_model.controllers import make_controller
from firmware_model.params import DEFAULT
from firmware_model.reference.sliding_mode import SlidingModeGains, SlidingModeLaw
from hil.sim.metrics import ONSET_WINDOW_S, fault_onsets, torque_rate
from hil.sim.runner import run
from hil.sim.scenarios import get_scenario


def test_torque_rate_counts_both_motors_and_skips_the_onset_window():
    t = np.arange(6) * 0.1
    tau = np.array([[0.0, 0.0], [1.0, -2.0], [1.0, -2.0], [4.0, -2.0], [4.0, 0.0],
                    [4.0, 0.0]])
    m = torque_rate(t, tau)
    assert m["n_steps"] == 5  # scans; both motors counted in the mean
    assert m["max_dtau_Nm"] == 3.0
    assert m["mean_dtau_Nm"] == pytest.approx((1 + 2 + 3 + 2) / 10)
    # a fault at 0.05 s: the steps at 0.1 and 0.2 s are its onset (window 0.2 s)
    m = torque_rate(t, tau, onsets=[0.05], window=0.2)
    assert m["n_steps"] == 3 and m["max_dtau_Nm"] == 3.0
    assert m["mean_dtau_Nm"] == pytest.approx(5 / 6)


def test_fault_onsets_are_the_starts_and_ends():
    faults = get_scenario("E3").faults
    assert fault_onsets(faults) == [0.0]
    assert ONSET_WINDOW_S == 0.5


def test_rate_limit_bounds_the_step_and_holds_the_integral():
    g = SlidingModeGains(torque_filter=0.0, torque_step=8.0)
    law = SlidingModeLaw(DEFAULT.vehicle, g, 0.01)
    prev = (0.0, 0.0)
    for _ in range(3):  # 1 m/s too slow: the law asks for full torque at once
        tau = law.step((0.0, 0.0), (1.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (1.0, 1.0))
        assert max(abs(tau[0] - prev[0]), abs(tau[1] - prev[1])) == pytest.approx(8.0)
        assert law.limited and law.integral == [0.0, 0.0]
        prev = tau
    free = SlidingModeLaw(DEFAULT.vehicle, SlidingModeGains(), 0.01)
    tau = free.step((0.0, 0.0), (1.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (1.0, 1.0))
    assert tau[0] == DEFAULT.vehicle.tau_max and free.integral[0] < 0.0


def test_integral_holds_while_the_demand_is_beyond_the_torque_limit():
    """The restart decision (docs/ftc.md §5): behind the filter the rate limit acts on the
    first scan only (then the filter's step 0.25 (40 - tau) is below 8 N m), while the law
    asks for more than tau_max on every scan; the integral holds as long as the clip acts
    (with the rate limit's hold alone it wound to its clamp, -0.5, in 26 scans), and runs
    again once the demand is within the limit."""
    lim = DEFAULT.vehicle.tau_max
    law = SlidingModeLaw(DEFAULT.vehicle, SlidingModeGains(torque_filter=0.03,
                                                           torque_step=8.0), 0.01)
    for k in range(100):  # 1 m/s too slow: a demand far beyond tau_max
        tau = law.step((0.0, 0.0), (1.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (1.0, 1.0))
        assert law.limited and law.integral == [0.0, 0.0], k
    assert tau[0] == pytest.approx(lim) and tau[1] == pytest.approx(lim)
    for _ in range(3):  # 1 cm/s too slow: the demand within the limit
        law.step((0.99, 0.0), (1.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (1.0, 1.0))
    assert law.integral[0] < 0.0


@pytest.mark.parametrize("name", ["ftc", "ftc-fixed"])
def test_torque_is_smooth_on_e3(name):
    scenario = get_scenario("E3")
    ctrl = make_controller(name)
    res = run(scenario, ctrl, seed=0, duration=15.0)
    m = torque_rate(res.trace.t, res.trace.tau_cmd, fault_onsets(scenario.faults_for(name)))
    assert m["mean_dtau_Nm"] <= 2.0, m
    assert m["max_dtau_Nm"] <= 10.0, m
