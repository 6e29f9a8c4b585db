"""Nodes in separate processes without a kernel bus (issue 18): the plant side and a
controller node on one shared python-can virtual channel (two threads), in lockstep over
SYNC, equal the one-process run bit for bit; the missing controller; the option checks.
The kernel-bus version, two processes on vcan0, is ``tests/test_vcan.py``."""

from __future__ import annotations

import re
import threading

import numpy as np
import pytest

from firmware_model.params import DEFAULT
from hil.can.harness import HilConfig, run_hil
from hil.can.logs import read_log
from hil.can.remote import (
    NODES,
    ExternalName,
    NoControllerError,
    make_node_controller,
    parse_nodes,
    run_controller_node,
)
from hil.cli import main
from hil.sim.scenarios import resolve_scenario

PLANT_SIDE = frozenset(NODES) - {"controller"}


def _split(name, duration, channel, log):
    box, ready = {}, threading.Event()
    ctrl = make_node_controller(name, DEFAULT)

    def node():
        box["ctrl"] = run_controller_node(ctrl, interface="virtual", channel=channel,
                                          duration=duration, idle_timeout=5,
                                          ready=ready.set)

    th = threading.Thread(target=node)
    th.start()
    assert ready.wait(30)
    cfg = HilConfig(interface="virtual", channel=channel, nodes=PLANT_SIDE, log=str(log))
    res = run_hil(resolve_scenario("E3"), ExternalName(name), seed=0, duration=duration,
                  config=cfg)
    th.join(30)
    return res, box["ctrl"]


@pytest.mark.parametrize("name", ["ftc-fixed", "pid-st"])
def test_split_over_sync_equals_the_one_process_run(tmp_path, name):
    base = name.replace("-st", "-fixed")
    one = run_hil(resolve_scenario("E3"), make_node_controller(base, DEFAULT), seed=0,
                  duration=2.0, config=HilConfig(log=str(tmp_path / "one.log")))
    two, ctrl = _split(name, 2.0, f"split-{name}", tmp_path / "two.log")
    for key in ("state", "tau_eff", "tau_cmd"):
        assert np.array_equal(getattr(one.run.trace, key), getattr(two.run.trace, key)), key
    assert np.array_equal(one.modes, two.modes)
    assert two.run.metrics == one.run.metrics
    o = one.summary()
    for key in ("controller_mode", "safe_state_entries", "time_in_safe_state_s", "acks",
                "scans"):
        assert ctrl[key] == o[key] and two.bus[key] == o[key], key
    assert ctrl["scans"] == ctrl["syncs"] == two.bus["sync"]["sent"] == 201
    a = [(r["id"], r["data"]) for r in read_log(tmp_path / "one.log")]
    b = [(r["id"], r["data"]) for r in read_log(tmp_path / "two.log")]
    syncs = [f for f in b if f[0] == 0x010]
    assert len(syncs) == 201 and [f for f in b if f[0] != 0x010] == a


def test_no_controller_on_the_bus_stops_with_its_message():
    cfg = HilConfig(interface="virtual", channel="split-nobody", nodes=PLANT_SIDE,
                    sync_timeout=0.2)
    with pytest.raises(NoControllerError, match=r"^no controller on the bus \(waited 200 ms "
                       r"for TORQUE_CMD 0x110 after SYNC 0x010 at t = 0\.000 s\)$"):
        run_hil(resolve_scenario("E3"), ExternalName("ftc-fixed"), duration=1.0, config=cfg)


def test_a_controller_that_stops_answering_ends_the_run():
    box = {}
    ctrl = make_node_controller("pid-fixed", DEFAULT)
    ready = threading.Event()
    th = threading.Thread(target=lambda: box.update(c=run_controller_node(
        ctrl, interface="virtual", channel="split-quits", duration=0.5, idle_timeout=5,
        ready=ready.set)))
    th.start()
    ready.wait(30)
    cfg = HilConfig(interface="virtual", channel="split-quits", nodes=PLANT_SIDE,
                    sync_timeout=0.05)
    with pytest.raises(NoControllerError, match=r"it stopped answering \(10 SYNCs in a row"):
        run_hil(resolve_scenario("E3"), ExternalName("pid-fixed"), duration=2.0, config=cfg)
    th.join(10)
    assert box["c"]["stopped"] == "duration" and box["c"]["scans"] == 51


