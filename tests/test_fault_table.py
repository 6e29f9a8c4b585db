"""The one table of sensor fault kinds (hil.sim.faults.KINDS): the file format, the envelopes
(hil.campaign.envelopes) and the strategies (tests/support/strategies.py) cover exactly its kinds,
and each envelope's ranges lie within what a fault schedule accepts."""

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import find as hfind
from support import strategies as hs

from firmware_model.interface import CHANNELS
from hil.campaign.envelopes import (
    ENVELOPES,
    MAGNITUDE_UNITS,
    Envelope,
    check_envelope,
    magnitude,
    magnitude_label,
    sample_schedule,
)
from hil.sim.faults import (
    KIND_ORDER,
    KINDS,
    SENSOR_KINDS,
    FaultSchedule,
    SensorFault,
    channel_class,
    param_range,
)

CLASSES = ("pos", "theta", "wheel")


def test_the_table_is_the_file_format():
    assert list(SENSOR_KINDS) == list(KINDS)
    assert sorted(KIND_ORDER) == sorted(KINDS) and len(KIND_ORDER) == len(KINDS)
    for name, k in KINDS.items():
        assert SENSOR_KINDS[name] == (k.required, k.optional, k.doc)
        assert k.effect in ("gain", "add", "hold", "invalid")
        assert (k.addend is not None) + (k.draw is not None) == (k.effect == "add")
        assert set(k.one_of) <= set(k.optional)
        assert k.param is None or k.param in k.fields
        assert name in MAGNITUDE_UNITS and magnitude_label(name, "wheel")


def test_the_stress_envelope_draws_exactly_the_kinds_of_the_table():
    env = ENVELOPES["stress"]
    assert env.sensor_kinds == tuple(KINDS)
    assert set(env.magnitudes) == set(KINDS)
    for name, k in KINDS.items():
        assert env.magnitudes[name] == k.stress


@pytest.mark.parametrize("name", sorted(ENVELOPES))
def test_every_envelope_draws_kinds_of_the_table_within_their_ranges(name):
    env = ENVELOPES[name]
    assert set(env.sensor_kinds) <= set(KINDS)
    assert set(env.magnitudes) == set(env.sensor_kinds)
    for kind, fields in env.magnitudes.items():
        assert set(KINDS[kind].required) <= set(fields) <= set(KINDS[kind].fields)
        for fname, per in fields.items():
            assert set(per) == set(CLASSES)
            for cls, (lo, hi) in per.items():
                plo, phi = param_range(fname, cls)
                assert plo <= lo <= hi <= phi, (kind, fname, cls)


@pytest.mark.parametrize("name", sorted(ENVELOPES))
def test_the_seeded_sampler_draws_exactly_the_envelopes_kinds(name):
    env = ENVELOPES[name]
    rng = np.random.default_rng(5)
    seen = set()
    for _ in range(400):
        s = sample_schedule(rng, env)
        seen |= {(f.kind, channel_class(f.channel)) for f in s.sensor}
        # what the sampler draws, the file format accepts (and gives back unchanged)
        assert FaultSchedule.from_dict(s.to_dict()) == s
        for f in s.sensor:
            assert magnitude(f, 20.0) >= 0.0
    assert seen == {(k, c) for k in env.sensor_kinds for c in CLASSES}


def test_the_strategies_cover_exactly_the_kinds_of_the_table():
    assert hs.ALL_SENSOR_PAIRS == tuple((k, c) for k in KINDS for c in CHANNELS)
    for kind in KINDS:   # each kind of the table is drawn by the stress strategy ...
        f = hfind(hs.sensor_faults("stress"), lambda f, kind=kind: f.kind == kind,
                  settings=settings(max_examples=500, database=None))
        assert f.kind == kind


@settings(max_examples=150, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(s=hs.fault_schedules("stress"))
def test_the_strategies_draw_only_what_a_schedule_accepts(s):
    # ... and every fault it draws is of the table and passes the file format's checks
    assert {f.kind for f in s.sensor} <= set(KINDS)
    assert FaultSchedule.from_dict(s.to_dict()) == s


def test_an_envelope_off_the_table_is_refused():
    stress = ENVELOPES["stress"]
    with pytest.raises(ValueError, match=r"sensor kind 'jitter' is not a kind of the fault table"):
        dataclasses.replace(stress, name="x", sensor_kinds=(*stress.sensor_kinds, "jitter"))
    mags = {**stress.magnitudes, "bias": {}}
    with pytest.raises(ValueError, match=r"draws 'bias' faults but has no range for \['value'\]"):
        dataclasses.replace(stress, magnitudes=mags)
    mags = {**stress.magnitudes, "bias": {"value": {"pos": (-2e3, 1.0), "theta": (0.0, 1.0),
                                                    "wheel": (0.0, 1.0)}}}
    with pytest.raises(ValueError, match=r"bias\.value on 'pos': expected a range within "
                                         r"\[-1000\.0, 1000\.0\], got \(-2000\.0, 1\.0\)"):
        dataclasses.replace(stress, magnitudes=mags)
    mags = {**stress.magnitudes, "noise": {"level": stress.magnitudes["noise"]["level"],
                                           "sigma": stress.magnitudes["noise"]["level"]}}
    with pytest.raises(ValueError, match=r"exactly one of \['sigma', 'level'\]"):
        dataclasses.replace(stress, magnitudes=mags)
    with pytest.raises(ValueError, match=r"magnitudes for 'bias', which it does not draw"):
        Envelope(name="y", doc="", sensor_kinds=("noise",), magnitudes={
            "noise": stress.magnitudes["noise"], "bias": stress.magnitudes["bias"]})
    check_envelope(stress)   # the shipped ones pass


def test_a_new_kind_needs_only_its_row():
    """A kind added to the table (a constant addend, "offset" with a field value) goes through
    the file format and both injectors, and the stress envelope would draw it, without another
    file: the scalar and batched injectors give the same values."""
    from hil.sim import faults

    row = dataclasses.replace(KINDS["bias"], name="offset", order=1,
                              addend=lambda f, t: 2.0 * f.value, constant=False)
    kinds = {**KINDS, "offset": row}
    rank = {k: n for n, k in enumerate(sorted(kinds, key=lambda k: kinds[k].order))}
    mp = pytest.MonkeyPatch()
    try:
        mp.setattr(faults, "KINDS", kinds)
        mp.setattr(faults, "KIND_RANK", rank)
        sched = FaultSchedule.from_dict({"sensor": [
            {"kind": "offset", "channel": "x", "start": 0.05, "value": 0.25},
            {"kind": "bias", "channel": "x", "start": 0.0, "value": 1.0}]})
        assert sched.sensor[0] == SensorFault("offset", "x", 0.05, value=0.25)
        ts = np.arange(20) * 0.01
        scalar = []
        inj = faults.SensorFaultInjector(sched, (1.0,) * 5, None)
        for t in ts.tolist():
            v, ok = [0.0] * 5, [True] * 5
            inj.apply(t, v, ok, (0, 1, 2))
            scalar.append(v[0])
        binj = faults.BatchedFaultInjector([sched], [(1.0,) * 5], [None])
        binj.prepare(ts, np.ones(len(ts), dtype=bool))
        batched = []
        for r in range(len(ts)):
            v, ok = np.zeros(1), np.ones(1, dtype=bool)
            binj.apply(0, r, v, ok)
            batched.append(float(v[0]))
        assert scalar == batched
        assert scalar[0] == 1.0 and scalar[-1] == 1.5
    finally:
        mp.undo()
