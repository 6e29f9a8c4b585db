"""HIL nodes in separate processes: the controller on its own node, in lockstep over SYNC
(docs/socketcan.md; issue 18).

``tmv-ftc hil --nodes LIST`` runs only the listed nodes in this process (``NODES``; the
default is all of them, the one-process harness of ``hil.can.harness``). Two splits:

* **the controller node** (``--nodes controller``): ``run_controller_node``. It latches the
  frames it receives, and on each valid SYNC (0x010) runs exactly one scan of the
  ``ControllerNode`` at the SYNC's time t_k = SYNC_SCAN * SYNC_PERIOD (``--controller-clock
  sync``), or on its own timer every period (``--controller-clock local``, real time only),
  and sends TORQUE_CMD, CTRL_STATUS and CTRL_DIAG. It stops after the scan at
  ``--duration``, or when no frame came for ``--idle-timeout`` seconds, and prints its own
  statistics.
* **the plant side** (``--nodes planner,plant[,operator][,injector]``): the harness's
  ``run_hil`` with ``ExternalController`` in place of the controller node. Each period,
  after the sensor and reference frames, it sends SYNC (on the plant's socket, so the plant's
  receiver never sees it) and, in lockstep, waits for the answering TORQUE_CMD for at most
  ``--sync-timeout`` seconds before the plant advances, and for the rest of the answer
  (CTRL_STATUS, CTRL_DIAG) as long: the frames that came with the first answer (within half
  the timeout after the torque) are the answer from then on, so a PLC that sends no
  CTRL_DIAG costs that wait once, and a stalled controller never desynchronises it.
  So the frames the plant receives, and the simulated times at which the
  controller sees its frames, are those of the one-process run: the run is bit-identical
  (``tests/test_vcan.py``, ``tests/test_hil_remote.py``). In real time it sends SYNC half a
  period after the sensors, where the one-process harness scans, and never waits.

No answer to the first SYNC within ``--sync-timeout``: ``NoControllerError``, "no controller
on the bus (waited N ms for TORQUE_CMD 0x110)", exit status ``EXIT_NO_CONTROLLER`` (4). After
the controller has answered once, ``LOST_AFTER`` SYNCs in a row without an answer stop the
run the same way (the drive's watchdog has long zeroed the torque by then); single misses
are counted (``sync.timeouts``) and the plant goes on.

Decisions (docs/socketcan.md): the fault injector does not act on SYNC (the clock master is
the bench itself); a SYNC with an E2E error is not answered (counted in ``sync_errors``);
the plant side's JSON reports the controller's mode, safe-state entries and time and its
acknowledges as CTRL_STATUS tells them (the controller's own JSON has its receiver's
statistics); frames a bus fault delays past the SYNC reach the controller at the next SYNC.
"""

from __future__ import annotations

import math
import time

import can

from firmware_model.controllers import make_controller
from firmware_model.params import DEFAULT
from hil.can.bus_errors import BusErrorLog, CanBusOffError
from hil.can.codec import Codec, HilCanError, MalformedFrame, load_codec
from hil.can.e2e import E2EChecker, Status, is_good
from hil.can.logs import open_log
from hil.can.nodes import ControllerNode, Mode, Outbox, Receiver, SafetyConfig, open_bus
from hil.can.nodes import percentiles as _percentiles
from hil.can.st_controller import make_st_controller

__all__ = ["NODES", "EXIT_NO_CONTROLLER", "LOST_AFTER", "NoControllerError", "parse_nodes",
           "ExternalController", "ExternalName", "run_controller_node", "make_node_controller",
           "sync_frame"]

