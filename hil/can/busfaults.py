"""Bus faults as data: what the fault injector does to frames on the bus path, and when.

A schedule is a list of ``[[bus]]`` tables (TOML or JSON, as ``hil/sim/faults.py``)::

    [[bus]]
    kind = "drop"            # drop | delay | duplicate | reorder | corrupt | replay | freeze
                             # | babble | bus_off
    message = "GNSS_POS"     # a message of tmv_ftc.dbc, or "*" for every message
    start = 2.0              # [s]
    end = 4.0                # [s], optional (open-ended)
    probability = 1.0        # per frame (default 1)
    delay = 0.004            # delay: [s]
    bits = 1                 # corrupt: bits flipped (default 1); or
    bytes = 3                #          bytes replaced by random bytes
    valid_crc = false        # corrupt: recompute the CRC after corrupting (a sender fault)
    age = 5                  # replay: re-send the frame from `age` frames earlier
    rate = 1000.0            # babble: junk frames per second
    frame_id = 0             # babble: identifier of the junk frames (default 0, top priority)
    block = false            # babble: model lost arbitration (frames with higher ids lost)
    node = "PLANT"           # bus_off: the node that is bus-off (default: every node)

A bad file gets a ``BusFaultError`` that names the field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from firmware_model.datafile import read_data
from firmware_model.errors import UserError

__all__ = ["BUS_KINDS", "BusFaultError", "BusFault", "BusFaultSchedule"]

#: kind -> (required fields, optional fields)
BUS_KINDS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "drop": ((), ("message", "probability")),
    "delay": (("delay",), ("message", "probability")),
    "duplicate": ((), ("message", "probability")),
    "reorder": ((), ("message", "probability")),
    "corrupt": ((), ("message", "probability", "bits", "bytes", "valid_crc")),
    "replay": ((), ("message", "probability", "age")),
    "freeze": ((), ("message",)),
    "babble": ((), ("rate", "frame_id", "block")),
    "bus_off": ((), ("node",)),
}
NODES = ("PLANNER", "PLANT", "CTRL", "OPERATOR")


class BusFaultError(UserError, ValueError):
    """A malformed bus fault schedule; the message names the field."""


@dataclass(frozen=True)
class BusFault:
    kind: str
    start: float = 0.0
    end: float | None = None
    message: str = "*"
    probability: float = 1.0
    delay: float = 0.0
    bits: int = 1
    bytes: int = 0
    valid_crc: bool = False
    age: int = 5
    rate: float = 1000.0
    frame_id: int = 0
    block: bool = False
    node: str | None = None

    def active(self, t: float) -> bool:
        return t >= self.start - 1e-12 and (self.end is None or t < self.end - 1e-12)

    def applies(self, name: str) -> bool:
        return self.message == "*" or self.message == name


def _num(where, raw, lo=None, hi=None, integer=False):
    if isinstance(raw, bool) or not isinstance(raw, (int, float)) or not math.isfinite(raw):
        raise BusFaultError(f"{where}: expected a finite number, got {raw!r}")
    if integer and raw != int(raw):
        raise BusFaultError(f"{where}: expected a whole number, got {raw!r}")
    if (lo is not None and raw < lo) or (hi is not None and raw > hi):
        raise BusFaultError(f"{where}: expected a number in [{lo}, {hi}], got {raw!r}")
    return int(raw) if integer else float(raw)


def _fault(where: str, d, messages) -> BusFault:
    if not isinstance(d, dict):
        raise BusFaultError(f"{where}: expected a table, got {d!r}")
    kind = d.get("kind")
    if kind not in BUS_KINDS:
        raise BusFaultError(f"{where}.kind: expected one of {sorted(BUS_KINDS)!r}, got {kind!r}")
    required, optional = BUS_KINDS[kind]
    allowed = {"kind", "start", "end", *required, *optional}
    for key in d:
        if key not in allowed:
            raise BusFaultError(f"{where}.{key}: not a field of a {kind!r} bus fault "
                                f"(fields: {sorted(allowed)!r})")
    for key in required:
        if key not in d:
            raise BusFaultError(f"{where}.{key}: required for a {kind!r} bus fault")
    kw: dict = {"kind": kind, "start": _num(f"{where}.start", d.get("start", 0.0), lo=0.0)}
    if d.get("end") is not None:
        kw["end"] = _num(f"{where}.end", d["end"])
        if kw["end"] <= kw["start"]:
            raise BusFaultError(f"{where}.end: expected > start ({kw['start']}), "
                                f"got {d['end']!r}")
    if "message" in d:
        if d["message"] != "*" and d["message"] not in messages:
            raise BusFaultError(f"{where}.message: expected '*' or one of "
                                f"{sorted(messages)!r}, got {d['message']!r}")
        kw["message"] = d["message"]
    checks = {"probability": dict(lo=0.0, hi=1.0), "delay": dict(lo=0.0, hi=10.0),
              "bits": dict(lo=1, hi=64, integer=True), "bytes": dict(lo=1, hi=8, integer=True),
              "age": dict(lo=1, hi=1000, integer=True), "rate": dict(lo=1.0, hi=20000.0),
              "frame_id": dict(lo=0, hi=0x7FF, integer=True)}
    for key, c in checks.items():
        if key in d:
            kw[key] = _num(f"{where}.{key}", d[key], **c)
    for key in ("valid_crc", "block"):
        if key in d:
            if not isinstance(d[key], bool):
                raise BusFaultError(f"{where}.{key}: expected true or false, got {d[key]!r}")
            kw[key] = d[key]
    if "node" in d:
        if d["node"] not in NODES:
            raise BusFaultError(f"{where}.node: expected one of {list(NODES)!r}, "
                                f"got {d['node']!r}")
        kw["node"] = d["node"]
    return BusFault(**kw)


@dataclass(frozen=True)
class BusFaultSchedule:
    faults: tuple[BusFault, ...] = ()

    def __add__(self, other: BusFaultSchedule) -> BusFaultSchedule:
        return BusFaultSchedule(self.faults + other.faults)

    @classmethod
    def from_dict(cls, data, messages, where: str = "bus faults") -> BusFaultSchedule:
        if not isinstance(data, dict):
            raise BusFaultError(f"{where}: expected a table, got {type(data).__name__}")
        unknown = set(data) - {"bus"}
        if unknown:
            raise BusFaultError(f"{where}.{sorted(unknown)[0]}: unknown section "
                                "(expected bus)")
        items = data.get("bus", [])
        if not isinstance(items, list):
            raise BusFaultError(f"{where}.bus: expected a list, got {items!r}")
        return cls(tuple(_fault(f"{where}.bus[{i}]", d, messages) for i, d in enumerate(items)))

    @classmethod
    def load(cls, path: str | Path, messages) -> BusFaultSchedule:
        path = Path(path)
        data = read_data(path, BusFaultError, "bus fault schedule")
        return cls.from_dict(data, messages, where=path.name)
