"""The nodes of the HIL bus: planner, plant, controller (the PLC), operator, fault injector.

Nodes do not own time: the harness (``hil.can.harness``) calls them in a fixed order on a
simulated clock (lockstep) or on the wall clock (real time). A node hands frames to the
harness (``Outbox``), which passes them through the fault injector onto the python-can bus;
received frames are fed to a node's ``Receiver``, whose ``feed`` never raises: malformed
frames are counted and dropped, and any unexpected exception in the decode path is counted
under ``internal`` (a listener that raises would otherwise stop a ``can.Notifier``).

Controller safe state (docs/hil.md, "Safe state"): a sensor group (GNSS = GNSS_POS +
GNSS_HEAD, wheels = WHEEL_ENC, reference = REF_POINT) without a fresh VALID frame for longer
than ``SafetyConfig.loss_timeout`` (0.1 s) puts the controller into SAFE_STOP: the torque
commands ramp linearly from their last value to zero over ``ramp_time`` (0.5 s), then
SAFE_STOPPED with TQ_ENABLE = 0. The mode and the reason are in CTRL_STATUS. Only a VALID
SAFE_ACK frame with the key, received while every group is fresh again, returns to RUN (the
controller program restarts from reset, as a PLC FB after passivation).
"""

from __future__ import annotations

import heapq
import math
from collections import deque
from dataclasses import dataclass, field

import can
import numpy as np

from firmware_model.interface import Measurement, Reference
from hil.can.busfaults import BusFaultSchedule
from hil.can.codec import MALFORMED_KINDS, Codec, MalformedFrame
from hil.can.e2e import (
    ERROR_STATUSES,
    MAX_DELTA,
    E2EChecker,
    E2EStateMachine,
    SMConfig,
    SMState,
    Status,
    is_good,
    protect,
)
from hil.sim.plants import make_plant, truth_of
from hil.sim.sensors import SensorSuite

__all__ = ["SafetyConfig", "Mode", "Receiver", "PlannerNode", "PlantNode", "ControllerNode",
           "OperatorNode", "FaultInjector", "ACK_KEY", "GROUPS"]

ACK_KEY = 0xA55A
#: sensor group -> messages, and its SAFE_REASON bit
GROUPS = {"gnss": (("GNSS_POS", "GNSS_HEAD"), 1), "wheels": (("WHEEL_ENC",), 2),
          "reference": (("REF_POINT",), 4)}


class Mode:
    INIT, RUN, HOLD, SAFE_STOP, SAFE_STOPPED = range(5)
    NAMES = ("INIT", "RUN", "HOLD", "SAFE_STOP", "SAFE_STOPPED")


@dataclass(frozen=True)
class SafetyConfig:
    #: a group without fresh VALID data for longer than this is lost [s]
    loss_timeout: float = 0.1
    #: torque ramp from the last command to zero [s]
    ramp_time: float = 0.5
    #: the drive applies zero torque without a VALID torque frame for this long [s]
    drive_timeout: float = 0.05
    sm: SMConfig = field(default_factory=SMConfig)
    #: the drive's E2E receiver of TORQUE_CMD, chosen so that the watchdog is the only timing
    #: rule at the drive (docs/hil.md, "The drive's margin"): up to 4 lost frames in a row
    #: are OK_SOME_LOST (MaxDeltaCounter 5), and the state machine stays VALID while one OK
    #: frame is in its window of 5 periods, i.e. up to drive_timeout / T - 1 = 4 lost frames
    drive_max_delta: int = 4
    drive_sm: SMConfig = field(default_factory=lambda: SMConfig(min_ok_valid=1))


class Counter:
    """Alive counters per message, 0..14."""

    def __init__(self):
        self.c: dict[str, int] = {}

    def next(self, name: str) -> int:
        v = self.c.get(name, -1)
        v = (v + 1) % 15
        self.c[name] = v
        return v


