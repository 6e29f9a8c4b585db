"""Properties of the CAN HIL harness (``-m properties``).

* decoding any byte string never raises anything but ``MalformedFrame`` and never yields an
  out-of-range value; the receive path (``Receiver.feed_raw``) never raises at all;
* a ``RuleBasedStateMachine`` drives the controller node (the PLC: E2E checks, state
  machines, safe state) with random interleavings of sensor frames, corrupted and replayed
  frames, silences and acknowledges, and checks the E2E and safe-state invariants each scan;
* loss of a sensor group ends in the safe state within the loss timeout (+ one scan), the
  torque is zero after the ramp, and the controller recovers after the acknowledge: 12 s
  later the error is below 0.2 m (closed loop over the virtual bus, ftc-fixed).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule
from property_budget import count, examples  # noqa: E402,I001 - tests/ is on sys.path
from support import strategies as hs

from firmware_model.controllers import make_controller
from firmware_model.params import DEFAULT
from hil.can.codec import MalformedFrame, load_codec
from hil.can.e2e import SMState
from hil.can.harness import HilConfig, run_hil
from hil.can.nodes import ACK_KEY, GROUPS, ControllerNode, Mode, Receiver, SafetyConfig
from hil.sim.scenarios import get_scenario

pytestmark = pytest.mark.properties
CODEC = load_codec()


_count = count


# -- decoding ---------------------------------------------------------------------------------
@examples(400)
@given(frame=hs.can_frames())
def test_decode_never_raises_and_never_yields_out_of_range(frame):
    _count("can decode")
    fid, data, dlc, ext, rtr = frame
    try:  # the DLC of the frame is its length (see the regression test for a mismatch)
        spec, values = CODEC.decode(fid, data, None, is_extended=ext, is_remote=rtr)
    except MalformedFrame:
        pass
    else:
        for name, lo, hi in spec.ranges:
            v = values[name]
            assert math.isfinite(v)
            assert (lo is None or v >= lo) and (hi is None or v <= hi), (name, v)
    rx = Receiver(CODEC, periodic=("GNSS_POS", "GNSS_HEAD", "WHEEL_ENC", "REF_POINT"),
                  sporadic=("SAFE_ACK",))
    rx.feed_raw(fid, data, 0.0, dlc=dlc, is_extended=ext, is_remote=rtr)
    assert rx.internal == 0
    for name, values in rx.end_scan().items():
        for sig, lo, hi in CODEC.by_name[name].ranges:
            assert (lo is None or values[sig] >= lo) and (hi is None or values[sig] <= hi)


def test_regression_codec_decode_dlc_mismatch_raises_malformed():
    """Found by the decode property: a DLC that disagrees with len(data) raised cantools'
    DecodeError; it is a MalformedFrame('wrong_dlc') now."""
    with pytest.raises(MalformedFrame, match="expected 8 data bytes, got 0"):
        CODEC.decode(0x080, b"", 8)


# -- the stateful test ------------------------------------------------------------------------
SENSOR_MSGS = ("GNSS_POS", "GNSS_HEAD", "WHEEL_ENC", "REF_POINT")
T = DEFAULT.timing.controller_period


class ControllerNodeMachine(RuleBasedStateMachine):
    """One scan per rule; frames are fed straight into the node's receiver (no bus)."""

    def __init__(self):
        super().__init__()
        _count("stateful steps")
        self.safety = SafetyConfig()
        self.node = ControllerNode(load_codec(), make_controller("smc"), DEFAULT, self.safety)
        self.t = 0.0
        self.counter = dict.fromkeys((*SENSOR_MSGS, "SAFE_ACK"), 0)
        self.last_frame: dict[str, bytearray] = {}
        self.last_good_send: dict[str, float] = {}
        self.prev_mode = self.node.mode
        self.acks_seen = 0
        self.err_hist = {m: [] for m in SENSOR_MSGS}
        self.good_now: set[str] = set()
        self.lim = DEFAULT.vehicle.tau_max

    # frames ---------------------------------------------------------------------------
    def _values(self, name, k):
        if name == "GNSS_POS":
            return {"GNSS_X": 8.0 + 0.001 * k, "GNSS_Y": 0.01 * k, "VALID_X": 1, "VALID_Y": 1}
        if name == "GNSS_HEAD":
            return {"GNSS_THETA": 1.5708, "VALID_THETA": 1}
        if name == "WHEEL_ENC":
            return {"ENC_L": 6, "ENC_R": 7, "VALID_L": 1, "VALID_R": 1}
        return {"REF_X": 10.0, "REF_Y": 0.1 * k}

    def _send(self, name, data, good):
        self.node.rx.feed_raw(CODEC.by_name[name].frame_id, data, self.t)
        if good:
            self.last_frame[name] = data
            self.last_good_send[name] = self.t
            self.good_now.add(name)

    def _fresh_frame(self, name):
        c = self.counter[name]
        self.counter[name] = (c + 1) % 15
        return CODEC.encode(name, self._values(name, int(self.t / T)), counter=c)

    def _scan(self, errors=()):
        self.prev_mode = self.node.mode
        self.prev_tau = self.node.tau
        acks_before = self.node.acks
        self.node.scan(self.t)
        self.acked = self.node.acks > acks_before
        for m in SENSOR_MSGS:  # the SM's window: entries from the scan it left NODATA
            if self.node.rx.sms[m].state is not SMState.NODATA:
                self.err_hist[m].append(m in errors)
        self.t = round(self.t + T, 9)
        self.scanned_good = self.good_now
        self.good_now = set()

    # rules ------------------------------------------------------------------------------
    @rule(groups=st.sets(st.sampled_from(SENSOR_MSGS)), n=st.integers(1, 10))
    def sensor_frames(self, groups, n):
        """n scans with fresh frames of the given messages (the others silent)."""
        for _ in range(n):
            for m in sorted(groups):
                self._send(m, self._fresh_frame(m), True)
            self._scan()

    @rule(n=st.integers(1, 30))
    def silence(self, n):
        for _ in range(n):
            self._scan()

    @rule(msg=st.sampled_from(SENSOR_MSGS), byte=st.integers(0, 7), bit=st.integers(0, 7))
    def corrupted_frame(self, msg, byte, bit):
        data = bytearray(self._fresh_frame(msg))
        data[byte] ^= 1 << bit
        self._send(msg, data, False)
        for m in SENSOR_MSGS:
            if m != msg:
                self._send(m, self._fresh_frame(m), True)
        self._scan(errors=(msg,))

    @precondition(lambda self: bool(self.last_frame))
    @rule(data=st.data())
    def replayed_frame(self, data):
        msg = data.draw(st.sampled_from(sorted(self.last_frame)))
        self._send(msg, bytearray(self.last_frame[msg]), False)
        self._scan()

    @rule(key_ok=st.booleans(), with_sensors=st.booleans())
    def acknowledge(self, key_ok, with_sensors):
        if with_sensors:
            for m in SENSOR_MSGS:
                self._send(m, self._fresh_frame(m), True)
        c = self.counter["SAFE_ACK"]
        self.counter["SAFE_ACK"] = (c + 1) % 15
        data = CODEC.encode("SAFE_ACK", {"ACK_REQ": 1, "ACK_KEY": ACK_KEY if key_ok else 1},
                            counter=c)
        self.node.rx.feed_raw(CODEC.by_name["SAFE_ACK"].frame_id, data, self.t)
        self._scan()

    # invariants -------------------------------------------------------------------------
    @invariant()
    def torques_finite_and_limited(self):
        tau = self.node.tau
        assert all(math.isfinite(v) and abs(v) <= self.lim + 1e-9 for v in tau)
        assert self.node.rx.internal == 0

    @invariant()
    def safe_state_is_left_only_by_an_accepted_acknowledge(self):
        if not hasattr(self, "acked"):
            return
        if self.prev_mode in (Mode.SAFE_STOP, Mode.SAFE_STOPPED) and not self.acked:
            assert self.node.mode in (Mode.SAFE_STOP, Mode.SAFE_STOPPED)
        if self.acked:
            # an acknowledge is accepted only with every sensor message fresh in that scan
            assert set(SENSOR_MSGS) <= self.scanned_good
            assert self.node.mode == Mode.RUN

    @invariant()
    def stopped_means_zero_torque_and_the_ramp_never_grows(self):
        if self.node.mode == Mode.SAFE_STOPPED:
            assert self.node.tau == (0.0, 0.0)
        if self.node.mode == Mode.SAFE_STOP and hasattr(self, "prev_tau") \
                and self.prev_mode == Mode.SAFE_STOP:
            assert all(abs(a) <= abs(b) + 1e-12 for a, b in zip(self.node.tau, self.prev_tau))

    @invariant()
    def a_lost_group_means_safe_state(self):
        """No good frame of a group's message for longer than the loss timeout (after the
        start-up grace) -> the node is in the safe state (or was never running)."""
        if not hasattr(self, "acked") or self.node.mode == Mode.INIT:
            return
        t_scan = round(self.t - T, 9)
        lim = self.safety.loss_timeout + 1e-9
        for _, (names, _) in GROUPS.items():
            for n in names:
                last = self.last_good_send.get(n, self.node.t_start)
                if t_scan - last > lim:
                    assert self.node.mode in (Mode.SAFE_STOP, Mode.SAFE_STOPPED), \
                        (n, t_scan, last, Mode.NAMES[self.node.mode])

    @invariant()
    def e2e_state_machine_bounds_errors(self):
        cfg = self.safety.sm
        for m in SENSOR_MSGS:
            sm = self.node.rx.sms[m]
            errs = sum(self.err_hist[m][-cfg.window:])
            if sm.state is SMState.VALID:
                assert sm.error_count <= cfg.max_error_valid
                assert errs <= cfg.max_error_valid
            if sm.state is SMState.NODATA:
                assert m not in self.last_good_send


