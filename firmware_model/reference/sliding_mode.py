"""Adaptive fixed-time sliding-mode inner law on the actuated pair (v_x, omega).

MODEL.md §5 (paper eqs. 58-64), with the nonholonomy decision: B(rho) has non-zero rows only
for v_x' and omega', so the law acts on those two rows, where B is the square matrix

    B_a = [[k_F / M,  k_F / M],        (v_x' per tau_L, tau_R)
           [-k_Y / I, k_Y / I]]        (omega' per tau_L, tau_R)

and B_a^+ = B_a^-1 (the left pseudo-inverse of B restricted to the actuated rows). With the
tracking error e_c = x - x_d on the actuated pair (x_d = (v_d, omega_d) from the kinematic
outer law):

    s_c   = e_c + beta_c * integral(|e_c|^p sgn(e_c) + |e_c|^q sgn(e_c)) dt
    u_n   = B_a^-1 [ -f_a(x) + x_d' - beta_c (|e_c|^p sgn(e_c) + |e_c|^q sgn(e_c)) ]
    u_d   = -B_a^-1 d_a
    u_smc = B_a^-1 [ -k_c1 ||s||^(p-1) s - k_c2 ||s||^(q-1) s - k_c3 sat(s / eps_s) ]
    u     = diag(eta_hat)^-1 (u_n + u_d + u_smc)        clipped to +-tau_max

Decision: the drift f_a is the nonlinear nominal model of the actuated rows (rolling
resistance, turning resistance, v_y omega) rather than A(rho) x of the parameter-dependent
linearisation: for the Coulomb-like friction the linearisation's A x is far from f(x)
(near 590 N against ~0 at 1 m/s), and d_hat then only has to absorb the true unknowns.
The switching term goes into B_a^-1 as an acceleration, so the gains keep the paper's units
(1/s^(1-p) etc.). Decision (discrete time, MODEL.md §7): every signed power with p < 1 gets the
boundary layer of the switching term, ||s||^(p-1) -> max(||s||, eps_s)^(p-1) (``layered_power``),
so the law's gain at the origin is finite (k_c1 eps_s^(p-1) + k_c2 eps_s^(q-1) + k_c3 / eps_s)
instead of the infinite slope of |s|^(1/2), which at a 10 ms scan with 15 mm/s encoder steps
chattered by about 8 N m per sample. Decision: p_c = 0.5, q_c = 1.5 (not given in the
paper); k_c3 and eps_s are free gains that go through the tuning procedure.

Decision (smooth torque, docs/ftc.md §5): the torque command passes a first-order low-pass
with time constant ``torque_filter`` and a rate limit of ``torque_step`` per period, in that
order, after the clip to +-tau_max; the filter's state is the last command. While the rate
limit or the clip to +-tau_max acts on either side, the integral holds (anti-windup: the
command is not what the law asked for), and the hold is graded: the integral takes the share
1 - min(1, excess / hold_band) of its increment, where excess is how far the demand lies
beyond the clip or the rate limit, in N m (``share``; ``limited`` is share < 1). The clip's
part is the restart decision of docs/ftc.md §5: with the rate limit's part alone, the
integral ran into its clamp +-int_limit (beta_c int_limit = 1.6 m/s on s) while the demand
sat beyond +-tau_max in a large transient, and the filtered loop did not come back from that
(a +-40 N m limit cycle after a restart). The grading is the decision of docs/codegen.md
(the REAL profile's test-bench tolerance): an all-or-nothing hold at the clip makes the
threshold an equilibrium when the demand sits at the clip (E3's weak motor), and there a
rounding of the comparison's operands switched the whole increment T rho; graded, the
increment is a continuous function of the demand and a rounding moves it by as little.
Decision (the stall guard, docs/ftc.md §5, "The stall guard"; issue 19's truth E4): while
the vehicle is slower than ``stall_ratio`` times the desired speed (v_d > 0) and one side's
|command|, low-passed with ``stall_filter``, is at ``stall_level`` x tau_max or above (the motor
has been at its limit for about a second, not for one noisy scan), the other side's demand may
not brake beyond -``stall_brake``. On a
tight turn with a weak outer motor the law otherwise brakes the inner track to make the yaw
rate, the forward force falls below the rolling resistance, the radius shrinks as the vehicle
slows, the turning resistance grows with it, and the vehicle stalls in the turn (truth E4:
0.19 m/s, docs/experiments.md §9.1). The guard acts on the demand, before the filter and the
rate limit, and how far it lifts the demand counts as excess in the graded hold.
Both are off (0) by default here; ``FTCGains`` turns them on; with
both off the law has only the clamp (the EKF peer's law as it was tuned). Inside the
boundary layer the law is a PI controller on e with the proportional gain
Kp = beta_c (eps^-1/2 + eps^1/2) + k_c1 eps^-1/2 + k_c2 eps^1/2 + k_c3 / eps, so the torque's
scan-to-scan noise is about Kp times that of the velocity estimate: the filter lowers the
high-frequency gain, and the layer eps_s has to be wide enough that Kp leaves the filtered
loop its phase margin (``inner_loop_gains``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from firmware_model.params import Vehicle
from firmware_model.reference.common import clip, sat

__all__ = ["SlidingModeGains", "SlidingModeLaw", "dual_power", "actuated_input_matrix",
           "inner_loop_gains"]


def dual_power(e: float, p: float) -> float:
    """The signed power |e|^p sgn(e) (MODEL.md §4: the bracket notation)."""
    return math.copysign(abs(e) ** p, e) if e != 0.0 else 0.0


def layered_power(e: float, p: float, eps: float) -> float:
    """|e|^p sgn(e) for |e| >= eps, and the line through the origin e eps^(p-1) inside.

    For p < 1 the signed power has an infinite slope at zero: sampled at the controller period
    with a quantised velocity it acts as a switching term and chatters at every sample
    (MODEL.md §7). Inside the boundary layer it is replaced by its secant, a finite gain
    eps^(p-1); outside it is exact. For p > 1 the same form is used for symmetry (it only
    changes values below eps^p).
    """
    a = abs(e)
    return e * (a if a > eps else eps) ** (p - 1.0)


def actuated_input_matrix(veh: Vehicle) -> tuple[tuple[float, float], tuple[float, float]]:
    """B_a: the v_x' and omega' rows of B(rho) (MODEL.md §3), per (tau_L, tau_R)."""
    kF, kY = veh.force_per_torque, veh.yaw_per_torque
    return ((kF / veh.M, kF / veh.M), (-kY / veh.I, kY / veh.I))


def inner_loop_gains(beta_c: float, k_c1: float, k_c2: float, k_c3: float,
                     eps: float) -> tuple[float, float]:
    """(Kp, Ki) of the law inside its boundary layer, per axis, in acceleration per velocity
    error (p = 1/2, q = 3/2): what the velocity estimate's noise is multiplied by."""
    r = eps ** -0.5 + eps ** 0.5          # layered powers: rho = r e
    ks = k_c1 * eps ** -0.5 + k_c2 * eps ** 0.5 + k_c3 / eps
    return beta_c * r + ks, ks * beta_c * r