NODES = ("planner", "plant", "operator", "injector", "controller")
#: exit status of ``tmv-ftc hil`` when no controller answers on the bus
EXIT_NO_CONTROLLER = 4
#: SYNCs in a row without an answer, after a first answer, that end the run
LOST_AFTER = 10
SEND_TIMEOUT = 0.05
#: receive queue of the controller node's sockets [bytes] (a CAN frame takes ~1 KB of it)
RCVBUF = 8 * 1024 * 1024
#: seconds a controller node waits for its first SYNC (the plant side may start later)
FIRST_SYNC_WAIT = 60.0
#: seconds the controller node waits for a SYNC to reach its data socket too
SETTLE = 0.05
#: an extended id nobody sends: a receive filter on it lets nothing through
NOTHING = 0x1FFFFFFF
ANSWER = ("TORQUE_CMD", "CTRL_STATUS", "CTRL_DIAG")


class NoControllerError(HilCanError, TimeoutError):
    """No TORQUE_CMD answered the SYNCs (the message names the wait and the frame id)."""


def parse_nodes(text: str | None) -> frozenset:
    """The node set of ``--nodes`` (comma-separated); ``ValueError`` names what is allowed."""
    if text is None:
        return frozenset(NODES)
    names = [n.strip() for n in text.split(",") if n.strip()]
    bad = [n for n in names if n not in NODES]
    if bad or not names:
        raise ValueError(f"--nodes: expected a comma-separated subset of {', '.join(NODES)}, "
                         f"got {text!r}")
    nodes = frozenset(names)
    if nodes == {"controller"}:
        return nodes
    if not {"plant", "planner"} <= nodes:
        raise ValueError(f"--nodes {text!r}: the supported splits are all nodes, 'controller' "
                         "alone, and the plant side 'planner,plant[,operator][,injector]' "
                         "(the plant and the planner share the bench's clock)")
    return nodes


def sync_frame(codec: Codec, k: int, period: float, counter: int, t: float) -> can.Message:
    data = codec.encode("SYNC", {"SYNC_SCAN": k, "SYNC_PERIOD": int(round(period * 1e6))},
                        counter)
    return can.Message(arbitration_id=codec.by_name["SYNC"].frame_id, data=data,
                       is_extended_id=False, timestamp=t)


class ExternalName:
    """Stands in for the controller object on the plant side: the name selects the
    scenario's faults (``Scenario.faults_for``) and goes into the JSON; no estimates."""

    gain_source = "external"

    def __init__(self, name: str):
        self.name = name

    def reset(self) -> None:
        pass

    def estimates(self) -> dict:
        return {}


class _Taps:
    """``ctrl.rx`` of the plant side: the real-time harness feeds the controller's socket
    here; it records answer frames and keeps an empty receiver's statistics (the plant side
    has no controller receiver)."""

    def __init__(self, owner, codec: Codec):
        self.owner = owner
        self.empty = Receiver(codec)

    def feed(self, msg, t) -> None:
        self.owner._seen(msg, t)

    def stats(self) -> dict:
        return self.empty.stats()

    def state(self, name):
        return self.empty.state(name)