class Outbox:
    """Frames a node wants to send this tick, as can.Message (the harness sends them)."""

    def __init__(self, codec: Codec, node: str):
        self.codec = codec
        self.node = node
        self.counter = Counter()
        self.frames: list[tuple[str, can.Message]] = []

    def put(self, name: str, values: dict, t: float) -> None:
        spec = self.codec.by_name[name]
        data = self.codec.encode(name, values, self.counter.next(name) if spec.e2e else None)
        self.frames.append((name, can.Message(arbitration_id=spec.frame_id, data=data,
                                              is_extended_id=False, timestamp=t)))

    def take(self) -> list[tuple[str, can.Message]]:
        out, self.frames = self.frames, []
        return out


class Receiver:
    """Checks and decodes received frames for one node; ``feed`` never raises.

    ``periodic``: messages with a state machine; ``sporadic``: event messages (SAFE_ACK),
    checked per frame only. Once per scan ``end_scan`` updates the state machines and returns
    the fresh values: messages with an OK frame this scan whose state machine is VALID.
    """

    def __init__(self, codec: Codec, periodic=(), sporadic=(), period: float = 0.01,
                 sm: SMConfig | None = None, max_delta: int = MAX_DELTA):
        sm = sm or SMConfig()
        self.codec = codec
        self.names = set(periodic) | set(sporadic)
        self.periodic = tuple(periodic)
        self.sporadic = tuple(sporadic)
        self.checkers = {}
        for n in self.names:
            spec = codec.by_name[n]
            if spec.e2e:
                gap = 0.5 * period if n in self.periodic else 0.0
                self.checkers[n] = E2EChecker(spec.data_id, codec.data_ids, min_gap=gap,
                                              max_delta=max_delta)
        self.sms = {n: E2EStateMachine(sm) for n in self.periodic}
        self.status_counts = {s.value: 0 for s in Status}
        self.malformed = dict.fromkeys(MALFORMED_KINDS, 0)
        self.received = 0
        self.ignored = 0
        self.internal = 0
        self._pending: dict[str, dict] = {}
        self._ok: set[str] = set()
        self._err: set[str] = set()

    @property
    def lost_frames(self) -> int:
        return sum(c.lost for c in self.checkers.values())

    @property
    def resyncs(self) -> int:
        """WRONG_SEQUENCE frames the checkers resynchronised on (docs/hil.md)."""
        return sum(c.resyncs for c in self.checkers.values())

    def feed(self, msg: can.Message, t: float) -> None:
        self.received += 1
        try:
            self._feed(msg, t)
        except Exception:  # noqa: BLE001 - the receive path must never stop
            self.internal += 1

    def feed_raw(self, frame_id: int, data, t: float, dlc: int | None = None,
                 is_extended: bool = False, is_remote: bool = False) -> None:
        """The receive path without a can.Message (the fast fuzz path)."""
        self.received += 1
        try:
            self._handle(frame_id, data, len(data) if dlc is None else dlc, is_extended,
                         is_remote, False, t)
        except Exception:  # noqa: BLE001
            self.internal += 1

    def _feed(self, msg: can.Message, t: float) -> None:
        self._handle(msg.arbitration_id, msg.data, msg.dlc, msg.is_extended_id,
                     msg.is_remote_frame, msg.is_error_frame, t)

    def _handle(self, frame_id, data, dlc, is_ext, is_rtr, is_err, t) -> None:
        codec = self.codec
        try:
            spec = codec.lookup(frame_id, dlc, is_extended=is_ext, is_remote=is_rtr,
                                is_error=is_err)
        except MalformedFrame as exc:
            self.malformed[exc.kind] += 1
            return
        name = spec.name
        if name not in self.names:
            self.ignored += 1
            return
        if len(data) != spec.length:
            self.malformed["wrong_dlc"] += 1
            return
        chk = self.checkers.get(name)
        if chk is not None:
            status = chk.check(data, t)
            self.status_counts[status.value] += 1
            if status in ERROR_STATUSES:
                self._err.add(name)
                return
            if not is_good(status):  # REPEATED: no new data
                return
        try:
            values = codec.decode_values(spec, data)
        except MalformedFrame as exc:
            self.malformed[exc.kind] += 1
            self._err.add(name)
            return
        self._pending[name] = values
        self._ok.add(name)

    def end_scan(self) -> dict[str, dict]:
        fresh = {}
        for n in self.periodic:
            ok = n in self._ok
            state = self.sms[n].update(ok, n in self._err)
            if ok and state is SMState.VALID:
                fresh[n] = self._pending[n]
        for n in self.sporadic:
            if n in self._ok:
                fresh[n] = self._pending[n]
        self._pending = {}
        self._ok = set()
        self._err = set()
        return fresh

    def state(self, name: str) -> SMState:
        return self.sms[name].state

    def stats(self) -> dict:
        return {"received": self.received, "ignored": self.ignored, "internal": self.internal,
                "status": dict(self.status_counts), "malformed": dict(self.malformed),
                "lost_frames": self.lost_frames, "resyncs": self.resyncs}


