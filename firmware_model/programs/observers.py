"""Gain scheduling and the observer hierarchy in the DSL.

``gain_schedule_block`` mirrors ``GainSet.interpolate`` (bilinear in (v_x, omega) over the
synthesis grid, clamped to the box; ``firmware_model.synthesis.bilinear_weights``): one
constant table per gain entry (ARRAY[0..44] of the 9 x 5 grid), four corner look-ups and
four weights per entry.

``observer_block`` mirrors ``firmware_model.reference.observers.ObserverHierarchy.step``
(MODEL.md §4 with the decisions of that module): the output error in the body frame, the
dead-zoned dual-power sliding term once per scan, then ``substeps`` (1) Euler steps of
x' = f(x, eta u) + d + L_x (e + v), d' = L_d (e + v), f_w' = L_w (e + v) with the scan's
measurement held, the velocity rows' increments scaled by 1 / (1 + h D) (the linearly
implicit friction step, ``model.implicit_reductions``).
"""

from __future__ import annotations

import numpy as np

from firmware_model.fixed.dsl import (
    ProgramBuilder,
    Sig,
    limit,
    maximum,
    minimum,
    select,
    sqrt,
    to_int,
)
from firmware_model.fixed.mathlib import PI, sin_cos, wrap
from firmware_model.programs.model import implicit_reductions, nominal_rhs

__all__ = ["gain_schedule_block", "observer_block", "output_error", "RANGES"]

SRC = "firmware_model/reference/observers.py"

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


def gain_schedule_block(p: ProgramBuilder, gainset, vx: Sig, w: Sig):
    """The interpolated gains: dict name -> matrix (list of rows of Sig; None for rows that
    are zero in every grid point)."""
    vx_axis = np.asarray(gainset.vx_axis, dtype=float)
    w_axis = np.asarray(gainset.omega_axis, dtype=float)
    for ax in (vx_axis, w_axis):
        if not np.allclose(np.diff(ax), ax[1] - ax[0]):
            raise ValueError("the gain schedule needs uniform grid axes")
    nx, nw = len(vx_axis), len(w_axis)
    out = {}
    with p.block("GainSchedule", doc="bilinear interpolation of the LMI gain tables in "
                 "(v_x, omega), clamped to the grid box",
                 source="firmware_model/gains.py (GainSet.interpolate)",
                 equations="MODEL.md §4 (LPV gains L(rho)), docs/synthesis.md"):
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
        base = (i * p.const(float(nw), frac=0) + j).clamp(0.0, nx * nw - 1.0, frac=0)
        corners = (base, (base + p.const(float(nw), frac=0)).clamp(0, nx * nw - 1, frac=0),
                   (base + p.const(1.0, frac=0)).clamp(0, nx * nw - 1, frac=0),
                   (base + p.const(float(nw + 1), frac=0)).clamp(0, nx * nw - 1, frac=0))
        for name in ("L_x", "L_d", "L_w"):
            T = np.asarray(gainset.tables[name], dtype=float)
            rows = []
            for r in range(T.shape[2]):
                if not np.any(T[:, :, r, :]):
                    rows.append(None)
                    continue
                row = []
                for c in range(T.shape[3]):
                    vals = T[:, :, r, c].reshape(-1)
                    tab = p.table(f"{name.replace('_', '')}_{r}_{c}", vals,
                                  doc=f"{name}[{r}][{c}] over the {nx} x {nw} grid",
                                  source="firmware_model/data/gains.json")
                    acc = None
                    for wt, k in zip(wts, corners):
                        term = tab[k] * wt
                        acc = term if acc is None else acc + term
                    row.append(acc)
                rows.append(row)
            out[name] = rows
    return out


def output_error(p: ProgramBuilder, veh, y, valid, x, f_p, f_w, c: Sig, s: Sig):
    """e_y = y - C x_hat - F f_hat, position part in the body frame; channels that are not
    valid give 0 (``ObserverHierarchy.output_error``)."""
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
    return [select(valid[i], e[i], zero) for i in range(5)]


def _sliding_term(p: ProgramBuilder, og, T: float, e):
    """The dead-zoned dual-power term on the normalised output error, one per scan."""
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


def observer_block(p: ProgramBuilder, params, og, gains, y, valid, x, d, f_p, f_w, u_eff):
    """One scan of the observer hierarchy. ``x`` (6), ``d`` (rows 3-5), ``f_w`` (2) are this
    scan's values at the start; returns (x+, d+, f_w+)."""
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
        for k in range(n):
            th = wrap(x[2]) if k else x[2]
            s, c = sin_cos(th)
            e = output_error(p, veh, y, valid, x, f_p, fw, c, s)
            if v is None:
                v = _sliding_term(p, og, T, e)
            ev = [e[i] + v[i] for i in range(5)]
            dx = [None if Lx[r] is None else _matvec(p, Lx[r], ev) * p.const(h)
                  for r in range(6)]
            f = nominal_rhs(p, veh, x, u_eff, c, s)
            dd = [f[3 + r] + d[r] for r in range(3)]
            inc = [dd[r] * p.const(h) + dx[3 + r] for r in range(3)]
            if og.implicit_friction:
                g = implicit_reductions(p, veh, x[3], x[5], h)
                inc = [inc[r] - inc[r] * g[r] for r in range(3)]
            xn = [x[0] + f[0] * p.const(h) + c * dx[0] - s * dx[1],
                  x[1] + f[1] * p.const(h) + s * dx[0] + c * dx[1],
                  x[2] + f[2] * p.const(h) + dx[2],
                  x[3] + inc[0],
                  x[4] + inc[1],
                  x[5] + inc[2]]
            lim = (Rx[0], Rx[1], PI + 0.5, Rx[3], Rx[4], Rx[5])
            x = [xn[r].clamp(-lim[r], lim[r]) for r in range(6)]
            d = [(d[r] + _matvec(p, Ld[3 + r], ev) * p.const(h)
                  - (d[r] * p.const(h * og.d_leak[r]) if og.d_leak[r] else p.const(0.0))
                  ).clamp(-Rd[r], Rd[r]) for r in range(3)]
            fw = [(fw[j] + _matvec(p, Lw[j], ev) * p.const(h)).clamp(-Rw, Rw) for j in (0, 1)]
        x[2] = wrap(x[2])
    return x, d, fw
