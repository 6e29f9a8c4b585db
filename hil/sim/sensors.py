"""Sensor models: GNSS pose at a configurable rate and incremental wheel encoders.

GNSS (MODEL.md §2): ``y_p = [X, Y, theta] + f_p``, Gaussian noise of the fault-free receiver,
then the injected faults, then rounding to the output resolution. A sample is new only every
``controller rate / gnss rate`` periods; between samples the last one is held and flagged not new.

Encoders: the plant integrates the wheel angles; the sensor counts whole pulses,
``floor(phi * ppr / 2 pi)``, and reports the pulses counted over each controller period, so the
quantisation of 2048 pulses/rev is real (one pulse per 10 ms period is 0.307 rad/s, i.e.
15 mm/s of track speed on a 5 cm wheel). A fault on a wheel-speed channel acts on the speed that
the pulse count represents and is rounded back to whole pulses.

Random streams: one ``numpy`` generator per purpose, spawned from the run's seed.

Two shapes: :class:`SensorSuite` samples one scenario; :class:`BatchedSensors` samples B
scenarios over numpy arrays with the same bits (``tests/test_batch_io.py``). Both use the same
timing (:func:`sensor_timing`), pose quantisation (:func:`quantise_pose`, Python's ``round`` or
``rint`` + 0.0, which turns numpy's -0.0 into the +0.0 that Python's int 0 gives) and fault
table (``hil.sim.faults``); each scenario of the batch keeps its own ``streams(seed)``.
Encoder counts are int64 in the batch (exact for |phi * cpr| < 2**63; the speeds ``counts / k``
and ``round(values * k)`` through float64 are exact for |counts| < 2**53). Not mirrored: the
scalar suite raises on a NaN/inf plant state (``round``/``floor`` of NaN); the batched one gives
garbage for that scenario instead.
"""

from __future__ import annotations

import math

import numpy as np

from firmware_model.interface import Measurement, wrap_angle
from firmware_model.params import Params
from hil.sim.faults import BatchedFaultInjector, FaultSchedule, SensorFaultInjector

__all__ = ["SensorSuite", "BatchedSensors", "streams", "sensor_timing", "quantise_pose"]

POSE = (0, 1, 2)
WHEELS = (3, 4)


def streams(seed: int, n: int = 4) -> list[np.random.Generator]:
    """Independent deterministic random generators for one run."""
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(n)]


def sensor_timing(params: Params) -> tuple[float, int, float, float]:
    """(controller period T, GNSS sample every n periods, counts per radian, counts per
    rad/s of wheel speed over one period)."""
    s = params.sensors
    T = params.timing.controller_period
    cpr = s.encoder_ppr / (2.0 * math.pi)
    return T, max(1, round(1.0 / (s.gnss_rate_hz * T))), cpr, cpr * T


def _rint(a):
    return np.rint(a) + 0.0


def quantise_pose(x, y, theta, rx: float, rt: float, rnd=round):
    """The GNSS output resolution: ``rnd(v / r) * r`` on x, y and the wrapped heading (floats
    with Python's ``round``; arrays with ``rnd=_rint``: the same bits)."""
    return rnd(x / rx) * rx, rnd(y / rx) * rx, rnd(wrap_angle(theta) / rt) * rt