# --------------------------------------------------------------------------------------------
class PlannerNode:
    """Sends the reference point of each scan (REF_POINT)."""

    def __init__(self, codec: Codec, trajectory):
        self.traj = trajectory
        self.out = Outbox(codec, "PLANNER")
        self.silent = False

    def publish(self, t: float):
        xr, yr, dxr, dyr, _, _ = self.traj.pva(t)
        if not self.silent:
            self.out.put("REF_POINT", {"REF_X": xr, "REF_Y": yr}, t)
        return (xr, yr), math.atan2(dyr, dxr)


class OperatorNode:
    """Sends SAFE_ACK frames at scripted times (the operator's acknowledge button)."""

    def __init__(self, codec: Codec, ack_times=(), key: int = ACK_KEY):
        self.out = Outbox(codec, "OPERATOR")
        self.pending = sorted(float(a) for a in ack_times)
        self.key = key

    def acknowledge(self, t: float) -> None:
        self.out.put("SAFE_ACK", {"ACK_REQ": 1, "ACK_KEY": self.key}, t)

    def publish(self, t: float) -> None:
        while self.pending and self.pending[0] <= t + 1e-9:
            self.pending.pop(0)
            self.acknowledge(t)


class PlantNode:
    """The simulated vehicle at its fine step, the sensors with their faults, the drive.
    ``plant``: which model (``hil.sim.plants``: "paper", the design model, or "truth").

    ``publish(t)`` samples the sensors on the true state (period start) and queues
    GNSS_POS, GNSS_HEAD and WHEEL_ENC; ``substep(t)`` applies the latest VALID torque through
    the actuator model (saturation, then the scheduled efficiency of the period) for one
    plant step. No VALID torque frame for ``drive_timeout``: zero torque (the drive's own
    watchdog). ``silence`` holds message names the plant stops sending (tests).
    """

    def __init__(self, codec: Codec, scenario, controller_name: str, seed: int, params,
                 safety: SafetyConfig, plant: str = "paper"):
        self.params = params
        self.faults = scenario.faults_for(controller_name)
        self.plant = make_plant(plant, params, (*scenario.initial_pose, 0.0, 0.0, 0.0),
                                truth_of(scenario))
        self.sensors = SensorSuite(params, self.faults, scenario.channel_scales(params), seed)
        self.out = Outbox(codec, "PLANT")
        self.rx = Receiver(codec, periodic=("TORQUE_CMD",), period=params.timing.controller_period,
                           sm=safety.drive_sm, max_delta=safety.drive_max_delta)
        self.safety = safety
        self.tau = (0.0, 0.0)
        self.eta = (1.0, 1.0)
        self.last_torque_t = None
        self.drive_timeouts = 0
        self._timed_out = False
        self.silence: set[str] = set()
        self._got = True
        self._torque_id = codec.by_name["TORQUE_CMD"].frame_id
        self.last_meas: Measurement | None = None

    def publish(self, t: float) -> Measurement:
        m = self.sensors.sample(t, self.plant.x)
        self.last_meas = m
        self.eta = self.faults.eta(t)
        v = m.valid
        put = self.out.put
        if "GNSS_POS" not in self.silence:
            put("GNSS_POS", {"GNSS_X": m.x, "GNSS_Y": m.y, "VALID_X": int(v[0]),
                             "VALID_Y": int(v[1])}, t)
        if "GNSS_HEAD" not in self.silence:
            put("GNSS_HEAD", {"GNSS_THETA": m.theta, "VALID_THETA": int(v[2])}, t)
        if "WHEEL_ENC" not in self.silence:
            put("WHEEL_ENC", {"ENC_L": m.count_l, "ENC_R": m.count_r, "VALID_L": int(v[3]),
                              "VALID_R": int(v[4])}, t)
        return m

    def receive(self, msgs, t: float, scan_boundary: bool) -> None:
        # one state machine update per period: when torque frames came, or at the boundary
        # that ends a period without any (NONEWDATA), *before* the frames of the new period
        # are fed. Lockstep sends the next frame at that boundary: before, the NONEWDATA
        # entry of the last period of a gap was skipped (n lost frames were n - 1 entries)
        if scan_boundary:
            if not self._got:
                self.rx.end_scan()
            self._got = False
        mine = False
        for msg in msgs:
            self.rx.feed(msg, t)
            mine = mine or msg.arbitration_id == self._torque_id
        if mine:
            self._got = True
            fresh = self.rx.end_scan()
            tq = fresh.get("TORQUE_CMD")
            if tq is not None:
                self.last_torque_t = t
                self.tau = ((tq["TAU_L"], tq["TAU_R"]) if tq["TQ_ENABLE"] else (0.0, 0.0))
                self._timed_out = False

    def substep(self, t: float) -> tuple[float, float]:
        if self.last_torque_t is None or t - self.last_torque_t > self.safety.drive_timeout \
                + 1e-9:
            if not self._timed_out and self.last_torque_t is not None:
                self.drive_timeouts += 1
            self._timed_out = self.last_torque_t is not None
            tau = (0.0, 0.0)
        else:
            tau = self.tau
        return self.plant.step_command(tau[0], tau[1], self.eta[0], self.eta[1], 1)


