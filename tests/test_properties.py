"""Property-based fault injection on the closed loop (hypothesis; ``-m properties``).

Bounds asserted (docs/campaigns.md), 20 s runs, start within 0.5 m / 0.2 rad of the reference:

* assumption-2 envelope, ftc-fixed: max position error over [10 s, 20 s] <= 0.2 m
  (``STEADY_BOUND_M``); |tau| <= 40 N m; eta_hat in [0.2, 1] (to 2**-24, the Q format of
  0.2); no NaN; no overflow bit latched;
* stress envelope: nothing raises, no NaN, torques within limits, eta_hat in range (ftc-fixed);
  every identifiable fault (``hil.campaign.envelopes.identifiable``) with onset >= 5 s, not
  masked by a
  dropout or stuck value on its channel (``hil.campaign.cases.masked``), is flagged on its channel
  within 1 s (ftc-fixed).

Example counts: bounded in the ``ci``/``dev`` profiles (``examples(n)``), the profile's count
under ``--hypothesis-profile=discovery``; printed at the end of the run.
"""

from __future__ import annotations

import dataclasses

import pytest
from hypothesis import example, given
from hypothesis import strategies as st
from property_budget import count, examples  # noqa: E402,I001 - tests/ is on sys.path
from support import strategies as hs

from firmware_model.controllers import make_controller
from hil.campaign.cases import STEADY_BOUND_M, Case, evaluate
from hil.campaign.envelopes import ENVELOPES, HEAVY_LOSS_ETA, IDENTIFIABLE, sample_case
from hil.sim.faults import FaultSchedule, SensorFault

pytestmark = pytest.mark.properties

_count = count


_CTRL: dict[str, object] = {}


def _ctrl(name):
    if name not in _CTRL:
        _CTRL[name] = make_controller(name)
    return _CTRL[name]


def _failed(v):
    return sorted(k for k, x in v.properties.items() if x is False)


# -- strategies: coverage and round trip ------------------------------------------------------
@pytest.mark.parametrize("kind, channel", hs.ALL_SENSOR_PAIRS)
def test_stress_strategy_covers_every_kind_on_every_channel(kind, channel):
    s = hs.sensor_faults("stress", kinds=(kind,), channels=(channel,))
    f = s.example()
    assert (f.kind, f.channel) == (kind, channel)
    sched = FaultSchedule(sensor=(f,))
    for fmt in ("toml", "json"):
        import json
        import tomllib

        text = sched.dumps(fmt)
        data = json.loads(text) if fmt == "json" else tomllib.loads(text)
        assert FaultSchedule.from_dict(data) == sched


@examples(30)
@given(sched=hs.fault_schedules("stress"))
def test_fault_schedules_round_trip_and_validate(sched):
    _count("schedule_round_trip")
    import tomllib

    assert FaultSchedule.from_dict(tomllib.loads(sched.dumps("toml"))) == sched
    assert FaultSchedule.from_dict(sched.to_dict()) == sched


def test_sampler_and_strategies_share_bounds():
    """The campaign's seeded sampler draws from the same envelope data."""
    for env in ENVELOPES.values():
        for i in range(50):
            traj, pose, sched, _ = sample_case(7, i, env)
            for f in sched.sensor:
                assert f.kind in env.sensor_kinds and env.onset[0] <= f.start <= env.onset[1]
            for a in sched.actuator:
                assert env.eta[0] <= a.eta <= env.eta[1]
                assert env.ramp[0] <= a.ramp <= env.ramp[1]


# -- assumption-2 -----------------------------------------------------------------------------
@examples(20)
@given(case=hs.cases("assumption-2", controller="ftc-fixed"))
def test_assumption2_guarantees_hold(case):
    """Steady error <= 0.2 m over [10, 20] s, torques within limits, eta_hat in [eta_min, 1],
    no NaN, no fixed-point saturation event."""
    _count("assumption-2 ftc-fixed")
    v = evaluate(case, _ctrl("ftc-fixed"))
    assert v.error is None, v.error
    assert not _failed(v), (_failed(v), v.metrics, case.faults)
    assert v.metrics["max_pos_err_ss_m"] <= STEADY_BOUND_M