ControllerNodeMachine.TestCase.settings = examples(25)
test_controller_node_state_machine = ControllerNodeMachine.TestCase


# -- safe state and recovery in the closed loop -----------------------------------------------
def _silence(messages, on):
    def hook(nodes):
        for m in messages:
            (nodes["plant"].silence.add if on else nodes["plant"].silence.discard)(m)
    return hook


#: The error RECOVER_S after the acknowledge must be below RECOVER_M [m]. Found by the
#: discovery run: GNSS silent at 2.21 s for 0.51 s (in E1's start-up, 0.83 m off), ack 0.36 s
#: later: the error was still 0.57 m 3 s after the ack (the first bound asked for < 0.5 m
#: then); re-run with 8 s, GNSS silent at 2.06 s for 0.69 s, ack 0.40 s later: 0.248 m 8 s
#: after the ack. A grid of 90 losses over the strategy's corners (both groups, onsets 1.5-2.5
#: s, 0.4-0.8 s long, acks 0.05-0.4 s after): worst 0.248 m after 8 s, 0.105 m after 12 s.
#: The estimator re-converges as well as the loop; E1's own start-up takes 3.2 s from 2 m.
RECOVER_S, RECOVER_M = 12.0, 0.2


@examples(6)
@given(group=st.sampled_from(("gnss", "wheels")), t_off=st.integers(150, 250),
       length=st.integers(15, 80), ack_after=st.integers(5, 40))
