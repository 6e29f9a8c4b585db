"""Campaign cases evaluated in batches (``tmv-ftc campaign --executor batched``).

:func:`evaluate_batched` gives, for every case, the same :class:`hil.campaign.cases.Verdict` as
:func:`hil.campaign.cases.evaluate` (properties, metrics, flag times; only ``wall_time_s`` differs):
the fixed-point cases of one controller and one duration run together through
``hil.sim.batch.run_batch``, which is bit-identical to one-by-one runs (``tests/test_batch.py``),
and the properties are computed from reductions taken at every scan instead of from recorded
traces, so a batch of 1,000 E1-length runs needs no more than a few arrays of 1,000:

* ``finite``: every plant state and torque command finite, accumulated scan by scan;
* ``torque_limits``: the largest |tau_cmd| (the controller's output, before the plant's clamp);
* ``eta_range``: the smallest and largest ``DIAG_ETA_HAT_*`` output, where the program has it;
* ``flagged``: the first scan at which each status bit is set (``hil.campaign.cases._flag_check``
  on a status word rebuilt from those first times gives the same answer as on the full trace,
  because it only ever asks for the first time a bit is set);
* ``no_saturation``, ``steady_error``: from the batch's saturation flags and metrics.

Cases of a controller without a fixed-point program (``ftc``, ``pid`` ...) are evaluated one by
one. If a batch raises, its cases are evaluated one by one, and so is a case whose plant state
stopped being finite (the batch carries it on as NaN where the single run raises), so "nothing
raises" is still judged per case.
"""

from __future__ import annotations

import time

import numpy as np

from firmware_model.controllers import make_controller
from firmware_model.params import DEFAULT
from hil.campaign.cases import (
    _ENVELOPE_PROPS,
    ETA_MIN,
    ETA_TOL,
    PROPERTIES,
    STEADY_BOUND_M,
    Case,
    Collector,
    Verdict,
    _flag_check,
    evaluate,
)
from hil.sim.batch import run_batch

__all__ = ["evaluate_batched", "BATCH_SIZE"]

#: Default number of scenarios run in one batch (memory: a few MB of state per 1,000).
BATCH_SIZE = 1000
#: Status bits the flag property reads: bit 1 armed, bits 2-6 the channel flags.
_STATUS_BITS = 7


class _Reductions:
    """The per-scan reductions ``evaluate`` needs, for one batch."""

    def __init__(self, ctrl, size: int, n_steps: int):
        outs = ctrl._outputs
        self.status_k = outs.get("STATUS")
        self.eta_k = [outs[n] for n in ("DIAG_ETA_HAT_0", "DIAG_ETA_HAT_1") if n in outs]
        self.finite = np.ones(size, dtype=bool)
        self.tau_abs = np.zeros(size)
        self.eta_lo = np.full(size, np.inf)
        self.eta_hi = np.full(size, -np.inf)
        #: first scan at which each status bit was set (n_steps: never)
        self.first = np.full((_STATUS_BITS, size), n_steps, dtype=np.int64)
        self.n_steps = n_steps

    def __call__(self, k, ctrl, u, x) -> None:
        self.finite &= np.isfinite(x).all(axis=1) & np.isfinite(u).all(axis=1)
        # NaN propagates (np.maximum), so a NaN command fails the limit as in ``evaluate``
        self.tau_abs = np.maximum(self.tau_abs, np.abs(u).max(axis=1))
        O = ctrl.exe.O
        for j in self.eta_k:
            e = O[j] * ctrl._fr[j]
            np.minimum(self.eta_lo, e, out=self.eta_lo)
            np.maximum(self.eta_hi, e, out=self.eta_hi)
        if self.status_k is not None:
            s = O[self.status_k]
            for b in range(1, _STATUS_BITS):
                on = ((s >> b) & 1).astype(bool) & (self.first[b] == self.n_steps)
                self.first[b][on] = k

    def status_word(self, j: int) -> np.ndarray | None:
        """A status sequence with the same first set time of every bit as the real one."""
        if self.status_k is None:
            return None
        st = np.zeros(self.n_steps, dtype=np.int64)
        for b in range(1, _STATUS_BITS):
            k = int(self.first[b, j])
            if k < self.n_steps:
                st[k:] |= 1 << b
        return st


