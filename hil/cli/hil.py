"""``tmv-ftc hil``: one scenario over the CAN bus (docs/hil.md).

``add_parser(subparsers)`` adds the subcommand to the ``tmv-ftc`` parser; ``run(args)`` runs
it. With ``--json`` it prints one JSON object: the keys of ``simulate`` plus the bus
statistics. Bad input raises ``hil.cli.UsageError`` (exit status 2) before the run: an
acknowledge or a bus fault outside the run, a log path that cannot be written, a CAN
interface that cannot be opened (``check_inputs``, ``probe_interface``).

Exit status (``EXIT_STATUS``, docs/hil.md): 0 the run ended as ``--expect`` says (default
``run``: not in the safe state), 2 bad input, 3 it did not: a run that ended in SAFE_STOP or
SAFE_STOPPED (or, with ``--expect safe-stop``, one that did not end there).
"""

from __future__ import annotations

from hil.cli.common import UsageError

__all__ = ["NAME", "HELP", "add_parser", "run", "check_inputs", "probe_interface",
           "EXIT_SAFE_STATE", "EXIT_STATUS"]

NAME = "hil"
HELP = "run one scenario over a CAN bus (HIL harness)"

#: exit status of a run that did not end as ``--expect`` says (by default: in the safe state)
EXIT_SAFE_STATE = 3
EXIT_STATUS = ("exit status: 0 the run ended as --expect says (default: not in the safe "
               "state), 2 bad input or a CAN interface that cannot be opened, 3 it did not "
               "(by default: it ended in SAFE_STOP or SAFE_STOPPED)")
SAFE_MODES = ("SAFE_STOP", "SAFE_STOPPED")


def add_parser(subparsers):
    from firmware_model.controllers import CONTROLLERS
    from hil.can.st_controller import ST_CONTROLLERS
    from hil.cli import validation as V
    from hil.cli.nodes import add_arguments as add_node_arguments
    from hil.sim.scenarios import SCENARIOS

    h = subparsers.add_parser(NAME, help=HELP, epilog=EXIT_STATUS)
    h.add_argument("--scenario", default="E3",
                   help=f"one of {', '.join(SCENARIOS)} or a scenario .toml/.json file")
    h.add_argument("--controller", default="ftc-fixed",
                   help="one of: " + ", ".join((*CONTROLLERS, *ST_CONTROLLERS)))
    h.add_argument("--seed", type=V.seed, default=0, help="0 .. 2**32-1")
    h.add_argument("--duration", type=V.duration, default=None,
                   help=f"override [s], > 0 and <= {V.MAX_DURATION_S:g}")
    h.add_argument("--interface", default="virtual",
                   help="python-can interface: virtual (default), socketcan, ...")
    h.add_argument("--channel", default=None,
                   help="bus channel (default: a private virtual channel; vcan0 on socketcan)")
    h.add_argument("--mode", default="lockstep", choices=("lockstep", "realtime"))
    h.add_argument("--bus-faults", default=None, help="bus fault schedule (.toml/.json)")
    h.add_argument("--ack", type=float, action="append", default=[],
                   help="send an operator acknowledge at this time [s], 0 .. the run's "
                   "duration (repeatable)")
    h.add_argument("--expect", default="run", choices=("run", "safe-stop", "any"),
                   help="how the run must end for exit status 0: run (default: not in the "
                   "safe state), safe-stop (in SAFE_STOP/SAFE_STOPPED), any; otherwise 3")
    h.add_argument("--log", default=None, help="CAN log (.asc, .blf, .log); also writes "
                   "<log>.metrics.json and <log>.png")
    h.add_argument("--json", action="store_true", help="print one JSON object")
    V.add_plant_option(h)
    add_node_arguments(h)  # --nodes, --sync-timeout, --idle-timeout, --controller-clock
    h.set_defaults(func=run)
    return h


def run(args) -> int:
    import math

    import can

    from firmware_model.params import DEFAULT
    from hil.can.harness import run_hil
    from hil.can.logs import LOG_SUFFIXES
    from hil.can.remote import make_node_controller
    from hil.cli.nodes import bus_faults_of, hil_config, run_cli, show_run
    from hil.sim.metrics import estimate_summary
    from hil.sim.scenarios import resolve_scenario

    split = run_cli(args)  # a controller node, or the plant side (docs/socketcan.md)
    if split is not None:
        return split
    scenario = resolve_scenario(args.scenario)
    ctrl = make_node_controller(args.controller, DEFAULT)  # also ftc-st, pid-st, smc-st
    if args.duration is not None and not (args.duration > 0 and math.isfinite(args.duration)):
        raise UsageError(f"--duration must be a positive number, got {args.duration!r}")
    if args.log and not args.log.endswith(LOG_SUFFIXES):
        raise UsageError(f"--log must end in one of {LOG_SUFFIXES!r}, got {args.log!r}")
    faults = bus_faults_of(args)
    duration = scenario.duration if args.duration is None else args.duration
    channel = check_inputs(args, duration, faults)
    config = hil_config(args, channel, faults)
    try:
        res = run_hil(scenario, ctrl, seed=args.seed, duration=args.duration, config=config)
    except (can.CanError, OSError, ImportError) as exc:
        raise UsageError(f"the HIL run on interface {args.interface!r} channel "
                         f"{channel!r} failed: {exc}") from None
    summary = res.summary()
    summary["plant"] = args.plant
    summary["gain_source"] = getattr(ctrl, "gain_source", "defaults")
    summary.update(estimate_summary(res.run, ctrl))
    if show_run(args, res, summary, f"HIL {scenario.name} ({args.mode}, {args.interface}, "
                f"{args.plant} plant)"):
        print(f"frames sent {summary['frames_sent']}, received {summary['frames_received']}, "
              f"dropped {summary['frames_dropped']}; E2E errors {summary['e2e_errors']}; "
              f"malformed {sum(summary['malformed'].values())}; safe state "
              f"{summary['time_in_safe_state_s']} s")
        if "scan_jitter" in summary:
            j = summary["scan_jitter"]
            print(f"scan jitter p50 {j['p50_ms']:.3f} ms, p99 {j['p99_ms']:.3f} ms, max "
                  f"{j['max_ms']:.3f} ms; deadline misses {summary['deadline_misses']}")
        for e in res.events:
            print(f"  {e[0]:8.3f} s  {e[1]}")
        if args.log:
            print(f"log: {args.log}")
    return _exit_status(args.expect, summary)


