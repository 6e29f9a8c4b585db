"""The tracking law of the fault-tolerant controller in the DSL: reference differentiation,
kinematic outer law, adaptive sliding-mode inner law.

Mirrors ``firmware_model.reference.tracking.TrackingLaw`` (MODEL.md §4-§5), with the inner law
of ``reference.sliding_mode.SlidingModeLaw`` (paper eqs. 58-64 with the decisions written
there) and the kinematic law of ``reference.kinematic`` (Kanayama). Five FUNCTION_BLOCKs,
one per stage of the multi-rate schedule: ``RefDifferentiator`` (reference point -> theta_r,
v_r), ``RefHeading`` (-> omega_r), ``KinematicLaw`` (pose error -> v_d, omega_d),
``CommandDifferentiator`` (their derivative) and ``SlidingModeLaw`` (torques).
"""

from __future__ import annotations

from firmware_model.fixed.dsl import ProgramBuilder, Sig, divide, limit, maximum, select, sqrt
from firmware_model.fixed.mathlib import PI, atan2, hypot, sin_cos, wrap
from firmware_model.programs.differentiator import DifferentiatorGains, differentiator_channel
from firmware_model.programs.model import nominal_rhs_actuated
from firmware_model.reference.sliding_mode import actuated_input_matrix

__all__ = ["reference_block", "kinematic_block", "sliding_mode_block"]

SRC = "firmware_model/reference/tracking.py"

#: The reference point moves by at most this much per scan [m] (100 m/s at 10 ms): the
#: declared range of the reference differentiators' prediction error (``differentiator``).
REF_JUMP = 1.0
#: The unwrapped reference heading changes by at most this much per scan [rad]: a wrapped
#: difference (< pi) plus the start, where theta_r goes from 0 to the path's heading.
HEADING_JUMP = 8.0


def _first_run(p: ProgramBuilder, name: str) -> Sig:
    """TRUE on the first run of the current block (its own state: in a rated block the
    first run need not be the first scan of the tracking law)."""
    ran = p.state(name, boolean=True, doc="the block has run")
    ran.next(ran | ~ran)
    return ~ran


def reference_block(p: ProgramBuilder, params, x_r: Sig, y_r: Sig, omega_r_filter: float,
                    period: int = 1, phase: int = 0, heading_rate: dict | None = None):
    """Differentiate the reference point: (theta_r, v_r, omega_r) (``TrackingLaw.reference``),
    omega_r low-passed with time constant ``omega_r_filter`` [s]. Two blocks:
    ``RefDifferentiator`` (the point's channels: v_r, theta_r) and ``RefHeading`` (the
    unwrapped heading's channel and its low-pass: omega_r), so that a multi-rate schedule can
    give them slots of their own (``heading_rate``: its period and phase, default the
    point's).

    Each block's differentiators start at the sample on the block's first run. ``period``,
    ``phase``: the slot in a multi-rate schedule (``ir`` module docstring, "Rates"); a block
    then steps with h = period * T, as ``TrackingLaw(ref_period=period)`` does.
    Equations: MODEL.md §4 (differentiator), docs/ftc.md §5.
    """
    T = params.timing.controller_period * period
    dg = DifferentiatorGains(T)
    with p.block("RefDifferentiator", doc="fixed-time differentiator on the reference point",
                 source=SRC,
                 equations="MODEL.md §4 (differentiator), §7 (implicit discretisation)",
                 period=period, phase=phase):
        first = _first_run(p, "ref_started")
        _, dx = differentiator_channel(p, "ref_x", x_r, first, dg, -1000.0, 1000.0, 5.0,
                                       jump=REF_JUMP)
        _, dy = differentiator_channel(p, "ref_y", y_r, first, dg, -1000.0, 1000.0, 5.0,
                                       jump=REF_JUMP)
        v_r = hypot(dx, dy).named("v_r")
        th_prev = p.state("theta_prev", -PI, PI, doc="last reference heading")
        th = select(v_r > p.const(1e-3), atan2(dy, dx), th_prev).named("theta_r")
        th_prev.next(th)
    hr = heading_rate or {"period": period, "phase": phase}
    T = params.timing.controller_period * hr["period"]
    dg = DifferentiatorGains(T)
    with p.block("RefHeading", doc="fixed-time differentiator on the unwrapped reference "
                 "heading, low-passed: omega_r", source=SRC,
                 equations="MODEL.md §4 (differentiator), docs/ftc.md §5 (omega_r filter)",
                 **hr):
        first = _first_run(p, "heading_started")
        th_last = p.state("theta_last", -PI, PI, doc="the heading of the last run")
        unwrapped = p.state("theta_unwrapped", -1000.0, 1000.0,
                            doc="reference heading, unwrapped")
        unw = (unwrapped + wrap(th - th_last)).clamp(-1000.0, 1000.0)
        th_last.next(th)
        unwrapped.next(unw)
        _, w_raw = differentiator_channel(p, "ref_heading", unw, first, dg, -1000.0, 1000.0,
                                          5.0, jump=HEADING_JUMP)
        w_f = p.state("omega_r_f", -5.0, 5.0, doc="omega_r low-passed")
        a = T / (omega_r_filter + T)
        w_r = select(first, w_raw, w_f + (w_raw - w_f) * p.const(a)).named("omega_r")
        w_f.next(w_r)
    return th, v_r, w_r


