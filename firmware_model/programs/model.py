"""The controller's nominal model f(x, u) in the DSL (``firmware_model.lpv.nominal_rhs``,
MODEL.md §2-3): friction regularised with eps, side-slip force and torque, no track slip.

Fixed point: the friction terms g v = F0 v / (|v| + eps) are formed as F0 times the ratio
v / (|v| + eps) in [-1, 1] (exact rewriting), so no 1 / eps = 100 range reaches the products;
the side-slip ratio v_y / v_x is taken for |v_x| >= eps only (as the reference does), declared
in +-10 (a saturation site; the observer's v_y estimate during the E4 start-up transient
reaches ratios near 2, so +-2 was too narrow).
"""

from __future__ import annotations

from firmware_model.fixed.dsl import ProgramBuilder, Sig, bound, divide, maximum, select, sqrt

__all__ = ["nominal_rhs", "nominal_rhs_actuated", "friction", "implicit_reductions"]

RATIO_MAX = 10.0


def friction(p: ProgramBuilder, veh, vx: Sig, vy: Sig, w: Sig):
    """(gL vL + gR vR, gR vR - gL vL, (gL + gR) vy) with g = F0 / (|v| + eps).

    Equations: MODEL.md §2 (friction).
    """
    hB, eps, F0 = veh.half_B, veh.eps_friction, veh.rolling_force
    vL = vx - w * p.const(hB)
    vR = vx + w * p.const(hB)
    dL = abs(vL) + p.const(eps)
    dR = abs(vR) + p.const(eps)
    rL = bound(divide(vL, dL, -1.01, 1.01), -1.0, 1.0)
    rR = bound(divide(vR, dR, -1.01, 1.01), -1.0, 1.0)
    iL = divide(p.const(1.0), dL, 0.0, 1.01 / eps)
    iR = divide(p.const(1.0), dR, 0.0, 1.01 / eps)
    sum_gv = (rL + rR) * p.const(F0)
    diff_gv = (rR - rL) * p.const(F0)
    g_vy = (iL + iR) * vy * p.const(F0)
    return sum_gv, diff_gv, g_vy


def implicit_reductions(p: ProgramBuilder, veh, vx: Sig, w: Sig, h: float,
                        omega_extra: Sig | None = None):
    """g = h D / (1 + h D) = 1 - 1 / (1 + h D) for the v_x, v_y, omega rows, with
    D = ``lpv.friction_stiffness`` (the observer's linearly implicit friction step: the
    increment becomes inc - g inc). 1 / d_S is the same node as in ``friction`` (shared when
    the program is built); the divisors are >= 1, the quotients in [0, 1).

    Why g and not the factor 1 / (1 + h D): a product of two signals keeps about 15 bits of
    each, so inc x factor truncated the velocity increment to 15 bits of its range every scan
    (measured: eta_hat 0.95 / 0.64 on E3 against 1.0 / 0.6). g is about 3e-4 while the
    vehicle moves, so the same truncation in g x inc is 3e-4 of that.
    ``omega_extra``: h times a further stiffness of the omega row (the turning moment's
    slope h c_hat ds/domega / I, ``observers.turning_moment_block``), added to its h D.
    Equations: MODEL.md §7, docs/ftc.md §2.
    """
    hB, eps, F0 = veh.half_B, veh.eps_friction, veh.rolling_force
    dL = abs(vx - w * p.const(hB)) + p.const(eps)
    dR = abs(vx + w * p.const(hB)) + p.const(eps)
    iL = divide(p.const(1.0), dL, 0.0, 1.01 / eps)
    iR = divide(p.const(1.0), dR, 0.0, 1.01 / eps)
    # h F0 eps / d^2 = (h F0 eps) i^2, formed as i (i eps) so that no 1/eps^2 range appears
    ieL = iL * p.const(eps)
    ieR = iR * p.const(eps)
    slope_h = (iL * ieL + iR * ieR) * p.const(h * F0)          # h (phi'_L + phi'_R)
    one = p.const(1.0)
    k = [slope_h * p.const(1.0 / veh.M),
         (iL + iR) * p.const(h * F0 / veh.M),
         slope_h * p.const(hB * hB / veh.I)]
    if omega_extra is not None:
        k[2] = k[2] + omega_extra
    return [divide(ki, one + ki, 0.0, 1.0) for ki in k]


def _side_slip(p: ProgramBuilder, veh, vx: Sig, vy: Sig, w: Sig):
    """(F_l, tau_s) of ``lpv.nominal_rhs``, zero for |v_x| < eps.

    Equations: MODEL.md §2 (side slip).
    """
    eps = veh.eps_friction
    moving = abs(vx) >= p.const(eps)
    avx = maximum(abs(vx), eps)
    ratio = divide(vy, avx, -RATIO_MAX, RATIO_MAX)
    ratio = select(vx < p.const(0.0), -ratio, ratio)          # v_y / v_x
    v = sqrt(vx * vx + vy * vy)
    F_l = abs(w) * v * ratio * p.const(veh.M)
    D = w * v * ratio * p.const(veh.L / (2.0 * veh.gamma_t * veh.g))
    tau_s = F_l * D
    zero = p.const(0.0)
    return select(moving, F_l, zero), select(moving, tau_s, zero)


def nominal_rhs(p: ProgramBuilder, veh, x, u, c: Sig, s: Sig):
    """The six rows of f(x, u) with (c, s) = (cos, sin) of x[2] given (computed once per
    sub-step by the caller).
    Equations: MODEL.md §3 (LPV model f(x, u)).
    """
    _, _, _, vx, vy, w = x
    tL, tR = u
    sum_gv, diff_gv, g_vy = friction(p, veh, vx, vy, w)
    F_l, tau_s = _side_slip(p, veh, vx, vy, w)
    F_dx = (tL + tR) * p.const(veh.force_per_torque)
    tau_d = (tR - tL) * p.const(veh.yaw_per_torque)
    return (
        vx * c - vy * s,
        vx * s + vy * c,
        w,
        (F_dx - sum_gv) * p.const(1.0 / veh.M) + vy * w,
        (F_l - g_vy) * p.const(1.0 / veh.M) - vx * w,
        (tau_d - diff_gv * p.const(veh.half_B) - tau_s) * p.const(1.0 / veh.I),
    )


def nominal_rhs_actuated(p: ProgramBuilder, veh, x) -> tuple[Sig, Sig]:
    """Rows v_x' and omega' of f(x, 0) (the sliding-mode law's drift f_a).

    Equations: MODEL.md §3.
    """
    _, _, _, vx, vy, w = x
    sum_gv, diff_gv, _ = friction(p, veh, vx, vy, w)
    _, tau_s = _side_slip(p, veh, vx, vy, w)
    return (vy * w - sum_gv * p.const(1.0 / veh.M),
            (-(diff_gv * p.const(veh.half_B)) - tau_s) * p.const(1.0 / veh.I))
