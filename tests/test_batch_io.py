"""The batched sensors (with the batched fault injector), input stage, references and eta are
bit-identical to the scalar SensorSuite / SensorFaultInjector / InputStage / Trajectory.pva /
FaultSchedule.eta beside which they are defined."""

import dataclasses
import math

import numpy as np
import pytest

from firmware_model.interface import Measurement, Reference, wrap_angle
from firmware_model.params import DEFAULT
from firmware_model.programs.process_image import BatchedInputStage, InputStage
from hil.campaign.cases import random_cases
from hil.sim.faults import (
    KIND_RANK,
    SENSOR_KINDS,
    ActuatorFault,
    FaultSchedule,
    SensorFault,
    SensorFaultInjector,
    apply_order,
    batched_eta,
)
from hil.sim.scenarios import get_scenario
from hil.sim.sensors import BatchedSensors, SensorSuite
from hil.sim.trajectories import BatchedReference, Circle, FigureEight, Line, Waypoints

T = DEFAULT.timing.controller_period
N = 300  # steps of the sensor comparisons (3 s)
CTRL = "ftc-fixed"
K_SPEED = 2.0 * math.pi / (DEFAULT.sensors.encoder_ppr * T)  # counts_to_speed(1)


def bits(a) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(a, dtype=np.float64)).view(np.int64)


def assert_same_bits(a, b, what=""):
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    assert a.shape == b.shape, what
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b), err_msg=f"NaN positions {what}")
    bad = (bits(a) != bits(b)) & ~(np.isnan(a) & np.isnan(b))
    assert not bad.any(), f"{what}: {int(bad.sum())} differ, first at {np.argwhere(bad)[0]}"


# -- the cases --------------------------------------------------------------------------------
def _squeeze(t: float) -> float:
    """Fault times of the envelopes (onsets 3-14 s, lengths up to 10 s) into the 3 s window."""
    return max(0.0, round((t - 3.0) * 0.2, 3))


def squeeze(s: FaultSchedule) -> FaultSchedule:
    sens = []
    for f in s.sensor:
        st = _squeeze(f.start)
        end = None if f.end is None else max(st + 0.01, _squeeze(f.end))
        sens.append(dataclasses.replace(f, start=st, end=end))
    act = tuple(dataclasses.replace(f, start=_squeeze(f.start), ramp=f.ramp * 0.2)
                for f in s.actuator)
    return FaultSchedule(tuple(sens), act)


def sf(kind, channel, start=0.0, end=None, **kw) -> SensorFault:
    return SensorFault(kind=kind, channel=channel, start=start, end=end, **kw)


