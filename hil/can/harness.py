"""Runs the HIL nodes over a python-can bus: lockstep (simulated clock, deterministic) or real
time (paced by the wall clock, reporting scan jitter and deadline misses).

Lockstep order per controller period k (t_k = k T), the order of ``hil.sim.runner.run``:

1. record the true state; the plant node samples its sensors at t_k and sends GNSS_POS,
   GNSS_HEAD, WHEEL_ENC; the planner sends REF_POINT(t_k); the operator its acknowledges;
2. the fault injector releases what is due at t_k onto the bus;
3. the controller node drains its bus, latches the process image, runs one scan and sends
   TORQUE_CMD, CTRL_STATUS, CTRL_DIAG, released at t_k as well;
4. for each plant step j of the period (1 ms): frames due at t_k + j h are released; the plant
   drains its bus, takes the latest VALID torque and integrates one RK4 step.

So the torque of scan k acts over [t_k, t_k+1), as in the direct runner, and with no bus
faults the run equals the direct runner fed through the same signal quantisation
(``QuantisedController``); ``tests/test_hil_harness.py`` shows it.

Real time: the same nodes, one thread, each plant step paced to the wall clock; the controller
receives through a ``can.Notifier`` (listener ``Inbox``, which guards the Notifier trap: it
cannot raise, and it implements ``on_error``) and scans half a period after the sensors were
sent, so the frames have arrived; the torque then acts from t_k + T/2.

python-can traps guarded here (docs/hil.md): a bounded VirtualBus queue blocks its sender
(``rx_queue_size=0`` everywhere, every bus is drained each tick, sends have a timeout and a
``CanError`` is counted); the virtual bus has no error states (``FaultInjector`` models
bus-off and lost arbitration).
"""

from __future__ import annotations

import itertools
import time
from collections import deque
from dataclasses import dataclass, field

import can
import numpy as np

from firmware_model.interface import Measurement, Reference
from firmware_model.params import DEFAULT, Params
from hil.can.busfaults import BusFaultSchedule
from hil.can.codec import Codec, load_codec
from hil.can.logs import open_log
from hil.can.nodes import (
    ControllerNode,
    FaultInjector,
    OperatorNode,
    PlannerNode,
    PlantNode,
    SafetyConfig,
    open_bus,
)
from hil.can.nodes import percentiles as _percentiles
from hil.can.remote import ExternalController
from hil.sim.metrics import tracking_metrics
from hil.sim.runner import RunResult, Trace, TraceRecorder, steady_window

__all__ = ["HilConfig", "HilResult", "run_hil", "QuantisedController", "Inbox", "open_bus"]

SEND_TIMEOUT = 0.05
_RUN_IDS = itertools.count()


@dataclass
class HilConfig:
    interface: str = "virtual"
    #: None: a channel of its own per run on the virtual interface; vcan0 on socketcan
    channel: str | None = None
    mode: str = "lockstep"
    bus_faults: BusFaultSchedule = field(default_factory=BusFaultSchedule)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    #: operator acknowledges at these times [s]
    acks: tuple[float, ...] = ()
    #: (time, callable(harness_nodes)) hooks, e.g. silencing a message (tests)
    events: tuple = ()
    log: str | None = None
    #: seconds a non-virtual receiver waits for a frame it knows was sent
    settle: float = 0.05
    #: the nodes run in this process (``hil.can.remote.NODES``); None: all of them. Without
    #: "controller" the controller is on its own node: SYNC out, its answer in (issue 18)
    nodes: frozenset | None = None
    #: seconds the plant side waits for the TORQUE_CMD answering a SYNC (lockstep)
    sync_timeout: float = 1.0
    #: the simulated vehicle (``hil.sim.plants``): "paper" (the design model, as
    #: ``hil.sim.runner.run``) or "truth"; ``tmv-ftc hil`` defaults to ``DEFAULT_PLANT``
    plant: str = "paper"


@dataclass
class HilResult:
    run: RunResult
    bus: dict
    events: list
    #: the bus faults of the run (``BusFault``), for the plot's fault intervals
    faults: tuple = ()
    #: the scenario's sensor and actuator faults for this controller (``FaultSchedule``)
    scenario_faults: object = None
    #: the controller's mode (``hil.can.nodes.Mode``) after each scan, one per trace row
    modes: np.ndarray | None = None

    def summary(self) -> dict:
        out = self.run.summary()
        out.update(self.bus)
        return out


