"""The FTC against the truth plant (issue 19, docs/ftc.md §4): model mismatch, torque
saturation and actuator loss are not read as sensor faults, the estimate stays with the truth,
an unobservable pose is a controlled stop reported as such, and the stuck-encoder test.

Fast cases only (about 40 s on one core); the seeds 0-14 measurements are in docs/ftc.md §4.
"""

import numpy as np
import pytest

from firmware_model.controllers import make_controller
from firmware_model.programs.registry import make_fixed_controller
from firmware_model.reference.ftc import MODE_DEGRADED, MODE_NORMAL, MODE_STOP, pose_observable
from hil.sim.faults import FaultSchedule, SensorFault
from hil.sim.metrics import position_error
from hil.sim.runner import run
from hil.sim.scenarios import SCENARIOS

CHANNELS = ("x", "y", "theta", "omega_l", "omega_r")


def _est_error(res, t_from):
    tr = res.trace
    E = tr.estimates
    xh = E["x_hat"] if "x_hat" in E else np.stack([E[f"x_hat_{i}"] for i in range(6)], 1)
    e = position_error(xh, tr.state)  # the estimate against the true position
    return float(e[tr.t >= t_from].max())


def _status_flags(ctrl) -> set:
    st = int(ctrl.exe.O[ctrl._outputs["STATUS"]])
    return {ch for i, ch in enumerate(CHANNELS) if st >> (i + 2) & 1}


def test_truth_e1_turning_resistance_is_not_a_sensor_fault():
    """Before issue 19 the start-up on the truth plant (big track slip, a heading estimate
    0.4 rad off for seconds) made theta, then y and x, alarm at 9.1, 12.1 and 24.6 s, and
    the estimate went 2.4 m off. Now no flag, and the estimate stays within 0.5 m."""
    ctrl = make_controller("ftc")
    res = run(SCENARIOS["E1"], ctrl, seed=0, plant="truth", duration=25.0)
    assert ctrl.flag_times == {}
    assert ctrl.mode == MODE_NORMAL
    assert _est_error(res, 1.0) < 0.5


def test_truth_e3_motor_loss_at_the_torque_limit_is_not_a_sensor_fault():
    """E3 on the truth plant (right motor at 60 %, commands at the limit for long stretches):
    before issue 19 both wheels, theta, x and y alarmed from 29.9 s and the vehicle was lost
    (340 m). The program (ftc-fixed, C back end) raises no flag and its estimate stays within
    0.5 m once the start-up is over."""
    ctrl = make_fixed_controller("ftc", backend="c")
    res = run(SCENARIOS["E3"], ctrl, seed=0, plant="truth", duration=40.0)
    assert _status_flags(ctrl) == set()
    assert float(res.trace.estimates["mode"][-1]) == MODE_NORMAL
    assert _est_error(res, 10.0) < 0.5
    assert ctrl.saturations() == []


@pytest.mark.parametrize("plant", [
    "paper",
    pytest.param("truth", marks=pytest.mark.xfail(strict=True, reason=(
        "open defect, docs/ftc.md §3 'On the truth plant': the design model's rolling "
        "resistance is 5x the truth plant's, d_hat's v_x row holds +2.3 m/s^2 on a healthy "
        "circle, and the efficiency reading takes that as a motor stronger than nominal: "
        "eta_hat stays at its upper bound 1"))),
])
def test_e3_efficiency_estimate_finds_the_weak_motor(plant):
    """E3's right motor is at 60 % from t = 0: after 40 s eta_hat_R is within 0.1 of 0.6
    and eta_hat_L within 0.1 of 1. Met on the design plant; on the truth plant eta_hat_R stays
    at 1 (the lead's measurement: `python -m benchmarks.ftc_no_blind --controller ftc
    --plants truth --scenarios E3`, field eta_end), so the loss is carried by d_hat and the
    sliding-mode integral instead. Strict: the test reports it when a fix lands."""
    ctrl = make_controller("ftc")
    res = run(SCENARIOS["E3"], ctrl, seed=0, plant=plant, duration=40.0)
    eta = np.asarray(res.trace.estimates["eta_hat"])[-1]
    assert abs(eta[1] - 0.6) < 0.1 and abs(eta[0] - 1.0) < 0.1, eta


def test_pose_observability_rule():
    ok = [False] * 5
    assert pose_observable(ok)
    for i in range(5):
        one = list(ok)
        one[i] = True
        assert pose_observable(one), CHANNELS[i]   # any single channel: still observable
    assert not pose_observable([True, False, True, False, False])   # x with the heading
    assert not pose_observable([False, True, True, False, False])   # y with the heading
    assert not pose_observable([False, False, False, True, True])   # both wheels
    assert pose_observable([True, True, False, True, False])        # GNSS position + a wheel