class ExternalController:
    """The controller node as the plant side sees it: SYNC out, the answer in (module
    docstring). Has the attributes of ``ControllerNode`` that ``run_hil`` reads."""

    def __init__(self, codec: Codec, params, sync_timeout: float = 1.0,
                 settle: float = 0.05):
        self.codec = codec
        self.T = params.timing.controller_period
        self.sync_timeout = sync_timeout
        self.settle = settle
        self.out = Outbox(codec, "PLANT")  # stays empty: SYNC goes out directly
        self.rx = _Taps(self, codec)
        self.tau = (0.0, 0.0)
        self.mode = Mode.INIT
        self.last_meas = None
        self.est: dict = {}
        self.events: list = []
        self.timeouts = 0
        self._ids = {codec.by_name[n].frame_id: n for n in ANSWER}
        self._sync_id = codec.by_name["SYNC"].frame_id
        self._answer = list(ANSWER)
        self._counter = -1
        self.sent = self.answered = self.missed = self._in_row = 0
        self.waits: list[float] = []
        self.latency: list[float] = []
        self.late = 0
        self.modes: list[int] = []
        self.acks_rejected = 0
        self._sync_wall: float | None = None
        self._answered_this = True
        self.attached = False
        self.bus_errors = BusErrorLog()
        self._tx_fail_row = 0
        self._learning = True
        self.incomplete = 0

    # -- wiring (run_hil calls this once its ports exist) --------------------------------
    def attach(self, p_plant, p_ctrl, others, logger, stats, realtime: bool) -> None:
        """Wire to ``run_hil``'s ports. The controller's port reads only the answer frames
        (a receive filter; on SocketCAN the kernel's), the field port (planner, operator)
        only sends (it reads nothing), and neither waits for frames it will not get: fewer
        system calls and wake-ups per period, which is what a kernel bus costs (inside
        user-mode Linux a system call takes ~19 us)."""
        self.p_plant, self.p_ctrl = p_plant, p_ctrl
        self.others = [p for p in others if p is not None]
        self.logger, self.stats_ref, self.realtime = logger, stats, realtime
        ids = sorted(self._ids)
        p_ctrl.bus.set_filters([{"can_id": i, "can_mask": 0x7FF, "extended": False}
                                for i in ids])
        if not realtime:
            p_ctrl.drain = list  # the answer is read by _wait; nothing else comes here
        for q in self.others:
            q.bus.set_filters([{"can_id": NOTHING, "can_mask": 0x1FFFFFFF,
                                "extended": True}])
            q.virtual = True     # drain without waiting for frames the filter holds back
            q.drain = _fast_drain(q)
        self.others = []
        p_plant.drain = _fast_drain(p_plant)
        self.attached = True

    def feed(self, msgs, t: float) -> None:
        for msg in msgs:
            self._seen(msg, t)

    def _seen(self, msg, t) -> None:
        """A frame on the controller's socket outside the lockstep wait (real time)."""
        if msg.is_error_frame:
            self._error_frame(msg)
            return
        name = self._ids.get(msg.arbitration_id)
        if name is None:
            return
        if name == "TORQUE_CMD" and self._sync_wall is not None and not self._answered_this:
            # a kernel bus stamps frames with the wall clock when they arrive; the virtual
            # bus carries the simulated time, and the arrival is not known: no figure
            if msg.timestamp > 1e9:
                self.latency.append(msg.timestamp - self._sync_wall)
            self._answered_this = True
            self.answered += 1
        self._decode(name, msg)

    def _error_frame(self, msg) -> None:
        self.bus_errors.frame(msg)
        if self.bus_errors.fatal:
            raise CanBusOffError(self.bus_errors.fatal)

    def _decode(self, name: str, msg) -> None:
        try:
            _, v = self.codec.decode(msg.arbitration_id, msg.data, msg.dlc)
        except MalformedFrame:
            return
        if name == "TORQUE_CMD":
            self.tau = (v["TAU_L"], v["TAU_R"]) if v["TQ_ENABLE"] else (0.0, 0.0)
        elif name == "CTRL_STATUS":
            self.mode = int(v["MODE"])
            self.modes.append(self.mode)
            self.acks_rejected += int(v["ACK_REJECTED"])

    def scan(self, t: float) -> tuple[float, float]:
        if not self.attached:
            raise HilCanError("ExternalController.scan before attach (run_hil wires it)")
        k = int(math.floor(t / self.T + 1e-9))  # real time: SYNC at t_k + T/2, still scan k
        self._counter = (self._counter + 1) % 15
        msg = sync_frame(self.codec, k, self.T, self._counter, t)
        if self.realtime and not self._answered_this:
            self.late += 1
        wall = time.time()   # before the send: on one CPU the answer may come inside it
        try:
            self.p_plant.bus.send(msg, timeout=SEND_TIMEOUT)
            self._tx_fail_row = 0
        except can.CanError as exc:
            kind = self.bus_errors.send_failed(exc)
            self._tx_fail_row += 1
            if kind == "bus_off" or self._tx_fail_row >= LOST_AFTER:
                raise CanBusOffError(f"SYNC cannot be sent ({self._tx_fail_row} in a row): "
                                     f"{self.bus_errors.lines[kind]}") from None
            self.stats_ref["tx_errors"] += 1
            return self.tau
        self._sync_wall = wall
        self._answered_this = False
        self.sent += 1
        self.stats_ref["frames_sent"] += 1
        for q in self.others:
            q.expected += 1
        if self.logger is not None:
            self.logger.on_message_received(msg)
        if not self.realtime:
            self._wait(t)
        return self.tau

    def _wait(self, t: float) -> None:
        start = time.perf_counter()
        got: dict[str, can.Message] = {}
        deadline = start + self.sync_timeout
        recv = self.p_ctrl.bus.recv
        while not all(n in got for n in self._answer):
            left = deadline - time.perf_counter()
            if left <= 0:
                break
            msg = recv(left)
            if msg is None:
                break
            if msg.is_error_frame:
                self._error_frame(msg)
                continue
            name = self._ids.get(msg.arbitration_id)
            if name is None or name in got:
                continue  # SYNC echo, sensor frames, babble: not part of the answer
            got[name] = msg
            if name == "TORQUE_CMD" and self._learning:
                # the first answer: the frames that follow the torque within half the
                # timeout (at least one settle) are the answer from then on
                deadline = time.perf_counter() + max(self.settle, 0.5 * self.sync_timeout)
        if "TORQUE_CMD" not in got:
            self.missed += 1
            self._in_row += 1
            waited = int(round(1e3 * (time.perf_counter() - start)))
            tid = self.codec.by_name["TORQUE_CMD"].frame_id
            if self.answered == 0:
                raise NoControllerError(f"no controller on the bus (waited "
                                        f"{round(self.sync_timeout * 1e3)} ms for "
                                        f"TORQUE_CMD 0x{tid:03X} after SYNC 0x"
                                        f"{self._sync_id:03X} at t = {t:.3f} s)")
            if self._in_row >= LOST_AFTER:
                raise NoControllerError(f"no controller on the bus: it stopped answering "
                                        f"({self._in_row} SYNCs in a row without TORQUE_CMD "
                                        f"0x{tid:03X}, the last one waited {waited} ms; "
                                        f"t = {t:.3f} s)")
            self.events.append((t, "no answer to SYNC"))
            return
        self._in_row = 0
        self.answered += 1
        self._answered_this = True
        self.waits.append(time.perf_counter() - start)
        if self._learning:
            # a frame the controller did not send with its first answer is not waited for
            self._answer = [n for n in self._answer if n in got]
            self._learning = False
        elif len(got) < len(self._answer):
            self.incomplete += 1
        # the bus order (the controller sends them in ANSWER order)
        for name in ANSWER:
            m = got.get(name)
            if m is None:
                continue
            self._decode(name, m)
            self.p_plant.expected += 1
            if self.logger is not None:
                logged = can.Message(arbitration_id=m.arbitration_id, data=bytes(m.data),
                                     is_extended_id=False, timestamp=t)
                self.logger.on_message_received(logged)

    def stats(self) -> dict:
        """What CTRL_STATUS told of the controller (the keys of ``ControllerNode.stats``),
        plus the SYNC statistics."""
        safe = (Mode.SAFE_STOP, Mode.SAFE_STOPPED)
        safe_time, entries, acks, prev = 0.0, 0, 0, None
        for m in self.modes:
            if prev in safe:
                safe_time += self.T
            if m == Mode.SAFE_STOP and prev not in safe:
                entries += 1
            if prev in safe and m not in safe:
                acks += 1
            prev = m
        out = {"controller_mode": Mode.NAMES[self.mode], "safe_state_entries": entries,
               "time_in_safe_state_s": round(safe_time, 6), "acks": acks,
               "acks_rejected": self.acks_rejected, "scans": len(self.modes)}
        sync = {"sent": self.sent, "answered": self.answered, "timeouts": self.missed,
                "timeout_s": self.sync_timeout, "answer": list(self._answer),
                "answers_incomplete": self.incomplete}
        if self.waits:
            sync["answer_wait"] = _percentiles(self.waits)
        if self.latency:
            sync["sync_to_command"] = _percentiles(self.latency)
        if self.realtime:
            sync["answers_late"] = self.late
        out["sync"] = sync
        if self.bus_errors.counts:
            out["bus_errors"] = self.bus_errors.summary()
        return out