def test_parse_nodes():
    assert parse_nodes(None) == frozenset(NODES)
    assert parse_nodes("controller") == {"controller"}
    assert parse_nodes("planner, plant") == {"planner", "plant"}
    with pytest.raises(ValueError, match=r"subset of planner, plant, operator, injector, "
                       r"controller, got 'plant,pump'"):
        parse_nodes("plant,pump")
    with pytest.raises(ValueError, match="supported splits"):
        parse_nodes("plant,controller")


@pytest.mark.parametrize("argv, message", [
    (["--nodes", "pump"], r"--nodes: expected a comma-separated subset"),
    (["--nodes", "controller"], r"a controller node needs a bus other processes share"),
    (["--nodes", "planner,plant"], r"the plant side needs a bus other processes share"),
    (["--nodes", "planner,plant", "--ack", "3"], r"--ack needs the operator node"),
    (["--controller-clock", "local"], r"--controller-clock local needs --mode realtime"),
    (["--nodes", "controller", "--sync-timeout", "0"], r"--sync-timeout must be a positive"),
    (["--nodes", "planner,plant,operator,injector", "--controller", "nope",
      "--interface", "socketcan"], r"--controller names the controller on the bus"),
])
def test_split_option_errors_exit_2(capsys, argv, message):
    assert main(["hil", *argv]) == 2
    err = capsys.readouterr().err
    assert re.search(message, err), err
    assert "Traceback" not in err


# -- errors of a real bus (python-can's SocketCAN reports them as error frames or failed sends)
def test_bus_error_frames_and_failed_sends_get_clear_messages():
    import errno

    import can

    from hil.can.bus_errors import describe_error_frame, describe_send_error

    def ef(cls, data=bytes(8)):
        return can.Message(arbitration_id=cls, is_error_frame=True, data=data,
                           is_extended_id=True)

    kind, line = describe_error_frame(ef(0x040))
    assert kind == "bus_off" and line.startswith("CAN error frame: bus-off") \
        and "restart-ms" in line
    kind, line = describe_error_frame(ef(0x020))
    assert kind == "no_ack" and "second node is on the bus in normal" in line
    kind, line = describe_error_frame(ef(0x004, bytes([0, 0x20, 0, 0, 0, 0, 0, 0])))
    assert kind == "controller" and "error-passive (TX)" in line
    kind, line = describe_error_frame(ef(0x024, bytes([0, 0x08, 0, 0, 0, 0, 0, 0])))
    assert kind == "no_ack" and "(also: controller)" in line
    kind, line = describe_send_error(can.CanOperationError("Failed to transmit: [Errno 105] "
                                                           "No buffer space available",
                                                           errno.ENOBUFS))
    assert kind == "no_ack" and "transmit queue full" in line
    kind, line = describe_send_error(can.CanOperationError("Failed to transmit: [Errno 100] "
                                                           "Network is down", errno.ENETDOWN))
    assert kind == "bus_off" and "interface down or bus-off" in line


def test_controller_node_stops_on_bus_off_with_the_reason():
    import can

    from hil.can.bus_errors import CanBusOffError
    from hil.can.codec import load_codec
    from hil.can.harness import open_bus
    from hil.can.remote import sync_frame

    ready = threading.Event()
    box = {}
    ctrl = make_node_controller("pid-fixed", DEFAULT)

    def node():
        try:
            run_controller_node(ctrl, interface="virtual", channel="split-busoff",
                                idle_timeout=5, ready=ready.set)
        except CanBusOffError as exc:
            box["exc"] = exc

    th = threading.Thread(target=node)
    th.start()
    ready.wait(30)
    bus = open_bus("virtual", "split-busoff")
    bus.send(can.Message(arbitration_id=0x040, is_error_frame=True, data=bytes(8),
                         is_extended_id=True))
    bus.send(sync_frame(load_codec(), 0, 0.01, 0, 0.0))
    th.join(10)
    bus.shutdown()
    assert "exc" in box and str(box["exc"]).startswith("CAN error frame: bus-off")