@example(group="gnss", t_off=221, length=51, ack_after=36)
@example(group="gnss", t_off=206, length=69, ack_after=40)
def test_sensor_group_loss_ends_in_safe_state_and_recovers_after_ack(group, t_off, length,
                                                                    ack_after):
    """Silence at t_off/100 s for length/100 s, ack ack_after/100 s after the restore:
    safe stop within 0.1 s + 1 scan, zero torque after the 0.5 s ramp, RUN after the ack,
    and RECOVER_S later the controller tracks again (error below RECOVER_M, torque not stuck
    at zero)."""
    _count("safe state + ack")
    s = SafetyConfig()
    t0, t1 = t_off / 100.0, (t_off + length) / 100.0
    t_ack = t1 + ack_after / 100.0
    msgs = GROUPS[group][0]
    ev = ((t0, _silence(msgs, True)), (t1, _silence(msgs, False)))
    res = run_hil(get_scenario("E1"), make_controller("ftc-fixed"), seed=1,
                  duration=t_ack + RECOVER_S, config=HilConfig(events=ev, acks=(t_ack,)))
    tr = res.run.trace
    t, modes = tr.t, res.modes
    assert modes.max() >= Mode.SAFE_STOP
    entry = t[np.argmax(modes >= Mode.SAFE_STOP)]
    assert t0 + s.loss_timeout - 1e-9 <= entry <= t0 + s.loss_timeout + 0.02
    after_ramp = (t >= entry + s.ramp_time + 1e-9) & (t < t_ack - 1e-9)
    assert np.all(tr.tau_cmd[after_ramp] == 0.0)
    assert np.all(modes[(t >= entry) & (t < t_ack - 1e-9)] >= Mode.SAFE_STOP)
    assert res.bus["acks"] == 1 and res.bus["internal_errors"] == 0
    tail = t >= t_ack + 0.1
    assert np.all(modes[tail] == Mode.RUN)
    e = np.hypot(tr.state[:, 0] - tr.ref[:, 0], tr.state[:, 1] - tr.ref[:, 1])
    assert np.abs(tr.tau_cmd[tail]).max() > 1.0
    assert e[-1] < RECOVER_M, (e[int(np.argmax(t >= t_ack))], e[-1])


