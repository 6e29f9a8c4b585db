"""``tmv-ftc hil --nodes``: the node split of docs/socketcan.md on the command line (the
nodes themselves are ``hil.can.remote``)."""

from __future__ import annotations

import json
import math
import sys

import can

from firmware_model.controllers import CONTROLLERS
from hil.can import (
    harness,  # harness.run_hil: looked up at the call (tests replace it)
    remote,
)
from hil.can.bus_errors import CanBusOffError
from hil.can.busfaults import BusFaultError, BusFaultSchedule
from hil.can.codec import HilCanError, load_codec
from hil.can.harness import HilConfig
from hil.can.logs import LOG_SUFFIXES
from hil.can.remote import (
    EXIT_NO_CONTROLLER,
    FIRST_SYNC_WAIT,
    NODES,
    ExternalName,
    NoControllerError,
    parse_nodes,
    run_controller_node,
)
from hil.can.st_controller import ST_CONTROLLERS
from hil.cli.common import SIM_COLUMNS, UsageError, print_table
from hil.report.plots import write_outputs
from hil.sim.scenarios import resolve_scenario


def add_arguments(h) -> None:
    """The node-split options of ``tmv-ftc hil`` (docs/socketcan.md)."""
    h.add_argument("--nodes", default=None,
                   help="nodes in this process, a subset of " + ",".join(NODES) +
                   " (default: all); 'controller' alone is a controller node, "
                   "'planner,plant,operator,injector' the plant side")
    h.add_argument("--sync-timeout", type=float, default=1.0,
                   help="plant side: seconds to wait for the TORQUE_CMD answering a SYNC "
                   "(default 1)")
    h.add_argument("--idle-timeout", type=float, default=10.0,
                   help="controller node: stop after this many seconds without SYNC "
                   "(default 10; the first SYNC is waited for at least 60 s)")
    h.add_argument("--controller-clock", default="sync", choices=("sync", "local"),
                   help="controller node: scan on each SYNC (default) or on its own timer "
                   "(--mode realtime)")


def bus_faults_of(args) -> BusFaultSchedule:
    """The ``--bus-faults`` schedule (none without it); a bad file is bad input."""
    if not args.bus_faults:
        return BusFaultSchedule()
    try:
        return BusFaultSchedule.load(args.bus_faults, load_codec().by_name)
    except BusFaultError as exc:
        raise UsageError(str(exc)) from None


def hil_config(args, channel, faults) -> HilConfig:
    """The harness configuration of ``tmv-ftc hil``'s options."""
    return HilConfig(interface=args.interface, channel=channel, mode=args.mode,
                     bus_faults=faults, acks=tuple(args.ack), log=args.log,
                     plant=getattr(args, "plant", "paper"))


def show_run(args, res, summary: dict, title: str) -> bool:
    """The end of a run on the plant side: ``--log``'s metrics and figure beside the log,
    then one JSON object (``--json``) or the table. True when the table was printed (the
    caller adds its own lines)."""
    if args.log:
        summary["outputs"] = write_outputs(res, args.log)
    if args.json:
        print(json.dumps(summary, default=float))
        return False
    print_table([summary], SIM_COLUMNS, title=title)
    return True


def _positive(name: str, v) -> None:
    if v is not None and not (v > 0 and math.isfinite(v)):
        raise UsageError(f"{name} must be a positive number, got {v!r}")


def run_cli(args) -> int | None:
    """``tmv-ftc hil`` with ``--nodes``: runs a split and returns the exit status, or None
    when every node is in this process (the caller's ordinary path)."""
    try:
        nodes = parse_nodes(getattr(args, "nodes", None))
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    _positive("--duration", args.duration)
    _positive("--sync-timeout", args.sync_timeout)
    _positive("--idle-timeout", args.idle_timeout)
    if "operator" not in nodes and args.ack:
        raise UsageError("--ack needs the operator node in this process (--nodes ...,operator)")
    if "injector" not in nodes and args.bus_faults:
        raise UsageError("--bus-faults needs the injector node in this process "
                         "(--nodes ...,injector)")
    if args.controller_clock == "local" and args.mode != "realtime":
        raise UsageError("--controller-clock local needs --mode realtime (in lockstep the "
                         "SYNC is the controller's clock)")
    if nodes == frozenset(NODES) or "controller" in nodes and "plant" in nodes:
        return None
    if "controller" in nodes:
        return _controller_cli(args)
    return _plant_cli(args, nodes)


def _open_error(args, exc):
    return UsageError(f"cannot open CAN interface {args.interface!r} channel "
                      f"{args.channel!r}: {exc}")


