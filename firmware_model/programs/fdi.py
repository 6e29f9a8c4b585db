"""Fault detection and isolation in the DSL: the residual tests and the isolation logic.

Mirrors ``firmware_model.reference.fdi.ResidualTest.update`` and ``FTC._isolate``
(docs/model.md "FDI", paper §3.1): the a-priori output errors of the prediction, a noise
level per channel from successive differences (exponentially weighted), a threshold
k_sigma sigma + margin on the jump r - b (b: the residual's baseline, low-passed and frozen
while the channel is pending) confirmed on n_confirm samples; wheel channels are not tested
while their side's low-passed torque is above the trust torque (and for the hold scans after);
once armed, a confirmed pose jump is moved into f_p and a wheel channel that jumps, leaves the
torque-dependent slip envelope or fails the stuck-encoder test (torque against speed) is
replaced by its reconstruction (docs/ftc.md §4).

The warm-up (the first t_warmup of updates) counts updates: the reference's float time
t < 1.0 s holds for the first 100 updates at 10 ms (100 x 0.01 accumulates to
1.0000000000000007), which is what ``warmup_updates`` gives.
"""

from __future__ import annotations

from firmware_model.fixed.dsl import ProgramBuilder, Sig, limit, maximum, minimum, select, sqrt
from firmware_model.fixed.mathlib import PI, sin_cos, wrap
from firmware_model.programs.observers import RANGES

__all__ = ["fdi_block"]

SRC = "firmware_model/reference/fdi.py, firmware_model/reference/ftc.py (FTC._isolate)"

#: Declared range of the residuals (saturation sites) and of the noise variances.
RES_RANGE = (10.0, 10.0, PI, 30.0, 30.0)
VAR_MAX = 100.0


def warmup_updates(t_warmup: float, period: float) -> int:
    """Number of updates with t < t_warmup when t accumulates ``period`` in float64."""
    t, n = 0.0, 0
    while t < t_warmup:
        t += period
        n += 1
    return n


# long function: one FUNCTION_BLOCK of the generated code: the residual tests of the five
# channels and the isolation logic in the order of docs/ftc.md §4
def fdi_block(p: ProgramBuilder, params, gains, y, new, x, f_p, f_w, armed: Sig,
              running: Sig, faulty, u_f, u_eff):
    """Returns (valid', f_p', faulty', (sin, cos), u_eff_f): the channels the observer may use this
    scan, the position-fault estimate, the latched fault flags, and sin/cos of the heading
    estimate x[2] (the observer's first step needs the same values and takes these).
    ``running``: the estimator has started (the tests only run then). ``u_f``: each side's
    low-passed |torque command| of the last scan (the arming's); ``u_eff``: eta_hat u of the
    last scan (the stuck-encoder test); ``u_eff_f``: that torque low-passed (this scan's).
    Equations: MODEL.md §4 (sensor faults), docs/ftc.md §4.
    """
    veh = params.vehicle
    T = params.timing.controller_period
    g = gains
    n_warm = warmup_updates(1.0, T)
    with p.block("FaultIsolation", doc="residual tests per sensor channel and the isolation "
                 "of pose jumps (f_p) and faulty wheel channels", source=SRC,
                 equations="MODEL.md §3-4 (sensor faults), docs/model.md (FDI)"):
        # the a-priori pose (kinematics one period ahead) and the raw residuals
        s, c = sin_cos(x[2])
        px = x[0] + (x[3] * c - x[4] * s) * p.const(T)
        py = x[1] + (x[3] * s + x[4] * c) * p.const(T)
        pth = x[2] + x[5] * p.const(T)
        raw = [(y[0] - px - f_p[0]).clamp(-RES_RANGE[0], RES_RANGE[0]),
               (y[1] - py - f_p[1]).clamp(-RES_RANGE[1], RES_RANGE[1]),
               wrap(y[2] - pth - f_p[2])]
        r, hB = veh.r, veh.half_B
        for j, sign in ((0, -1.0), (1, 1.0)):
            pred = x[3] * p.const(1.0 / r) + x[5] * p.const(sign * hB / r)
            raw.append((y[3 + j] - pred - f_w[j]).clamp(-RES_RANGE[3 + j], RES_RANGE[3 + j]))
        n_upd = p.state("fdi_updates", 0.0, 1e6, frac=0, doc="updates since power-on")
        warm = n_upd < p.const(float(n_warm), frac=0)
        n_upd.next(select(running, minimum(n_upd + p.const(1.0, frac=0), 1e6), n_upd))
        a_warm = T / (0.2 * 2.0 + T)
        a_run = T / (1.0 * 2.0 + T)
        a_b = T / (g.fdi_t_base + T)
        # wheel channels the actuators explain (FTC._wheels_held), counted in scans
        n_hold = round(g.wheel_hold_time / T)
        held = [None, None, None]
        for j in (0, 1):
            hs = p.state(f"wheel_hold_{'lr'[j]}", 0.0, float(n_hold), frac=0,
                         doc="scans left in which the wheel's residual is not tested")
            run_hold = select(u_f[j] > p.const(g.wheel_trust_torque),
                              p.const(float(n_hold), frac=0),
                              maximum(hs - p.const(1.0, frac=0), 0.0))
            nxt = select(running, run_hold, hs)
            hs.next(nxt)
            held.append(nxt > p.const(0.0, frac=0))
        fired = []
        pending = []
        jumps = []
        for i in range(5):
            fl = g.fdi_floor[i]
            var = p.state(f"fdi_var_{i}", 0.0, VAR_MAX, init=fl * fl, doc="residual noise "
                          "variance estimate")
            prev = p.state(f"fdi_prev_{i}", -RES_RANGE[i], RES_RANGE[i], doc="last residual")
            seen = p.state(f"fdi_seen_{i}", boolean=True, doc="a residual was stored")
            count = p.state(f"fdi_count_{i}", 0.0, 1000.0, frac=0, doc="consecutive alarms")
            base = p.state(f"fdi_base_{i}", -RES_RANGE[i], RES_RANGE[i],
                           doc="residual baseline (the jump test)")
            test = running & new[i]
            diff = (raw[i] - prev).clamp(-2 * RES_RANGE[i], 2 * RES_RANGE[i])
            jump = (raw[i] - base).clamp(-2 * RES_RANGE[i], 2 * RES_RANGE[i])
            d2 = diff * diff * p.const(0.5)
            d2c = select(warm, d2, minimum(d2, var * p.const(3.0 * 3.0)))
            var_new = (var + (d2c - var) * select(warm, p.const(a_warm), p.const(a_run)))
            var_new = var_new.clamp(0.0, VAR_MAX)
            var.next(select(test & seen, var_new, var))
            prev.next(select(test, raw[i], prev))
            seen.next(seen | test)
            sigma = maximum(sqrt(var), fl).named(f"sigma_{i}")
            over = abs(jump) > sigma * p.const(g.k_sigma) + p.const(g.fdi_margin[i])
            tested = test & ~warm if held[i] is None else test & ~warm & ~held[i]
            cnt1 = minimum(count + p.const(1.0, frac=0), 1000.0)
            confirm = cnt1 >= p.const(float(g.n_confirm), frac=0)
            fire = tested & over & confirm
            zero = p.const(0.0, frac=0)
            idle = count if held[i] is None else select(test & held[i], zero, count)
            cnt_next = select(tested, select(over, select(confirm, zero, cnt1), zero), idle)
            count.next(cnt_next)
            # the baseline follows the residual unless the sample alarms
            base.next(select(test & ~(tested & over),
                             (base + jump * p.const(a_b)).clamp(-RES_RANGE[i], RES_RANGE[i]),
                             base))
            fired.append(fire)
            pending.append(cnt_next > zero)
            jumps.append(jump)
        # isolation (only once armed)
        valid = list(new)
        fp = list(f_p)
        flags = list(faulty)
        Rp = RANGES["f_p"]
        for i in range(3):
            jump = armed & fired[i]
            fp[i] = select(jump, (f_p[i] + jumps[i]).clamp(-Rp[i], Rp[i]), f_p[i])
            flags[i] = faulty[i] | jump
            valid[i] = new[i] & ~(armed & ~fired[i] & pending[i])
        stuck, u_eff_f = _stuck_test(p, g, T, y, new, running, u_eff)
        for j in (0, 1):
            i = 3 + j
            w = abs(y[i])
            env = (w * p.const(g.slip_envelope + g.skid_envelope) + p.const(g.slip_margin)
                   + u_f[j] * p.const(g.slip_torque))
            envelope = ~held[i] & (abs(f_w[j]) > env)
            flag = armed & (fired[i] | envelope | stuck[j])
            flags[i] = faulty[i] | flag
            valid[i] = new[i] & ~(armed & (flags[i] | pending[i]))
    return valid, fp, flags, (s, c), u_eff_f