class Inbox(can.Listener):
    """A Notifier listener that only appends to a deque: it cannot raise, and ``on_error``
    counts receive-thread errors instead of letting the Notifier stop delivering."""

    def __init__(self):
        self.q: deque = deque()
        self.errors = 0

    def on_message_received(self, msg: can.Message) -> None:
        self.q.append(msg)

    def on_error(self, exc: Exception) -> None:
        self.errors += 1

    def take(self) -> list:
        out = []
        q = self.q
        while q:
            out.append(q.popleft())
        return out


class Port:
    """One node's bus, with the count of frames others sent that it has not yet read."""

    def __init__(self, name: str, bus: can.BusABC, virtual: bool, settle: float):
        self.name = name
        self.bus = bus
        self.virtual = virtual
        self.settle = settle
        self.expected = 0
        self.missing = 0

    def drain(self) -> list:
        out = []
        recv = self.bus.recv
        if self.virtual:
            while (msg := recv(0)) is not None:
                out.append(msg)
        else:
            while True:
                msg = recv(self.settle if len(out) < self.expected else 0)
                if msg is None:
                    break
                out.append(msg)
            if len(out) < self.expected:
                self.missing += self.expected - len(out)
        self.expected = max(0, self.expected - len(out))
        return out


class QuantisedController:
    """A controller seen through the bus quantisation: the measurement, reference and torque
    pass through the DBC's encode/decode (``Codec.roundtrip``), exactly as in the HIL run.
    Give it to ``hil.sim.runner.run`` to get the direct run the lockstep HIL must equal."""

    def __init__(self, inner, codec: Codec | None = None):
        self.inner = inner
        self.codec = codec or load_codec()
        self.name = inner.name

    def __getattr__(self, item):
        return getattr(self.inner, item)

    def reset(self) -> None:
        self.inner.reset()

    def estimates(self):
        return self.inner.estimates()

    def step(self, meas: Measurement, ref: Reference):
        rt = self.codec.roundtrip
        v = meas.valid
        p = rt("GNSS_POS", {"GNSS_X": meas.x, "GNSS_Y": meas.y, "VALID_X": int(v[0]),
                            "VALID_Y": int(v[1])})
        h = rt("GNSS_HEAD", {"GNSS_THETA": meas.theta, "VALID_THETA": int(v[2])})
        w = rt("WHEEL_ENC", {"ENC_L": meas.count_l, "ENC_R": meas.count_r,
                             "VALID_L": int(v[3]), "VALID_R": int(v[4])})
        r = rt("REF_POINT", {"REF_X": ref.x, "REF_Y": ref.y})
        m = Measurement(p["GNSS_X"], p["GNSS_Y"], h["GNSS_THETA"], int(w["ENC_L"]),
                        int(w["ENC_R"]), (bool(p["VALID_X"]), bool(p["VALID_Y"]),
                                          bool(h["VALID_THETA"]), bool(w["VALID_L"]),
                                          bool(w["VALID_R"])))
        u = self.inner.step(m, Reference(r["REF_X"], r["REF_Y"]))
        tq = rt("TORQUE_CMD", {"TAU_L": float(u[0]), "TAU_R": float(u[1]), "TQ_ENABLE": 1})
        return tq["TAU_L"], tq["TAU_R"]


def run_hil(scenario, controller, seed: int = 0, params: Params = DEFAULT,
            duration: float | None = None, config: HilConfig | None = None,
            progress=None) -> HilResult:
    """One scenario over the bus; returns the direct runner's result plus bus statistics
    (the order of a period is in the module docstring: ``_Run.period``)."""
    config = config or HilConfig()
    if config.mode not in ("lockstep", "realtime"):
        raise ValueError(f"mode must be 'lockstep' or 'realtime', got {config.mode!r}")
    t_wall = time.perf_counter()
    run = _Run(scenario, controller, seed, params, duration, config)
    try:
        run.start_clock()
        for k in range(run.N):
            run.period(k)
            if progress is not None and k % 500 == 0:
                progress(k, run.N)
    finally:
        run.bus.close()
    return run.result(t_wall)


