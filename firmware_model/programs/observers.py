"""Gain scheduling and the observer hierarchy in the DSL.

``gain_schedule_block`` mirrors ``GainSet.interpolate`` (bilinear in (v_x, omega) over the
synthesis grid, clamped to the box; ``firmware_model.synthesis.bilinear_weights``) with the
sliced schedule of ``firmware_model.gain_schedule`` (``SlicedGainSchedule``): four corner
look-ups and four weights per re-interpolated entry, from one table per slice position
(its entries' ARRAY[0..44] grids one after the other).

``observer_block`` mirrors ``firmware_model.reference.observers.ObserverHierarchy.step``
(MODEL.md §4 with the decisions of that module): the output error in the body frame, the
dead-zoned dual-power sliding term once per scan, then ``substeps`` (1) Euler steps of
x' = f(x, eta u) + d + L_x (e + v), d' = L_d (e + v), f_w' = L_w (e + v) with the scan's
measurement held, the velocity rows' increments scaled by 1 / (1 + h D) (the linearly
implicit friction step, ``model.implicit_reductions``).
"""

from __future__ import annotations

import math

import numpy as np

from firmware_model.fixed.dsl import (
    ProgramBuilder,
    Sig,
    as_bool_int,
    bound,
    divide,
    limit,
    maximum,
    minimum,
    select,
    sqrt,
    to_int,
)
from firmware_model.fixed.ir import DINT_MAX
from firmware_model.fixed.mathlib import PI, sin_cos, wrap
from firmware_model.gain_schedule import TABLES, entry_peak, schedule_slices, scheduled_entries
from firmware_model.programs.model import implicit_reductions, nominal_rhs

__all__ = ["gain_schedule_block", "observer_block", "output_error", "turning_moment_block",
           "RANGES"]

SRC = "firmware_model/reference/observers.py"

#: In the sliced gain schedule, an entry whose peak is below this fraction of its slice
#: position's peak carries its own range (docs/firmware.md, "The sliced gain schedule").
OWN_FORMAT_BELOW = 0.5

#: Declared ranges of the estimator states (real units): X, Y [m], theta [rad],
#: v_x, v_y [m/s], omega [rad/s]; the disturbance rows [m/s^2, rad/s^2]; f_w [rad/s];
#: f_p X, Y [m], theta [rad]; the body-frame output error.
RANGES = {
    "x": (1000.0, 1000.0, PI, 5.0, 5.0, 5.0),
    "d": (30.0, 30.0, 30.0),
    "f_w": 50.0,
    "f_p": (100.0, 100.0, 2.5),
    "e": (10.0, 10.0, PI, 30.0, 30.0),
}