@pytest.mark.parametrize("name", ["ftc", "ftc-fixed"])
def test_unobservable_pose_is_a_controlled_stop(name):
    """A GNSS X step at 12 s, then a heading step at 14 s: both are flagged, the first leaves
    the pose observable (degraded), the second does not: the controller stops the vehicle and
    says so (estimates()["mode"]; the program's DIAG_MODE and STATUS bit 8)."""
    sc = SCENARIOS["E1"].with_faults(FaultSchedule(sensor=(
        SensorFault(kind="bias", channel="x", start=12.0, value=1.0),
        SensorFault(kind="bias", channel="theta", start=14.0, value=0.5))))
    ctrl = (make_controller("ftc") if name == "ftc"
            else make_fixed_controller("ftc", backend="c"))
    res = run(sc, ctrl, seed=0, duration=20.0)
    mode = np.asarray(res.trace.estimates["mode"])
    t = res.trace.t
    assert mode[t < 12.0].max() == MODE_NORMAL
    assert mode[(t > 12.5) & (t < 14.0)].min() == MODE_DEGRADED
    assert mode[t > 14.5].min() == MODE_STOP
    v_end = res.trace.state[-1, 3]
    assert abs(v_end) < 0.05 and abs(res.trace.state[-1, 5]) < 0.05   # stopped
    if name == "ftc":
        assert set(ctrl.flag_times) == {"x", "theta"}
    else:
        assert _status_flags(ctrl) == {"x", "theta"}
        assert int(ctrl.exe.O[ctrl._outputs["STATUS"]]) >> 8 & 1


def test_stuck_encoder_torque_against_speed():
    """FTC._stuck_test: a reading frozen for stuck_scans new samples is implausible only if
    the side's applied torque moved by more than stuck_torque meanwhile (a wheel at constant
    speed may read the same count for a long time)."""
    ctrl = make_controller("ftc")
    g = ctrl.gains
    y = [0.0, 0.0, 0.0, 20.0, 20.0]
    new = [True] * 5
    ctrl.u, ctrl.eta = (10.0, 10.0), (1.0, 1.0)
    for k in range(100):        # the filtered torque settles at 10 N m, the readings live
        ctrl._stuck_test([0.0, 0.0, 0.0, 20.0 + 0.307 * (k % 2), 20.0 - 0.307 * (k % 2)], new)
    for _ in range(200):        # constant torque, frozen readings: consistent
        assert ctrl._stuck_test(y, new) == [False, False]
    fired = None
    for k in range(200):        # the left torque rises to 30 N m, the reading stays frozen
        ctrl.u = (30.0, 10.0)
        out = ctrl._stuck_test(y, new)
        assert not out[1]
        if out[0] and fired is None:
            fired = k
    assert fired is not None and fired < 2 * g.stuck_scans
    ctrl.reset()
    ctrl.u, ctrl.eta = (10.0, 10.0), (1.0, 1.0)
    for k in range(400):        # the same torque step with a live reading: no alarm
        if k == 100:
            ctrl.u = (30.0, 10.0)
        yk = [0.0, 0.0, 0.0, 20.0 + 0.307 * (k % 2), 20.0 - 0.307 * (k % 2)]
        assert ctrl._stuck_test(yk, new) == [False, False]


@pytest.mark.parametrize("name", ["ftc", "ftc-fixed"])
def test_stuck_encoder_is_flagged_when_the_torque_moves(name):
    """A left encoder stuck at its reading from 20 s, then the left motor at 50 % from 20.5 s:
    the command rises by ~10 N m, the frozen reading cannot follow, and the torque-against-speed
    test flags omega_l at 21.47 s (float and program alike). Before issue 19 nothing tested
    it. (The 1.5 s of stuck readings before it have already pulled the estimate off: the right
    wheel is flagged at 23.7 s as well and the controller stops, MODE_STOP.)"""
    from hil.sim.faults import ActuatorFault

    sc = SCENARIOS["E1"].with_faults(FaultSchedule(
        sensor=(SensorFault(kind="stuck", channel="omega_l", start=20.0),),
        actuator=(ActuatorFault(side="left", eta=0.5, start=20.5),)))
    ctrl = (make_controller("ftc") if name == "ftc"
            else make_fixed_controller("ftc", backend="c"))
    times = {}
    step = ctrl.step

    def probed(meas, ref):
        u = step(meas, ref)
        k = len(times.setdefault("_k", [])) + 1
        times["_k"].append(k)
        flags = (set(ctrl.flag_times) if name == "ftc" else _status_flags(ctrl))
        if "omega_l" in flags and "omega_l" not in times:
            times["omega_l"] = k * ctrl.period
        return u

    ctrl.step = probed
    run(sc, ctrl, seed=0, duration=23.0)
    assert 20.5 < times["omega_l"] < 22.0, times.get("omega_l")


