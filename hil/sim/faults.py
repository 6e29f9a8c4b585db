"""Faults as data: sensor and actuator faults, schedules, their file format, and injection.

A schedule is a list of sensor faults (each on one channel of ``CHANNELS`` with a start and an
optional end) and a list of actuator faults (efficiency loss per side, stepped or ramped). It
loads from TOML or JSON; a bad file gets a ``FaultScheduleError`` that names the field::

    [[sensor]]
    kind = "bias"          # noise | bias | drift | stuck | dropout | spike | scale
    channel = "x"          # x | y | theta | omega_l | omega_r
    start = 60.0           # [s]
    end = 80.0             # [s], optional (open-ended)
    value = 1.0            # kind-specific fields, see KINDS

    [[actuator]]
    side = "right"         # left | right
    eta = 0.6              # efficiency reached
    start = 0.0
    ramp = 0.0             # [s] linear ramp from 1 to eta; 0 is a step

Units are the channel's: m for x and y, rad for theta, rad/s for the wheel speeds.

One table, :data:`KINDS`, says what each sensor fault kind is: its fields and their ranges,
how it acts on a channel (gain, addend, random addend, hold, invalid) and where among the faults
of a channel, and the stress envelope's ranges and the plot magnitude; the file format, the
scalar :class:`SensorFaultInjector`, the batched :class:`BatchedFaultInjector` (B schedules
over numpy arrays, the same bits), the envelopes and the test strategies all read it. A new
kind is a row here and, when its arithmetic is not an addend, gain, hold or invalid flag, a
branch in the two injectors (docs/faults.md). Efficiency losses come in both shapes as well:
``FaultSchedule.eta`` and ``eta_array`` / :func:`batched_eta`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from firmware_model.errors import UserError
from firmware_model.interface import CHANNELS

__all__ = ["FaultKind", "KINDS", "SENSOR_KINDS", "KIND_ORDER", "KIND_RANK", "apply_order",
           "channel_class", "field_checks", "param_range", "noise_sigma", "spike_probability",
           "SIDES", "FaultScheduleError", "SensorFault", "ActuatorFault", "FaultSchedule",
           "SensorFaultInjector", "BatchedFaultInjector", "batched_eta", "paper_noise"]

SIDES = ("left", "right")
#: The largest magnitude a fault may have, per channel class (x, y: ``pos``; ``theta``; wheel
#: speeds: ``wheel``): the range of the PLC's process image and of the CAN frames (+-1000 m;
#: 2 pi rad; the encoder's +-1000 pulses per 10 ms scan, 306.8 rad/s at 2048 pulses per
#: revolution). Bias, stuck value, spike amplitude and noise sigma are bounded by it, a drift
#: rate by it per second; a noise level (fraction of the channel's scale) by 1; a scale
#: fault's gain by +-10. A larger fault would only saturate the frames, or in the busless
#: loop drive the float controller to overflow (docs/faults.md).
MAGNITUDE_LIMITS = {"pos": 1000.0, "theta": 2 * math.pi, "wheel": 300.0}
LEVEL_MAX = 1.0
GAIN_MAX = 10.0
#: A spike fault's probability per sample when the schedule gives none.
SPIKE_PROBABILITY = 0.05


def channel_class(channel: str) -> str:
    """The class of a channel for magnitudes and units: ``pos`` (x, y), ``theta``, ``wheel``."""
    return {"x": "pos", "y": "pos", "theta": "theta"}.get(channel, "wheel")


def field_checks(field: str, cls: str) -> dict:
    """The bounds of a fault field on a channel class (keywords of the file format's number
    check): sigma and level >= 0 and at most the channel's limit (level: 1); probability in
    [0, 1]; value, rate and amplitude within +- the limit; gain within +-``GAIN_MAX``."""
    lim = MAGNITUDE_LIMITS[cls]
    return {"sigma": {"nonneg": True, "hi": lim}, "level": {"nonneg": True, "hi": LEVEL_MAX},
            "probability": {"lo": 0.0, "hi": 1.0}, "value": {"lo": -lim, "hi": lim},
            "rate": {"lo": -lim, "hi": lim}, "amplitude": {"lo": -lim, "hi": lim},
            "gain": {"lo": -GAIN_MAX, "hi": GAIN_MAX}}[field]


def param_range(field: str, cls: str) -> tuple[float, float]:
    """[lo, hi] that a schedule accepts for ``field`` on channel class ``cls``."""
    c = field_checks(field, cls)
    return (0.0 if c.get("nonneg") else c["lo"]), c["hi"]


def noise_sigma(f, scale: float) -> float:
    """A noise fault's standard deviation: ``sigma``, or ``level`` x the channel's scale."""
    return f.sigma if f.sigma is not None else f.level * scale


def spike_probability(f) -> float:
    return SPIKE_PROBABILITY if f.probability is None else f.probability


def _draw_noise(f, rng, scale):
    return noise_sigma(f, scale) * float(rng.standard_normal())


def _draw_spike(f, rng, scale):
    if float(rng.random()) < spike_probability(f):
        return f.amplitude if rng.random() < 0.5 else -f.amplitude
    return None


_POS_RAD_WHEEL = {"pos": "m", "theta": "rad", "wheel": "rad/s"}


@dataclass(frozen=True)
class FaultKind:
    """One kind of sensor fault: a row of :data:`KINDS`, the one table that the file format,
    the scalar injector, the batched injector (:class:`BatchedFaultInjector`), the envelopes
    (``hil.campaign.envelopes``) and the strategies (``tests/support/strategies.py``) read.

    ``effect`` is how it acts on the channel's value, ``order`` where among the faults of one
    channel (docs/faults.md): ``gain`` multiplies by the field ``param``; ``add`` adds
    ``addend(f, t)`` (over a float t or an array of times, the same operations; ``constant``:
    it does not depend on t) or, for a random kind, ``draw(f, rng, scale)`` (the addend, or
    None when nothing is added, drawn from the run's fault stream); ``hold`` holds the value
    read at onset (or the fault's ``param`` when given); ``invalid`` flags the sample not new.
    ``one_of``: exactly one of these optional fields. ``stress``: field -> channel class ->
    the range the stress envelope draws (within :func:`param_range`). ``magnitude``: one
    number for plots (None: the fault's duration), named ``magnitude_name`` in ``unit`` (one
    string, or one per channel class).
    """

    name: str
    required: tuple[str, ...]
    optional: tuple[str, ...]
    doc: str
    effect: str
    order: int
    param: str | None = None
    one_of: tuple[str, ...] = ()
    addend: Callable | None = None
    constant: bool = False
    draw: Callable | None = None
    stress: dict = field(default_factory=dict)
    magnitude: Callable | None = None
    magnitude_name: str = ""
    unit: dict | str = "-"

    @property
    def fields(self) -> tuple[str, ...]:
        return (*self.required, *self.optional)

    @property
    def random(self) -> bool:
        return self.draw is not None


_KIND_ROWS = (
    FaultKind("noise", (), ("sigma", "level"),
              "adds zero-mean Gaussian noise; sigma absolute, or level x channel scale",
              effect="add", order=3, one_of=("sigma", "level"), draw=_draw_noise,
              stress={"level": {"pos": (0.0, 0.1), "theta": (0.0, 0.1), "wheel": (0.0, 0.1)}},
              magnitude=lambda f: f.level if f.level is not None else f.sigma,
              magnitude_name="noise level", unit="of scale"),
    FaultKind("bias", ("value",), (), "adds a constant offset",
              effect="add", order=1, param="value", addend=lambda f, t: f.value, constant=True,
              stress={"value": {"pos": (-3.0, 3.0), "theta": (-1.0, 1.0),
                                "wheel": (-10.0, 10.0)}},
              magnitude=lambda f: abs(f.value), magnitude_name="|bias|", unit=_POS_RAD_WHEEL),
    FaultKind("drift", ("rate",), (), "adds rate x (t - start): a ramp",
              effect="add", order=2, param="rate", addend=lambda f, t: f.rate * (t - f.start),
              stress={"rate": {"pos": (-0.2, 0.2), "theta": (-0.05, 0.05),
                               "wheel": (-1.0, 1.0)}},
              magnitude=lambda f: abs(f.rate), magnitude_name="|rate|",
              unit={"pos": "m/s", "theta": "rad/s", "wheel": "rad/s²"}),
    FaultKind("stuck", (), ("value",), "holds the value read at onset (or the given value)",
              effect="hold", order=5, param="value", magnitude_name="stuck for", unit="s"),
    FaultKind("dropout", (), (), "no new sample: the channel is flagged invalid and holds",
              effect="invalid", order=6, magnitude_name="dropped for", unit="s"),
    FaultKind("spike", ("amplitude",), ("probability",),
              "adds +-amplitude with the given probability per sample (default 0.05)",
              effect="add", order=4, param="amplitude", draw=_draw_spike,
              stress={"amplitude": {"pos": (0.1, 5.0), "theta": (0.05, 2.0),
                                    "wheel": (1.0, 30.0)},
                      "probability": {"pos": (0.01, 0.2), "theta": (0.01, 0.2),
                                      "wheel": (0.01, 0.2)}},
              magnitude=lambda f: f.amplitude, magnitude_name="amplitude", unit=_POS_RAD_WHEEL),
    FaultKind("scale", ("gain",), (), "multiplies the true value by gain",
              effect="gain", order=0, param="gain",
              stress={"gain": {"pos": (0.5, 1.5), "theta": (0.5, 1.5), "wheel": (0.0, 2.0)}},
              magnitude=lambda f: abs(f.gain - 1.0), magnitude_name="|gain − 1|", unit="-"),
)
#: The sensor fault kinds, in the file format's order (the stress envelope draws in this order).
KINDS: dict[str, FaultKind] = {k.name: k for k in _KIND_ROWS}
#: For each sensor fault kind: (required fields, optional fields), and what it does.
SENSOR_KINDS: dict[str, tuple[tuple[str, ...], tuple[str, ...], str]] = {
    k.name: (k.required, k.optional, k.doc) for k in _KIND_ROWS}
#: The order in which the faults of one channel apply, whatever their order in the schedule
#: (docs/faults.md): scale, bias, drift, noise, spike, stuck, dropout.
KIND_ORDER = tuple(k.name for k in sorted(_KIND_ROWS, key=lambda k: k.order))
KIND_RANK = {kind: k for k, kind in enumerate(KIND_ORDER)}


def apply_order(faults) -> list[int]:
    """Indices of ``faults`` (sensor faults) in the order they apply (``KIND_ORDER``)."""
    return sorted(range(len(faults)), key=lambda n: KIND_RANK[faults[n].kind])


class FaultScheduleError(UserError, ValueError):
    """A fault schedule that is malformed; the message names the field."""


@dataclass(frozen=True)
class SensorFault:
    """One sensor fault on one channel, active for start <= t < end."""

    kind: str
    channel: str
    start: float = 0.0
    end: float | None = None
    sigma: float | None = None
    level: float | None = None
    value: float | None = None
    rate: float | None = None
    amplitude: float | None = None
    probability: float | None = None
    gain: float | None = None

    def active(self, t: float) -> bool:
        return t >= self.start and (self.end is None or t < self.end)

    @property
    def index(self) -> int:
        return CHANNELS.index(self.channel)


@dataclass(frozen=True)
class ActuatorFault:
    """Efficiency loss on one side: 1 before start, ramps linearly to eta over ramp seconds."""

    side: str
    eta: float
    start: float = 0.0
    ramp: float = 0.0
    end: float | None = None

    def factor(self, t: float) -> float:
        if t < self.start or (self.end is not None and t >= self.end):
            return 1.0
        if self.ramp <= 0.0:
            return self.eta
        return self._ramped(min(1.0, (t - self.start) / self.ramp))

    def _ramped(self, frac):
        """The efficiency a fraction ``frac`` into the ramp (a float or an array)."""
        return 1.0 - (1.0 - self.eta) * frac

    def factor_array(self, t: np.ndarray) -> np.ndarray:
        """:meth:`factor` over an array of times: the same operations, so the same bits."""
        off = (t < self.start) if self.end is None else ((t < self.start) | (t >= self.end))
        if self.ramp <= 0.0:
            on = np.full(t.shape, self.eta)
        else:
            on = self._ramped(np.minimum(1.0, (t - self.start) / self.ramp))
        return np.where(off, 1.0, on)


def _num(where: str, raw, *, positive=False, nonneg=False, lo=None, hi=None) -> float:
    if isinstance(raw, bool) or not isinstance(raw, (int, float)):
        raise FaultScheduleError(f"{where}: expected a number, got {raw!r}")
    v = float(raw)
    if not math.isfinite(v):
        raise FaultScheduleError(f"{where}: expected a finite number, got {raw!r}")
    if positive and v <= 0:
        raise FaultScheduleError(f"{where}: expected a positive number, got {raw!r}")
    if nonneg and v < 0:
        raise FaultScheduleError(f"{where}: expected a number >= 0, got {raw!r}")
    if lo is not None and v < lo or hi is not None and v > hi:
        if lo is None:
            raise FaultScheduleError(f"{where}: expected a number <= {hi}, got {raw!r}")
        raise FaultScheduleError(f"{where}: expected a number in [{lo}, {hi}], got {raw!r}")
    return v


def _window(where: str, d: dict) -> tuple[float, float | None]:
    start = _num(f"{where}.start", d.get("start", 0.0), nonneg=True)
    end = d.get("end")
    if end is not None:
        end = _num(f"{where}.end", end)
        if end <= start:
            raise FaultScheduleError(f"{where}.end: expected > start ({start}), got {end!r}")
    return start, end


def _sensor_from_dict(where: str, d) -> SensorFault:
    if not isinstance(d, dict):
        raise FaultScheduleError(f"{where}: expected a table, got {d!r}")
    kind = d.get("kind")
    if kind not in KINDS:
        raise FaultScheduleError(
            f"{where}.kind: expected one of {sorted(KINDS)!r}, got {kind!r}")
    channel = d.get("channel")
    if channel not in CHANNELS:
        raise FaultScheduleError(
            f"{where}.channel: expected one of {list(CHANNELS)!r}, got {channel!r}")
    fk = KINDS[kind]
    required, optional = fk.required, fk.optional
    allowed = {"kind", "channel", "start", "end", *required, *optional}
    for key in d:
        if key not in allowed:
            raise FaultScheduleError(
                f"{where}.{key}: not a field of a {kind!r} fault (fields: {sorted(allowed)!r})")
    for key in required:
        if key not in d:
            raise FaultScheduleError(f"{where}.{key}: required for a {kind!r} fault")
    start, end = _window(where, d)
    cls = channel_class(channel)
    kw = {}
    for key in fk.fields:
        if key in d:
            kw[key] = _num(f"{where}.{key}", d[key], **field_checks(key, cls))
    if fk.one_of and sum(key in kw for key in fk.one_of) != 1:
        raise FaultScheduleError(f"{where}.{fk.one_of[0]}: a {kind} fault needs exactly one "
                                 f"of {', '.join(fk.one_of)}")
    return SensorFault(kind=kind, channel=channel, start=start, end=end, **kw)


def _actuator_from_dict(where: str, d) -> ActuatorFault:
    if not isinstance(d, dict):
        raise FaultScheduleError(f"{where}: expected a table, got {d!r}")
    allowed = {"side", "eta", "start", "ramp", "end"}
    for key in d:
        if key not in allowed:
            raise FaultScheduleError(
                f"{where}.{key}: not a field of an actuator fault (fields: {sorted(allowed)!r})")
    side = d.get("side")
    if side not in SIDES:
        raise FaultScheduleError(f"{where}.side: expected one of {list(SIDES)!r}, got {side!r}")
    if "eta" not in d:
        raise FaultScheduleError(f"{where}.eta: required for an actuator fault")
    eta = _num(f"{where}.eta", d["eta"], lo=0.0, hi=1.0)
    start, end = _window(where, d)
    ramp = _num(f"{where}.ramp", d.get("ramp", 0.0), nonneg=True)
    return ActuatorFault(side=side, eta=eta, start=start, ramp=ramp, end=end)


@dataclass(frozen=True)
class FaultSchedule:
    """Sensor and actuator faults of one run."""

    sensor: tuple[SensorFault, ...] = ()
    actuator: tuple[ActuatorFault, ...] = ()

    def __add__(self, other: FaultSchedule) -> FaultSchedule:
        return FaultSchedule(self.sensor + other.sensor, self.actuator + other.actuator)

    def eta(self, t: float) -> tuple[float, float]:
        """Actuator efficiency (eta_L, eta_R) at time t: the product of the active faults."""
        eL = eR = 1.0
        for f in self.actuator:
            if f.side == "left":
                eL *= f.factor(t)
            else:
                eR *= f.factor(t)
        return eL, eR

    def eta_array(self, t: np.ndarray) -> np.ndarray:
        """:meth:`eta` over an array of times: (len(t), 2), the same bits."""
        e = [np.ones(len(t)), np.ones(len(t))]   # 1.0 * factor is exact, as in eta
        for f in self.actuator:
            side = 0 if f.side == "left" else 1
            e[side] = e[side] * f.factor_array(t)
        return np.stack(e, axis=1)

    # -- file format ---------------------------------------------------------------------
    def to_dict(self) -> dict:
        def clean(obj) -> dict:
            return {k: v for k, v in dataclasses.asdict(obj).items() if v is not None}

        return {"sensor": [clean(f) for f in self.sensor],
                "actuator": [clean(f) for f in self.actuator]}

    @classmethod
    def from_dict(cls, data, where: str = "schedule") -> FaultSchedule:
        if not isinstance(data, dict):
            raise FaultScheduleError(f"{where}: expected a table, got {type(data).__name__}")
        unknown = set(data) - {"sensor", "actuator"}
        if unknown:
            raise FaultScheduleError(
                f"{where}.{sorted(unknown)[0]}: unknown section (expected sensor, actuator)")
        out = []
        for key, parse in (("sensor", _sensor_from_dict), ("actuator", _actuator_from_dict)):
            items = data.get(key, [])
            if not isinstance(items, list):
                raise FaultScheduleError(f"{where}.{key}: expected a list, got {items!r}")
            out.append(tuple(parse(f"{key}[{i}]", d) for i, d in enumerate(items)))
        return cls(*out)

    @classmethod
    def load(cls, path: str | Path) -> FaultSchedule:
        """Read a schedule from a .toml or .json file."""
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise FaultScheduleError(
                f"{path}: cannot read fault schedule ({exc.strerror or exc})") from exc
        except UnicodeDecodeError as exc:
            raise FaultScheduleError(f"{path}: not a UTF-8 text file (byte {exc.start}: "
                                     f"{exc.reason})") from None
        try:
            data = json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
        except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
            raise FaultScheduleError(
                f"{path}: not valid {path.suffix[1:] or 'toml'}: {exc}") from exc
        except RecursionError:
            raise FaultScheduleError(f"{path}: nested too deeply") from None
        try:
            return cls.from_dict(data, where=path.name)
        except FaultScheduleError as exc:  # name the file in front of the field
            if str(exc).startswith(path.name):
                raise
            raise FaultScheduleError(f"{path.name}: {exc}") from None

    def dumps(self, fmt: str = "toml") -> str:
        if fmt == "json":
            return json.dumps(self.to_dict(), indent=2) + "\n"
        import tomli_w

        return tomli_w.dumps(self.to_dict())

    def dump(self, path: str | Path) -> None:
        path = Path(path)
        path.write_text(self.dumps("json" if path.suffix == ".json" else "toml"))


def paper_noise(level: float, channels=CHANNELS, start: float = 0.0) -> FaultSchedule:
    """The paper's "5 % white noise" on the given channels (MODEL.md §6 decision)."""
    return FaultSchedule(sensor=tuple(
        SensorFault(kind="noise", channel=c, start=start, level=level) for c in channels))


class SensorFaultInjector:
    """Applies the sensor faults of a schedule to one sample of the five channels.

    Order on a channel: ``KIND_ORDER`` (scale, bias, drift, noise, spike, then stuck, then
    dropout); what each kind does is its row of :data:`KINDS`. ``scales`` are the channel
    scales that ``level`` refers to.
    """

    def __init__(self, schedule: FaultSchedule, scales, rng: np.random.Generator):
        self.faults = schedule.sensor
        self.scales = tuple(float(s) for s in scales)
        self.rng = rng
        self._stuck: dict[int, float] = {}
        self._order = apply_order(self.faults)
        # (n, fault, channel, its row, the row's effect) in apply order, looked up once
        self._rows = [(n, self.faults[n], self.faults[n].index, KINDS[self.faults[n].kind],
                       KINDS[self.faults[n].kind].effect) for n in self._order]

    def apply(self, t: float, values: list[float], valid: list[bool], group) -> None:
        """Modify ``values`` and ``valid`` in place for the channels in ``group``."""
        stuck_now = []
        for n, f, i, kind, effect in self._rows:
            if i not in group:  # another sensor's call: leave its faults (and stuck values) alone
                continue
            if not f.active(t):
                if effect == "hold":
                    self._stuck.pop(n, None)
                continue
            if effect == "gain":
                values[i] *= getattr(f, kind.param)
            elif effect == "add":
                if kind.draw is None:
                    values[i] += kind.addend(f, t)
                else:
                    a = kind.draw(f, self.rng, self.scales[i])
                    if a is not None:
                        values[i] += a
            elif effect == "hold":
                stuck_now.append((n, i, getattr(f, kind.param)))
            elif effect == "invalid":
                valid[i] = False
        for n, i, held in stuck_now:
            if n not in self._stuck:
                self._stuck[n] = values[i] if held is None else held
            values[i] = self._stuck[n]


# -- the batched injector (B schedules over numpy arrays, the same bits) -----------------------
def _end(f) -> float:
    return math.inf if f.end is None else float(f.end)


def _window_mask(ts, start, end, cols, B: int):
    """bool (len(ts), B): ts >= start[j] and ts < end[j] for the columns j in cols (False
    elsewhere). The window is a run of rows: found by searchsorted, which compares the same
    doubles with the same < as the scalar ``SensorFault.active``."""
    m = np.zeros((len(ts), B), dtype=bool)
    if len(cols):
        lo = np.searchsorted(ts, start[cols], "left").tolist()
        hi = np.searchsorted(ts, end[cols], "left").tolist()
        for c, a, b in zip(cols.tolist(), lo, hi):
            if a < b:
                m[a:b, c] = True
    return m


class _WindowSlot:
    """Slot s of one channel for one effect: the s-th such fault of each scenario, active for
    start[j] <= t < end[j] (start inf: scenario j has no fault in this slot); the ``invalid``
    kinds use it as it is."""

    def __init__(self, B: int):
        self.start = np.full(B, math.inf)
        self.end = np.full(B, math.inf)

    def mask(self, ts, cols=None):
        """bool (len(ts), B): where the fault of column j is active (only the ``cols``)."""
        if cols is None:
            cols = np.flatnonzero(self.start < math.inf)
        return _window_mask(ts, self.start, self.end, cols, len(self.start))


class _OpSlot(_WindowSlot):
    """Slot s of one channel: the s-th ``gain`` or ``add`` fault of each scenario.

    Per block of steps (``prepare``; rows = steps, columns = scenarios): ``Ms`` where the
    value is multiplied by ``param`` (an active gain fault); ``Ma`` where ``Ad`` (``param``
    when every addend of the slot is constant) is added: an active deterministic addend, a
    random draw that added something; ``any_ms`` / ``any_ma``: per step, whether any scenario
    has it (Python bools, so an idle slot costs nothing).
    """

    def __init__(self, B: int):
        super().__init__(B)
        self.param = np.zeros(B)            # the gain, or a constant addend
        self.effect = np.zeros(B, dtype=np.int8)   # 0 none, 1 gain, 2 add, 3 random add
        self.timed: dict[int, SensorFault] = {}    # columns whose addend depends on t

    def finish(self) -> None:
        e = self.effect
        self.scale_cols = np.flatnonzero(e == 1)
        self.det_cols = np.flatnonzero(e == 2)
        self.const_cols = np.array([j for j in self.det_cols.tolist() if j not in self.timed],
                                   dtype=np.int64)
        self.any_scale = len(self.scale_cols) > 0
        self.any_rand = bool((e == 3).any())
        self.any_add = len(self.det_cols) > 0 or self.any_rand
        self.const_addend = not self.timed and not self.any_rand

    def prepare(self, ts) -> None:
        """The deterministic part of a block (times ts); the random part is written into
        ``Ad`` / ``Ma`` by the injector, then ``seal``."""
        if self.any_scale:
            self.Ms = self.mask(ts, self.scale_cols)
            self.any_ms = self.Ms.any(axis=1).tolist()
        if self.any_add:
            self.Ma = self.mask(ts, self.det_cols)
            if not self.const_addend:
                self.Ad = np.zeros((len(ts), len(self.effect)))
                self.Ad[:, self.const_cols] = self.param[self.const_cols]
                for j, f in self.timed.items():
                    self.Ad[:, j] = KINDS[f.kind].addend(f, ts)

    def seal(self) -> None:
        if self.any_add:
            self.any_ma = self.Ma.any(axis=1).tolist()


class _HoldSlot(_WindowSlot):
    """Slot s of one channel's ``hold`` faults: the value held (``value`` where the fault
    gives one, else the value read at onset) while the slot's fault is active."""

    def __init__(self, B: int):
        super().__init__(B)
        self.value = np.zeros(B)
        self.has_value = np.zeros(B, dtype=bool)

    def reset(self) -> None:
        B = len(self.start)
        self.held = np.zeros(B, dtype=bool)
        self.any_held = False
        self.hval = np.zeros(B)

    def prepare(self, ts) -> None:
        self.act = self.mask(ts)
        self.any_act = self.act.any(axis=1).tolist()


class _Draw:
    """One random fault of one scenario, in the injector's draw order."""

    __slots__ = ("slot", "f", "scale", "kind", "start", "end", "pose")

    def __init__(self, slot, f, scale: float, pose: bool):
        self.slot = slot
        self.f = f
        self.scale = scale
        self.kind = f.kind
        self.start = f.start
        self.end = _end(f)
        self.pose = pose


class BatchedFaultInjector:
    """The B injectors ``SensorFaultInjector(schedules[j], scales[j], rngs[j])`` over arrays.

    The faults of a channel are laid out in *slots* (slot s holds the s-th fault of that
    channel's ``gain``/``add`` kinds, in ``KIND_ORDER``, of each scenario; likewise the
    ``hold`` and ``invalid`` kinds), so one numpy operation per slot applies them to every
    scenario, masked where a fault is inactive (``np.multiply/np.add(..., where=active)``: an
    inactive fault leaves the value untouched, no ``+ 0.0`` that would turn -0.0 into +0.0).

    The random draws depend only on the fault stream and on which faults are active at t in
    the group being sampled (the pose group on GNSS steps, the wheel group every step), never
    on the values, so :meth:`prepare` replays them a block of steps ahead in the scalar
    injector's order: per step, the active random pose faults then the active random wheel
    faults. A scenario whose random faults are all noise gets one bulk ``standard_normal`` per
    block; all spikes: one bulk ``random`` walked in Python; any other mix: a scalar replay
    through each kind's ``draw`` (numpy ``Generator`` draws are sequential on the bit stream,
    so a bulk draw gives the numbers of the single draws; ``tests/test_batch_io.py``).
    """

    def __init__(self, schedules, scales, rngs, pose=(0, 1, 2), wheels=(3, 4)):
        schedules = list(schedules)
        self.rngs = list(rngs)
        self.B = B = len(schedules)
        self.pose, self.wheels = tuple(pose), tuple(wheels)
        per = []   # per scenario: (ops[i], holds[i], drops[i]) lists of faults, apply order
        for sched in schedules:
            fs = [sched.sensor[n] for n in apply_order(sched.sensor)]
            eff = [KINDS[f.kind].effect for f in fs]
            per.append((fs, *([[f for f, e in zip(fs, eff) if f.index == i and e in want]
                                for i in range(5)] for want in (("gain", "add"), ("hold",),
                                                                 ("invalid",)))))
        def slots(cls, which):
            return [[cls(B) for _ in range(max((len(p[which][i]) for p in per), default=0))]
                    for i in range(5)]

        self._ops, self._holds, self._drops = (slots(_OpSlot, 1), slots(_HoldSlot, 2),
                                               slots(_WindowSlot, 3))
        self._plans: list[list[_Draw]] = []
        self._modes: list[str] = []
        self.wheel_fault = np.zeros(B, dtype=bool)
        for j, (fs, ops, holds, drops) in enumerate(per):
            slot_of = {}
            for i in range(5):
                for sl, f in zip(self._ops[i], ops[i]):
                    kind = KINDS[f.kind]
                    sl.start[j], sl.end[j] = f.start, _end(f)
                    if kind.effect == "gain":
                        sl.effect[j], sl.param[j] = 1, getattr(f, kind.param)
                    elif kind.random:
                        sl.effect[j] = 3
                    else:
                        sl.effect[j] = 2
                        if kind.constant:
                            sl.param[j] = kind.addend(f, 0.0)
                        else:
                            sl.timed[j] = f
                    slot_of[id(f)] = sl
                for st, f in zip(self._holds[i], holds[i]):
                    st.start[j], st.end[j] = f.start, _end(f)
                    held = getattr(f, KINDS[f.kind].param)
                    if held is not None:
                        st.value[j], st.has_value[j] = held, True
                for d, f in zip(self._drops[i], drops[i]):
                    d.start[j], d.end[j] = f.start, _end(f)
            self.wheel_fault[j] = any(f.index in self.wheels for f in fs)
            # draw order: per step the pose call (its faults in order), then the wheels
            rand = [f for f in fs if KINDS[f.kind].random]
            plan = [_Draw(slot_of[id(f)], f, float(scales[j][f.index]), grp is self.pose)
                    for grp in (self.pose, self.wheels) for f in rand if f.index in grp]
            kinds = {d.kind for d in plan}
            self._plans.append(plan)
            self._modes.append("none" if not plan else kinds.pop() if len(kinds) == 1
                               and kinds <= {"noise", "spike"} else "mixed")
        for i in range(5):
            for sl in self._ops[i]:
                sl.finish()
        self._random_scenarios = [j for j in range(B) if self._plans[j]]
        self.any_wheel_fault = bool(self.wheel_fault.any())
        self.reset()

    def reset(self) -> None:
        """The state before the first sample."""
        self._ubuf = [np.empty(0)] * self.B
        for i in range(5):
            for st in self._holds[i]:
                st.reset()

    # -- a block of steps ahead: the fault windows evaluated, the random draws replayed -------
    def prepare(self, ts, gnss) -> None:
        """The block of steps at times ``ts`` (``gnss``: bool per step, a pose sample)."""
        B, rows = self.B, len(ts)
        for i in range(5):
            for sl in self._ops[i]:
                sl.prepare(ts)
            for st in self._holds[i]:
                st.prepare(ts)
        self._drop = [None] * 5               # per channel: (keep mask, any dropout) per step
        for i in range(5):
            if self._drops[i]:
                on = np.zeros((rows, B), dtype=bool)
                for d in self._drops[i]:
                    on |= d.mask(ts)
                self._drop[i] = (~on, on.any(axis=1).tolist())
        for j in self._random_scenarios:
            plan = self._plans[j]
            A = np.empty((rows, len(plan)), dtype=bool)
            for c, d in enumerate(plan):
                a = (ts >= d.start) & (ts < d.end)
                A[:, c] = a & gnss if d.pose else a
            if self._modes[j] == "noise":   # one normal per active fault per call, in order
                V = np.zeros(A.shape)
                V[A] = self.rngs[j].standard_normal(int(A.sum()))
                V *= np.array([noise_sigma(d.f, d.scale) for d in plan])
                Fm = A
            else:
                V, Fm = self._walk(j, plan, A)
            for c, d in enumerate(plan):
                d.slot.Ad[:, j] = V[:, c]
                d.slot.Ma[:, j] = Fm[:, c]
        for i in range(5):
            for sl in self._ops[i]:
                sl.seal()

    def _walk(self, j: int, plan, A):
        """Replay the draws of the events (row-major order of A) one by one."""
        er, ec = np.nonzero(A)
        V = np.zeros(A.shape)
        Fm = np.zeros(A.shape, dtype=bool)
        rng = self.rngs[j]
        out_r, out_c, out_v = [], [], []
        if self._modes[j] == "spike":   # uniforms only: one bulk draw, walked here
            pa = [spike_probability(d.f) for d in plan]
            pb = [d.f.amplitude for d in plan]
            E = len(er)
            U = self._ubuf[j]
            if len(U) < 2 * E:
                U = np.concatenate([U, rng.random(2 * E - len(U))])
            ul = U.tolist()
            p = 0
            for r, c in zip(er.tolist(), ec.tolist()):
                if ul[p] < pa[c]:
                    out_r.append(r)
                    out_c.append(c)
                    out_v.append(pb[c] if ul[p + 1] < 0.5 else -pb[c])
                    p += 2
                else:
                    p += 1
            self._ubuf[j] = U[p:]
        else:                           # any mix: the scalar draws, as the injector makes them
            draws = [(KINDS[d.kind].draw, d.f, d.scale) for d in plan]
            for r, c in zip(er.tolist(), ec.tolist()):
                draw, f, scale = draws[c]
                a = draw(f, rng, scale)
                if a is not None:
                    out_r.append(r)
                    out_c.append(c)
                    out_v.append(a)
        if out_r:
            V[out_r, out_c] = out_v
            Fm[out_r, out_c] = True
        return V, Fm

    # -- one group call ---------------------------------------------------------------------
    def apply(self, i: int, r: int, v, vrow) -> None:
        """The injector on channel i for one group call at row r of the block (v: the (B,)
        values, vrow: the (B,) validity, both in place)."""
        for sl in self._ops[i]:
            if sl.any_scale and sl.any_ms[r]:
                np.multiply(v, sl.param, out=v, where=sl.Ms[r])
            if sl.any_add and sl.any_ma[r]:
                np.add(v, sl.param if sl.const_addend else sl.Ad[r], out=v, where=sl.Ma[r])
        for st in self._holds[i]:
            if not st.any_act[r]:
                if st.any_held:       # every fault of this slot ended: forget the values
                    st.held = np.zeros(self.B, dtype=bool)
                    st.any_held = False
                continue
            act = st.act[r]
            new = act & ~st.held
            if new.any():
                st.hval = np.where(new, np.where(st.has_value, st.value, v), st.hval)
            st.held = act
            st.any_held = True
            np.copyto(v, st.hval, where=act)
        dr = self._drop[i]
        if dr is not None and dr[1][r]:
            vrow &= dr[0][r]


def batched_eta(schedules, n_steps: int, T: float) -> np.ndarray:
    """(n_steps, B, 2): ``schedules[j].eta(k * T)`` for every step k and scenario j."""
    t = np.arange(int(n_steps)) * T
    schedules = list(schedules)
    out = np.ones((len(t), len(schedules), 2))
    for j, sched in enumerate(schedules):
        out[:, j] = sched.eta_array(t)
    return out