HANDMADE = {
    # two (or more) faults on the same channel
    "two_bias_x": [sf("bias", "x", 0.2, 1.5, value=0.7), sf("bias", "x", 0.5, value=-1.3)],
    "chain_theta": [sf("noise", "theta", 0.1, level=0.05), sf("drift", "theta", 0.3, rate=0.3),
                    sf("scale", "theta", 0.2, 2.0, gain=1.4), sf("bias", "theta", 0.0, value=2.5),
                    sf("scale", "theta", 1.0, gain=0.7)],
    "two_noise_wheel": [sf("noise", "omega_l", 0.0, sigma=2.0),
                        sf("noise", "omega_l", 0.5, 2.5, level=0.08),
                        sf("noise", "omega_r", 1.0, level=0.1)],
    # noise and spike in one scenario (the scalar replay of the draws)
    "noise_spike_same": [sf("spike", "omega_l", 0.2, amplitude=20.0, probability=0.4),
                         sf("noise", "omega_l", 0.0, level=0.05)],
    "noise_spike_mixed": [sf("noise", "x", 0.1, 2.0, level=0.02),
                          sf("spike", "y", 0.3, amplitude=3.0, probability=0.3),
                          sf("spike", "omega_r", 0.0, amplitude=15.0),
                          sf("noise", "omega_l", 0.4, sigma=1.0)],
    # spikes only (bulk uniforms)
    "spikes": [sf("spike", "theta", 0.0, amplitude=1.5, probability=0.5),
               sf("spike", "theta", 0.6, 2.0, amplitude=0.2, probability=0.9),
               sf("spike", "omega_r", 0.1, amplitude=10.0, probability=0.2)],
    # stuck: twice on a channel, with a value, ending and coming back, with dropout
    "stuck": [sf("stuck", "x", 0.3, 0.8), sf("stuck", "x", 0.6, 1.9),
              sf("stuck", "x", 2.2, 2.6), sf("stuck", "y", 0.4, value=3.0),
              sf("dropout", "y", 1.0, 1.6), sf("stuck", "omega_l", 0.5, 1.0),
              sf("stuck", "omega_l", 1.5), sf("bias", "omega_l", 0.7, value=5.0)],
    # dropout from the first sample (last_pose initialised from the dropped sample)
    "dropout_first": [sf("dropout", "x", 0.0, 0.5), sf("dropout", "theta", 0.0),
                      sf("dropout", "omega_r", 0.0, 1.0)],
    # onsets exactly on the controller grid (start == k * T as the run computes it)
    "grid": [sf("bias", "x", 37 * T, 120 * T, value=0.5), sf("dropout", "omega_l", 50 * T,
                                                               51 * T),
             sf("drift", "y", 10 * T, rate=0.1), sf("stuck", "theta", 80 * T, 81 * T)],
    # every kind on one wheel
    "all_kinds_wheel": [sf("scale", "omega_r", 0.1, gain=0.0), sf("bias", "omega_r", 0.2,
                                                                   value=-4.0),
                        sf("drift", "omega_r", 0.3, rate=2.0),
                        sf("noise", "omega_r", 0.4, level=0.1),
                        sf("spike", "omega_r", 0.5, amplitude=9.0, probability=0.5),
                        sf("stuck", "omega_r", 1.2, 1.4), sf("dropout", "omega_r", 2.0, 2.1)],
}


def make_cases():
    """(schedule, scales, seed, trajectory) per scenario: stress, assumption-2, E1-E4,
    handmade."""
    out = []
    for env, n, seed in (("stress", 100, 11), ("assumption-2", 20, 12)):
        for c in random_cases(n, seed, env, [CTRL], duration=3.0):
            sc = c.scenario()
            out.append((squeeze(sc.faults_for(CTRL)), sc.channel_scales(DEFAULT), c.seed,
                        sc.trajectory))
    for name in ("E1", "E2", "E3", "E4"):
        sc = get_scenario(name)
        out.append((sc.faults_for(CTRL), sc.channel_scales(DEFAULT), 1000 + len(out),
                    sc.trajectory))
    scales = (10.0, 10.0, math.pi, 20.6, 20.6)
    for k, faults in enumerate(HANDMADE.values()):
        out.append((FaultSchedule(tuple(faults)), scales, 77 + k, Circle()))
    return out