# ------------------------------------------------------------------------------------------
def run_controller_node(controller, *, params=None, interface: str = "socketcan",
                        channel: str | None = "vcan0", mode: str = "lockstep",
                        clock: str = "sync", duration: float | None = None,
                        idle_timeout: float = 10.0, log: str | None = None,
                        safety=None, ready=None) -> dict:
    """The controller alone on its node (module docstring); returns its statistics.

    Two sockets on the channel: one that lets only SYNC through (the node blocks on it, so
    it wakes once per period, not once per frame) and one for every frame, read when the
    SYNC has come up to that same SYNC (a CAN interface delivers in order, so these are the
    frames sent before it; later ones stay for the next scan). The answer goes out on the
    second. ``ready()`` is called once both
    are open (a test starts the plant side then). It stops after the scan at ``duration``,
    or when no SYNC (``local`` clock: no frame) came for ``idle_timeout`` seconds (for the
    first SYNC it waits at least ``FIRST_SYNC_WAIT``, 60 s)."""
    params = params or DEFAULT
    if clock not in ("sync", "local"):
        raise ValueError(f"clock must be 'sync' or 'local', got {clock!r}")
    if clock == "local" and mode != "realtime":
        raise ValueError("--controller-clock local needs --mode realtime (in lockstep the "
                         "SYNC is the clock)")
    if mode not in ("lockstep", "realtime"):
        raise ValueError(f"mode must be 'lockstep' or 'realtime', got {mode!r}")
    run = _NodeRun(controller, params, interface, channel, mode, clock, duration,
                   idle_timeout, safety)
    run.run(log, ready)
    return run.report()