# -- stress -----------------------------------------------------------------------------------
@examples(15)
@given(case=hs.cases("stress", controller="ftc-fixed"))
def test_stress_nothing_raises_and_limits_hold(case):
    _count("stress ftc-fixed")
    v = evaluate(case, _ctrl("ftc-fixed"))
    assert v.error is None, v.error
    for p in ("finite", "torque_limits", "eta_range"):
        assert v.properties[p] is not False, (p, case.faults)


# the eta_hat lower bound at the fixed-point limit: found by the first stress runs
# (eta_hat = 0.19999998807907104 after an abrupt loss, the Q format of 0.2): see docs
@example(case=Case(0, "ftc-fixed", {"type": "circle", "radius": 9.0, "omega": 0.1,
                                    "cx": 0.0, "cy": 0.0, "phase": 0.0},
                   (9.0, 0.0, 1.5707963267948966),
                   {"sensor": [{"kind": "bias", "channel": "y", "start": 3.62, "end": 10.801,
                                "value": -2.8923843570182552}],
                    "actuator": [{"side": "right", "eta": 0.44, "start": 7.69, "ramp": 2.0}]},
                   5, 20.0, "stress"))
@examples(10)
@given(case=hs.cases("stress", controller="ftc-fixed"))
def test_stress_eta_hat_stays_in_range(case):
    _count("stress eta range")
    v = evaluate(case, _ctrl("ftc-fixed"))
    assert v.properties["eta_range"] is not False


@st.composite
def _identifiable_cases(draw):
    """A stress case plus one identifiable fault with onset in [6, 12] s lasting >= 2 s."""
    case = draw(hs.cases("stress", controller="ftc"))
    kind, cls = draw(st.sampled_from((("bias", "pos"), ("bias", "theta"), ("bias", "wheel"),
                                      ("scale", "wheel"))))
    ch = draw(st.sampled_from({"pos": ("x", "y"), "theta": ("theta",),
                               "wheel": ("omega_l", "omega_r")}[cls]))
    start = draw(st.integers(6000, 12000)) / 1000.0
    end = start + draw(st.integers(2000, 6000)) / 1000.0
    sign = draw(st.sampled_from((-1.0, 1.0)))
    if kind == "bias":
        mag = draw(st.floats(IDENTIFIABLE[("bias", cls)],
                             {"pos": 3.0, "theta": 1.0, "wheel": 10.0}[cls]))
        f = SensorFault("bias", ch, start, end, value=sign * mag)
    else:
        f = SensorFault("scale", ch, start, end, gain=1.0 + sign * draw(st.floats(0.5, 1.0)))
    # the identifiable fault first; the others of the case only after it was due
    others = [d for d in case.faults["sensor"] if d["start"] >= end]
    # actuator losses as drawn, except the heavy ones the promise excludes (HEAVY_LOSS_ETA)
    act = [a for a in case.faults["actuator"] if a["eta"] >= HEAVY_LOSS_ETA]
    faults = {"sensor": [FaultSchedule(sensor=(f,)).to_dict()["sensor"][0], *others],
              "actuator": act}
    return Case(0, "ftc-fixed", case.trajectory, case.initial_pose, faults, case.seed, 20.0,
                "stress")


@examples(15)
@given(case=_identifiable_cases())
def test_stress_identifiable_faults_are_flagged_within_1s(case):
    """The PLC program (ftc-fixed) flags every identifiable fault within 1 s."""
    _count("stress flags ftc-fixed")
    v = evaluate(case, _ctrl("ftc-fixed"))
    assert v.error is None
    assert v.properties["flagged"] is True, (v.flag_times, case.faults)


# -- regressions found by the properties ------------------------------------------------------
def test_regression_fdi_residual_saturates_on_first_scan_far_from_origin():
    """Found by the assumption-2 property: the FDI residual (range +-10 m) saturated on the
    first scan, before the estimate starts, when the vehicle started more than 10 m from the
    origin. Fixed in firmware_model/programs/ftc.py (the residuals see the estimate until the
    estimator runs)."""
    # no faults at all: circle R = 14.55 m, start (14.73, -0.44, 1.54)
    case = Case(0, "ftc-fixed", {"type": "circle", "radius": 14.554173266933418,
                                 "omega": 0.041287932875513744, "cx": 0.0, "cy": 0.0,
                                 "phase": 0.0},
                (14.73384709707504, -0.43897751440214905, 1.540126906383927),
                {"sensor": [], "actuator": []}, 1, 3.0, "assumption-2")
    v = evaluate(case, _ctrl("ftc-fixed"))
    assert v.properties["no_saturation"] is True, v.metrics.get("saturations")