class _Bus:
    """The buses of one run: a port per sending group (plant, controller, the field nodes, a
    babbler), the fault injector between the senders and the buses, the log, and in real
    time the controller's ``Inbox`` behind a ``can.Notifier``. Whatever fails while they are
    opened, each one opened is shut down (``close``)."""

    def __init__(self, config: HilConfig, channel, nodes: dict, rt: bool):
        self.config, self.channel = config, channel
        self.virtual = config.interface == "virtual"
        self.injector = nodes["injector"]
        self.buses: list = []
        self.logger = self.inbox = self.notifier = None
        if config.log:  # before any bus: a log that cannot be opened leaves no bus open
            self.logger = open_log(config.log)
        try:
            self.plant, self.ctrl, self.field = (self._port(n) for n in
                                                 ("plant", "ctrl", "field"))
            has_babble = any(f.kind == "babble" for f in config.bus_faults.faults)
            self.babble = self._port("babbler") if has_babble else None
            self.ports = [p for p in (self.plant, self.ctrl, self.field, self.babble)
                          if p is not None]
            self.senders = ((nodes["plant"], self.plant, "PLANT"),
                            (nodes["planner"], self.field, "PLANNER"),
                            (nodes["operator"], self.field, "OPERATOR"),
                            (nodes["ctrl"], self.ctrl, "CTRL"))
            if rt:
                self.inbox = Inbox()
                self.notifier = can.Notifier(self.ctrl.bus, [self.inbox], timeout=0.05)
            self.stats = {"frames_sent": 0, "tx_errors": 0}
            if hasattr(nodes["ctrl"], "attach"):
                nodes["ctrl"].attach(self.plant, self.ctrl, (self.field, self.babble),
                                     self.logger, self.stats, rt)
        except BaseException:
            self.close()
            raise

    def _port(self, name: str) -> Port:
        b = open_bus(self.config.interface, self.channel)
        self.buses.append(b)
        return Port(name, b, self.virtual, self.config.settle)

    def send_all(self, t: float) -> None:
        """Every node's queued frames into the injector, then what is due at ``t``."""
        for node, p, name in self.senders:
            for mname, msg in node.out.take():
                self.injector.submit(mname, msg, p, name, t)
        self.flush(t)

    def flush(self, t: float) -> None:
        """The frames the injector releases at ``t`` onto their buses (a failed send is a
        tx error); every other port expects each one."""
        stats = self.stats
        for msg, p in self.injector.due(t, self.babble):
            try:
                p.bus.send(msg, timeout=SEND_TIMEOUT)
            except can.CanError:
                stats["tx_errors"] += 1
                continue
            stats["frames_sent"] += 1
            for q in self.ports:
                if q is not p:
                    q.expected += 1
            if self.logger is not None:
                self.logger.on_message_received(msg)

    def close(self) -> None:
        _close(self.notifier, self.logger, self.buses)


class _Clock:
    """Real time: the wall clock a run is paced to, and the scans' lateness, durations and
    deadline misses (``scan_jitter``, ``scan_duration``, ``deadline_misses``)."""

    def __init__(self, period: float):
        self.period = period
        self.t0 = time.perf_counter()
        self.lateness: list[float] = []
        self.durations: list[float] = []
        self.misses = 0

    def pace(self, t: float) -> None:
        """Wait until ``t`` after the start (sleeping to 0.3 ms before it, then spinning)."""
        target = self.t0 + t
        while True:
            d = target - time.perf_counter()
            if d <= 0:
                return
            if d > 0.0004:
                time.sleep(d - 0.0003)

    def scan_started(self, t: float) -> float:
        start = time.perf_counter()
        self.lateness.append(start - (self.t0 + t))
        return start

    def scan_ended(self, t: float, start: float) -> None:
        end = time.perf_counter()
        self.durations.append(end - start)
        if end - (self.t0 + t) > self.period:
            self.misses += 1

    def stats(self, inbox) -> dict:
        return {"scan_jitter": _percentiles(self.lateness),
                "scan_duration": _percentiles(self.durations),
                "deadline_misses": self.misses,
                "scans_late_over_1ms": int(sum(1 for x in self.lateness if x > 1e-3)),
                "notifier_errors": inbox.errors}


