"""The CAN HIL harness: message set, E2E protection, nodes, fault injector, runs, logs.

See docs/hil.md.
"""

from hil.can.busfaults import BusFault, BusFaultError, BusFaultSchedule
from hil.can.codec import DBC_PATH, Codec, HilCanError, MalformedFrame, load_codec
from hil.can.e2e import E2EChecker, E2EStateMachine, SMConfig, SMState, Status, protect
from hil.can.harness import HilConfig, HilResult, QuantisedController, run_hil
from hil.can.nodes import ControllerNode, FaultInjector, Mode, Receiver, SafetyConfig

__all__ = [
    # message set
    "DBC_PATH", "Codec", "load_codec", "MalformedFrame", "HilCanError",
    # E2E
    "protect", "Status", "E2EChecker", "SMState", "SMConfig", "E2EStateMachine",
    # nodes and faults
    "Receiver", "ControllerNode", "SafetyConfig", "Mode", "FaultInjector",
    "BusFault", "BusFaultSchedule", "BusFaultError",
    # runs
    "HilConfig", "HilResult", "QuantisedController", "run_hil",
]