@dataclass(frozen=True)
class SlidingModeGains:
    beta_c: float = 3.2    # paper
    k_c1: float = 7.5      # paper
    k_c2: float = 9.8      # paper
    k_c3: float = 0.5      # free: boundary-layer switching gain [m/s^2]
    eps_s: float = 0.05    # free: boundary-layer width [m/s]
    p_c: float = 0.5       # Decision
    q_c: float = 1.5       # Decision
    #: Clamp on each integral state (anti-windup) [m/s].
    int_limit: float = 0.5
    #: Time constant [s] of the first-order low-pass on the torque command (0: none).
    torque_filter: float = 0.0
    #: Largest change of a torque command per period [N m] (0: no rate limit).
    torque_step: float = 0.0
    #: The efficiency compensation divides by max(eta_hat, eta_comp_min) (decision,
    #: docs/ftc.md §5): the loop gain is eta / eta_hat, and an eta_hat that collapses to
    #: eta_min = 0.2 (the truth plant's turning resistance read as a motor loss) multiplied
    #: it by 5, beyond the filtered loop's gain margin (3.5).
    eta_comp_min: float = 0.5
    #: The graded hold's band [N m] (anti-windup, docs/ftc.md §5): the integral takes the
    #: share 1 - min(1, excess / hold_band) of its increment, where excess is how far the
    #: demand lies beyond the clip or the rate limit (0 inside both).
    hold_band: float = 1.0
    #: The stall guard (module docstring): below stall_ratio x v_d, with one side's |command|,
    #: low-passed with stall_filter [s] (``tau_f``), at stall_level x tau_max or above, the
    #: other side's demand is at least -stall_brake [N m] (0: no guard). ``FTCGains`` sets
    #: stall_filter to its arm_torque_filter: the FTC's arming reads the same ``tau_f``.
    stall_ratio: float = 0.8
    stall_brake: float = 0.0
    stall_filter: float = 0.2
    stall_level: float = 0.98