# long function: one FUNCTION_BLOCK of the generated code, its statements in the order
# the reference's gain schedule runs them (a split would split the FB's text the same way)
def gain_schedule_block(p: ProgramBuilder, gainset, vx: Sig, w: Sig, slices: int = 1,
                        period: int = 1, phase: int = 0):
    """The interpolated gains: dict name -> matrix (list of rows of Sig; None for rows that
    are zero in every grid point).

    ``slices`` > 1: the sliced schedule of ``firmware_model.gain_schedule`` (the float
    reference's ``SlicedGainSchedule``): each gain is a state, initialised to the gains at
    rest; a slot counter 0..slices-1 advances once per scan the block runs, and position m's
    entry of the current slot is re-interpolated from the position's table (its ``slices``
    entry tables one after the other, looked up at ``slot * cells + corner``).
    ``period``, ``phase``: the block's slot in a multi-rate schedule (``ir`` module docstring,
    "Rates"): the slice counter then advances once per run, and before the first run the
    gains the observer reads hold the gains at rest (``initial_hold``), as
    ``gain_schedule.RatedGainSchedule`` does.
    Equations: MODEL.md §4 (LPV gains), docs/synthesis.md.
    """
    vx_axis = np.asarray(gainset.vx_axis, dtype=float)
    w_axis = np.asarray(gainset.omega_axis, dtype=float)
    for ax in (vx_axis, w_axis):
        if not np.allclose(np.diff(ax), ax[1] - ax[0]):
            raise ValueError("the gain schedule needs uniform grid axes")
    nx, nw = len(vx_axis), len(w_axis)
    cells = nx * nw
    doc = "bilinear interpolation of the LMI gain tables in (v_x, omega), clamped to the box"
    if slices > 1:
        doc += f"; {slices} slices, one re-interpolated per scan"
    if period > 1:
        doc += f"; runs every {period} scans, in slot {phase}"
    with p.block("GainSchedule", doc=doc,
                 source="firmware_model/gains.py (GainSet.interpolate), "
                 "firmware_model/gain_schedule.py",
                 equations="MODEL.md §4 (LPV gains L(rho)), docs/synthesis.md",
                 period=period, phase=phase):
        def cell(v, axis):
            a0, da, n = float(axis[0]), float(axis[1] - axis[0]), len(axis)
            u = (limit(a0, v, float(axis[-1])) - p.const(a0)) * p.const(1.0 / da)
            u = u.clamp(0.0, n - 1.0)
            i = minimum(to_int(u), float(n - 2)).clamp(0.0, n - 2.0, frac=0)
            t = limit(0.0, u - i, 1.0)
            return i, t

        i, tx = cell(vx, vx_axis)
        j, tw = cell(w, w_axis)
        one = p.const(1.0)
        wts = ((one - tx) * (one - tw), tx * (one - tw), (one - tx) * tw, tx * tw)
        base = (i * p.const(float(nw), frac=0) + j).clamp(0.0, cells - 1.0, frac=0)
        corners = (base, (base + p.const(float(nw), frac=0)).clamp(0, cells - 1, frac=0),
                   (base + p.const(1.0, frac=0)).clamp(0, cells - 1, frac=0),
                   (base + p.const(float(nw + 1), frac=0)).clamp(0, cells - 1, frac=0))

        def interpolated(tab, offset=None):
            acc = None
            for wt, k in zip(wts, corners):
                if offset is not None:
                    k = (k + offset).clamp(0, slices * cells - 1, frac=0)
                term = tab[k] * wt
                acc = term if acc is None else acc + term
            return acc

        tables = {name: np.asarray(gainset.tables[name], dtype=float) for name in TABLES}
        value = {}
        if slices <= 1:
            for name, r, c in scheduled_entries(gainset):
                vals = tables[name][:, :, r, c].reshape(-1)
                tab = p.table(f"{name.replace('_', '')}_{r}_{c}", vals,
                              doc=f"{name}[{r}][{c}] over the {nx} x {nw} grid",
                              source="firmware_model/data/gains.json")
                value[(name, r, c)] = interpolated(tab)
        else:
            slot = p.state("sched_slot", 0.0, slices - 1.0, frac=0,
                           doc="the gain slice re-interpolated this scan")
            last = p.const(float(slices - 1), frac=0)
            slot.next(select(slot >= last, p.const(0.0, frac=0),
                             slot + p.const(1.0, frac=0)))
            offset = slot * p.const(float(cells), frac=0)
            now = [slot.eq(p.const(float(k), frac=0)) for k in range(slices)]
            rest = gainset.interpolate(0.0, 0.0)
            for m, pos in enumerate(schedule_slices(gainset, slices)):
                vals = np.zeros(slices * cells)
                for k, (name, r, c) in enumerate(pos):
                    vals[k * cells:(k + 1) * cells] = tables[name][:, :, r, c].reshape(-1)
                peak = float(np.abs(vals).max())
                tab = p.table(f"GS_{m}", vals,
                              doc=f"slice position {m}: " + ", ".join(
                                  f"{n}[{r}][{c}]" for n, r, c in pos)
                              + f", {cells} grid values each",
                              source="firmware_model/data/gains.json")
                # a convex combination of the table's values: within its peak
                fresh = bound(interpolated(tab, offset), -peak, peak)
                for k, (name, r, c) in enumerate(pos):
                    # on slot k, fresh is a convex combination of this entry's grid values:
                    # within the entry's own peak; an entry much smaller than its position's
                    # peak gets that as its format (a LIMIT that never acts)
                    own = entry_peak(gainset, (name, r, c))
                    small = 0.0 < own < OWN_FORMAT_BELOW * peak
                    val = bound(fresh, -own, own) if small else fresh
                    # the state's range a little wider than the bound: the table values are
                    # rounded to nearest, the declared range is not; its format is the
                    # value's when that fits (no rescaling between the two)
                    lim = (own if small else peak) * (1.0 + 2.0**-12)
                    qv = val.node.type.frac
                    g = p.state(f"g_{name.replace('_', '')}_{r}_{c}", -lim, lim,
                                init=float(rest[name][r, c]),
                                frac=qv if math.ceil(lim * 2.0**qv) <= DINT_MAX else None,
                                doc=f"{name}[{r}][{c}], refreshed on slot {k}")
                    cur = select(now[k], val, g)
                    p.initial_hold(cur, float(rest[name][r, c]))
                    g.next(cur)
                    value[(name, r, c)] = cur
        out = {}
        for name, T in tables.items():
            rows = []
            for r in range(T.shape[2]):
                if (name, r, 0) not in value:
                    rows.append(None)
                    continue
                rows.append([value[(name, r, c)] for c in range(T.shape[3])])
            out[name] = rows
    return out