def _stuck_test(p: ProgramBuilder, g, T: float, y, new, running: Sig, u_eff):
    """Torque against speed (``FTC._stuck_test``): per side, the applied torque eta_hat u
    low-passed (the arming's filter), the count of new samples with an unchanged reading
    (up to stuck_scans) and the filtered torque when the reading last changed; stuck when
    the count is full and the torque has moved by more than stuck_torque since.
    Equations: docs/ftc.md §4 (stuck encoder).
    """
    a = T / (g.arm_torque_filter + T)
    n_st = float(g.stuck_scans)
    zero = p.const(0.0, frac=0)
    out = []
    filtered = []
    for j in (0, 1):
        side = "lr"[j]
        uf = p.state(f"stuck_torque_{side}", -40.0, 40.0, doc="low-passed eta_hat u")
        n = p.state(f"stuck_count_{side}", 0.0, n_st, frac=0, doc="scans the reading froze")
        u0 = p.state(f"stuck_torque0_{side}", -40.0, 40.0, doc="u_eff_f when it froze")
        prev = p.state(f"stuck_prev_{side}", -320.0, 320.0, frac=y[3 + j].frac,
                       doc="last wheel reading")
        seen = p.state(f"stuck_seen_{side}", boolean=True, doc="a reading was stored")
        uf_n = limit(-40.0, uf + (u_eff[j] - uf) * p.const(a), 40.0)
        uf_cur = select(running, uf_n, uf)
        uf.next(uf_cur)
        filtered.append(uf_cur)
        test = running & new[3 + j]
        same = seen & y[3 + j].eq(prev)
        n_n = select(same, minimum(n + p.const(1.0, frac=0), n_st), zero)
        n.next(select(test, n_n, n))
        u0.next(select(test & ~same, uf_n, u0))
        prev.next(select(test, y[3 + j], prev))
        seen.next(seen | test)
        moved = abs((uf_n - select(same, u0, uf_n)).clamp(-80.0, 80.0)) > p.const(g.stuck_torque)
        out.append(test & (n_n >= p.const(n_st, frac=0)) & moved)
    return out, filtered