class SlidingModeLaw:
    """Discrete-time implementation at the controller period (explicit Euler integral)."""

    def __init__(self, veh: Vehicle, gains: SlidingModeGains, period: float):
        self.veh = veh
        self.g = gains
        self.T = period
        (a, b), (c, d) = actuated_input_matrix(veh)
        det = a * d - b * c
        self.Binv = ((d / det, -b / det), (-c / det, a / det))
        self.reset()

    def reset(self) -> None:
        self.integral = [0.0, 0.0]
        self.tau = [0.0, 0.0]  # the last command: the torque filter's state
        self.share = 1.0       # the share of the integral's increment taken last period
        #: |commands|, low-passed with stall_filter: what the stall guard reads, and the FTC's
        #: arming (``FTC._u_f``)
        self.tau_f = [0.0, 0.0]

    @property
    def limited(self) -> bool:
        """Did the rate limit or the clip act in the last period (the graded hold took less
        than the whole increment)?"""
        return self.share < 1.0

    def step(self, x_a, xd_a, xd_dot_a, f_a, d_a, eta_hat) -> tuple[float, float]:
        """One period. All arguments are pairs over (v_x, omega):

        ``x_a`` estimated state, ``xd_a`` desired state, ``xd_dot_a`` its derivative,
        ``f_a`` nominal drift, ``d_a`` disturbance estimate, ``eta_hat`` efficiency estimate.
        Returns the torques (tau_L, tau_R).
        """
        g = self.g
        eps = g.eps_s
        e = (x_a[0] - xd_a[0], x_a[1] - xd_a[1])
        rho = [layered_power(e[i], g.p_c, eps) + layered_power(e[i], g.q_c, eps) for i in (0, 1)]
        s = (e[0] + g.beta_c * self.integral[0], e[1] + g.beta_c * self.integral[1])
        ns = max(math.hypot(s[0], s[1]), eps)
        f1 = g.k_c1 * ns ** (g.p_c - 1.0)
        f2 = g.k_c2 * ns ** (g.q_c - 1.0)
        w = [0.0, 0.0]
        for i in (0, 1):
            w[i] = (-f_a[i] + xd_dot_a[i] - g.beta_c * rho[i] - d_a[i]
                    - f1 * s[i] - f2 * s[i] - g.k_c3 * sat(s[i] / g.eps_s))
        Bi = self.Binv
        u = (Bi[0][0] * w[0] + Bi[0][1] * w[1], Bi[1][0] * w[0] + Bi[1][1] * w[1])
        lim = self.veh.tau_max
        em = g.eta_comp_min
        q = (u[0] / max(eta_hat[0], em), u[1] / max(eta_hat[1], em))
        tau = [clip(q[0], -lim, lim), clip(q[1], -lim, lim)]
        lift = [0.0, 0.0]  # how far the stall guard lifts each side's demand
        if g.stall_brake > 0.0 and xd_a[0] > 0.0 and x_a[0] < g.stall_ratio * xd_a[0]:
            for i in (0, 1):
                if self.tau_f[1 - i] >= g.stall_level * lim and tau[i] < -g.stall_brake:
                    lift[i] = -g.stall_brake - tau[i]
                    tau[i] = -g.stall_brake
        share = 1.0
        if g.torque_filter > 0.0 or g.torque_step > 0.0:
            a = self.T / (g.torque_filter + self.T)
            r = g.torque_step if g.torque_step > 0.0 else 2.0 * lim
            excess = 0.0
            for i in (0, 1):
                # how far the law's demand lies beyond what is applied: beyond +-tau_max
                # (|u| - lim and |LIMIT(u) / eta| - lim, as the program computes it: it
                # clips u before the division) or beyond the rate limit (|inc| - r)
                q_c = clip(u[i], -lim, lim) / max(eta_hat[i], em)
                inc = a * (tau[i] - self.tau[i])
                excess = max(excess, abs(u[i]) - lim, abs(q_c) - lim, abs(inc) - r, lift[i])
                tau[i] = clip(self.tau[i] + clip(inc, -r, r), -lim, lim)
            share = 1.0 - clip(excess / g.hold_band, 0.0, 1.0)
        self.tau = tau
        a_s = self.T / (g.stall_filter + self.T)
        self.tau_f = [self.tau_f[i] + a_s * (abs(tau[i]) - self.tau_f[i]) for i in (0, 1)]
        self.share = share
        for i in (0, 1):
            self.integral[i] = clip(self.integral[i] + self.T * rho[i] * share, -g.int_limit,
                                    g.int_limit)
        return (tau[0], tau[1])