class _NodeRun:
    """One run of ``run_controller_node``: its sockets, its loop over SYNCs (or the local
    timer), one scan per SYNC and the statistics it returns."""

    def __init__(self, controller, params, interface, channel, mode, clock, duration,
                 idle_timeout, safety):
        self.controller = controller
        self.interface, self.channel, self.mode, self.clock = interface, channel, mode, clock
        self.duration, self.idle_timeout = duration, idle_timeout
        self.T = T = params.timing.controller_period
        self.codec = codec = load_codec()
        self.node = ControllerNode(codec, controller, params, safety or SafetyConfig())
        sync_spec = codec.by_name["SYNC"]
        self.sync_id = sync_spec.frame_id
        self.sync_chk = E2EChecker(sync_spec.data_id, codec.data_ids, min_gap=0.5 * T)
        self.period_us = int(round(T * 1e6))
        self.rt = mode == "realtime"
        self.stats = {"frames_received": 0, "frames_sent": 0, "tx_errors": 0, "syncs": 0,
                      "sync_errors": {}, "sync_not_in_order": 0}
        self.durations, self.lateness, self.latency = [], [], []
        self.sync_times: list[tuple] = []   # real time, SYNC clock: (k T, start, end) per scan
        self.misses = 0
        self.stopped = "idle"
        self.t_wall = time.perf_counter()
        self.sync_bus = self.data_bus = self.logger = None
        self.errors = BusErrorLog()
        self.tx_fail_row = 0

    def _error_frame(self, m) -> None:
        self.errors.frame(m)
        if self.errors.fatal:
            raise CanBusOffError(self.errors.fatal)

    def run(self, log: str | None, ready) -> None:
        """Open the two sockets (and the log), call ``ready()``, loop until the end; the
        sockets and the log are closed however it ends."""
        try:
            self.sync_bus = open_bus(self.interface, self.channel,
                                     can_filters=[{"can_id": self.sync_id, "can_mask": 0x7FF,
                                                   "extended": False}])
            self.data_bus = open_bus(self.interface, self.channel)
            for b in (self.sync_bus, self.data_bus):
                _big_receive_buffer(b)
            self.read = _reader(self.data_bus)
            if log:
                self.logger = open_log(log)
            if ready is not None:
                ready()
            self._loop()
        finally:
            if self.logger is not None:
                self.logger.stop()
            for b in (self.sync_bus, self.data_bus):
                if b is not None:
                    b.shutdown()

    def _loop(self) -> None:
        """Wait for the next SYNC (or the local timer's next period) and scan, until the
        scan at ``duration`` (``stopped = "duration"``) or ``idle_timeout`` without one."""
        T, clock, duration, stats = self.T, self.clock, self.duration, self.stats
        last = time.perf_counter()
        next_local = None
        k_local = 0
        while True:
            now = time.perf_counter()
            if clock == "local" and next_local is not None:
                if now >= next_local:
                    n_before = stats["frames_received"]
                    self._scan(k_local * T, next_local)
                    if stats["frames_received"] > n_before:
                        last = time.perf_counter()
                    if duration is not None and k_local * T >= duration - 1e-9:
                        self.stopped = "duration"
                        return
                    k_local += 1
                    next_local += T
                    continue
                if now - last >= self.idle_timeout:
                    return
                wait = max(0.0, min(next_local - now, 0.5 * T))
            else:
                limit = (self.idle_timeout if stats["syncs"]
                         else max(self.idle_timeout, FIRST_SYNC_WAIT))
                wait = max(0.0, limit - (now - last))
                if wait <= 0.0:
                    return
            msg = self.sync_bus.recv(wait)
            if msg is None:
                continue
            now = time.perf_counter()
            t = self._accept_sync(msg)
            if t is None:
                continue
            last = now
            if clock == "local":
                if next_local is None:   # the local timer starts at the first SYNC
                    next_local = now + 0.5 * T
                continue
            scheduled = t if self.rt else None
            stamp = msg.timestamp if msg.timestamp > 1e9 else time.time()
            self._scan(t, scheduled, stamp if self.rt else None, bytes(msg.data))
            if duration is not None and t >= duration - 1e-9:
                self.stopped = "duration"
                return

    def _accept_sync(self, msg) -> float | None:
        """The scan time k T of a SYNC that is valid (E2E, period), counted in ``syncs``;
        None for an error frame, or a malformed or E2E-failed SYNC (counted in
        ``sync_errors``; a repeated one is not)."""
        stats = self.stats
        if msg.is_error_frame:
            self._error_frame(msg)
            return None
        if self.logger is not None:
            self.logger.on_message_received(msg)
        stats["frames_received"] += 1
        try:
            _, v = self.codec.decode(msg.arbitration_id, msg.data, msg.dlc,
                                     is_extended=msg.is_extended_id,
                                     is_remote=msg.is_remote_frame,
                                     is_error=msg.is_error_frame)
        except MalformedFrame as exc:
            stats["sync_errors"][exc.kind] = stats["sync_errors"].get(exc.kind, 0) + 1
            return None
        k = int(v["SYNC_SCAN"])
        t = k * self.T
        status = self.sync_chk.check(msg.data, t)
        if not is_good(status):
            if status is not Status.REPEATED:
                stats["sync_errors"][status.value] = \
                    stats["sync_errors"].get(status.value, 0) + 1
            return None
        if int(v["SYNC_PERIOD"]) != self.period_us:
            raise HilCanError(f"SYNC period {int(v['SYNC_PERIOD'])} us, but this "
                              f"controller runs every {self.period_us} us (params.timing)")
        stats["syncs"] += 1
        return t

    def _take(self, t, sync_data=None) -> None:
        """Feed the frames that came before this SYNC (the data socket sees the SYNC
        too, so frames sent after it stay for the next scan)."""
        read, stats, logger, feed = self.read, self.stats, self.logger, self.node.rx.feed
        sync_id = self.sync_id
        deadline = None
        while True:
            m = read()
            if m is None:
                if sync_data is None:
                    return
                # the SYNC woke us on its own socket: it is on its way to this one
                now = time.perf_counter()
                deadline = deadline or now + SETTLE
                if now >= deadline:
                    stats["sync_not_in_order"] += 1
                    return
                m = self.data_bus.recv(deadline - now)
                if m is None:
                    continue
            if m.is_error_frame:
                self._error_frame(m)
                continue
            if m.arbitration_id == sync_id and not m.is_extended_id:
                if sync_data is not None and bytes(m.data) == sync_data:
                    return
                continue       # an older SYNC (one not answered): skip it
            stats["frames_received"] += 1
            if logger is not None:
                logger.on_message_received(m)
            feed(m, t)

    def _scan(self, t, scheduled, sync_rx=None, sync_data=None) -> None:
        """One scan at ``t``: the frames before the SYNC in, the answer out; its duration,
        and against ``scheduled`` (real time) its lateness or its place on the SYNC clock."""
        start = time.perf_counter()
        if scheduled is not None and self.clock == "local":
            self.lateness.append(start - scheduled)
        self._take(t, sync_data)
        self.node.scan(t)
        for _, m in self.node.out.take():
            self._send(m, sync_rx)
        end = time.perf_counter()
        self.durations.append(end - start)
        if scheduled is not None:
            if self.clock == "local":
                self.misses += end - scheduled > self.T
            else:
                self.sync_times.append((scheduled, start, end))

    def _send(self, m, sync_rx) -> None:
        stats = self.stats
        try:
            self.data_bus.send(m, timeout=SEND_TIMEOUT)
            self.tx_fail_row = 0
        except can.CanError as exc:
            stats["tx_errors"] += 1
            kind = self.errors.send_failed(exc)
            self.tx_fail_row += 1
            if kind == "bus_off" or self.tx_fail_row >= 3 * LOST_AFTER:
                raise CanBusOffError(f"the controller's frames cannot be sent "
                                     f"({self.tx_fail_row} in a row): "
                                     f"{self.errors.lines[kind]}") from None
            return
        stats["frames_sent"] += 1
        if self.logger is not None:
            self.logger.on_message_received(m)
        if sync_rx is not None and m.arbitration_id == 0x110:
            self.latency.append(time.time() - sync_rx)

    def report(self) -> dict:
        """The node's statistics (the JSON of ``tmv-ftc hil --nodes controller``)."""
        node, T = self.node, self.T
        out = {"node": "controller", "controller": self.controller.name,
               "interface": self.interface, "channel": str(self.channel), "mode": self.mode,
               "controller_clock": self.clock, "stopped": self.stopped,
               "idle_timeout_s": self.idle_timeout}
        out.update(self.stats)
        rx = node.rx.stats()
        e2e = {k: rx["status"][k] for k in ("wrong_crc", "masquerade", "repeated",
                                           "wrong_sequence", "early")}
        e2e["lost"] = rx["lost_frames"]
        e2e["timeout"] = node.timeouts
        out["e2e_errors"] = e2e
        out["malformed"] = rx["malformed"]
        out["internal_errors"] = rx["internal"]
        out.update(node.stats())
        out["scan_duration"] = _percentiles(self.durations)
        st_times = getattr(self.controller, "scan_times", None)
        if st_times:
            out["st_scan"] = _percentiles(st_times)  # the interpreter alone (ftc-st, ...)
        lateness, misses, sync_times = self.lateness, self.misses, self.sync_times
        if sync_times:
            # the SYNC clock's schedule: k T plus the earliest phase seen, so a scan's
            # lateness is how much later than its best-placed SYNC it started (>= 0)
            origin = min(start - kt for kt, start, _ in sync_times)
            lateness = [start - kt - origin for kt, start, _ in sync_times]
            misses = sum(1 for kt, _, end in sync_times if end - (kt + origin) > T)
        if self.rt:
            out["scan_jitter"] = _percentiles(lateness)
            out["deadline_misses"] = misses
            if self.latency:
                out["sync_to_command"] = _percentiles(self.latency)
        if self.errors.counts:
            out["bus_errors"] = self.errors.summary()
        out["torque_last"] = list(node.tau)
        out["events"] = [[round(a, 6), b] for a, b in node.events]
        out["wall_time_s"] = time.perf_counter() - self.t_wall
        return out