class _Record(TraceRecorder):
    """The trace of a run, one row per controller period (``hil.sim.runner.TraceRecorder``),
    and the controller mode of each scan (``HilResult.modes``)."""

    def __init__(self, N: int, T: float, controller, plant):
        super().__init__(N, T, controller)
        self.modes = np.empty(N, dtype=np.int8)
        self.controller = controller
        self.k_speed = 1.0 / plant.sensors.counts_per_speed

    def end_of_period(self, k: int, ctrl, plant, m, u) -> None:
        """What period ``k`` leaves: the slip, what the controller read (``m`` when it read
        nothing yet), its torque (zero before its first scan), its mode and estimates."""
        self.slip[k] = plant.plant.slip
        cm = ctrl.last_meas if ctrl.last_meas is not None else m
        self.meas[k] = (cm.x, cm.y, cm.theta, cm.count_l * self.k_speed,
                        cm.count_r * self.k_speed)
        self.valid[k] = cm.valid
        self.counts[k] = (cm.count_l, cm.count_r)
        self.tau_cmd[k] = ctrl.tau if u is not None else (0.0, 0.0)
        self.modes[k] = ctrl.mode
        if self.record_est:
            self.est_rows.append(ctrl.est or self.controller.estimates())

    def trace(self) -> Trace:
        # a remote or ST controller's estimate rows may be ragged: keep what stacks
        return super().trace(lenient=True)


class _Run:
    """One HIL run: the nodes, their buses (``_Bus``), the record, and in real time the
    clock; ``period(k)`` is one controller period in the order of the module docstring."""

    def __init__(self, scenario, controller, seed: int, params: Params, duration, config):
        self.scenario, self.controller, self.seed, self.config = (scenario, controller, seed,
                                                                  config)
        self.rt = config.mode == "realtime"
        self.T = params.timing.controller_period
        self.n_sub = params.timing.substeps
        self.h = params.timing.plant_step
        duration = scenario.duration if duration is None else duration
        self.N = int(round(duration / self.T)) + 1
        self.codec = codec = load_codec()
        safety = config.safety
        channel = config.channel
        if channel is None:
            channel = f"tmv-hil-{next(_RUN_IDS)}-{id(config):x}" \
                if config.interface == "virtual" else "vcan0"
        self.plant = PlantNode(codec, scenario, controller.name, seed, params, safety,
                               config.plant)
        self.planner = PlannerNode(codec, scenario.trajectory)
        self.operator = OperatorNode(codec, config.acks)
        if config.nodes is None or "controller" in config.nodes:
            self.ctrl = ControllerNode(codec, controller, params, safety)
        else:  # the controller on its own node (hil.can.remote): SYNC out, the answer in
            self.ctrl = ExternalController(codec, params, config.sync_timeout, config.settle)
        self.injector = FaultInjector(config.bus_faults, codec, seed, tick=self.h)
        self.nodes = {"plant": self.plant, "planner": self.planner, "operator": self.operator,
                      "ctrl": self.ctrl, "injector": self.injector}
        self.events = sorted(config.events, key=lambda e: e[0])
        self.rec = _Record(self.N, self.T, controller, self.plant)
        self.clock = None
        self.bus = _Bus(config, channel, self.nodes, self.rt)  # last: run_hil closes it

    def start_clock(self) -> None:
        self.clock = _Clock(self.T)

    def scan(self, t: float):
        """One controller scan at ``t``: what its bus holds, the scan, its frames out."""
        ctrl, clock = self.ctrl, self.clock
        if self.rt:
            start = clock.scan_started(t)
            for msg in self.bus.inbox.take():
                ctrl.rx.feed(msg, msg.timestamp if self.bus.virtual else t)
        else:
            ctrl.feed(self.bus.ctrl.drain(), t)
        u = ctrl.scan(t)
        self.bus.send_all(t)
        if self.rt:
            clock.scan_ended(t, start)
        return u

    def period(self, k: int) -> None:
        rt, bus, plant, rec, h = self.rt, self.bus, self.plant, self.rec, self.h
        tk = k * self.T
        if rt:
            self.clock.pace(tk)
        while self.events and self.events[0][0] <= tk + 1e-9:
            self.events.pop(0)[1](self.nodes)
        rec.state[k] = plant.plant.x
        m = plant.publish(tk)
        (xr, yr), head = self.planner.publish(tk)
        rec.ref[k] = (xr, yr)
        rec.ref_heading[k] = head
        self.operator.publish(tk)
        rec.eta[k] = plant.eta
        bus.send_all(tk)
        bus.field.drain()
        if bus.babble is not None:
            bus.babble.drain()
        u = None
        if not rt:
            u = self.scan(tk)
        for j in range(self.n_sub):
            tj = tk + j * h
            if j > 0:
                if rt:
                    self.clock.pace(tj)
                bus.flush(tj)
                if rt and j == self.n_sub // 2:
                    u = self.scan(tj)
                elif not rt:
                    late = bus.ctrl.drain()
                    if late:
                        self.ctrl.feed(late, tj)
            plant.receive(bus.plant.drain(), tj, j == 0)
            eff = plant.substep(tj)
            if j == 0:
                rec.tau_eff[k] = eff
        rec.end_of_period(k, self.ctrl, plant, m, u)

    def result(self, t_wall: float) -> HilResult:
        rec, scenario = self.rec, self.scenario
        window = steady_window(scenario.window, float(rec.t[-1]))
        metrics = tracking_metrics(rec.t, rec.state, rec.ref, rec.ref_heading, window)
        metrics["window_s"] = list(window)
        res = RunResult(scenario.name, self.controller.name, self.seed, rec.trace(), metrics,
                        time.perf_counter() - t_wall)
        bus = bus_stats(self.bus.stats, self.injector, self.ctrl, self.plant, self.bus.ports,
                        self.codec)
        bus["interface"] = self.config.interface
        bus["channel"] = str(self.bus.channel)
        bus["mode"] = self.config.mode
        if self.rt:
            bus.update(self.clock.stats(self.bus.inbox))
        return HilResult(res, bus, list(self.ctrl.events), tuple(self.config.bus_faults.faults),
                         self.plant.faults, rec.modes)