def test_stall_guard_limits_the_inner_brake_at_the_limit():
    """The stall guard (docs/ftc.md §5): below 0.8 v_d with the right |command|, low-passed,
    at the limit, the left demand brakes by at most stall_brake, and the lift counts in the
    graded hold; above 0.8 v_d, reversing, for a command that has only just reached the
    limit, or without the guard, the law brakes as it asks."""
    from firmware_model.params import DEFAULT
    from firmware_model.reference.sliding_mode import SlidingModeGains, SlidingModeLaw
    veh = DEFAULT.vehicle
    T = DEFAULT.timing.controller_period
    on = SlidingModeGains(torque_filter=0.03, torque_step=8.0, stall_brake=5.0)
    off = SlidingModeGains(torque_filter=0.03, torque_step=8.0, stall_brake=0.0)

    def demand(g, v_hat, v_d=1.0, right_f=40.0):
        law = SlidingModeLaw(veh, g, T)
        law.tau = [-20.0, 40.0]  # the filter's state: already braking left, right at the limit
        law.tau_f = [20.0, right_f]  # |commands| low-passed: right at the limit for a while
        # a large yaw-rate demand: the law asks for +tau_max right and a hard brake left
        tau = law.step((v_hat, 0.1), (v_d, 1.5), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (1.0, 1.0))
        return tau, law.share

    (tl_off, tr_off), _ = demand(off, 0.3)
    assert tr_off == pytest.approx(veh.tau_max) and tl_off < -20.0
    (tl_on, tr_on), share = demand(on, 0.3)
    assert tr_on == pytest.approx(veh.tau_max)
    assert tl_on > tl_off and tl_on <= -5.0 + 1e-9  # rate-limited from -20 toward -5
    assert share == 0.0                             # the lift is far beyond the hold band
    (tl_fast, _), _ = demand(on, 0.9)               # 0.9 > 0.8 v_d: no guard
    assert tl_fast == pytest.approx(tl_off)
    (tl_rev, _), _ = demand(on, -0.3, v_d=-1.0)     # reversing: no guard
    assert tl_rev < -20.0
    (tl_new, _), _ = demand(on, 0.3, right_f=30.0)  # right only just at the limit: no guard
    assert tl_new == pytest.approx(tl_off)


def test_stall_guard_filter_is_the_arming_filter():
    """The stall guard and the arming read one filter: the law's |command| low-passed with
    the FTC's arm_torque_filter (the program's Arming block keeps it, programs/ftc.py). Checked
    against the low-pass recomputed from the commands of a run that reaches the limit (truth
    E4's start, at full torque)."""
    ctrl = make_controller("ftc")
    res = run(SCENARIOS["E4"], ctrl, seed=0, plant="truth", duration=3.0)
    g = ctrl.gains
    assert g.sliding.stall_filter == g.arm_torque_filter
    T = ctrl.period
    a = T / (g.arm_torque_filter + T)
    f = [0.0, 0.0]
    for u in res.trace.tau_cmd:
        f = [f[i] + a * (abs(float(u[i])) - f[i]) for i in (0, 1)]
    assert ctrl._u_f == pytest.approx(f, abs=1e-9)
    assert ctrl.track.law.tau_f is ctrl._u_f
    assert max(ctrl._u_f) > 30.0


@pytest.mark.parametrize("name", ["ftc", "ftc-fixed"])
def test_stall_guard_keeps_truth_e4_out_of_the_stall(name):
    """Truth E4 seed 0 to 65 s (the tight left loop of 52-55.5 s and the peak after it):
    without the guard the vehicle stalls in the loop and ends 4.3 m behind at 62 s; with it,
    float and program stay within 1.5 m (1.33 m over the whole run, docs/ftc.md §5)."""
    def max_err(ctrl):
        res = run(SCENARIOS["E4"], ctrl, seed=0, plant="truth", duration=65.0)
        tr = res.trace
        e = position_error(tr.ref[:, :2], tr.state)
        return float(e[tr.t >= 30.0].max())

    ctrl = make_controller("ftc") if name == "ftc" else make_fixed_controller("ftc", backend="c")
    with_guard = max_err(ctrl)
    assert with_guard < 1.5
    if name == "ftc":
        without = max_err(make_controller("ftc", gains={"stall_brake": 0.0}))
        assert without > 3.0