def output_error(p: ProgramBuilder, veh, y, valid, x, f_p, f_w, c: Sig, s: Sig):
    """(e_y, (e_X, e_Y)): e_y = y - C x_hat - F f_hat, position part in the body frame;
    channels that are not valid give 0 (``ObserverHierarchy.output_error``); and the position
    part in the world frame, 0 unless both position channels are valid.
    Equations: MODEL.md §4 (output error), docs/ftc.md §2.
    """
    R = RANGES["e"]
    ex = (y[0] - x[0] - f_p[0]).clamp(-R[0], R[0])
    ey = (y[1] - x[1] - f_p[1]).clamp(-R[1], R[1])
    e = [c * ex + s * ey, c * ey - s * ex,
         wrap(y[2] - x[2] - f_p[2]).clamp(-R[2], R[2])]
    r, hB = veh.r, veh.half_B
    for j, sign in ((0, -1.0), (1, 1.0)):
        pred = x[3] * p.const(1.0 / r) + x[5] * p.const(sign * hB / r)
        e.append((y[3 + j] - pred - f_w[j]).clamp(-R[3 + j], R[3 + j]))
    zero = p.const(0.0)
    both = valid[0] & valid[1]
    return ([select(valid[i], e[i], zero) for i in range(5)],
            (select(both, ex, zero), select(both, ey, zero)))


def _sliding_term(p: ProgramBuilder, og, T: float, e):
    """The dead-zoned dual-power term on the normalised output error, one per scan.

    Equations: MODEL.md §4 (sliding term), docs/ftc.md §2.
    """
    v = []
    for i in range(5):
        sig = og.sigma_design[i]
        s_int = p.state(f"obs_sint_{i}", -og.int_limit, og.int_limit,
                        doc="integral sliding variable (design sigmas x s)")
        z = e[i] * p.const(1.0 / sig)
        az = abs(z)
        sqz = sqrt(az)
        dual = select(z < p.const(0.0), -sqz, sqz) + z * sqz     # [z]^(1/2) + [z]^(3/2)
        grow = s_int + dual * p.const(T)
        leak = s_int * p.const(1.0 - T)
        si = limit(-og.int_limit, select(az > p.const(og.dead_zone), grow, leak), og.int_limit)
        s_int.next(si)
        sv = z + si * p.const(og.gamma)
        dz = maximum(abs(sv) - p.const(og.dead_zone), 0.0)
        sdz = sqrt(dz)
        mag = (sdz * p.const(og.mu1) + dz * sdz * p.const(og.mu2)) * p.const(sig)
        bounded = minimum(mag, abs(e[i]) * p.const(og.bound))
        v.append(select(sv < p.const(0.0), -bounded, bounded))
    return v


def _matvec(p: ProgramBuilder, row, ev):
    acc = None
    for g, e in zip(row, ev):
        t = g * e
        acc = t if acc is None else acc + t
    return acc