def kinematic_block(p: ProgramBuilder, params, gains, x_hat, x_r: Sig, y_r: Sig,
                    th_r: Sig, v_r: Sig, w_r: Sig, period: int = 1, phase: int = 0,
                    command_rate: dict | None = None):
    """Course-angle Kanayama law (``KinematicLaw``, ``TrackingLaw.kinematic``) and the
    differentiator on its command (``CommandDifferentiator``, ``TrackingLaw.command_rate``),
    two blocks; the differentiator starts at the sample on its block's first run.
    ``period``, ``phase``: as ``reference_block`` (h = period * T); ``command_rate``: the
    differentiator's, default the law's.

    Returns (v_d, omega_d, dv_d, domega_d).
    Equations: MODEL.md §5 (kinematic law), docs/ftc.md §5.
    """
    with p.block("KinematicLaw", doc="pose error in the body frame (course angle theta + "
                 "beta) to desired body velocities",
                 source=SRC + ", firmware_model/reference/kinematic.py",
                 equations="MODEL.md §5 (nonholonomy decision: Kanayama outer law)",
                 period=period, phase=phase):
        X, Y, th, vx, vy = x_hat[0], x_hat[1], x_hat[2], x_hat[3], x_hat[4]
        # beta = atan(v_y / v_x) for v_x > 0.1 (atan2 with a positive x is the same)
        moving = vx > p.const(0.1)
        beta = select(moving, atan2(vy, maximum(vx, 0.1)), p.const(0.0)).named("beta")
        course = wrap(th + beta)
        s, c = sin_cos(course)
        dX = (x_r - X).clamp(-20.0, 20.0)
        dY = (y_r - Y).clamp(-20.0, 20.0)
        ex = (c * dX + s * dY).named("e_x")
        ey = (c * dY - s * dX).named("e_y")
        eth = wrap(th_r - course).named("e_theta")
        s_e, c_e = sin_cos(eth)
        g = gains
        v_d = limit(-g.v_max, v_r * c_e + ex * p.const(g.k_x), g.v_max)
        vs = maximum(abs(v_r), 0.2)
        w_d = limit(-g.omega_max, w_r + vs * (ey * p.const(g.k_y) + s_e * p.const(g.k_theta)),
                    g.omega_max)
        v_d.named("v_d")
        w_d.named("omega_d")
    cr = command_rate or {"period": period, "phase": phase}
    T = params.timing.controller_period * cr["period"]
    with p.block("CommandDifferentiator", doc="fixed-time differentiator on the desired "
                 "body velocities (the nominal term's x_d')", source=SRC,
                 equations="MODEL.md §4 (differentiator), §5 (x_d')", **cr):
        first = _first_run(p, "cmd_started")
        dg = DifferentiatorGains(T)
        _, dv = differentiator_channel(p, "cmd_v", v_d, first, dg, -5.0, 5.0, 20.0)
        _, dw = differentiator_channel(p, "cmd_w", w_d, first, dg, -5.0, 5.0, 20.0)
    return v_d, w_d, dv, dw