class ControllerNode:
    """The PLC: latch the process image from the latest VALID frames, one controller step,
    write TORQUE_CMD, CTRL_STATUS and CTRL_DIAG (see the module docstring for the safe state).
    """

    def __init__(self, codec: Codec, controller, params, safety: SafetyConfig):
        self.ctrl = controller
        self.safety = safety
        self.T = params.timing.controller_period
        self.out = Outbox(codec, "CTRL")
        self.rx = Receiver(codec, periodic=("GNSS_POS", "GNSS_HEAD", "WHEEL_ENC", "REF_POINT"),
                           sporadic=("SAFE_ACK",), period=self.T, sm=safety.sm)
        controller.reset()
        self.values = [0.0, 0.0, 0.0, 0, 0]
        self.ref = None
        self.last_fresh: dict[str, float] = {}
        self.mode = Mode.INIT
        self.reason = 0
        self.tau = (0.0, 0.0)
        self.tau_entry = (0.0, 0.0)
        self.t_entry = 0.0
        self.t_start: float | None = None
        self.scan_count = 0
        self.safe_time = 0.0
        self.hold_time = 0.0
        self.safe_entries = 0
        self.acks = 0
        self.acks_rejected = 0
        self.timeouts = 0
        self._lost_prev: set[str] = set()
        self.events: list[tuple[float, str]] = []
        self.last_meas = None
        self.est: dict = {}

    def feed(self, msgs, t: float) -> None:
        for msg in msgs:
            self.rx.feed(msg, t)

    def _lost(self, t: float) -> set[str]:
        lost = set()
        lim = self.safety.loss_timeout + 1e-9
        for group, (names, _) in GROUPS.items():
            for n in names:
                last = self.last_fresh.get(n, self.t_start)
                if t - last > lim:
                    lost.add(group)
        return lost

    # long function: one PLC scan of the controller node in order (receive, E2E checks, the
    # safe-state machine, the controller, send), as docs/hil.md describes the scan
    def scan(self, t: float) -> tuple[float, float]:
        if self.t_start is None:
            self.t_start = t
        fresh = self.rx.end_scan()
        v = self.values
        valid = [False] * 5
        for n in fresh:
            self.last_fresh[n] = t
        p = fresh.get("GNSS_POS")
        if p is not None:
            v[0], v[1] = p["GNSS_X"], p["GNSS_Y"]
            valid[0], valid[1] = bool(p["VALID_X"]), bool(p["VALID_Y"])
        h = fresh.get("GNSS_HEAD")
        if h is not None:
            v[2] = h["GNSS_THETA"]
            valid[2] = bool(h["VALID_THETA"])
        w = fresh.get("WHEEL_ENC")
        if w is not None:
            v[3], v[4] = int(w["ENC_L"]), int(w["ENC_R"])
            valid[3], valid[4] = bool(w["VALID_L"]), bool(w["VALID_R"])
        r = fresh.get("REF_POINT")
        if r is not None:
            self.ref = Reference(r["REF_X"], r["REF_Y"])
        meas = Measurement(v[0], v[1], v[2], v[3], v[4], tuple(valid))
        self.last_meas = meas
        lost = self._lost(t)
        for g in lost - self._lost_prev:
            self.timeouts += 1
            self.events.append((t, f"timeout {g}"))
        self._lost_prev = lost
        ack = fresh.get("SAFE_ACK")
        ack_ok = ack is not None and ack["ACK_REQ"] == 1 and ack["ACK_KEY"] == ACK_KEY
        ack_rejected = False
        have_all = all(n in self.last_fresh for n in self.rx.periodic) and self.ref is not None
        if self.mode in (Mode.SAFE_STOP, Mode.SAFE_STOPPED):
            self.safe_time += self.T
            self.reason |= sum(GROUPS[g][1] for g in lost)
            if ack_ok:
                if not lost and all(n in fresh for n in self.rx.periodic):
                    self.acks += 1
                    self.events.append((t, "acknowledged"))
                    self.ctrl.reset()
                    self.mode = Mode.RUN
                    self.reason = 0
                else:
                    self.acks_rejected += 1
                    ack_rejected = True
        elif ack is not None:
            self.acks_rejected += 1
            ack_rejected = True
        if self.mode in (Mode.INIT, Mode.RUN, Mode.HOLD):
            if lost and (self.mode != Mode.INIT or t - self.t_start > self.safety.loss_timeout):
                self.mode = Mode.SAFE_STOP
                self.safe_entries += 1
                self.reason = sum(GROUPS[g][1] for g in lost)
                self.t_entry = t
                self.tau_entry = self.tau
                self.events.append((t, "safe stop " + ",".join(sorted(lost))))
            elif not have_all:
                self.mode = Mode.INIT
                self.tau = (0.0, 0.0)
            else:
                u = self.ctrl.step(meas, self.ref)
                self.tau = (float(u[0]), float(u[1]))
                self.mode = Mode.RUN if all(n in fresh for n in self.rx.periodic) \
                    else Mode.HOLD
        if self.mode == Mode.SAFE_STOP:
            k = max(0.0, 1.0 - (t - self.t_entry) / self.safety.ramp_time)
            self.tau = (self.tau_entry[0] * k, self.tau_entry[1] * k)
            if k == 0.0:
                self.mode = Mode.SAFE_STOPPED
                self.events.append((t, "safe stopped"))
        elif self.mode == Mode.SAFE_STOPPED:
            self.tau = (0.0, 0.0)
        elif self.mode == Mode.HOLD:
            self.hold_time += self.T
        enable = int(self.mode in (Mode.RUN, Mode.HOLD, Mode.SAFE_STOP))
        self.out.put("TORQUE_CMD", {"TAU_L": self.tau[0], "TAU_R": self.tau[1],
                                    "TQ_ENABLE": enable}, t)
        est = self.ctrl.estimates() if self.mode in (Mode.RUN, Mode.HOLD) else self.est
        self.est = est
        self._status(t, est, ack_rejected)
        self.scan_count += 1
        return self.tau

    def _status(self, t: float, est: dict, ack_rejected: bool) -> None:
        flags = 0
        f = est.get("flags")
        if f is not None:
            for i, x in enumerate(np.asarray(f).ravel()[:8]):
                if x > 0.5:
                    flags |= 1 << i
        st = self.rx.state
        self.out.put("CTRL_STATUS", {
            "MODE": self.mode, "SAFE_REASON": self.reason,
            "OVERFLOW": int(float(est.get("overflow", 0.0)) > 0.0),
            "ACK_REJECTED": int(ack_rejected), "FAULT_FLAGS": flags,
            # the controller's fault-tolerance mode (FTC.mode: 0 normal, 1 degraded, 2 stop)
            "FTC_MODE": min(2, max(0, int(round(float(est.get("mode", 0.0)))))),
            "E2E_REF": int(st("REF_POINT")), "E2E_POS": int(st("GNSS_POS")),
            "E2E_HEAD": int(st("GNSS_HEAD")), "E2E_WHEEL": int(st("WHEEL_ENC")),
            "SCAN": self.scan_count & 0xFFFF}, t)
        avail = 0
        eta = est.get("eta_hat")
        if eta is None and "eta_hat_0" in est:
            eta = (est["eta_hat_0"], est["eta_hat_1"])
        d = est.get("d_hat")
        if d is None and "d_hat_0" in est:
            d = (est["d_hat_0"], est["d_hat_1"])
        vals = {}
        if eta is not None:
            avail |= 1
            vals["ETA_HAT_L"], vals["ETA_HAT_R"] = float(eta[0]), float(eta[1])
        if d is not None:
            avail |= 2
            vals["D_HAT_0"], vals["D_HAT_1"] = float(d[0]), float(d[1])
        vals["DIAG_AVAIL"] = avail
        self.out.put("CTRL_DIAG", vals, t)

    def stats(self) -> dict:
        return {"controller_mode": Mode.NAMES[self.mode], "safe_state_entries": self.safe_entries,
                "time_in_safe_state_s": round(self.safe_time, 6),
                "time_in_hold_s": round(self.hold_time, 6), "acks": self.acks,
                "acks_rejected": self.acks_rejected, "timeouts": self.timeouts,
                "scans": self.scan_count}