def test_regression_ftc_fixed_never_arms():
    """Found by the stress flag property: ftc-fixed's residual tests never armed on E1 (its
    torque chatters, from the second derivative of the quantised reference point, and touched
    0.98 tau_max, which reset the arming). Fixed: arming judges the low-passed |torque|
    (FTCGains.arm_torque_filter); the chatter itself is still open (docs/firmware.md)."""
    # E1 geometry, one identifiable fault: a 1 m bias on x from 8 s to 12 s
    case = Case(0, "ftc-fixed", {"type": "circle", "radius": 10.0, "omega": 0.1, "cx": 0.0,
                                 "cy": 0.0, "phase": 0.0}, (10.0, 0.0, 1.5707963267948966),
                {"sensor": [{"kind": "bias", "channel": "x", "start": 8.0, "end": 12.0,
                             "value": 1.0}], "actuator": []}, 0, 14.0, "stress")
    v = evaluate(case, _ctrl("ftc-fixed"))
    assert v.properties["flagged"] is True, v.flag_times


# -- regressions found by the 1,000-case stress campaign (docs/campaigns.md) -----------------
_CAMPAIGN_201 = Case(201, "ftc-fixed", {"type": "circle", "radius": 10.855402000599756,
                                        "omega": 0.08119184727073331, "cx": 0.0, "cy": 0.0,
                                        "phase": 0.0},
                     (10.57885661482203, 0.29128680039434995, 1.7672965895954817),
                     {"sensor": [{"kind": "dropout", "channel": "x", "start": 3.314,
                                  "end": 12.433},
                                 {"kind": "dropout", "channel": "omega_l", "start": 5.792},
                                 {"kind": "bias", "channel": "x", "start": 5.447,
                                  "value": -2.535263691472043}], "actuator": []},
                     675390361, 20.0, "stress")
_CAMPAIGN_576 = Case(576, "ftc-fixed", {"type": "circle", "radius": 13.01201277375278,
                                        "omega": 0.0897593522275748, "cx": 0.0, "cy": 0.0,
                                        "phase": 0.0},
                     (13.475056773544644, -0.0028664802303302117, 1.639310812225377),
                     {"sensor": [{"kind": "noise", "channel": "omega_l", "start": 6.285,
                                  "end": 14.527, "level": 0.0513031102883628},
                                 {"kind": "bias", "channel": "omega_l", "start": 13.519,
                                  "value": -7.890153503045312}],
                      "actuator": [{"side": "left", "eta": 0.5143138578236399, "start": 4.759,
                                    "ramp": 7.282954821946599}]},
                     1158891368, 20.0, "stress")


def test_regression_a_bias_under_a_dropout_is_not_promised():
    """Campaign case 201: a -2.5 m bias on x from 5.4 s while x is dropped out (3.3-12.4 s)
    was "missed" (flagged at 12.47 s, when x came back). No sample, no test: the property now
    skips faults masked by a dropout or stuck value on their channel (``campaign.masked``)."""
    from hil.campaign.cases import masked

    bias = _CAMPAIGN_201.schedule.sensor[2]
    assert masked(bias, _CAMPAIGN_201.schedule)
    v = evaluate(_CAMPAIGN_201, _ctrl("ftc-fixed"))
    assert v.properties["flagged"] is None        # nothing left to check in this case
    assert 12.433 <= v.flag_times["x"] <= 12.433 + 1.0   # flagged within 1 s of the restore


def test_regression_a_bias_under_channel_noise_must_clear_the_noise_threshold():
    """Campaign case 576: a -7.9 rad/s bias on omega_l under 5 % noise on that channel (sigma
    1.23 rad/s) was never flagged: the residual test's threshold is then 6 sigma + 0.5 = 7.9
    rad/s, and the promise asks for 1.5 times that. ``identifiable`` now takes the channel's
    extra noise into account."""
    from hil.campaign.envelopes import identifiable

    s = _CAMPAIGN_576.schedule
    bias = s.sensor[1]
    scales = _CAMPAIGN_576.scenario().channel_scales()
    assert identifiable(bias) and not identifiable(bias, s, scales)
    big = SensorFault("bias", "omega_l", 13.519, value=-20.0)
    assert identifiable(big, FaultSchedule(sensor=(s.sensor[0], big)), scales)