def _startup_gain(p: ProgramBuilder, og, valid) -> Sig:
    """The start-up running mean's gain 1 / n of the n-th new GNSS position sample, 0 after
    ``startup_samples`` and for a sample that is not new (``ObserverHierarchy.startup_gain``;
    the counter starts at 1: the first valid pose initialises the estimate). A table of
    1 / n, indexed by the counter: a LOOKUP instead of a division every scan.
    Equations: docs/ftc.md §2 ("Start-up").
    """
    K = og.startup_samples
    new = valid[0] & valid[1]
    n = p.state("obs_startup_n", 0.0, K + 1.0, init=1.0, frac=0,
                doc="new GNSS position samples taken (start-up running mean)")
    n1 = minimum(n + as_bool_int(new), float(K + 1))
    n.next(n1)
    inv = p.table("startup_gain", [1.0 / k if 2 <= k <= K else 0.0 for k in range(K + 2)],
                  lo=0.0, hi=1.0, doc="the running mean's gain 1 / n (start-up)",
                  source="firmware_model/reference/observers.py")
    return select(new, inv[n1], p.const(0.0)).named("startup_gain")


def turning_moment_block(p: ProgramBuilder, params, og, vx: Sig, w: Sig, d_w: Sig,
                         period: int = 1, phase: int = 0):
    """The turning moment's slow block (``ObserverHierarchy.turning_moment``): at the
    estimate (v_x, omega) the Kitano-Kuma shape s = B omega / (0.925 B |omega| + k_R |v_x|
    + B w_eps) and its slope ds/domega = B a / den^2 (``turning_shape``), the learning step
    c_hat += h k s (-I d_hat_omega) / (s^2 + s0^2) (h = period T), projected onto
    [0, turn_max], and its transfer out of d_hat_omega. Returns (d_hat_omega after the
    transfer, m = -c_hat s / I, h_obs c_hat ds / I with h_obs the observer's step, block);
    m and the slope term are held between runs (``ir`` module docstring, "Rates"); the
    caller takes the adjusted d_hat_omega on the scans the block runs only.
    Equations: docs/synthesis.md §4 ("a structured turning moment"), docs/firmware.md.
    """
    if og.turn_shape != "kitano":
        raise ValueError(f"turning_moment_block: the program has the 'kitano' shape only, "
                         f"got turn_shape={og.turn_shape!r}")
    veh = params.vehicle
    T = params.timing.controller_period
    h = T * period
    h_obs = T / og.substeps
    B, I = veh.B, veh.I
    s_max = 1.0 / 0.925
    with p.block("TurningMoment", doc="structured turning-resistance moment: the "
                 "Kitano-Kuma shape, its coefficient c_hat learned from d_hat_omega",
                 source=SRC + " (ObserverHierarchy.turning_moment, turning_shape)",
                 equations="docs/synthesis.md §4 (a structured turning moment)",
                 period=period, phase=phase) as blk:
        c = p.state("turn_c", 0.0, og.turn_max, doc="turning-resistance coefficient [N m]")
        a = abs(vx) * p.const(og.turn_k_radius) + p.const(B * og.turn_w_eps)
        den = abs(w) * p.const(0.925 * B) + a
        s = divide(w * p.const(B), den, -s_max, s_max).named("turn_shape")
        ds = divide(a * p.const(B), den * den, 0.0, 1.01 / og.turn_w_eps).named("turn_slope")
        # the normalised gradient: |s| / (s^2 + s0^2) <= 1 / (2 s0)
        q_max = 1.01 * RANGES["d"][2] / (2.0 * og.turn_s0)
        q = divide(s * d_w, s * s + p.const(og.turn_s0 * og.turn_s0), -q_max, q_max)
        c_new = limit(0.0, c + q * p.const(-h * og.turn_rate * I), og.turn_max)
        c.next(c_new)
        # the transfer as the difference of the moment with the old and the new c_hat, both
        # formed alike: m + d_hat_omega is then unchanged by a run in integers too. Formed as
        # (c_new - c) s / I, its products truncate toward zero while m's do not cancel them,
        # and the lost part fed back into c_hat (measured: 125 N m against the float's 21 on
        # paper E3 seed 0)
        m_old = -((c * s) * p.const(1.0 / I))
        m = -((c_new * s) * p.const(1.0 / I))
        d_adj = (d_w + (m_old - m)).clamp(-RANGES["d"][2], RANGES["d"][2])
        slope = (c_new * ds) * p.const(h_obs / I)
        m.named("turn_m")
        slope.named("turn_slope_h")
    return d_adj, m, slope, blk


