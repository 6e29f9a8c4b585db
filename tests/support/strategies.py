"""Hypothesis strategies for fault-injection properties (reusable outside the test suite).

Every strategy draws inside an envelope of ``hil.campaign.envelopes`` (``"assumption-2"`` or
``"stress"``, or an ``Envelope`` of your own), from the same bounds as the campaign's seeded
sampler (``hil.campaign.envelopes.sample_case``)::

    from hypothesis import given
    from support import strategies as hs

    @given(case=hs.cases("assumption-2", controller="ftc-fixed"))
    def test_mine(case):
        verdict = hil.campaign.cases.evaluate(case)
        ...

* :func:`sensor_faults` / :func:`actuator_faults` / :func:`fault_schedules`: every sensor
  fault kind of the fault table ``hil.sim.faults.KINDS`` on every channel (restrict with
  ``kinds`` / ``channels``), with onset times, lengths and magnitudes, the envelope's ranges;
* :func:`trajectories` (circle radius and speed, figure-eight scale), :func:`initial_poses`
  (an offset from the reference's start pose), :func:`seeds`;
* :func:`cases`: a whole ``hil.campaign.cases.Case``;
* :func:`process_image_rows`: input rows of a fixed-point program inside its declared ranges;
* :func:`can_frames`: arbitrary CAN frames (ids of the message set and others, any bytes);
* :func:`bus_fault_schedules`: bus faults of the HIL harness (the stress envelope).
"""

from __future__ import annotations

import math

from hypothesis import strategies as st

from firmware_model.interface import CHANNELS
from hil.campaign.envelopes import Envelope, channel_class, get_envelope, offset_pose
from hil.sim.faults import KINDS, SIDES, ActuatorFault, FaultSchedule, SensorFault
from hil.sim.trajectories import Circle, FigureEight

__all__ = ["sensor_faults", "actuator_faults", "fault_schedules", "trajectories",
           "initial_poses", "seeds", "cases", "process_image_rows", "can_frames",
           "bus_fault_schedules"]


def _float(r) -> st.SearchStrategy[float]:
    lo, hi = float(r[0]), float(r[1])
    if hi <= lo:
        return st.just(lo)
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def _times(r) -> st.SearchStrategy[float]:
    # millisecond resolution: readable fault files, exact TOML round trips
    lo, hi = int(math.ceil(r[0] * 1000)), int(math.floor(r[1] * 1000))
    return st.integers(lo, max(lo, hi)).map(lambda v: v / 1000.0)


@st.composite
def sensor_faults(draw, envelope: str | Envelope = "stress", kinds=None, channels=None):
    """One sensor fault of the envelope (``kinds`` / ``channels`` narrow the choice)."""
    env = get_envelope(envelope)
    kind = draw(st.sampled_from(tuple(kinds or env.sensor_kinds)))
    channel = draw(st.sampled_from(tuple(channels or env.channels)))
    start = draw(_times(env.onset))
    end = None
    if not env.open_ended or draw(st.booleans()):
        end = round(start + draw(_times((max(0.01, env.length[0]), env.length[1]))), 3)
    kw = {}
    cls = channel_class(channel)
    for fname, per in env.kind_fields(kind).items():
        kw[fname] = draw(_float(per[cls]))
    return SensorFault(kind=kind, channel=channel, start=start, end=end, **kw)


@st.composite
def actuator_faults(draw, envelope: str | Envelope = "stress"):
    env = get_envelope(envelope)
    return ActuatorFault(side=draw(st.sampled_from(SIDES)),
                         eta=draw(_float(env.eta)), start=draw(_times(env.onset)),
                         ramp=draw(_float(env.ramp)))


@st.composite
def fault_schedules(draw, envelope: str | Envelope = "stress"):
    env = get_envelope(envelope)
    unique = (lambda f: (f.kind, f.channel)) if env.one_per_kind_and_channel else None
    sensor = draw(st.lists(sensor_faults(env), min_size=env.n_sensor[0],
                           max_size=env.n_sensor[1], unique_by=unique))
    act = draw(st.lists(actuator_faults(env), min_size=env.n_actuator[0],
                        max_size=env.n_actuator[1], unique_by=lambda a: a.side))
    return FaultSchedule(sensor=tuple(sensor), actuator=tuple(act))


