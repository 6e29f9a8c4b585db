"""The actuator efficiency observer in the DSL.

Mirrors ``firmware_model.reference.efficiency.EfficiencyObserver`` with the residual of
``residual_from_observer`` (MODEL.md §5, paper eq. 49, in the correction form of that module):
B_u = B_a diag(u), eta_meas = eta + (B_u^T B_u + eps_u I)^-1 B_u^T (r_a - B_u eta), a
low-passed innovation per side, the linear plus dual-power update bounded by |delta| / T,
projected onto [eta_min, 1] and held while |u_i| < u_hold; ``transfer`` is the acceleration the
new eta explains (removed from d_hat by the caller).

Fixed point: det = a11 a22 - a12^2 >= eps_u^2 holds exactly; interval arithmetic cannot see
it, so the divisor is MAX(det, eps_u^2), which never changes the value.
"""

from __future__ import annotations

from firmware_model.fixed.dsl import ProgramBuilder, divide, limit, maximum, minimum, select
from firmware_model.fixed.mathlib import signed_power_half, signed_power_three_halves
from firmware_model.reference.sliding_mode import actuated_input_matrix

__all__ = ["efficiency_block"]

C_RANGE = 50.0


def efficiency_block(p: ProgramBuilder, params, eg, k_lin: float, u, eta, d_a, hold=None,
                     period: int = 1, phase: int = 0):
    """Returns (eta+, transfer, block) with transfer = (v_x row, omega row). ``hold``: per
    side, a BOOL that holds the estimate this scan besides |u_i| < u_hold (``FTC._eta_hold``).

    ``period``, ``phase``: the block's slot in a multi-rate schedule (``ir`` module
    docstring, "Rates"); it then steps with h = period * T (``EfficiencyObserver(period=h)``),
    and the caller applies eta+ and transfer on the scans the block runs only
    (``ProgramBuilder.ran``).
    Equations: MODEL.md §5 (efficiency observer), docs/ftc.md §3.
    """
    veh = params.vehicle
    T = params.timing.controller_period * period
    (b11, b12), (b21, b22) = actuated_input_matrix(veh)
    with p.block("EfficiencyObserver", doc="actuator efficiency eta per motor from the "
                 "observer's actuated-row residual",
                 source="firmware_model/reference/efficiency.py",
                 equations="MODEL.md §5 (paper eq. 49, correction form)",
                 period=period, phase=phase) as blk:
        m11, m12 = u[0] * p.const(b11), u[1] * p.const(b12)
        m21, m22 = u[0] * p.const(b21), u[1] * p.const(b22)
        eL, eR = eta
        # r_a = B_u eta + d_a (residual_from_observer), so res = r_a - B_u eta is d_a: in
        # integers exactly too (the same products are added and subtracted)
        res0, res1 = d_a
        a11 = m11 * m11 + m21 * m21 + p.const(eg.eps_u)
        a12 = m11 * m12 + m21 * m22
        a22 = m12 * m12 + m22 * m22 + p.const(eg.eps_u)
        bt0 = m11 * res0 + m21 * res1
        bt1 = m12 * res0 + m22 * res1
        det = maximum(a11 * a22 - a12 * a12, eg.eps_u * eg.eps_u)
        c0 = divide(a22 * bt0 - a12 * bt1, det, -C_RANGE, C_RANGE).named("corr_L")
        c1 = divide(a11 * bt1 - a12 * bt0, det, -C_RANGE, C_RANGE).named("corr_R")
        a = T / (eg.t_filter + T)
        sc = eg.delta_scale
        new_eta = []
        for i, c in enumerate((c0, c1)):
            delta = p.state(f"eff_delta_{i}", -C_RANGE, C_RANGE, doc="low-passed innovation")
            hold_i = abs(u[i]) < p.const(eg.u_hold)
            if hold is not None:
                hold_i = hold_i | hold[i]
            dn = (delta + (c - delta) * p.const(a)).clamp(-C_RANGE, C_RANGE)
            z = dn * p.const(1.0 / sc)
            rate = dn * p.const(k_lin) + (signed_power_half(z) * p.const(eg.mu1)
                                          + signed_power_three_halves(z) * p.const(eg.mu2)
                                          ) * p.const(sc)
            bound = abs(dn) * p.const(1.0 / T)
            rate = maximum(-bound, minimum(bound, rate))
            e_new = limit(eg.eta_min, eta[i] + rate * p.const(T), 1.0)
            delta.next(select(hold_i, delta, dn))
            new_eta.append(select(hold_i, eta[i], e_new))
        dL, dR = new_eta[0] - eL, new_eta[1] - eR
        transfer = (m11 * dL + m12 * dR, m21 * dL + m22 * dR)
    return new_eta, transfer, blk
