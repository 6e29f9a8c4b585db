"""The whole fault-tolerant controller (``ftc``) as a fixed-point program.

Mirrors ``firmware_model.reference.ftc.FTC.step`` block by block, in the same order (one
FUNCTION_BLOCK each in the generated ST):

``InputLatch`` -> ``FaultIsolation`` -> ``GainSchedule`` -> ``TurningMoment`` ->
``ObserverHierarchy`` -> ``EfficiencyObserver`` -> ``RefDifferentiator`` -> ``KinematicLaw``
-> ``ControlledStop`` -> ``SlidingModeLaw`` -> ``Arming``.

The estimator states (x_hat, d_hat, f_p, f_w), the last torque, eta_hat and the flags are
program-level states (the top-level FB holds them and passes them to the blocks), because
several blocks read them before the observer writes them, as in the reference.

Scans before the first valid pose do nothing (zero torque, no state changes); the first valid
pose starts the estimate there (``ObserverHierarchy.update``). The reference's restart on a
non-finite estimate has no counterpart: integers are never NaN, and every state is clamped to
its declared range (a saturation site; none fires in E1-E4).
"""

from __future__ import annotations

import dataclasses

from firmware_model.fixed.dsl import ProgramBuilder, as_bool_int, limit, minimum, select
from firmware_model.fixed.mathlib import hypot
from firmware_model.fixed.targets import S7_1200
from firmware_model.programs.efficiency import efficiency_block
from firmware_model.programs.fdi import fdi_block
from firmware_model.programs.observers import (
    RANGES,
    gain_schedule_block,
    observer_block,
    turning_moment_block,
)
from firmware_model.programs.process_image import declare_inputs, latch
from firmware_model.programs.tracking import kinematic_block, reference_block, sliding_mode_block
from firmware_model.reference.efficiency import EfficiencyGains
from firmware_model.reference.ftc import RATES
from firmware_model.reference.observers import ObserverGains

__all__ = ["build", "SPLIT_PRODUCTS"]

#: Products of two signals with the split multiply on the S7-1200. Off: measured on E2 seeds
#: 0-2 it moved the max error by -4, -0.5 and +12 mm against the plain products' +5, +3
#: and +19 mm, made the RMS no better, and costs 54 % more scan time (docs/firmware.md).
SPLIT_PRODUCTS = False
#: Products of a signal with a constant that would drop 8 or more bits of the signal are
#: split (docs/firmware.md: without it the efficiency observer's innovation below 3e-3 is
#: lost and eta_hat stalls in DINT).
SPLIT_CONST_PRODUCTS = True