@st.composite
def trajectories(draw, envelope: str | Envelope = "stress"):
    env = get_envelope(envelope)
    if env.p_eight > 0 and draw(st.booleans()):
        omega = draw(_float(env.eight_omega))
        ax = draw(_float(env.eight_scale_for(omega)))
        return FigureEight(ax=ax, ay=ax / 2.0, y0=0.0, omega=omega)
    R = draw(_float(env.radius))
    return Circle(radius=R, omega=draw(_float(env.speed)) / R)


def initial_poses(envelope: str | Envelope, trajectory):
    """A start pose near the reference's start: an offset of ``pose_offset`` metres in any
    direction and ``heading_offset`` radians."""
    env = get_envelope(envelope)
    return st.builds(lambda d, a, h: offset_pose(trajectory, d, a, h), _float(env.pose_offset),
                     _float((-math.pi, math.pi)), _float(env.heading_offset))


def seeds() -> st.SearchStrategy[int]:
    return st.integers(0, 2**31 - 2)


@st.composite
def cases(draw, envelope: str | Envelope = "stress", controller: str = "ftc-fixed",
          duration: float | None = None):
    """A ``hil.campaign.cases.Case``: trajectory, initial pose, schedule and seed of the
    envelope."""
    from hil.campaign.cases import Case

    env = get_envelope(envelope)
    traj = draw(trajectories(env))
    pose = draw(initial_poses(env, traj))
    sched = draw(fault_schedules(env))
    return Case(0, controller, traj.to_dict(), pose, sched.to_dict(), draw(seeds()),
                env.duration if duration is None else float(duration), env.name)


def process_image_rows(prog, outside: bool = False):
    """One process-image input row of ``prog`` (``prog.inputs`` order) inside the declared
    ranges (``outside=True``: any DINT, which the program's input sites saturate)."""
    parts = []
    for node in prog.inputs:
        if node.is_bool:
            parts.append(st.integers(0, 1))
        elif outside:
            parts.append(st.integers(-(2**31) + 1, 2**31 - 1))
        else:
            parts.append(st.integers(node.type.lo, node.type.hi))
    return st.tuples(*parts).map(list)


def can_frames(ids=None):
    """(frame_id, data, dlc, is_extended, is_remote): the message set's ids (and ids near and
    outside it), any bytes, lengths 0-8 (and a DLC that may disagree with them)."""
    from hil.can.codec import load_codec

    known = sorted(load_codec().by_id) if ids is None else list(ids)
    fid = st.one_of(st.sampled_from(known), st.integers(0, 0x7FF))
    return st.tuples(fid, st.binary(min_size=0, max_size=8),
                     st.one_of(st.none(), st.integers(0, 15)), st.booleans(), st.booleans())


_BUS_KINDS = ("drop", "corrupt", "replay", "duplicate", "freeze", "delay")
_SENSOR_MESSAGES = ("GNSS_POS", "GNSS_HEAD", "WHEEL_ENC", "REF_POINT")


@st.composite
def bus_fault_schedules(draw, t_range=(0.5, 4.0), max_faults: int = 3):
    """Bus faults of the HIL harness on the sensor/reference messages (stress envelope)."""
    from hil.can.busfaults import BusFaultSchedule
    from hil.can.codec import load_codec

    n = draw(st.integers(0, max_faults))
    out = []
    for _ in range(n):
        kind = draw(st.sampled_from(_BUS_KINDS))
        start = draw(_times(t_range))
        d = {"kind": kind, "message": draw(st.sampled_from(_SENSOR_MESSAGES)),
             "start": start, "end": round(start + draw(_times((0.01, 0.5))), 3)}
        if kind == "drop":
            d["probability"] = draw(st.sampled_from((0.3, 0.7, 1.0)))
        elif kind == "replay":
            d["age"] = draw(st.integers(1, 20))
        elif kind == "delay":
            d["delay"] = draw(st.sampled_from((0.002, 0.004, 0.02)))
        out.append(d)
    return BusFaultSchedule.from_dict({"bus": out}, load_codec().by_name)


#: every (kind, channel) pair of the fault table, for coverage checks
ALL_SENSOR_PAIRS = tuple((k, c) for k in KINDS for c in CHANNELS)