def test_regression_figure_eights_stay_within_the_circles_speed():
    """Campaign case 106 (and 5 more): a figure-eight of ax = 13.8 m at 0.093 rad/s starts at
    1.81 m/s; from a standing start the torque limit cannot follow it, so the residual tests
    never armed. Both envelopes now cap the peak reference speed at the circles' top speed."""
    import math

    for env in ENVELOPES.values():
        for i in range(300):
            traj, *_ = sample_case(7, i, env)
            if traj.to_dict()["type"] == "figure_eight":
                assert math.sqrt(2) * traj.ax * traj.omega <= env.speed[1] + 1e-12
        lo, hi = env.eight_scale_for(0.0926)
        assert math.sqrt(2) * hi * 0.0926 <= env.speed[1] + 1e-12


def test_regression_two_drifts_on_one_channel_leave_the_assumption2_envelope():
    """Found by the discovery run (2,000 examples): two 7.8 mm/s drifts on x from 5 s, 15.6
    mm/s in all, on a figure-eight (ax 8 m, 0.094 rad/s) gave 0.203 m over [10, 20] s against
    the 0.2 m bound. The envelope bounds a drift per channel (1 cm/s), so repeats of a kind on
    a channel are no longer drawn; one drift at the bound gives 0.136 m."""
    from hypothesis import find

    env = ENVELOPES["assumption-2"]
    assert env.one_per_kind_and_channel
    for i in range(300):
        _, _, sched, _ = sample_case(3, i, env)
        keys = [(f.kind, f.channel) for f in sched.sensor]
        assert len(keys) == len(set(keys))
    with pytest.raises(Exception, match="No examples found"):
        find(hs.fault_schedules("assumption-2"),
             lambda s: len({(f.kind, f.channel) for f in s.sensor}) < len(s.sensor))
    traj = {"type": "figure_eight", "ax": 8.0, "ay": 4.0, "y0": 0.0, "omega": 0.09375}
    one = Case(0, "ftc-fixed", traj, (0.0, 0.0, 0.7853981633974483),
               {"sensor": [{"kind": "drift", "channel": "x", "start": 5.0, "rate": 0.01}],
                "actuator": []}, 0, 20.0, "assumption-2")
    v = evaluate(one, _ctrl("ftc-fixed"))
    assert not _failed(v) and v.metrics["max_pos_err_ss_m"] <= STEADY_BOUND_M


_DISCOVERY_HEAVY_LOSS = Case(0, "ftc-fixed", {"type": "figure_eight", "ax": 9.4, "ay": 4.7,
                                              "y0": 0.0, "omega": 0.08421877187003063},
                             (0.0, 0.0, 0.7853981633974483),
                             {"sensor": [{"kind": "bias", "channel": "omega_l", "start": 6.0,
                                          "end": 8.0, "value": 5.0}],
                              "actuator": [{"side": "left", "eta": 0.3125, "start": 3.0,
                                            "ramp": 0.0}]}, 0, 20.0, "stress")