def _verdicts(cases: list[Case], res, red: _Reductions, tau_max: float, T: float,
              wall: float) -> list[Verdict]:
    out = []
    for j, case in enumerate(cases):
        wanted = _ENVELOPE_PROPS.get(case.envelope, _ENVELOPE_PROPS["stress"])
        props: dict[str, bool | None] = dict.fromkeys(PROPERTIES)
        props["no_raise"] = True
        props["finite"] = bool(red.finite[j])
        props["torque_limits"] = bool(red.tau_abs[j] <= tau_max + 1e-9)
        if red.eta_k:
            props["eta_range"] = bool(red.eta_lo[j] >= ETA_MIN - ETA_TOL
                                      and red.eta_hi[j] <= 1.0 + ETA_TOL)
        sats = res.saturations[j]
        props["no_saturation"] = not sats
        m = res.metrics[j]
        props["steady_error"] = bool(m["max_pos_err_ss_m"] <= STEADY_BOUND_M)
        status = red.status_word(j)
        if status is None:
            props["flagged"], times = None, {}
        else:
            props["flagged"], times = _flag_check(case, status, T)
        metrics = {k: v for k, v in m.items() if k != "window_s"}
        if sats:
            metrics["saturations"] = sats
        out.append(Verdict(case, {k: v for k, v in props.items() if k in wanted}, metrics,
                           flag_times=times, wall_time_s=wall))
    return out


def _run_one_batch(cases: list[Case], progress=None) -> list[Verdict]:
    """One batch; ``progress(fraction)`` every 500 scans."""
    T = DEFAULT.timing.controller_period
    n_steps = int(round(cases[0].duration / T)) + 1
    holder = {}

    def observer(k, ctrl, u, x):
        if "red" not in holder:
            holder["red"] = _Reductions(ctrl, len(cases), n_steps)
        holder["red"](k, ctrl, u, x)
        if progress is not None and k % 500 == 0:
            progress(k / n_steps)

    t0 = time.perf_counter()
    res = run_batch([c.scenario() for c in cases], cases[0].controller,
                    [c.seed for c in cases], observer=observer, plant=cases[0].plant)
    wall = (time.perf_counter() - t0) / len(cases)
    red = holder["red"]
    out = _verdicts(cases, res, red, DEFAULT.vehicle.tau_max, T, wall)
    diverged = np.flatnonzero(~red.finite)
    if len(diverged):
        # a plant state that left the floats: the single run raises there (the sensors cannot
        # count pulses of a NaN wheel angle), so "nothing raises" is judged one by one

        ctrl = make_controller(cases[0].controller)
        for j in diverged:
            out[j] = evaluate(cases[j], ctrl)
    return out


def evaluate_batched(cases: list[Case], batch_size: int = BATCH_SIZE,
                     progress=None) -> list[Verdict]:
    """Every case's verdict, fixed-point cases in batches of up to ``batch_size`` (grouped by
    controller, duration and plant, in case order); sorted by case index. ``progress(done, total)``
    during and after each batch (``done`` may be fractional inside a batch)."""
    groups: dict[tuple[str, float, str], list[Case]] = {}
    singles: list[Case] = []
    for c in cases:
        if c.controller.endswith("-fixed"):
            groups.setdefault((c.controller, c.duration, c.plant), []).append(c)
        else:
            singles.append(c)
    col = Collector(len(cases), progress)
    tick = col.tick
    for group in groups.values():
        for i in range(0, len(group), max(1, batch_size)):
            part = group[i:i + batch_size]
            n = len(part)
            inner = None if progress is None else (
                lambda frac, n=n: progress(col.done + frac * n, len(cases)))
            try:
                verdicts = _run_one_batch(part, inner)
            except Exception:  # noqa: BLE001 - judged per case below
                ctrl = make_controller(part[0].controller)
                verdicts = [evaluate(c, ctrl) for c in part]
            tick(verdicts)
    ctrls = {}
    for c in singles:
        if c.controller not in ctrls:
            ctrls[c.controller] = make_controller(c.controller)
        tick([evaluate(c, ctrls[c.controller])])
    return col.sorted()
