"""Fault envelopes as data: the bounds that both the hypothesis strategies (``support.strategies``)
and the campaign's seeded random sampler (``hil.campaign.cases``, :func:`sample_case`) draw from.

Two envelopes (docs/campaigns.md):

``assumption-2``
    The regime where the paper's guarantees apply: *gradual* sensor faults (bounded noise, slow
    drift, small gain errors) and *slow* efficiency loss (a ramp of at least 10 s to eta >= 0.6).
    Every fault kind of this envelope has a bounded rate of change, which is what Assumption 2
    of the paper asks of the faults the observers must track.
``stress``
    Everything the foundation can inject: abrupt steps (bias), stuck values, dropouts, spikes,
    gain errors, noise, drift, on every channel, with actuator losses down to eta = 0.3 (steps
    or ramps). Bus faults of the HIL harness (drop, corrupt, replay, silence...) belong to this
    envelope too (``support.strategies.bus_fault_schedules``).

Magnitudes are per channel class: ``pos`` (x, y) in m, ``theta`` in rad, ``wheel`` (omega_l,
omega_r) in rad/s; ``noise`` is a ``level`` (fraction of the channel's scale, as the paper's
"5 %"). ``stuck`` holds the value read at onset and ``dropout`` has no magnitude: their
magnitude for plots is the fault's duration.

The kinds, their fields, the ranges a schedule accepts, the stress envelope's ranges and the
plot magnitudes are those of the fault table ``hil.sim.faults.KINDS``; an envelope is checked
against it when it is built (:func:`check_envelope`): only kinds of the table, a range for every
field a drawn fault needs, each within what a fault schedule accepts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from firmware_model.interface import CHANNELS
from firmware_model.reference.ftc import FTCGains
from hil.sim.faults import (
    KINDS,
    SIDES,
    ActuatorFault,
    FaultSchedule,
    SensorFault,
    channel_class,
    noise_sigma,
    param_range,
)
from hil.sim.trajectories import Circle, FigureEight, Trajectory

__all__ = ["Envelope", "ENVELOPES", "get_envelope", "check_envelope", "channel_class", "magnitude",
           "sample_schedule", "sample_trajectory", "sample_pose", "sample_case",
           "start_pose", "IDENTIFIABLE", "identifiable", "MAGNITUDE_UNITS", "magnitude_unit",
           "magnitude_label", "describe"]

Range = tuple[float, float]


@dataclass(frozen=True)
class Envelope:
    """The bounds of one envelope (every range is [lo, hi], inclusive)."""

    name: str
    doc: str
    #: sensor fault kinds drawn, and the channels they go on
    sensor_kinds: tuple[str, ...]
    channels: tuple[str, ...] = CHANNELS
    #: number of sensor / actuator faults in one schedule
    n_sensor: tuple[int, int] = (0, 2)
    n_actuator: tuple[int, int] = (0, 1)
    #: onset of a fault [s] and its length [s] (None: open-ended allowed, with p = 1/2)
    onset: Range = (5.0, 10.0)
    length: Range = (1.0, 10.0)
    open_ended: bool = True
    #: at most one fault of each kind on a channel: the bounds are per channel, and two drifts
    #: (gains, noises) on one channel add up past them (found by the discovery run: two
    #: 7.8 mm/s drifts on x, 15.6 mm/s in all, against the 1 cm/s the envelope states)
    one_per_kind_and_channel: bool = False
    #: kind -> field -> channel class -> range
    magnitudes: dict = field(default_factory=dict)
    #: actuator: efficiency reached and the ramp length [s] (0: a step allowed when lo = 0)
    eta: Range = (0.6, 1.0)
    ramp: Range = (10.0, 30.0)
    #: trajectories: circle radius [m], circle speed [m/s], figure-eight scale ax [m]
    #: (ay = ax / 2), figure-eight angular rate [rad/s]; probability of a figure-eight
    radius: Range = (6.0, 15.0)
    speed: Range = (0.5, 1.2)
    eight_scale: Range = (8.0, 14.0)
    eight_omega: Range = (0.06, 0.1)
    p_eight: float = 0.3
    #: initial pose: offset from the reference's start point [m] and heading offset [rad]
    pose_offset: Range = (0.0, 0.5)
    heading_offset: Range = (-0.2, 0.2)
    #: run length the properties use [s]
    duration: float = 20.0

    def __post_init__(self):
        check_envelope(self)

    def kind_fields(self, kind: str) -> dict:
        return self.magnitudes.get(kind, {})

    def eight_scale_for(self, omega: float) -> Range:
        """The figure-eight scales allowed at angular rate omega: ``eight_scale`` capped so
        that the peak reference speed, sqrt(2) ax omega (at the start, the centre crossing),
        stays within the circles' ``speed`` range. A faster figure-eight asks for more than
        the torque limit from a standing start (measured on the 1,000-case stress campaign:
        of the figure-eights with a peak speed of 1.6-2.1 m/s, 5 of 39 never armed their
        residual tests and 9 armed after 5 s, against none of the 834 cases below 1.2 m/s;
        docs/campaigns.md)."""
        lo, hi = self.eight_scale
        return (lo, max(lo, min(hi, self.speed[1] / (math.sqrt(2.0) * omega))))


def check_envelope(env: Envelope) -> None:
    """Raise ``ValueError`` unless ``env`` draws only kinds of the fault table
    (``hil.sim.faults.KINDS``), with a range on each of its channels' classes for every field a
    drawn fault needs (the required ones, and exactly one of a ``one_of`` group) and only for
    fields of the kind, each range within what a fault schedule accepts
    (``hil.sim.faults.param_range``)."""
    where = f"envelope {env.name!r}"
    for kind in env.sensor_kinds:
        if kind not in KINDS:
            raise ValueError(f"{where}: sensor kind {kind!r} is not a kind of the fault table "
                             f"(hil.sim.faults.KINDS: {list(KINDS)!r})")
    classes = sorted({channel_class(c) for c in env.channels})
    for kind, fields in env.magnitudes.items():
        if kind not in env.sensor_kinds:
            raise ValueError(f"{where}: magnitudes for {kind!r}, which it does not draw")
        for fname, per in fields.items():
            if fname not in KINDS[kind].fields:
                raise ValueError(f"{where}: {kind}.{fname} is not a field of a {kind!r} fault "
                                 f"(fields: {list(KINDS[kind].fields)!r})")
            for cls in classes:
                if cls not in per:
                    raise ValueError(f"{where}: {kind}.{fname} has no range for {cls!r}")
                lo, hi = per[cls]
                plo, phi = param_range(fname, cls)
                if not plo <= lo <= hi <= phi:
                    raise ValueError(f"{where}: {kind}.{fname} on {cls!r}: expected a range "
                                     f"within [{plo}, {phi}], got {per[cls]!r}")
    for kind in env.sensor_kinds:
        fk, drawn = KINDS[kind], env.magnitudes.get(kind, {})
        missing = [f for f in fk.required if f not in drawn]
        if missing:
            raise ValueError(f"{where}: draws {kind!r} faults but has no range for {missing!r}")
        if fk.one_of and sum(f in drawn for f in fk.one_of) != 1:
            raise ValueError(f"{where}: a {kind!r} fault needs a range for exactly one of "
                             f"{list(fk.one_of)!r}")


_A2_MAG = {
    "noise": {"level": {"pos": (0.0, 0.005), "theta": (0.0, 0.005), "wheel": (0.0, 0.01)}},
    "drift": {"rate": {"pos": (-0.01, 0.01), "theta": (-0.002, 0.002),
                       "wheel": (-0.02, 0.02)}},
    "scale": {"gain": {"pos": (0.995, 1.005), "theta": (0.99, 1.01), "wheel": (0.98, 1.02)}},
}

#: every kind of the fault table, with the table's stress ranges
_STRESS_MAG = {k.name: k.stress for k in KINDS.values()}

ENVELOPES: dict[str, Envelope] = {
    "assumption-2": Envelope(
        name="assumption-2",
        doc="gradual sensor faults (noise <= 0.5 % of scale (1 % on wheels), drift <= 1 cm/s, "
            "2 mrad/s, 0.02 rad/s^2, gain within 0.5 % / 1 % / 2 %) and slow efficiency loss "
            "(ramps of 10-30 s to eta >= 0.6): the paper's Assumption 2 regime",
        sensor_kinds=("noise", "drift", "scale"),
        one_per_kind_and_channel=True,
        magnitudes=_A2_MAG,
        eta=(0.6, 1.0), ramp=(10.0, 30.0),
        # the start within 10 m of the origin: the residual range of the fixed-point FDI
        # (see docs/campaigns.md, "Found": a start farther out latches an overflow bit)
        radius=(5.0, 9.4), eight_scale=(8.0, 12.0)),
    "stress": Envelope(
        name="stress",
        doc="every sensor fault kind on every channel (abrupt biases up to 3 m / 1 rad / "
            "10 rad/s, stuck values, dropouts, spikes, gain 0-2 on wheels), actuator steps or "
            "ramps down to eta = 0.3; bus faults in the HIL",
        sensor_kinds=tuple(KINDS),
        n_sensor=(1, 3), n_actuator=(0, 2),
        onset=(3.0, 14.0), length=(0.2, 10.0),
        magnitudes=_STRESS_MAG,
        eta=(0.3, 1.0), ramp=(0.0, 10.0)),
}


def get_envelope(name: str | Envelope) -> Envelope:
    if isinstance(name, Envelope):
        return name
    try:
        return ENVELOPES[name]
    except KeyError:
        raise ValueError(f"unknown envelope {name!r}; expected one of "
                         f"{sorted(ENVELOPES)!r}") from None


# -- what is identifiable with this sensor set ------------------------------------------------
#: A fault the FTC's residual tests must flag within ``FLAG_WITHIN_S`` of its onset, provided
#: the onset is after the tests armed and the fault lasts at least that long: (kind, channel
#: class) -> the least |magnitude| (bias: |value|, scale: |gain - 1|). Pose jumps above the
#: test threshold (k_sigma sigma + margin: 0.33 m, 0.07 rad) with a factor 1.5; a wheel
#: channel off the slip envelope (0.08 |Omega| + 0.5 rad/s at Omega ~ 20 rad/s).
#: Stuck values, dropouts, drift, noise and spikes are not in the list: a value stuck at
#: constant speed, a slow drift or an isolated spike is consistent with the model (or is
#: handled as a missing sample), so the sensor set cannot tell it from the truth.
IDENTIFIABLE: dict[tuple[str, str], float] = {
    ("bias", "pos"): 0.5,
    ("bias", "theta"): 0.2,
    # 7 rad/s, not 5: the discovery run found 5 rad/s biases on omega_l, on a 6 m circle at
    # 1.19 m/s, flagged 2 s late while the pose channels raised false alarms; 6 and 7 rad/s
    # were flagged within 30 ms in the same cases (docs/campaigns.md, item 10)
    ("bias", "wheel"): 7.0,
    ("scale", "wheel"): 0.5,
}
FLAG_WITHIN_S = 1.0


def magnitude(f: SensorFault | ActuatorFault, run_end: float | None = None) -> float:
    """One number per fault for plots: |value|, |rate|, level, amplitude, |gain - 1|,
    1 - eta; the duration for stuck and dropout (when open-ended: up to ``run_end``, or inf
    without it). Units: :func:`magnitude_label`."""
    if isinstance(f, ActuatorFault):
        return 1.0 - f.eta
    of = KINDS[f.kind].magnitude
    if of is not None:
        return of(f)
    if f.end is None:
        return math.inf if run_end is None else max(0.0, run_end - f.start)
    return f.end - f.start


# -- units, for reports and plots -------------------------------------------------------------
#: The unit of a fault's magnitude by kind and channel class (``pos``: x, y; ``theta``;
#: ``wheel``: omega_l, omega_r). A kind whose magnitude has one unit on every channel maps to
#: a string.
MAGNITUDE_UNITS: dict[str, dict[str, str] | str] = {
    **{k.name: k.unit for k in KINDS.values()}, "actuator": "-"}
_MAGNITUDE_NAMES = {**{k.name: k.magnitude_name for k in KINDS.values()}, "actuator": "1 − η"}


def magnitude_unit(kind: str, cls: str | None = None) -> str:
    u = MAGNITUDE_UNITS[kind]
    return u if isinstance(u, str) else u[cls or "pos"]


def magnitude_label(kind: str, cls: str | None = None) -> str:
    """An axis label for :func:`magnitude` of ``kind`` on channel class ``cls``, with its
    unit: ``|rate| [rad/s²]``, ``noise level [of scale]``, ``1 − η [-]``..."""
    return f"{_MAGNITUDE_NAMES[kind]} [{magnitude_unit(kind, cls)}]"


def describe(f: SensorFault | ActuatorFault) -> str:
    """One line a person reads: ``drift on omega_l, -0.668 rad/s², 3.85-8.17 s``."""
    if isinstance(f, ActuatorFault):
        how = "step" if f.ramp <= 0 else f"ramp of {f.ramp:.1f} s"
        end = "" if f.end is None else f" until {f.end:.2f} s"
        return f"{f.side} motor to η = {f.eta:.3g} from {f.start:.2f} s ({how}){end}"
    cls = channel_class(f.channel)
    when = f"{f.start:.2f}-{f.end:.2f} s" if f.end is not None else f"from {f.start:.2f} s"
    k = f.kind
    if k in ("bias", "drift"):
        v = f.value if k == "bias" else f.rate
        what = f", {v:+.3g} {magnitude_unit(k, cls)}"
    elif k == "spike":
        what = f", ±{f.amplitude:.3g} {magnitude_unit(k, cls)}"
    elif k == "noise":
        what = (f", {100 * f.level:.3g} % of scale" if f.level is not None
                else f", σ {f.sigma:.3g}")
    elif k == "scale":
        what = f", gain {f.gain:.3g}"
    else:
        what = ""
    return f"{k} on {f.channel}{what}, {when}"


#: Below this efficiency an actuator loss voids the flag promise while it acts. Found by the
#: discovery run: a step to eta = 0.31 on the left motor at 3 s drives the loop to its torque
#: limit and the residual tests raise false pose alarms (theta at 5.3 s); a 5 rad/s bias on
#: omega_l at 6 s, at the IDENTIFIABLE threshold, was then flagged 2.0 s late (at eta >= 0.4,
#: or a 7 rad/s bias, within 0.03 s). The false alarms themselves are an open FDI defect
#: (docs/campaigns.md), recorded by a strict xfail.
#: It is judged on the side's efficiency, the product of its losses (FaultSchedule.eta):
#: the discovery run also found two left-motor losses of 0.47 each (0.22 together) and a
#: wheel gain error at its threshold that went unflagged.
#: 0.65 since issue 19 (was 0.4): a wheel channel is not tested while its side's low-passed
#: torque command exceeds FTCGains.wheel_trust_torque (24 N m, docs/ftc.md §4), and a side
#: below 0.65 needs more than that for the ~15 N m of a 1 m/s circle.
HEAVY_LOSS_ETA = 0.65
#: Margin factor over the residual test's threshold (as in IDENTIFIABLE).
TEST_MARGIN_FACTOR = 1.5


def identifiable(f: SensorFault, schedule: FaultSchedule | None = None,
                 scales=None) -> bool:
    """Is f a fault this sensor set must flag? Its magnitude reaches IDENTIFIABLE, and, when
    the rest of the ``schedule`` (with the channel ``scales`` its noise levels refer to) adds
    noise on f's channel during [onset, onset + FLAG_WITHIN_S]: a bias must also reach 1.5
    times the residual test's threshold at that noise, k_sigma sigma + margin (``FTCGains``;
    the test adapts to the noise it measures, docs/ftc.md), and a gain error is not promised
    at all (its residual, |g - 1| x Omega, depends on the wheel speed of the moment, and the
    test's noise estimate decays only after the noise ends). (Found by the 1,000-case stress
    campaign: the two unflagged faults that no dropout or stuck value hid sat under extra
    noise on their wheel channel: a -7.9 rad/s bias under 5 % noise, sigma 1.23 rad/s, where
    the threshold is 1.5 x (6 x 1.23 + 0.5) = 11.8 rad/s; a gain of 0.41 under 9 % noise,
    flagged 4.1 s late.)"""
    thr = IDENTIFIABLE.get((f.kind, channel_class(f.channel)))
    if thr is None or magnitude(f) < thr:
        return False
    if schedule is None:
        return True
    i = CHANNELS.index(f.channel)
    t0, t1 = f.start, f.start + FLAG_WITHIN_S
    # a heavy actuator loss under way (the product over a side's faults): HEAVY_LOSS_ETA
    for k in range(11):
        if min(schedule.eta(t0 + (t1 - t0) * k / 10.0)) < HEAVY_LOSS_ETA:
            return False
    var = 0.0
    for g in schedule.sensor:
        if g is f or g.kind != "noise" or g.channel != f.channel:
            continue
        if g.start < t1 and (g.end is None or g.end > t0):
            sig = noise_sigma(g, float(scales[i]))
            var += sig * sig
    if var == 0.0:
        return True

    if f.kind == "scale":
        return False
    gains = FTCGains()
    need = TEST_MARGIN_FACTOR * (gains.k_sigma * math.sqrt(var) + gains.fdi_margin[i])
    return magnitude(f) >= need


# -- the seeded sampler (numpy) ---------------------------------------------------------------
def _u(rng: np.random.Generator, r: Range) -> float:
    return float(rng.uniform(r[0], r[1])) if r[1] > r[0] else float(r[0])


def sample_sensor_fault(rng: np.random.Generator, env: Envelope) -> SensorFault:
    kind = env.sensor_kinds[int(rng.integers(len(env.sensor_kinds)))]
    channel = env.channels[int(rng.integers(len(env.channels)))]
    start = round(_u(rng, env.onset), 3)
    end = None
    if not env.open_ended or rng.random() < 0.5:
        end = round(start + max(0.01, _u(rng, env.length)), 3)
    kw = {}
    cls = channel_class(channel)
    for fname, per in env.kind_fields(kind).items():
        kw[fname] = _u(rng, per[cls])
    return SensorFault(kind=kind, channel=channel, start=start, end=end, **kw)


def sample_actuator_fault(rng: np.random.Generator, env: Envelope) -> ActuatorFault:
    side = SIDES[int(rng.integers(len(SIDES)))]
    return ActuatorFault(side=side, eta=_u(rng, env.eta), start=round(_u(rng, env.onset), 3),
                         ramp=_u(rng, env.ramp))


def sample_schedule(rng: np.random.Generator, env: Envelope) -> FaultSchedule:
    ns = int(rng.integers(env.n_sensor[0], env.n_sensor[1] + 1))
    na = int(rng.integers(env.n_actuator[0], env.n_actuator[1] + 1))
    sensor = [sample_sensor_fault(rng, env) for _ in range(ns)]
    if env.one_per_kind_and_channel:   # drop repeats (after drawing: the stream is unchanged)
        seen: set = set()
        sensor = [f for f in sensor
                  if (f.kind, f.channel) not in seen and not seen.add((f.kind, f.channel))]
    act = [sample_actuator_fault(rng, env) for _ in range(na)]
    sides: set = set()   # one loss per side: two would multiply below the envelope's floor
    act = [a for a in act if a.side not in sides and not sides.add(a.side)]
    return FaultSchedule(sensor=tuple(sensor), actuator=tuple(act))


def sample_trajectory(rng: np.random.Generator, env: Envelope) -> Trajectory:
    if rng.random() < env.p_eight:
        omega = _u(rng, env.eight_omega)
        ax = _u(rng, env.eight_scale_for(omega))
        return FigureEight(ax=ax, ay=ax / 2.0, y0=0.0, omega=omega)
    R = _u(rng, env.radius)
    return Circle(radius=R, omega=_u(rng, env.speed) / R)


def start_pose(traj: Trajectory) -> tuple[float, float, float]:
    """The reference's pose at t = 0 (position and tangent heading)."""
    x, y, dx, dy, _, _ = traj.pva(0.0)
    return (x, y, math.atan2(dy, dx))


def offset_pose(traj: Trajectory, dist: float, angle: float, dheading: float):
    x, y, th = start_pose(traj)
    return (x + dist * math.cos(angle), y + dist * math.sin(angle), th + dheading)


def sample_pose(rng: np.random.Generator, env: Envelope, traj: Trajectory):
    return offset_pose(traj, _u(rng, env.pose_offset), _u(rng, (-math.pi, math.pi)),
                       _u(rng, env.heading_offset))


def sample_case(seed: int, index: int, env: Envelope | str):
    """Case ``index`` of a campaign with ``seed``: (trajectory, pose, schedule, run seed).
    Each case has its own generator (``default_rng([seed, index])``), so a case does not
    depend on how the campaign is split over workers."""
    env = get_envelope(env)
    rng = np.random.default_rng([int(seed), int(index)])
    traj = sample_trajectory(rng, env)
    pose = sample_pose(rng, env, traj)
    sched = sample_schedule(rng, env)
    run_seed = int(rng.integers(0, 2**31 - 1))
    return traj, pose, sched, run_seed