class SensorSuite:
    """GNSS + encoders with injected faults, sampled once per controller period."""

    def __init__(self, params: Params, schedule: FaultSchedule, scales, seed: int):
        self.params = params
        self.T, self.gnss_every, self.cpr, self.counts_per_speed = sensor_timing(params)
        rng_gnss, rng_fault, _, _ = streams(seed)
        self.rng = rng_gnss
        self.injector = SensorFaultInjector(schedule, scales, rng_fault)
        self.k = 0
        self.last_pose = None
        self.last_counts = [0, 0]
        self.prev_count_abs = None
        self._fault_on_pose = any(f.index in POSE for f in schedule.sensor)
        self._fault_on_wheels = any(f.index in WHEELS for f in schedule.sensor)

    def sample(self, t: float, x) -> Measurement:
        """Read the sensors at time t from the plant state x (8 states)."""
        s = self.params.sensors
        values = [0.0] * 5
        valid = [False] * 5
        # --- GNSS --------------------------------------------------------------------
        if self.k % self.gnss_every == 0:
            n = self.rng.standard_normal(3).tolist()
            values[0] = x[0] + s.gnss_sigma_xy * n[0]
            values[1] = x[1] + s.gnss_sigma_xy * n[1]
            values[2] = wrap_angle(x[2]) + s.gnss_sigma_theta * n[2]
            valid[0] = valid[1] = valid[2] = True
            if self._fault_on_pose:
                self.injector.apply(t, values, valid, POSE)
            pose = quantise_pose(values[0], values[1], values[2], s.gnss_resolution_xy,
                                 s.gnss_resolution_theta)
            if self.last_pose is None:
                self.last_pose = list(pose)
            for i in POSE:
                if valid[i]:
                    self.last_pose[i] = pose[i]
        elif self.last_pose is None:
            self.last_pose = [x[0], x[1], wrap_angle(x[2])]
        # --- encoders ----------------------------------------------------------------
        cpr = self.cpr
        abs_counts = (math.floor(x[6] * cpr), math.floor(x[7] * cpr))
        if self.prev_count_abs is None:
            self.prev_count_abs = abs_counts
        counts = [abs_counts[0] - self.prev_count_abs[0], abs_counts[1] - self.prev_count_abs[1]]
        self.prev_count_abs = abs_counts
        valid[3] = valid[4] = True
        if self._fault_on_wheels:
            k = self.counts_per_speed
            values[3] = counts[0] / k
            values[4] = counts[1] / k
            self.injector.apply(t, values, valid, WHEELS)
            counts = [round(values[3] * k), round(values[4] * k)]
        for j, i in enumerate(WHEELS):
            if valid[i]:
                self.last_counts[j] = counts[j]
        self.k += 1
        p = self.last_pose
        return Measurement(p[0], p[1], p[2], self.last_counts[0], self.last_counts[1],
                           tuple(valid))


