"""The message set (``tmv_ftc.dbc``) compiled once: encode with clamping and E2E protection,
decode with the checks cantools does not make.

cantools' ``Message.decode`` decodes whatever bits come, without looking at the signal
ranges; a receiver here must. ``Codec.decode`` raises ``MalformedFrame`` (kind: unknown_id,
wrong_dlc, not_data (remote, error or extended frames), out_of_range, reserved) and the
receiving node counts and drops it; nothing in the decode path raises anything else.

Signal quantities carry the PLC process image (``firmware_model.programs.process_image``):
GNSS X/Y at the receiver's 1 mm resolution (exact: the sensor model rounds to it), the heading
at 1e-4 rad (the sensor resolution), encoder pulses per scan as integers, the reference point
in Q13 m (maps exactly to the Q20 image), the torques in Q16 N m (the program's output format).
So the bus quantises only the reference point and float controllers' torques; ``roundtrip``
gives the direct runner the same quantisation (``harness.QuantisedController``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import cantools

from hil.can.e2e import protect

__all__ = ["DBC_PATH", "MalformedFrame", "HilCanError", "MessageSpec", "Codec", "load_codec",
           "MALFORMED_KINDS"]

DBC_PATH = Path(__file__).with_name("tmv_ftc.dbc")
MALFORMED_KINDS = ("unknown_id", "wrong_dlc", "not_data", "out_of_range", "reserved")


class HilCanError(Exception):
    """Base of the HIL harness's errors."""


class MalformedFrame(HilCanError, ValueError):
    """A frame the message set does not allow; ``kind`` is one of ``MALFORMED_KINDS``."""

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


@dataclass
class MessageSpec:
    name: str
    frame_id: int
    length: int
    data_id: int | None          # None: not E2E-protected
    message: object = field(repr=False)
    #: (signal name, minimum, maximum) of the value signals
    ranges: tuple = ()
    reserved: tuple = ()
    defaults: dict = field(default_factory=dict)

    @property
    def e2e(self) -> bool:
        return self.data_id is not None