def _fast_drain(port):
    """``Port.drain`` of the harness with ``_reader``'s one system call per empty poll (the
    plant polls its port at every 1 ms step: python-can's ``recv(0)`` is a select and two
    clock reads, ~55 us inside user-mode Linux). The same frames, the same waits: up to
    ``settle`` for frames known to be sent."""
    read = _reader(port.bus)
    if getattr(port.bus, "socket", None) is None:
        return port.drain

    def drain():
        out = []
        while True:
            msg = read()
            if msg is None:
                if port.virtual or len(out) >= port.expected:
                    break
                msg = port.bus.recv(port.settle)
                if msg is None:
                    break
            out.append(msg)
        if not port.virtual and len(out) < port.expected:
            port.missing += port.expected - len(out)
        port.expected = max(0, port.expected - len(out))
        return out
    return drain


def _big_receive_buffer(bus, size: int = RCVBUF) -> None:
    """A deep kernel receive queue for a SocketCAN socket: the node reads its data socket
    only when a SYNC comes, and a stall of the node (or a replay that runs ahead) must not
    overflow it (the default holds ~200 frames, 2 s of traffic would be 1,600). Root may
    exceed ``net.core.rmem_max`` (SO_RCVBUFFORCE); anyone else gets at most that."""
    import socket

    sock = getattr(bus, "socket", None)
    if sock is None:
        return
    force = getattr(socket, "SO_RCVBUFFORCE", 33)
    try:
        sock.setsockopt(socket.SOL_SOCKET, force, size)
    except OSError:
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, size)
        except OSError:
            pass