def _close(notifier, logger, buses) -> None:
    """Stop the notifier and the log and shut every bus down, each even if another fails
    (a bus left open prints python-can's "VirtualBus was not properly shut down")."""
    first = None
    for close in ([notifier.stop] if notifier is not None else []) + \
            ([logger.stop] if logger is not None else []) + [b.shutdown for b in buses]:
        try:
            close()
        except Exception as exc:  # noqa: BLE001 - the others must still be closed
            first = first or exc
    if first is not None:
        raise first


def bus_stats(stats, injector, ctrl, plant, ports, codec) -> dict:
    rx_c, rx_p = ctrl.rx.stats(), plant.rx.stats()
    e2e = {}
    for key in ("wrong_crc", "masquerade", "repeated", "wrong_sequence", "early"):
        e2e[key] = rx_c["status"][key] + rx_p["status"][key]
    e2e["lost"] = rx_c["lost_frames"] + rx_p["lost_frames"]
    e2e["timeout"] = ctrl.timeouts + plant.drive_timeouts
    malformed = {k: rx_c["malformed"][k] + rx_p["malformed"][k] for k in rx_c["malformed"]}
    out = {
        "frames_sent": stats["frames_sent"],
        "frames_received": rx_c["received"] + rx_p["received"],
        "frames_dropped": injector.dropped,
        "tx_errors": stats["tx_errors"],
        "rx_missing": sum(p.missing for p in ports),
        "injected": {k: v for k, v in injector.injected.items() if v},
        "e2e_errors": e2e,
        "malformed": malformed,
        "internal_errors": rx_c["internal"] + rx_p["internal"],
        # WRONG_SEQUENCE frames the receivers resynchronised on (each one is also counted
        # in e2e_errors.wrong_sequence: equal counts = no wrong sequence after a resync)
        "e2e_resyncs": rx_c["resyncs"] + rx_p["resyncs"],
        "values_clamped": codec.clamped,
    }
    out.update(ctrl.stats())
    out["drive_timeouts"] = plant.drive_timeouts
    return out