class Codec:
    """Encode/decode every message of the DBC (see the module docstring)."""

    def __init__(self, path: str | Path = DBC_PATH):
        self.db = cantools.database.load_file(str(path), strict=True)
        self.by_name: dict[str, MessageSpec] = {}
        self.by_id: dict[int, MessageSpec] = {}
        for m in self.db.messages:
            attrs = m.dbc.attributes if m.dbc is not None else {}
            data_id = attrs["E2E_DataID"].value if "E2E_DataID" in attrs else None
            crc = cnt = False  # an E2E message has both (bytes 0 and 1: e2e.protect writes them)
            ranges, reserved = [], []
            for s in m.signals:
                if s.name.endswith("_CRC"):
                    crc = True
                elif s.name.endswith("_CNT"):
                    cnt = True
                elif "_RSV" in s.name:
                    reserved.append(s.name)
                else:
                    ranges.append((s.name, s.minimum, s.maximum))
            if data_id is not None and not (crc and cnt):
                raise HilCanError(f"{m.name}: an E2E message needs a *_CRC and a *_CNT signal")
            spec = MessageSpec(m.name, m.frame_id, m.length, data_id, m, tuple(ranges),
                               tuple(reserved))
            spec.defaults = {s.name: 0 for s in m.signals}
            self.by_name[m.name] = spec
            self.by_id[m.frame_id] = spec
        self.data_ids = tuple(s.data_id for s in self.by_name.values() if s.e2e)
        if len(set(self.data_ids)) != len(self.data_ids):
            raise HilCanError(f"E2E Data IDs must be unique, got {self.data_ids!r}")
        self.clamped = 0

    def spec(self, name: str) -> MessageSpec:
        try:
            return self.by_name[name]
        except KeyError:
            raise HilCanError(f"unknown message {name!r}; expected one of "
                              f"{sorted(self.by_name)!r}") from None

    # -- sending -------------------------------------------------------------------------
    def clamp(self, spec: MessageSpec, values: dict) -> dict:
        """Values limited to their signal ranges (counted in ``clamped``); NaN becomes 0."""
        out = dict(spec.defaults)
        out.update(values)
        for name, lo, hi in spec.ranges:
            v = out[name]
            if isinstance(v, float) or not isinstance(v, int):
                v = float(v)
                if not math.isfinite(v):
                    self.clamped += 1
                    v = 0.0
            if lo is not None and v < lo:
                self.clamped += 1
                v = lo
            elif hi is not None and v > hi:
                self.clamped += 1
                v = hi
            out[name] = v
        return out

    def encode(self, name: str, values: dict, counter: int | None = None) -> bytearray:
        """8 bytes for message ``name``; an E2E message gets ``counter`` and its CRC."""
        spec = self.spec(name)
        data = bytearray(spec.message.encode(self.clamp(spec, values), scaling=True,
                                             padding=False, strict=False))
        if spec.e2e:
            protect(data, spec.data_id, 0 if counter is None else counter)
        return data

    def roundtrip(self, name: str, values: dict) -> dict:
        """What a receiver decodes from ``values`` sent as message ``name``."""
        spec = self.spec(name)
        return spec.message.decode(self.encode(name, values), decode_choices=False)

    # -- receiving -----------------------------------------------------------------------
    def lookup(self, frame_id: int, dlc: int, *, is_extended: bool = False,
               is_remote: bool = False, is_error: bool = False) -> MessageSpec:
        """The message of a frame, or ``MalformedFrame`` (unknown id, wrong DLC, not data)."""
        if is_extended or is_remote or is_error:
            raise MalformedFrame("not_data", f"frame 0x{frame_id:X}: expected a standard "
                                 f"data frame, got extended={is_extended} remote={is_remote} "
                                 f"error={is_error}")
        spec = self.by_id.get(frame_id)
        if spec is None:
            raise MalformedFrame("unknown_id", f"frame 0x{frame_id:X}: not in the message set")
        if dlc != spec.length:
            raise MalformedFrame("wrong_dlc", f"{spec.name}: expected DLC {spec.length}, "
                                 f"got {dlc!r}")
        return spec

    def decode_values(self, spec: MessageSpec, data) -> dict:
        """Scaled values, range-checked (``MalformedFrame`` out_of_range / reserved)."""
        values = spec.message.decode(bytes(data), decode_choices=False, scaling=True)
        for name in spec.reserved:
            if values[name] != 0:
                raise MalformedFrame("reserved", f"{spec.name}.{name}: expected 0, "
                                     f"got {values[name]!r}")
        for name, lo, hi in spec.ranges:
            v = values[name]
            if (lo is not None and v < lo) or (hi is not None and v > hi):
                raise MalformedFrame("out_of_range", f"{spec.name}.{name}: expected a value "
                                     f"in [{lo}, {hi}], got {v!r}")
        return values

    def decode(self, frame_id: int, data, dlc: int | None = None, **flags) -> tuple:
        """(spec, values) of a frame; ``MalformedFrame`` for anything the set does not allow."""
        spec = self.lookup(frame_id, len(data) if dlc is None else dlc, **flags)
        if len(data) != spec.length:
            # the DLC said one length and the payload has another
            raise MalformedFrame("wrong_dlc", f"{spec.name}: expected {spec.length} data "
                                 f"bytes, got {len(data)}")
        return spec, self.decode_values(spec, data)


_CODEC: Codec | None = None


def load_codec() -> Codec:
    """A fresh codec on the package's DBC (the parsed database is shared)."""
    global _CODEC
    if _CODEC is None:
        _CODEC = Codec()
    c = Codec.__new__(Codec)
    c.__dict__.update(_CODEC.__dict__)
    c.clamped = 0
    return c