class BatchedSensors:
    """The B sensor suites ``SensorSuite(params, schedules[j], scales[j], seeds[j])``.

    ``sample(k, X)`` must be called for k = 0, 1, 2, ... in order (the random draws are replayed
    in that order), with X the 8 plant-state arrays of shape (B,); it returns
    ``(values, valid)``: ``values`` float64 (5, B) = what ``Measurement`` holds (x, y, theta,
    count_l, count_r; the counts as exact float64 integers, also in ``self.counts``, int64
    (2, B)), ``valid`` bool (5, B). The same bits as ``SensorSuite.sample(k * T, x_j)``. The
    GNSS noise and the fault windows and draws are prepared ``block`` steps ahead (memory
    O(block x B) for long runs).
    """

    def __init__(self, params: Params, schedules, scales, seeds, n_steps: int,
                 block: int = 512):
        schedules = list(schedules)
        scales = [tuple(float(s) for s in sc) for sc in scales]
        seeds = list(seeds)
        B = len(schedules)
        if len(scales) != B or len(seeds) != B:
            raise ValueError("schedules, scales and seeds must have one entry per scenario")
        self.B = B
        self.params = params
        s = params.sensors
        self.T, self.gnss_every, self.cpr, self.counts_per_speed = sensor_timing(params)
        self.n_steps = int(n_steps)
        self.block = max(1, int(block))
        self._sxy, self._sth = s.gnss_sigma_xy, s.gnss_sigma_theta
        self._rx, self._rt = s.gnss_resolution_xy, s.gnss_resolution_theta
        self._rng_gnss, rng_fault = [], []
        for sd in seeds:
            g, f, _, _ = streams(sd)
            self._rng_gnss.append(g)
            rng_fault.append(f)
        self.injector = BatchedFaultInjector(schedules, scales, rng_fault, POSE, WHEELS)
        self._reset()

    def _reset(self) -> None:
        """The state before the first sample."""
        self._k = 0
        self._k0 = self._k1 = 0
        self._last_pose = None
        self.counts = np.zeros((2, self.B), dtype=np.int64)
        self._prev_abs = None
        self.injector.reset()

    def _fill(self, k0: int) -> None:
        """A block of steps ahead: the GNSS noise drawn, the faults prepared."""
        B, ge = self.B, self.gnss_every
        k1 = min(k0 + self.block, self.n_steps)
        ks = np.arange(k0, k1)
        gm = (ks % ge) == 0
        mg = int(gm.sum())
        self._g0 = -(-k0 // ge)
        Z = np.empty((B, mg, 3))              # (B, mg, 3), scenario j from its own stream
        for j, rng in enumerate(self._rng_gnss):
            Z[j] = rng.standard_normal((mg, 3))
        Z[:, :, 0:2] *= self._sxy             # sigma * n, as the scalar suite computes it
        Z[:, :, 2] *= self._sth
        self._gz = Z
        self.injector.prepare(ks * self.T, gm)   # ks * T: the same doubles as k * T
        self._k0, self._k1 = k0, k1

    def sample(self, k: int, X):
        """The sensors at step k (t = k * T) from the plant state X: ``(values, valid)``."""
        k = int(k)
        if k != self._k:
            raise ValueError(f"BatchedSensors.sample: expected step {self._k}, got {k} "
                             "(steps must be sampled in order from 0)")
        if k >= self.n_steps:
            raise IndexError(f"step {k} beyond n_steps = {self.n_steps}")
        if k >= self._k1:
            self._fill(k)
        r = k - self._k0
        B = self.B
        inj = self.injector
        valid = np.empty((5, B), dtype=bool)
        # --- GNSS ------------------------------------------------------------------------
        if k % self.gnss_every == 0:
            g = self._gz[:, k // self.gnss_every - self._g0]   # (B, 3)
            v = [np.asarray(X[0]) + g[:, 0], np.asarray(X[1]) + g[:, 1],
                 wrap_angle(np.asarray(X[2])) + g[:, 2]]
            valid[0:3] = True
            for i in POSE:
                inj.apply(i, r, v[i], valid[i])
            pose = np.stack(quantise_pose(v[0], v[1], v[2], self._rx, self._rt, _rint))
            if self._last_pose is None:
                self._last_pose = pose
            else:
                np.copyto(self._last_pose, pose, where=valid[0:3])
        else:
            valid[0:3] = False
            if self._last_pose is None:   # not reached: step 0 is always a GNSS step
                self._last_pose = np.stack([np.asarray(X[0], dtype=float),
                                            np.asarray(X[1], dtype=float),
                                            wrap_angle(np.asarray(X[2], dtype=float))])
        # --- encoders --------------------------------------------------------------------
        ab = np.floor(np.stack([np.asarray(X[6]), np.asarray(X[7])]) * self.cpr)
        ab = ab.astype(np.int64)
        if self._prev_abs is None:
            self._prev_abs = ab
        counts = ab - self._prev_abs
        self._prev_abs = ab
        valid[3:5] = True
        if inj.any_wheel_fault:
            kc = self.counts_per_speed
            w = counts / kc
            for i in WHEELS:
                inj.apply(i, r, w[i - 3], valid[i])
            counts = np.where(inj.wheel_fault, np.rint(w * kc).astype(np.int64), counts)
        np.copyto(self.counts, counts, where=valid[3:5])
        self._k += 1
        values = np.empty((5, B))
        values[0:3] = self._last_pose
        values[3:5] = self.counts
        return values, valid