def observer_block(p: ProgramBuilder, params, og, gains, y, valid, x, d, f_p, f_w, u_eff,
                   sin_cos_x2=None, turn=None):
    """One scan of the observer hierarchy. ``x`` (6), ``d`` (rows 3-5), ``f_w`` (2) are this
    scan's values at the start; returns (x+, d+, f_w+). ``sin_cos_x2``: (sin, cos) of x[2]
    computed by an earlier block (the fault isolation needs them too), used for the first
    step instead of computing them again. ``turn``: (m, h_obs c_hat ds / I), the
    TurningMoment block's held outputs: m joins the omega row's prediction, the slope term
    its implicit friction stiffness (``ObserverHierarchy.step``).
    Equations: MODEL.md §4 (observer hierarchy), §7, docs/ftc.md §2.
    """
    veh = params.vehicle
    T = params.timing.controller_period
    n = og.substeps
    h = T / n
    Rx, Rd, Rw = RANGES["x"], RANGES["d"], RANGES["f_w"]
    with p.block("ObserverHierarchy", doc="state, disturbance and wheel-speed-fault "
                 "observers (augmented-state UIO), "
                 + (f"{n} Euler sub-steps per scan" if n > 1 else "one Euler step per scan")
                 + (", friction terms linearly implicit" if og.implicit_friction else ""),
                 source=SRC, equations="MODEL.md §4 (observers), §7 (discrete time)"):
        x = list(x)
        d = list(d)
        fw = list(f_w)
        Lx, Ld, Lw = gains["L_x"], gains["L_d"], gains["L_w"]
        v = None
        startup = _startup_gain(p, og, valid) if og.startup_samples else None
        for k in range(n):
            if k == 0 and sin_cos_x2 is not None:
                s, c = sin_cos_x2
            else:
                s, c = sin_cos(wrap(x[2]) if k else x[2])
            e, e_world = output_error(p, veh, y, valid, x, f_p, fw, c, s)
            if v is None:
                v = _sliding_term(p, og, T, e)
            ev = [e[i] + v[i] for i in range(5)]
            dx = [None if Lx[r] is None else _matvec(p, Lx[r], ev) * p.const(h)
                  for r in range(6)]
            f = nominal_rhs(p, veh, x, u_eff, c, s)
            dd = [f[3 + r] + d[r] for r in range(3)]
            if turn is not None:
                dd[2] = dd[2] + turn[0]
            inc = [dd[r] * p.const(h) + dx[3 + r] for r in range(3)]
            if og.implicit_friction:
                g = implicit_reductions(p, veh, x[3], x[5], h,
                                        omega_extra=None if turn is None else turn[1])
                inc = [inc[r] - inc[r] * g[r] for r in range(3)]
            xn = [x[0] + f[0] * p.const(h) + c * dx[0] - s * dx[1],
                  x[1] + f[1] * p.const(h) + s * dx[0] + c * dx[1],
                  x[2] + f[2] * p.const(h) + dx[2],
                  x[3] + inc[0],
                  x[4] + inc[1],
                  x[5] + inc[2]]
            if k == 0 and startup is not None:
                # the start-up running mean (ObserverHierarchy.startup_gains), in the world
                # frame: the body-frame output error rotated back
                xn[0] = xn[0] + e_world[0] * startup
                xn[1] = xn[1] + e_world[1] * startup
                xn[2] = xn[2] + e[2] * startup
            lim = (Rx[0], Rx[1], PI + 0.5, Rx[3], Rx[4], Rx[5])
            x = [xn[r].clamp(-lim[r], lim[r]) for r in range(6)]
            d = [(d[r] + _matvec(p, Ld[3 + r], ev) * p.const(h)
                  - (d[r] * p.const(h * og.d_leak[r]) if og.d_leak[r] else p.const(0.0))
                  ).clamp(-Rd[r], Rd[r]) for r in range(3)]
            fw = [(fw[j] + _matvec(p, Lw[j], ev) * p.const(h)).clamp(-Rw, Rw) for j in (0, 1)]
        x[2] = wrap(x[2])
    return x, d, fw