def _exit_status(expect: str, summary: dict) -> int:
    import sys

    mode = summary["controller_mode"]
    ended_safe = mode in SAFE_MODES
    if expect == "run" and ended_safe:
        print(f"tmv-ftc: the run ended in the safe state ({mode}, "
              f"{summary['time_in_safe_state_s']} s in it): exit status {EXIT_SAFE_STATE}",
              file=sys.stderr)
        return EXIT_SAFE_STATE
    if expect == "safe-stop" and not ended_safe:
        print(f"tmv-ftc: --expect safe-stop, but the run ended in {mode}: exit status "
              f"{EXIT_SAFE_STATE}", file=sys.stderr)
        return EXIT_SAFE_STATE
    return 0


def check_inputs(args, duration: float, faults) -> str | None:
    """What argparse cannot check, before the run (exit status 2): the acknowledges and the
    bus faults lie within the run, the log and its two siblings can be written, and a kernel
    CAN interface can be opened. Returns the channel (vcan0 by default on socketcan)."""
    import math


    for a in args.ack:
        if not (math.isfinite(a) and 0.0 <= a <= duration):
            raise UsageError(f"--ack {a:g}: an acknowledge must be a time within the run, "
                             f"0 .. {duration:g} s")
    for i, f in enumerate(faults.faults):
        if f.start >= duration:
            what = f.kind if f.kind in ("babble", "bus_off") else f"{f.kind} {f.message}"
            raise UsageError(f"--bus-faults: bus[{i}] ({what}) starts at {f.start:g} s, "
                             f"at or after the end of the run ({duration:g} s)")
    if args.log:
        check_log_path(args.log)
    channel = args.channel
    if channel is None and args.interface == "socketcan":
        channel = "vcan0"
    if args.interface != "virtual":
        probe_interface(args.interface, channel)
    return channel


def check_log_path(log: str) -> None:
    """The log, ``<log>.metrics.json`` and ``<log>.png`` must be writable files: not
    directories, in a directory that exists or can be created and that a file can be
    created in (tried with a temporary file of our own, deleted at once)."""
    import tempfile
    from pathlib import Path


    path = Path(log)
    stem = path.with_suffix("")
    for p in (path, stem.with_name(stem.name + ".metrics.json"),
              stem.with_name(stem.name + ".png")):
        if p.is_dir():
            raise UsageError(f"--log {log}: {p} is a directory")
    parent = path.parent
    existing = parent
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise UsageError(f"--log {log}: cannot create the log's directory {parent} "
                         f"({existing} is not a directory)")
    try:
        with tempfile.NamedTemporaryFile(dir=existing, prefix=".tmv-ftc-probe-"):
            pass
    except OSError as exc:
        raise UsageError(f"--log {log}: cannot write in {existing} "
                         f"({exc.strerror or exc})") from None


def probe_interface(interface: str, channel) -> None:
    """Open and shut one bus of a kernel interface, so that a missing kernel module or
    device is reported up front, with what is missing (docs/socketcan.md)."""
    import errno

    from hil.can.harness import open_bus

    try:
        bus = open_bus(interface, channel)
    except OSError as exc:
        if exc.errno == errno.EAFNOSUPPORT:
            raise UsageError(
                f"--interface {interface}: this kernel has no SocketCAN (address family "
                f"AF_CAN not supported: the can/vcan kernel modules are missing or not "
                f"loaded), so channel {channel!r} cannot be opened. On a kernel with them: "
                f"sudo modprobe vcan; sudo ip link add dev {channel} type vcan; sudo ip "
                f"link set up {channel}. See docs/socketcan.md; without a kernel bus use "
                f"--interface virtual") from None
        if exc.errno in (errno.ENODEV, errno.ENXIO):
            raise UsageError(
                f"--interface {interface}: no CAN device {channel!r} (create a virtual one: "
                f"sudo ip link add dev {channel} type vcan; sudo ip link set up {channel}; "
                f"see docs/socketcan.md)") from None
        raise UsageError(f"--interface {interface}: cannot open channel {channel!r}: "
                         f"{exc}") from None
    except Exception as exc:  # noqa: BLE001 - drivers raise anything (TypeError, ...)
        hint = " (this interface may need --channel)" if channel is None else ""
        raise UsageError(f"--interface {interface}: cannot open channel {channel!r}: "
                         f"{exc}{hint}") from None
    bus.shutdown()