# --------------------------------------------------------------------------------------------
class FaultInjector:
    """Bus faults on the path from a sender to the bus (``BusFaultSchedule``).

    ``submit(name, msg, node, t)`` takes a frame a node sends; ``due(t)`` returns the frames
    to put on the bus now (in order), including babble frames. python-can's virtual bus has
    no error states, no arbitration and no bus-off: ``bus_off`` periods and ``block``-ing
    babblers are modelled here by discarding the frames that would not get through.
    """

    def __init__(self, schedule: BusFaultSchedule, codec: Codec, seed: int = 0,
                 tick: float = 0.001):
        self.faults = schedule.faults
        self.codec = codec
        self.rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(5)[4])
        self.tick = tick
        self._heap: list = []
        self._seq = 0
        self.history: dict[str, deque] = {}
        self.frozen: dict[int, bytes] = {}
        self.held: dict[str, tuple] = {}
        self.injected = {k: 0 for k in ("drop", "delay", "duplicate", "reorder", "corrupt",
                                        "replay", "freeze", "babble", "bus_off", "blocked")}
        self._babble_next: dict[int, float] = {}

    @property
    def dropped(self) -> int:
        return self.injected["drop"] + self.injected["bus_off"] + self.injected["blocked"]

    def _push(self, t: float, msg: can.Message, sender) -> None:
        heapq.heappush(self._heap, (round(t / self.tick), self._seq, msg, sender))
        self._seq += 1

    def _p(self, f) -> bool:
        return f.probability >= 1.0 or float(self.rng.random()) < f.probability

    def submit(self, name: str, msg: can.Message, sender, node: str, t: float) -> None:
        hist = self.history.setdefault(name, deque(maxlen=64))
        original = bytes(msg.data)
        release = t
        extra: list[bytes] = []
        for n, f in enumerate(self.faults):
            if not f.active(t):
                if f.kind == "freeze":
                    self.frozen.pop(n, None)
                continue
            k = f.kind
            if k == "bus_off":
                if f.node is None or f.node == node:
                    self.injected["bus_off"] += 1
                    hist.append(original)
                    return
                continue
            if k == "babble":
                if f.block and msg.arbitration_id > f.frame_id:
                    self.injected["blocked"] += 1
                    hist.append(original)
                    return
                continue
            if not f.applies(name):
                continue
            if k == "freeze":
                if n not in self.frozen:
                    self.frozen[n] = hist[-1] if hist else original
                msg.data = bytearray(self.frozen[n])
                self.injected["freeze"] += 1
                continue
            if not self._p(f):
                continue
            if k == "drop":
                self.injected["drop"] += 1
                hist.append(original)
                return
            if k == "delay":
                release = max(release, t + f.delay)
                self.injected["delay"] += 1
            elif k == "duplicate":
                extra.append(bytes(msg.data))
                self.injected["duplicate"] += 1
            elif k == "replay":
                if len(hist) >= f.age:
                    extra.append(hist[-f.age])
                    self.injected["replay"] += 1
            elif k == "corrupt":
                msg.data = self.corrupt(bytearray(msg.data), f, name)
                self.injected["corrupt"] += 1
            elif k == "reorder":
                if name not in self.held:
                    self.held[name] = (msg, sender)
                    self.injected["reorder"] += 1
                    hist.append(original)
                    return
        hist.append(original)
        self._push(release, msg, sender)
        for data in extra:
            self._push(release, can.Message(arbitration_id=msg.arbitration_id, data=data,
                                            is_extended_id=False, timestamp=t), sender)
        held = self.held.pop(name, None)
        if held is not None:  # a held frame goes out after the next one: swapped
            self._push(release, held[0], held[1])

    def corrupt(self, data: bytearray, f, name: str) -> bytearray:
        counter = data[1] & 0x0F
        if f.bytes:
            for i in self.rng.choice(len(data), size=f.bytes, replace=False):
                old = data[i]
                new = int(self.rng.integers(0, 255))
                data[int(i)] = new if new < old else new + 1  # always a different byte
        else:
            for b in self.rng.choice(8 * len(data), size=f.bits, replace=False):
                data[int(b) // 8] ^= 1 << (int(b) % 8)
        spec = self.codec.by_name[name]
        if f.valid_crc and spec.e2e:
            protect(data, spec.data_id, counter)
        return data

    def due(self, t: float, babble_sender=None) -> list[tuple[can.Message, object]]:
        now = round(t / self.tick)
        out = []
        for n, f in enumerate(self.faults):
            if f.kind == "babble" and f.active(t):
                nxt = self._babble_next.setdefault(n, t)
                while nxt <= t + 1e-12:
                    data = bytes(self.rng.integers(0, 256, size=int(self.rng.integers(0, 9)),
                                                   dtype=np.uint8))
                    out.append((can.Message(arbitration_id=f.frame_id, data=data,
                                            is_extended_id=False, timestamp=t), babble_sender))
                    self.injected["babble"] += 1
                    nxt += 1.0 / f.rate
                self._babble_next[n] = nxt
        while self._heap and self._heap[0][0] <= now:
            _, _, msg, sender = heapq.heappop(self._heap)
            msg.timestamp = t
            out.append((msg, sender))
        return out


def open_bus(interface: str, channel, **kw) -> can.BusABC:
    if interface == "virtual":
        return can.Bus(interface="virtual", channel=channel, preserve_timestamps=True,
                       rx_queue_size=0, **kw)
    return can.Bus(interface=interface, channel=channel, **kw)


def percentiles(x) -> dict:
    if len(x) == 0:
        return {}
    a = np.asarray(x) * 1e3
    return {"p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)),
            "max_ms": float(a.max()), "mean_ms": float(a.mean())}