# -- gaps of 1..20 frames on every protected periodic message, in the closed loop ----------
PROTECTED_PERIODIC = ("GNSS_POS", "GNSS_HEAD", "WHEEL_ENC", "REF_POINT", "TORQUE_CMD")


@examples(12)
@given(msg=st.sampled_from(PROTECTED_PERIODIC), gap=st.integers(1, 20),
       kind=st.sampled_from(("drop", "corrupt")))
@example(msg="GNSS_POS", gap=3, kind="drop")
@example(msg="GNSS_POS", gap=7, kind="corrupt")
@example(msg="TORQUE_CMD", gap=5, kind="drop")
def test_gap_of_n_frames_holds_or_stops_as_the_table_says(msg, gap, kind):
    """`gap` frames of `msg` dropped or corrupted from 0.60 s, over the virtual bus: the
    controller HOLDs for exactly ``stale_scans`` scans and stays out of the safe state when
    that is at most the 10 scans of the loss timeout, else safe-stops 0.11 s after the last
    fresh frame; the drive trips its watchdog exactly when ``drive_back`` says so
    (tests/test_hil_gaps.py holds both tables and their derivation; docs/hil.md)."""
    from test_hil_gaps import AGE_SCANS, drive_back, stale_scans  # noqa: I001

    from hil.can.busfaults import BusFaultSchedule

    _count("gap table")
    t0 = 0.6
    sched = BusFaultSchedule.from_dict(
        {"bus": [{"kind": kind, "message": msg, "start": t0, "end": t0 + gap * T - 1e-3}]},
        CODEC.by_name)
    res = run_hil(get_scenario("E3"), make_controller("pid"), seed=2, duration=t0 + 0.5,
                  config=HilConfig(bus_faults=sched))
    b = res.bus
    assert b["injected"][kind] == gap and b["internal_errors"] == 0
    assert b["e2e_errors"]["wrong_sequence"] == b["e2e_resyncs"] <= 1
    modes = res.modes
    if msg == "TORQUE_CMD":
        trips = (drive_back(kind, gap) + 1) * T > SafetyConfig().drive_timeout + 1e-9
        assert b["drive_timeouts"] == int(trips), (b["drive_timeouts"], trips)
        assert b["safe_state_entries"] == 0  # the controller cannot see the drive's side
        return
    stale = stale_scans(kind, gap)
    hold = np.flatnonzero(modes == Mode.HOLD)
    k0 = round(t0 / T)
    if stale <= AGE_SCANS:
        assert b["safe_state_entries"] == 0 and b["controller_mode"] == "RUN"
        assert list(hold) == list(range(k0, k0 + stale)), (hold, stale)
    else:
        entry = int(np.argmax(modes >= Mode.SAFE_STOP))
        assert entry == k0 + AGE_SCANS, entry
        assert b["safe_state_entries"] == 1


def _recovery_error(controller: str, t_off: float, length: float, ack_after: float) -> float:
    """The position error RECOVER_S after the acknowledge of a GNSS silence in E1, seed 1."""
    t0, t1 = t_off, t_off + length
    t_ack = t1 + ack_after
    msgs = GROUPS["gnss"][0]
    ev = ((t0, _silence(msgs, True)), (t1, _silence(msgs, False)))
    res = run_hil(get_scenario("E1"), make_controller(controller), seed=1,
                  duration=t_ack + RECOVER_S, config=HilConfig(events=ev, acks=(t_ack,)))
    tr = res.run.trace
    return float(np.hypot(tr.state[-1, 0] - tr.ref[-1, 0], tr.state[-1, 1] - tr.ref[-1, 1]))


@pytest.mark.parametrize("controller", ["ftc", "ftc-fixed"])
def test_regression_ftc_recovers_from_a_long_gnss_silence_in_its_start_up(controller):
    """Found by the property above (its local database) after the torque filter of f155d1b:
    restarted after a 0.79 s GNSS silence at 1.5 s of E1's start-up (ack 0.30 s after), the
    ftc (float and program alike) entered a +-40 N m limit cycle and was 1.6 m off 12 s after
    the ack. The cause: the law's integral wound up to its clamp while the demand sat beyond
    +-tau_max (the anti-windup held it only while the rate limit acted); it now holds while
    the clip acts too (docs/ftc.md §5, "Restart"): 0.068 m (ftc), 0.069 m (ftc-fixed)."""
    assert _recovery_error(controller, 1.50, 0.79, 0.30) < RECOVER_M