def _controller_cli(args) -> int:
    if args.interface == "virtual":
        raise UsageError("a controller node needs a bus other processes share: "
                         "--interface socketcan --channel vcan0 (the virtual bus is "
                         "in-process)")
    if args.log and not args.log.endswith(".log") and not args.log.endswith(
            (".asc", ".blf", ".csv", ".trc")):
        raise UsageError(f"--log must end in .log, .asc, .blf, .csv or .trc, got {args.log!r}")
    ctrl = remote.make_node_controller(args.controller)  # looked up late: tests/vcan_driver.py
    # replaces it with prebuilt controllers
    try:
        out = run_controller_node(
            ctrl, interface=args.interface, channel=args.channel or "vcan0", mode=args.mode,
            clock=args.controller_clock, duration=args.duration,
            idle_timeout=args.idle_timeout, log=args.log,
            ready=lambda: print(f"controller node {args.controller} ready on "
                                f"{args.interface} {args.channel or 'vcan0'}",
                                file=sys.stderr, flush=True))
    except (can.CanError, OSError, ImportError) as exc:
        raise _open_error(args, exc) from None
    except HilCanError as exc:
        print(f"tmv-ftc: error: {exc}", file=sys.stderr)
        return 1
    for line in out.get("bus_errors", {}).get("messages", []):
        print(f"tmv-ftc: warning: {line}", file=sys.stderr)
    if args.json:
        print(json.dumps(out, default=float))
    else:
        print(f"controller node {out['controller']}: {out['scans']} scans on "
              f"{out['syncs']} SYNCs, stopped by {out['stopped']}; mode "
              f"{out['controller_mode']}; frames received {out['frames_received']}, sent "
              f"{out['frames_sent']}; E2E errors {out['e2e_errors']}")
        d = out["scan_duration"]
        if d:
            print(f"scan duration p50 {d['p50_ms']:.3f} ms, p99 {d['p99_ms']:.3f} ms, max "
                  f"{d['max_ms']:.3f} ms")
        if "scan_jitter" in out and out["scan_jitter"]:
            j = out["scan_jitter"]
            print(f"scan jitter p50 {j['p50_ms']:.3f} ms, p99 {j['p99_ms']:.3f} ms, max "
                  f"{j['max_ms']:.3f} ms; deadline misses {out['deadline_misses']}")
    if out["syncs"] == 0 and out["controller_clock"] == "sync":
        print(f"tmv-ftc: error: no SYNC on the bus within "
              f"{max(args.idle_timeout, FIRST_SYNC_WAIT):g} s (is the plant "
              "side running? `tmv-ftc hil --nodes planner,plant,operator,injector`)",
              file=sys.stderr)
        return EXIT_NO_CONTROLLER
    return 0


def _plant_cli(args, nodes) -> int:

    if args.interface == "virtual":
        raise UsageError("the plant side needs a bus other processes share: --interface "
                          "socketcan --channel vcan0 (the virtual bus is in-process)")
    known = set(CONTROLLERS) | set(ST_CONTROLLERS)
    if args.controller not in known:
        raise UsageError(f"--controller names the controller on the bus (it selects the "
                          f"scenario's faults); expected one of {sorted(known)!r}, got "
                          f"{args.controller!r}")
    if args.log and not args.log.endswith(LOG_SUFFIXES):
        raise UsageError(f"--log must end in one of {LOG_SUFFIXES!r}, got {args.log!r}")
    scenario = resolve_scenario(args.scenario)
    config = hil_config(args, args.channel, bus_faults_of(args))
    config.nodes = nodes
    config.sync_timeout = args.sync_timeout
    name = args.controller
    try:
        res = harness.run_hil(scenario, ExternalName(name), seed=args.seed, duration=args.duration,
                      config=config)
    except NoControllerError as exc:
        print(f"tmv-ftc: error: {exc}", file=sys.stderr)
        return EXIT_NO_CONTROLLER
    except CanBusOffError as exc:
        print(f"tmv-ftc: error: {exc}", file=sys.stderr)
        return 1
    except (can.CanError, OSError, ImportError) as exc:
        raise _open_error(args, exc) from None
    summary = res.summary()
    for line in summary.get("bus_errors", {}).get("messages", []):
        print(f"tmv-ftc: warning: {line}", file=sys.stderr)
    summary["gain_source"] = "external"
    summary["plant"] = config.plant
    summary["nodes"] = sorted(nodes)
    if show_run(args, res, summary, f"HIL {scenario.name} plant side ({args.mode}, "
                f"{args.interface}, {config.plant} plant), controller on the bus"):
        s = summary["sync"]
        print(f"SYNC sent {s['sent']}, answered {s['answered']}, timeouts {s['timeouts']}; "
              f"frames sent {summary['frames_sent']}, received {summary['frames_received']}; "
              f"E2E errors {summary['e2e_errors']}; controller mode "
              f"{summary['controller_mode']}")
    return 0