def plant_states(B: int, n: int, seed: int, near_zero: bool = False) -> np.ndarray:
    """A smooth random path (n, 8, B): heading running over several turns (wrap), wheel
    angles growing (either sign, standing still for a while)."""
    rng = np.random.default_rng(seed)
    X = np.zeros((n, 8, B))
    th0 = rng.uniform(-10.0, 10.0, B)
    w = rng.uniform(-1.5, 1.5, B)[None, :] * np.sin(np.arange(n)[:, None] * 0.01 + 1.0)
    th = th0 + np.cumsum(w * T, axis=0)
    v = rng.uniform(0.2, 1.5, B)
    pos0 = (rng.uniform(-0.002, 0.002, (2, B)) if near_zero
            else rng.uniform(-12.0, 12.0, (2, B)))
    X[:, 0] = pos0[0] + np.cumsum(v * np.cos(th) * T, axis=0) * (0.0 if near_zero else 1.0)
    X[:, 1] = pos0[1] + np.cumsum(v * np.sin(th) * T, axis=0) * (0.0 if near_zero else 1.0)
    X[:, 2] = (rng.uniform(-3e-4, 3e-4, (n, B)) if near_zero else th)
    X[:, 3] = v
    om = rng.uniform(-30.0, 30.0, (2, B))[None] * (1.0 + 0.3 * rng.standard_normal((n, 2, B)))
    om[n // 3: n // 3 + 20] = 0.0
    X[:, 6:8] = rng.uniform(-50.0, 50.0, (2, B)) + np.cumsum(om * T, axis=0)
    return X


def run_scalar(params, cases, states):
    n, _, B = states.shape
    suites = [SensorSuite(params, s, sc, sd) for s, sc, sd, _ in cases]
    vals = np.empty((n, 5, B))
    valid = np.empty((n, 5, B), dtype=bool)
    for k in range(n):
        tk = k * params.timing.controller_period
        xs = states[k].T.tolist()
        for j, su in enumerate(suites):
            m = su.sample(tk, xs[j])
            assert type(m.count_l) is int and type(m.count_r) is int
            vals[k, :, j] = (m.x, m.y, m.theta, m.count_l, m.count_r)
            valid[k, :, j] = m.valid
    return vals, valid


def run_batched(params, cases, states, block=512):
    n, _, B = states.shape
    bs = BatchedSensors(params, [c[0] for c in cases], [c[1] for c in cases],
                        [c[2] for c in cases], n, block=block)
    vals = np.empty((n, 5, B))
    valid = np.empty((n, 5, B), dtype=bool)
    for k in range(n):
        vals[k], valid[k] = bs.sample(k, list(states[k]))
        np.testing.assert_array_equal(bs.counts, vals[k, 3:5])
    return vals, valid


@pytest.fixture(scope="module")
def cases():
    return make_cases()


@pytest.fixture(scope="module")
def states(cases):
    return plant_states(len(cases), N, seed=5)


@pytest.fixture(scope="module")
def scalar(cases, states):
    return run_scalar(DEFAULT, cases, states)


# -- building blocks --------------------------------------------------------------------------
def test_bulk_draws_equal_single_draws():
    a, b = np.random.default_rng(3), np.random.default_rng(3)
    np.testing.assert_array_equal(a.standard_normal((500, 3)),
                                  [b.standard_normal(3) for _ in range(500)])
    np.testing.assert_array_equal(a.standard_normal(700),
                                  [float(b.standard_normal()) for _ in range(700)])
    np.testing.assert_array_equal(a.random(700), [float(b.random()) for _ in range(700)])
    assert a.standard_normal() == b.standard_normal()  # the streams stay in step


def test_wrap_and_round_match_python():
    rng = np.random.default_rng(4)
    x = np.concatenate([rng.uniform(-1e4, 1e4, 20000), rng.normal(0.0, 4.0, 20000),
                        [0.0, -0.0, math.pi, -math.pi, 2 * math.pi, -3 * math.pi, 1e-300,
                         -1e-300, 5e-324]])
    assert_same_bits(wrap_angle(x), [wrap_angle(v) for v in x.tolist()], "wrap")
    y = np.concatenate([x, np.arange(-50, 50) + 0.5, [-0.3, -0.5, 2.5, 1e17]])
    assert_same_bits((np.rint(y) + 0.0) * 1e-3, [round(v) * 1e-3 for v in y.tolist()], "round")


def test_kind_order_is_the_injectors(cases):
    for s, sc, _, _ in cases:
        assert apply_order(s.sensor) == SensorFaultInjector(s, sc, None)._order
    # one table: every kind has a rank, in the order docs/faults.md gives
    from hil.sim import faults

    assert KIND_RANK is faults.KIND_RANK
    assert sorted(faults.KIND_ORDER) == sorted(SENSOR_KINDS) and len(set(faults.KIND_ORDER)) == 7


def test_cases_cover_every_kind_in_the_window(cases):
    t = np.arange(N) * T
    seen = set()
    spikes = {"pose": 0, "wheel": 0}
    for s, _, _, _ in cases:
        for f in s.sensor:
            on = (t >= f.start) & (t < (math.inf if f.end is None else f.end))
            if on.any():
                seen.add(f.kind)
                if f.kind == "spike":
                    spikes["wheel" if f.channel.startswith("omega") else "pose"] += 1
    assert seen == set(SENSOR_KINDS)
    assert min(spikes.values()) >= 3


# -- sensors ----------------------------------------------------------------------------------
@pytest.mark.parametrize("block", [512, 7])
def test_sensors_bit_identical(cases, states, scalar, block):
    vals, valid = run_batched(DEFAULT, cases, states, block=block)
    sv, sval = scalar
    np.testing.assert_array_equal(valid, sval)
    assert_same_bits(vals, sv, "values")
    # the faults did something: invalid samples, and values off the truth beyond the noise
    assert (~sval).any()
    assert np.abs(sv[:, 0] - states[:, 0]).max() > 1.0


def test_sensors_bit_identical_gnss_every_5(cases):
    params = dataclasses.replace(
        DEFAULT, sensors=dataclasses.replace(DEFAULT.sensors, gnss_rate_hz=20.0))
    sub = cases[:40] + cases[-(len(HANDMADE) + 4):]
    st = plant_states(len(sub), 200, seed=6)
    sv, sval = run_scalar(params, sub, st)
    vals, valid = run_batched(params, sub, st, block=33)
    assert BatchedSensors(params, [], [], [], 1).gnss_every == 5
    np.testing.assert_array_equal(valid, sval)
    assert_same_bits(vals, sv, "values")
    assert not sval[1:5, 0:3].any()  # pose not new between GNSS samples


def test_sensors_bit_identical_unrounded_pose(cases, states):
    """A GNSS resolution of 2**-60 makes the rounding the identity (v * 2**60 is an integer
    for |v| >= 2**-7), so the pose is the injected float itself: the fault arithmetic is
    compared to the last bit, not only after the 1 mm / 0.1 mrad quantisation."""
    params = dataclasses.replace(DEFAULT, sensors=dataclasses.replace(
        DEFAULT.sensors, gnss_resolution_xy=2.0**-60, gnss_resolution_theta=2.0**-60))
    sv, sval = run_scalar(params, cases, states)
    vals, valid = run_batched(params, cases, states, block=100)
    np.testing.assert_array_equal(valid, sval)
    assert_same_bits(vals, sv, "values")
    # not quantised: most pose values are off the 1e-3 grid
    assert np.mean(np.abs(sv[:, 0] * 1e3 - np.round(sv[:, 0] * 1e3)) > 1e-6) > 0.9


def test_sensors_negative_zero_rounding(cases):
    """Noise-free GNSS on a state within half a resolution step of 0: Python's round gives the
    int 0, so the pose is +0.0, never -0.0."""
    params = dataclasses.replace(DEFAULT, sensors=dataclasses.replace(
        DEFAULT.sensors, gnss_sigma_xy=0.0, gnss_sigma_theta=0.0))
    sub = [c for c in cases[-len(HANDMADE):]] + [(FaultSchedule(), c[1], c[2], c[3])
                                                 for c in cases[:6]]
    st = plant_states(len(sub), 60, seed=7, near_zero=True)
    sv, sval = run_scalar(params, sub, st)
    vals, valid = run_batched(params, sub, st)
    assert (sv[:, 0:3] == 0.0).any()
    np.testing.assert_array_equal(valid, sval)
    assert_same_bits(vals, sv, "values")


def test_sensors_must_be_sampled_in_order(cases):
    bs = BatchedSensors(DEFAULT, [c[0] for c in cases[:3]], [c[1] for c in cases[:3]],
                        [1, 2, 3], 4)
    X = list(np.zeros((8, 3)))
    bs.sample(0, X)
    with pytest.raises(ValueError):
        bs.sample(2, X)
    bs.sample(1, X)
    bs.sample(2, X)
    bs.sample(3, X)
    with pytest.raises(IndexError):
        bs.sample(4, X)


# -- input stage ------------------------------------------------------------------------------
def test_input_stage_bit_identical(cases, states, scalar):
    sv, sval = scalar
    n, _, B = sv.shape
    rng = np.random.default_rng(8)
    vals = sv.copy()
    ref = BatchedReference([c[3] for c in cases], n, T)
    rx, ry = ref.x.copy(), ref.y.copy()
    bad = np.array([np.nan, np.inf, -np.inf, 1e4, -1e4, 1500.0, 4.0, -3.5, 1e300])
    hit = rng.random(vals.shape) < 0.03
    vals[hit] = rng.choice(bad, size=int(hit.sum()))
    for r in (rx, ry):
        hit = rng.random(r.shape) < 0.03
        r[hit] = rng.choice(bad, size=int(hit.sum()))
    valid = sval.copy()
    stages = [InputStage(K_SPEED) for _ in range(B)]
    bst = BatchedInputStage(K_SPEED, B)
    for k in range(n):
        want = []
        for j, st in enumerate(stages):
            v = vals[k, :, j].tolist()
            cl, cr = (int(c) if math.isfinite(c) and c.is_integer() else c for c in v[3:5])
            m = Measurement(v[0], v[1], v[2], cl, cr, tuple(valid[k, :, j].tolist()))
            want.append(list(st.image(m, Reference(float(rx[k, j]), float(ry[k, j])))))
        got = bst.image(vals[k], valid[k], rx[k], ry[k])
        assert got.dtype == np.int64 and got.shape == (12, B)
        np.testing.assert_array_equal(got, np.array(want, dtype=np.int64).T, err_msg=f"k={k}")
    np.testing.assert_array_equal(bst.rejected, [s.rejected for s in stages])
    np.testing.assert_array_equal(bst.clamped, [s.clamped for s in stages])
    assert bst.rejected.min() > 0 and bst.clamped.min() > 0


# -- references and eta -----------------------------------------------------------------------
def test_reference_bit_identical(cases):
    trajs = [c[3] for c in cases] + [
        Circle(radius=7.3, omega=-0.13, cx=1.5, cy=-2.0, phase=0.7),
        FigureEight(ax=12.0, ay=6.0, y0=-1.0, omega=0.083),
        Line(x0=1.0, y0=-2.0, heading_rad=2.5, speed=0.8), Line(),
        Waypoints([[0, 0], [5, 1], [8, 6], [2, 9]], speed=1.1)]
    n = 2001
    ref = BatchedReference(trajs, n, T)
    want = np.empty((3, n, len(trajs)))
    for j, tr in enumerate(trajs):
        for k in range(n):
            a, b, dx, dy, _, _ = tr.pva(k * T)
            want[:, k, j] = a, b, math.atan2(dy, dx)
    assert_same_bits(ref.x, want[0], "x_r")
    assert_same_bits(ref.y, want[1], "y_r")
    assert_same_bits(ref.heading, want[2], "heading")
    xr, yr, hr = ref.at(17)
    assert_same_bits(np.stack([xr, yr, hr]), want[:, 17], "at")


def test_eta_bit_identical(cases):
    scheds = [c[0] for c in cases] + [FaultSchedule(actuator=(
        ActuatorFault("right", 0.6, 0.5, ramp=1.0, end=2.0),
        ActuatorFault("right", 0.8, 1.0, ramp=0.0), ActuatorFault("left", 0.3, 37 * T, 0.7),
        ActuatorFault("left", 0.9, 0.0, ramp=0.0, end=150 * T)))]
    assert sum(len(s.actuator) for s in scheds) > 30
    n = 400
    got = batched_eta(scheds, n, T)
    want = np.array([[s.eta(k * T) for s in scheds] for k in range(n)])
    assert got.shape == (n, len(scheds), 2)
    assert_same_bits(got, want, "eta")
    assert (got < 1.0).any() and (got == 1.0).any()