def _reader(bus):
    """A function that returns the next frame waiting on ``bus``, or None, without
    blocking: one ``recv(MSG_DONTWAIT)`` on a SocketCAN socket (python-can's ``recv(0)``
    costs a select, a recvmsg and two clock reads), ``recv(0)`` on any other interface."""
    import socket
    import struct

    sock = getattr(bus, "socket", None)
    if sock is None or not hasattr(socket, "MSG_DONTWAIT"):
        return lambda: bus.recv(0)
    frame = struct.Struct("=IB3x8s")
    flag_eff, flag_rtr, flag_err = 0x80000000, 0x40000000, 0x20000000
    dontwait = socket.MSG_DONTWAIT

    def read():
        while True:
            try:
                raw = sock.recv(72, dontwait)
            except (BlockingIOError, InterruptedError):
                return None
            if len(raw) != frame.size:
                continue       # a CAN FD frame: not in this message set
            can_id, dlc, data = frame.unpack(raw)
            ext = bool(can_id & flag_eff)
            return can.Message(
                arbitration_id=can_id & (0x1FFFFFFF if ext else 0x7FF), is_extended_id=ext,
                is_remote_frame=bool(can_id & flag_rtr), is_error_frame=bool(can_id & flag_err),
                dlc=dlc, data=data[:min(dlc, 8)], check=False)
    return read


# ------------------------------------------------------------------------------------------
def make_node_controller(name: str, params=None):
    """A controller by name: the registry's (``firmware_model.controllers``) or the generated
    ST through the interpreter (``ftc-st``, ``pid-st``, ``smc-st``: ``hil.can.st_controller``)."""
    params = params or DEFAULT
    if name.endswith("-st"):
        return make_st_controller(name, params)
    return make_controller(name, params)