def _layered(p: ProgramBuilder, e: Sig, eps: float) -> Sig:
    """layered_power(e, 1/2, eps) + layered_power(e, 3/2, eps) (``sliding_mode``):
    e / sqrt(max(|e|, eps)) + e sqrt(max(|e|, eps)).
    Equations: MODEL.md §5 (sliding-mode law).
    """
    r = sqrt(maximum(abs(e), eps))
    return divide(e, r, -10.0, 10.0) + e * r


def _stall_guard(p: ProgramBuilder, sg, lim: float, v_hat: Sig, v_d: Sig, taus, cmd_f):
    """The stall guard (decision, ``SlidingModeLaw``; docs/ftc.md §5): below stall_ratio x v_d
    (v_d > 0), with one side's |command|, low-passed (``cmd_f``, the caller's), at
    stall_level x tau_max or above, the other side's demand brakes by at most stall_brake.
    Returns the guarded demands and how far it lifted each (for the graded hold; None
    without the guard)."""
    if sg.stall_brake <= 0.0:
        return taus, [None, None]
    if cmd_f is None:
        raise ValueError("sliding_mode_block: the stall guard reads the caller's low-passed "
                         "|torque command| (cmd_f)")
    slow = ((v_d > p.const(0.0)) & (v_hat < v_d * p.const(sg.stall_ratio))).named("stall_slow")
    guarded, lifts = [], []
    for i in (0, 1):
        lifted = maximum(taus[i], -sg.stall_brake)
        hot = cmd_f[1 - i] >= p.const(sg.stall_level * lim)
        g_i = select(slow & hot, lifted, taus[i])
        lifts.append((g_i - taus[i]).named(f"stall_lift_{'LR'[i]}"))
        guarded.append(g_i)
    return guarded, lifts


def _smoothed(p: ProgramBuilder, sg, T: float, lim: float, taus, demand, lifts):
    """The torque command's low-pass and rate limit (decision, docs/ftc.md §5) and the graded
    hold's share of the integral's increment (``SlidingModeLaw.step``). ``demand``: per side
    (u, u / eta); ``lifts``: the stall guard's lift per side (None without it). Returns the
    commands, the share and "nothing limits" (None, None without the filter)."""
    if not (sg.torque_filter > 0.0 or sg.torque_step > 0.0):
        return taus, None, None
    # the filter's state is the last command, held while the block is not enabled
    a = T / (sg.torque_filter + T)
    r = sg.torque_step if sg.torque_step > 0.0 else 2.0 * lim
    taus = list(taus)
    excess = []
    for i in (0, 1):
        # how far the law's demand lies beyond what is applied: beyond +-tau_max
        # (|u| - lim, |u / eta| - lim), beyond the rate limit (|inc| - r), or the stall
        # guard's lift
        u, tau = demand[i]
        last = p.state(f"tau_cmd_{'LR'[i]}", -lim, lim, doc="last torque command")
        inc = (taus[i] - last) * p.const(a) if a < 1.0 else taus[i] - last
        ex = maximum(maximum(abs(u) - p.const(lim), abs(tau) - p.const(lim)),
                     abs(inc) - p.const(r))
        ex = ex if lifts[i] is None else maximum(ex, lifts[i])
        excess.append(ex.named(f"demand_excess_{'LR'[i]}"))
        taus[i] = limit(-lim, last + limit(-r, inc, r), lim)
        last.next(taus[i])
    beyond = maximum(excess[0], excess[1]).named("demand_excess")
    # the graded hold (anti-windup, docs/ftc.md §5): the integral takes the share
    # 1 - min(1, excess / hold_band) of its increment
    share = (p.const(1.0) - limit(0.0, beyond * p.const(1.0 / sg.hold_band), 1.0)
             ).named("integral_share")
    # the whole increment where nothing limits: a plain 32-bit product keeps about
    # 15 bits of the increment, which the common case does not need to lose
    return taus, share, (beyond <= p.const(0.0)).named("whole_increment")