# long function: the program's top level in scan order, one call per block, as the generated
# program reads; split, the schedule would be scattered over functions
def build(params, gains, target=S7_1200, gainset=None, rates=None):
    """The IR of ``ftc`` with ``gains`` (an ``FTCGains``) and the committed gain file.

    ``rates``: block -> (period, phase), the multi-rate schedule (default
    ``reference.ftc.RATES``, the float reference's; ``{}``: every block on every scan).
    Equations: MODEL.md §4-5, docs/ftc.md.
    """
    rates = dict(RATES) if rates is None else dict(rates)

    def rate(block):
        period, phase = rates.get(block, (1, 0))
        return {"period": int(period), "phase": int(phase)}

    if gainset is None:
        from firmware_model.gains import load_gains  # lazy: kept, its line is cited in the ST

        gainset = load_gains(params=params)
    og = dataclasses.replace(ObserverGains(), d_leak=gainset.disturbance_leak)
    k_eta = gainset.constants["K_eta"]
    eg = EfficiencyGains()
    k_lin = float(min(k_eta[0][0], k_eta[1][1]))
    veh = params.vehicle
    lim = veh.tau_max
    T = params.timing.controller_period
    k_enc = 2.0 * 3.141592653589793 / (params.sensors.encoder_ppr * T)

    p = ProgramBuilder("ftc", target, doc="global fixed-time fault-tolerant controller "
                       "(Yan et al., Actuators 2025) with the decisions of docs/ftc.md")
    p.prog.gains_hash = gainset.gains_hash
    p.split_products = SPLIT_PRODUCTS
    p.split_const_products = SPLIT_CONST_PRODUCTS
    io = declare_inputs(p)
    Rx, Rd, Rw, Rp = RANGES["x"], RANGES["d"], RANGES["f_w"], RANGES["f_p"]
    xs = [p.state(f"x_hat_{i}", -Rx[i], Rx[i], program_level=True, doc="state estimate")
          for i in range(6)]
    ds = [p.state(f"d_hat_{i}", -Rd[i], Rd[i], program_level=True,
                  doc="disturbance estimate (rows v_x, v_y, omega)") for i in range(3)]
    fps = [p.state(f"f_p_{i}", -Rp[i], Rp[i], program_level=True, doc="position fault")
           for i in range(3)]
    fws = [p.state(f"f_w_{j}", -Rw, Rw, program_level=True, doc="wheel-speed fault")
           for j in range(2)]
    u_prev = [p.state(f"u_prev_{j}", -lim, lim, program_level=True, doc="last torque")
              for j in range(2)]
    etas = [p.state(f"eta_hat_{j}", 0.0, 1.0, init=1.0, program_level=True,
                    doc="actuator efficiency estimate") for j in range(2)]
    started = p.state("started", boolean=True, program_level=True, doc="estimator running")
    armed = p.state("armed", boolean=True, program_level=True, doc="residual tests armed")
    faulty = [p.state(f"faulty_{i}", boolean=True, program_level=True,
                      doc="latched sensor fault flag") for i in range(5)]
    # the Arming block's low-passed |torque| and "tracking", read by the fault isolation and
    # the efficiency observer of the next scan (FTC._u_f, FTC._err)
    arm_u = [p.state(f"arm_torque_{side}", 0.0, lim, program_level=True,
                     doc="low-passed |torque|") for side in ("L", "R")]
    tracking = p.state("tracking", boolean=True, program_level=True,
                       doc="estimated position error below arm_error (last scan)")

    with p.block("InputLatch", doc="last valid sample of each channel (interface.InputLatch)",
                 source="firmware_model/interface.py", equations="MODEL.md §2 (outputs y)"):
        y = [latch(p, "y_x", io.x, io.valid[0], -1000.0, 1000.0),
             latch(p, "y_y", io.y, io.valid[1], -1000.0, 1000.0),
             latch(p, "y_theta", io.theta, io.valid[2], -3.1416, 3.1416)]
        for j, enc in enumerate((io.enc_l, io.enc_r)):
            w = (enc * p.const(k_enc)).clamp(-320.0, 320.0)
            y.append(latch(p, f"y_omega_{'lr'[j]}", w, io.valid[3 + j], -320.0, 320.0))
        pose_ok = io.valid[0] & io.valid[1] & io.valid[2]
    new = list(io.valid)
    init = ~started & pose_ok
    active = started | pose_ok
    u_eff = [etas[j] * u_prev[j] for j in (0, 1)]

    # Before the estimator runs, the residual and output-error computations still execute (a
    # dataflow program has no IF around a block); they are fed the estimate itself, so their
    # declared ranges cannot be exceeded by a vehicle that starts far from the origin (f_p is
    # zero until the estimator runs).
    y_run = [select(started, y[i], xs[i]) for i in range(3)] + \
        [select(started, y[3 + j], p.const(0.0)) for j in (0, 1)]
    valid, fp, flags, sc_x2, u_eff_f = fdi_block(p, params, gains, y_run, new, xs, fps, fws,
                                                 armed, started, faulty, arm_u, u_eff)
    turn = og.turn_rate > 0.0
    with p.enabled(started):
        sched = gain_schedule_block(p, gainset, xs[3], xs[5], og.gain_slices,
                                    **rate("GainSchedule"))
        d_in = list(ds)
        turn_io = None
        if turn:
            # the turning moment's slow block (FTC.step: before the observer's step); its
            # transfer applies on its slot only, its m and slope hold in between
            d_adj, turn_m, turn_slope, tm = turning_moment_block(
                p, params, og, xs[3], xs[5], ds[2], **rate("TurningMoment"))
            d_in[2] = select(p.ran(tm), d_adj, ds[2]) if tm.rated else d_adj
            turn_io = (turn_m, turn_slope)
        x_o, d_o, fw_o = observer_block(p, params, og, sched, y_run, valid, xs, d_in, fp, fws,
                                        u_eff, sin_cos_x2=sc_x2, turn=turn_io)
    zero = p.const(0.0)
    x_init = [y[0], y[1], y[2], zero, zero, zero]
    x_new = [select(started, x_o[i], select(init, x_init[i], xs[i])) for i in range(6)]
    # the lateral disturbance is held until the tests arm (ObserverHierarchy.step with
    # armed=False; ``armed`` is last scan's, as FTC.armed is when its observer runs)
    run_d = [started, started & armed if og.hold_lateral_until_armed else started, started]
    d_obs = [select(run_d[r], d_o[r], d_in[r]) for r in range(3)]
    fw_new = [select(started, fw_o[j], fws[j]) for j in (0, 1)]

    # the sides whose efficiency estimate is held (FTC._eta_hold): all while a low-passed
    # command is at its limit, the vehicle is not tracking or a side's applied torque is above
    # the trust torque (FTC._spinning), and a braking side
    ulim = p.const(0.98 * lim)
    trust = p.const(gains.wheel_trust_torque)
    hold_all = ((arm_u[0] >= ulim) | (arm_u[1] >= ulim) | ~tracking
                | (abs(u_eff_f[0]) > trust) | (abs(u_eff_f[1]) > trust))
    r, hB = veh.r, veh.half_B
    eta_hold = []
    for j, sign in ((0, -1.0), (1, 1.0)):
        w_hat = x_new[3] * p.const(1.0 / r) + x_new[5] * p.const(sign * hB / r)
        zero_t = p.const(0.0)
        brake = (((u_prev[j] < zero_t) & (w_hat > zero_t))
                 | ((u_prev[j] > zero_t) & (w_hat < zero_t)))
        eta_hold.append(hold_all | brake)
    # the mode from the latched flags (FTC.mode): degraded once a channel is isolated, the
    # controlled stop once the isolated ones leave the pose unobservable
    degraded = flags[0] | flags[1] | flags[2] | flags[3] | flags[4]
    stop = ((flags[0] | flags[1]) & flags[2]) | (flags[3] & flags[4])
    with p.enabled(active):
        eta_blk, transfer, eff = efficiency_block(p, params, eg, k_lin, u_prev, etas,
                                                  (d_obs[0], d_obs[2]), eta_hold,
                                                  **rate("EfficiencyObserver"))
        if eff.rated:
            # a rated efficiency observer's eta+ and transfer apply on the scans it runs;
            # between them eta holds and nothing more leaves d_hat (reference: FTC.step)
            ran_eff = p.ran(eff)
            eta_new = [select(ran_eff, eta_blk[j], etas[j]) for j in (0, 1)]
            transfer = [select(ran_eff, t, zero) for t in transfer]
        else:
            eta_new = eta_blk
        d_new = [(d_obs[0] - transfer[0]).clamp(-Rd[0], Rd[0]), d_obs[1],
                 (d_obs[2] - transfer[1]).clamp(-Rd[2], Rd[2])]
        th_r, v_r, w_r = reference_block(p, params, io.ref_x, io.ref_y,
                                         gains.omega_r_filter, **rate("RefDifferentiator"),
                                         heading_rate=rate("RefHeading"))
        # likewise the pose seen by the laws is the reference point until the first pose
        x_law = [select(active, x_new[0], io.ref_x), select(active, x_new[1], io.ref_y),
                 *x_new[2:]]
        v_k, w_k, dv_k, dw_k = kinematic_block(p, params, gains, x_law, io.ref_x, io.ref_y,
                                               th_r, v_r, w_r, **rate("KinematicLaw"),
                                               command_rate=rate("CommandDifferentiator"))
        with p.block("ControlledStop", doc="once the pose is unobservable, the desired speed "
                     "and yaw rate decay to zero (stop_time)",
                     source="firmware_model/reference/ftc.py (FTC._stop)",
                     equations="docs/ftc.md §4 (unobservable pose)"):
            k_s = T / (gains.stop_time + T)
            cmd = [p.state(f"stop_cmd_{n}", -b, b, doc="last desired " + n)
                   for n, b in (("v", gains.v_max), ("omega", gains.omega_max))]
            dec = [c * p.const(k_s) for c in cmd]
            v_d = select(stop, cmd[0] - dec[0], v_k)
            w_d = select(stop, cmd[1] - dec[1], w_k)
            dv = select(stop, -(dec[0] * p.const(1.0 / T)), dv_k)
            dw = select(stop, -(dec[1] * p.const(1.0 / T)), dw_k)
            cmd[0].next(v_d)
            cmd[1].next(w_d)
        # the observer's turning moment fed forward into the law's omega-row disturbance
        # (FTCGains.turn_feedforward; FTC.step's d_law)
        d_law_w = d_new[2] + turn_m if turn and gains.turn_feedforward else d_new[2]
        # the stall guard reads the Arming block's low-passed |torque| of the last scan (the
        # float law's tau_f, which FTC._u_f reads: FTCGains.sliding)
        tau_l, tau_r = sliding_mode_block(p, params, gains, x_new, (d_new[0], d_law_w),
                                          eta_new, v_d, w_d, dv, dw, cmd_f=arm_u)
        with p.block("Arming", doc="the residual tests are armed once the vehicle has "
                     "tracked calmly for arm_time", source="firmware_model/reference/ftc.py",
                     equations="docs/ftc.md (arming)"):
            n_arm = round(gains.arm_time / T)
            calm_n = p.state("calm_scans", 0.0, float(n_arm), frac=0, doc="calm scans")
            dist = hypot((x_law[0] - io.ref_x).clamp(-20.0, 20.0),
                         (x_law[1] - io.ref_y).clamp(-20.0, 20.0))
            a_f = T / (gains.arm_torque_filter + T)
            u_f = []
            for st, tau in zip(arm_u, (tau_l, tau_r)):
                nxt_f = limit(0.0, st + (abs(tau) - st) * p.const(a_f), lim)
                st.next(nxt_f)
                u_f.append(nxt_f)
            near = dist < p.const(gains.arm_error)
            tracking.next(near)
            calm = near & (u_f[0] < ulim) & (u_f[1] < ulim)
            nxt = select(calm, minimum(calm_n + p.const(1.0, frac=0), float(n_arm)),
                         p.const(0.0, frac=0))
            calm_n.next(nxt)
            armed_new = armed | (nxt >= p.const(float(n_arm), frac=0))

    # program-level commits
    for i in range(6):
        xs[i].next(x_new[i])
    for r in range(3):
        ds[r].next(select(active, d_new[r], ds[r]))
        fps[r].next(select(started, fp[r], fps[r]))
    for j in (0, 1):
        fws[j].next(fw_new[j])
        etas[j].next(select(active, eta_new[j], etas[j]))
    taus = [select(active, t, zero) for t in (tau_l, tau_r)]
    for j in (0, 1):
        u_prev[j].next(select(active, taus[j], u_prev[j]))
    started.next(started | pose_ok)
    armed.next(select(active, armed_new, armed))
    for i in range(5):
        faulty[i].next(select(started, flags[i], faulty[i]))

    p.output("TAU_L", taus[0].clamp(-lim, lim, frac=16), doc="left motor torque [N m]")
    p.output("TAU_R", taus[1].clamp(-lim, lim, frac=16), doc="right motor torque [N m]")
    status = as_bool_int(started | pose_ok)
    bits = [armed, *faulty, degraded & ~stop, stop]
    for k, b in enumerate(bits):
        status = status + as_bool_int(b) * p.const(float(2 ** (k + 1)), frac=0)
    p.output("STATUS", status, doc="bit 0 running, 1 armed, 2-6 fault flags X Y THETA L R, "
             "7 degraded (a channel isolated), 8 controlled stop (pose unobservable)")
    names = ["X", "Y", "THETA", "VX", "VY", "OMEGA"]
    for i in range(6):
        p.output(f"DIAG_X_HAT_{i}", x_new[i], doc=f"estimate of {names[i]}")
    for j in (0, 1):
        p.output(f"DIAG_ETA_HAT_{j}", select(active, eta_new[j], etas[j]),
                 doc="efficiency estimate")
    for r in range(3):
        p.output(f"DIAG_D_HAT_{r}", select(active, d_new[r], ds[r]), doc="disturbance")
    p.output("DIAG_MODE", as_bool_int(degraded) + as_bool_int(stop),
             doc="0 normal, 1 degraded, 2 controlled stop (FTC.mode)")
    p.output("DIAG_V_D", v_d, doc="desired speed [m/s]")
    p.output("DIAG_OMEGA_D", w_d, doc="desired yaw rate [rad/s]")
    return p.finish()