def test_regression_heavy_actuator_loss_voids_the_flag_promise():
    """Found by the discovery run: a left-motor step to eta = 0.31 at 3 s, then a 5 rad/s bias
    on omega_l (6-8 s): flagged 2.0 s late. The promise now excludes faults while a side's
    efficiency is below HEAVY_LOSS_ETA (and a wheel bias must reach 7 rad/s, see below)."""
    from hil.campaign.envelopes import identifiable

    v = evaluate(_DISCOVERY_HEAVY_LOSS, _ctrl("ftc-fixed"))
    # as found: flagged 2 s late; later the heavy loss itself raised a false omega_l flag at
    # 3.19 s (docs/campaigns.md item 8); since issue 19 the wheel test is held while the
    # side's torque is above the trust torque (docs/ftc.md §4), so the bias goes unflagged:
    # either way not the prompt flag the property would promise
    t = v.flag_times.get("omega_l")
    assert t is None or not 6.0 <= t <= 6.0 + 1.0, t
    assert v.properties["flagged"] is None               # no longer promised
    d = _DISCOVERY_HEAVY_LOSS.faults
    bias7 = {**d["sensor"][0], "value": 7.0}
    heavy = FaultSchedule.from_dict({"sensor": [bias7], "actuator": d["actuator"]})
    assert identifiable(heavy.sensor[0]) and not identifiable(heavy.sensor[0], heavy,
                                                              (1.0,) * 5)
    milder = dataclasses.replace(_DISCOVERY_HEAVY_LOSS, faults={
        "sensor": [bias7], "actuator": [{**d["actuator"][0], "eta": HEAVY_LOSS_ETA}]})
    assert evaluate(milder, _ctrl("ftc-fixed")).properties["flagged"] is True


def test_an_actuator_loss_raises_no_false_alarm():
    """Found with the case above: with any abrupt actuator loss (eta 0.8 to 0.31 at 3 s) and a
    true omega_l bias at 6 s, the residual tests also flagged x, y, theta and omega_r, which no
    fault touched (a strict xfail until issue 19); without the loss only omega_l is flagged.
    Fixed by the jump test and the torque-aware wheel tests (docs/ftc.md §4)."""
    d = _DISCOVERY_HEAVY_LOSS.faults
    case = dataclasses.replace(_DISCOVERY_HEAVY_LOSS, faults={
        "sensor": d["sensor"], "actuator": [{**d["actuator"][0], "eta": 0.8}]})
    v = evaluate(case, _ctrl("ftc-fixed"))
    assert set(v.flag_times) - {"armed"} == {"omega_l"}, v.flag_times


def test_regression_two_losses_on_one_side_compound():
    """Found by the discovery run: two left-motor losses of 0.47 each (a step at 3 s and a
    ramp from 7 s: 0.22 together), then a 0.5 wheel gain error on omega_l at 10.8 s, unflagged.
    The heavy-loss exclusion now judges the side's product of losses, and the envelopes draw
    at most one loss per side (two would multiply below the stated floor, eta = 0.3)."""
    from hypothesis import find

    from hil.campaign.envelopes import identifiable

    sched = FaultSchedule.from_dict({
        "sensor": [{"kind": "scale", "channel": "omega_l", "start": 10.803, "end": 12.803,
                    "gain": 0.5}],
        "actuator": [{"side": "left", "eta": 0.46875, "start": 3.0, "ramp": 0.0},
                     {"side": "left", "eta": 0.46875, "start": 7.01,
                      "ramp": 4.2930770200972415}]})
    assert not identifiable(sched.sensor[0], sched, (1.0,) * 5)
    for env in ENVELOPES.values():
        for i in range(300):
            _, _, s, _ = sample_case(5, i, env)
            assert len({a.side for a in s.actuator}) == len(s.actuator)
    with pytest.raises(Exception, match="No examples found"):
        find(hs.fault_schedules("stress"),
             lambda s: len({a.side for a in s.actuator}) < len(s.actuator))


def test_regression_a_wheel_bias_at_5_rad_s_is_marginal():
    """Found by the discovery run: a 5 rad/s bias on omega_l (6-8 s) on a 6 m circle at 1.19
    m/s was flagged 2 s late, and the pose channels raised false alarms (the open FDI defect
    above); a 7 rad/s bias is flagged within 30 ms. The wheel-bias threshold is 7 rad/s."""
    case = Case(0, "ftc-fixed", {"type": "circle", "radius": 6.0, "omega": 0.19791666666666666,
                                 "cx": 0.0, "cy": 0.0, "phase": 0.0},
                (6.0, 0.0, 1.6957963267948966),
                {"sensor": [{"kind": "bias", "channel": "omega_l", "start": 6.0, "end": 8.0,
                             "value": 7.0}], "actuator": []}, 0, 20.0, "stress")
    assert IDENTIFIABLE[("bias", "wheel")] == 7.0
    v = evaluate(case, _ctrl("ftc-fixed"))
    assert v.properties["flagged"] is True and v.flag_times["omega_l"] <= 6.05