def sliding_mode_block(p: ProgramBuilder, params, gains, x_hat, d_hat, eta, v_d, w_d, dv, dw,
                       cmd_f=None):
    """The adaptive sliding-mode inner law on (v_x, omega) (``SlidingModeLaw.step``).

    ``cmd_f``: the last scan's |torque command| per side, low-passed with the stall guard's
    ``stall_filter`` (``SlidingModeLaw.tau_f``), which the stall guard reads: the ftc
    program's Arming block keeps it (arm_torque_filter).
    Returns (tau_L, tau_R).
    Equations: MODEL.md §5 (adaptive sliding-mode law), docs/ftc.md §5.
    """
    veh = params.vehicle
    T = params.timing.controller_period
    sg = gains.sliding
    with p.block("SlidingModeLaw", doc="adaptive fixed-time sliding mode on (v_x, omega) "
                 "with the disturbance and efficiency estimates",
                 source="firmware_model/reference/sliding_mode.py",
                 equations="MODEL.md §5 (paper eqs. 58-64, boundary-layer decision §7)"):
        eps = sg.eps_s
        f_v, f_w = nominal_rhs_actuated(p, veh, x_hat)
        e = ((x_hat[3] - v_d).clamp(-10.0, 10.0), (x_hat[5] - w_d).clamp(-10.0, 10.0))
        rho = [_layered(p, e[i], eps) for i in (0, 1)]
        ints = [p.state(f"smc_int_{k}", -sg.int_limit, sg.int_limit,
                        doc="integral of the signed powers") for k in ("v", "w")]
        s = [e[i] + ints[i] * p.const(sg.beta_c) for i in (0, 1)]
        ns = maximum(hypot(s[0], s[1]), eps).named("s_norm")
        rns = sqrt(ns)
        f1 = divide(p.const(sg.k_c1), rns, 0.0, 1.01 * sg.k_c1 / eps**0.5)  # k_c1 ns^(p-1)
        f2 = rns * p.const(sg.k_c2)                                   # k_c2 ns^(q-1)
        f_a = (f_v, f_w)
        xd_dot = (dv, dw)
        w = []
        for i in (0, 1):
            sat = limit(-1.0, s[i] * p.const(1.0 / sg.eps_s), 1.0)
            wi = (xd_dot[i] - f_a[i] - rho[i] * p.const(sg.beta_c) - d_hat[i]
                  - (f1 + f2) * s[i] - sat * p.const(sg.k_c3))
            w.append(wi.clamp(-200.0, 200.0))
        (a, b), (c, d) = actuated_input_matrix(veh)
        det = a * d - b * c
        Bi = ((d / det, -b / det), (-c / det, a / det))
        lim = veh.tau_max
        taus = []
        demand = []
        for i in (0, 1):
            u = w[0] * p.const(Bi[i][0]) + w[1] * p.const(Bi[i][1])
            # LIMIT(u / eta) = LIMIT(LIMIT(u, +-lim) / eta) for eta in (0, 1]: the quotient
            # then stays within lim / eta_min
            u_c = limit(-lim, u, lim)
            tau = divide(u_c, maximum(eta[i], sg.eta_comp_min), -5.0 * lim, 5.0 * lim)
            taus.append(limit(-lim, tau, lim))
            demand.append((u, tau))
        taus, lifts = _stall_guard(p, sg, lim, x_hat[3], v_d, taus, cmd_f)
        taus, share, whole = _smoothed(p, sg, T, lim, taus, demand, lifts)
        for i in (0, 1):
            taus[i].named(f"tau_{'LR'[i]}")
            step = rho[i] * p.const(T)
            if share is not None:
                step = select(whole, step, step * share)
            ints[i].next(limit(-sg.int_limit, ints[i] + step, sg.int_limit))
    return taus[0], taus[1]
