"""The four cooperating unknown-input observers of MODEL.md §4, as one discrete-time update.

The paper writes four observers (state x, disturbance d, position-sensor fault f_p,
wheel-speed-sensor fault f_w) that share the output error y - C x_hat - F f_hat. Read as one
system, they are the row blocks of an observer for the augmented state
z = [x; d; f_p; f_w] (MODEL.md §3), and that is how they are implemented: one output error,
one gain table from the LMI synthesis (``firmware_model.synthesis``), partitioned by rows

    x_hat'  = f(x_hat, eta_hat u) + d_hat + L_x (y - C x_hat - F f_hat) + v_x     (state)
    d_hat'  =                 - leak d_hat + L_d (y - C x_hat - F f_hat) + v_d     (disturbance)
    f_w'    =                              L_w (y - C x_hat - F f_hat) + v_w     (wheel-speed fault)
    f_p     : jump isolation (below)                                           (position fault)

Coordinates. The output error of the position channels is rotated into the body frame,
e_XY^b = R(theta_hat)^T e_XY, and the X, Y rows of the correction are rotated back, so the gain
tables do not depend on theta (docs/synthesis.md: the LMI is solved in the body frame).

Where the observers deviate from the printed equations, and why (docs/model.md):

* the disturbance d acts on the dynamic rows (v_x', v_y', omega') only: the kinematic rows are
  exact, and a disturbance there could not be told from a position-sensor fault;
* the wheel-speed "fault" f_w also absorbs the track slip (y_w = C_w x + Omega Theta): at constant
  wheel speed the two cannot be told apart (MODEL.md §7). A wheel channel is declared faulty only
  when its residual jumps (``fdi``) or f_w leaves the plausible slip envelope;
* the position fault f_p is not a continuous observer state: a constant GNSS bias is not
  observable with this sensor set (MODEL.md §3). f_p absorbs residual *jumps*: when the residual
  test of a pose channel fires, f_p takes the mean residual of the confirming samples, and the
  corrected measurement y_p - f_p is used from then on ("the reconstructed value replaces the
  faulty measurement", paper §3.1);
* the sliding terms v = mu1 [s]^(1/2) + mu2 [s]^(3/2) act on an integral sliding variable of the
  *measurable* output error (MODEL.md §4 decision), normalised by the design noise and with a
  dead zone of ``dead_zone`` noise sigmas, so they add the fast nonlinear convergence for large
  errors (start-up, fault transients) without injecting the sensor noise at small errors; they
  enter through the same gain L as the linear term and are bounded by ``bound`` x |e| (explicit
  Euler on the 3/2 power diverges for large errors, MODEL.md §7: unbounded, one 5-sigma noise
  sample on a wheel channel blew the estimate up within 5 periods).

Discrete time: one step per period (``substeps`` = 1), explicit Euler except on the friction
parts of the velocity rows' diagonal, which are taken linearly implicitly: the v_x, v_y, omega
increments are divided by 1 + h D (``lpv.friction_stiffness``). The friction regularisation
makes the observer stiff near standstill (294 1/s): the explicit map I + h (A - L C) then has
spectral radius 2.35 at h = 10 ms with both tracks at rest, and the semi-implicit map stays
inside the unit circle at every grid node, at 300 random interior points and at 24 near-rest
points (``tests/test_observers_discrete.py``). Until this decision the observer took five
explicit sub-steps of 2 ms, which cost half of the S7-1200 scan (docs/firmware.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from firmware_model.interface import wrap_angle
from firmware_model.lpv import friction_stiffness, nominal_rhs
from firmware_model.params import Params
from firmware_model.reference.sliding_mode import dual_power

__all__ = ["ObserverGains", "ObserverHierarchy", "D_ROWS", "turning_shape"]

#: State rows on which the disturbance estimate acts (v_x', v_y', omega').
D_ROWS = (3, 4, 5)


def turning_shape(veh, g, vx: float, w: float) -> tuple[float, float]:
    """The turning-resistance moment's shape s(v_x, omega) and its slope ds/domega.

    Wong (*Theory of Ground Vehicles*, steering of tracked vehicles) gives the turning moment
    mu_t(R) W L/4 with Kitano and Kuma's fit mu_t = mu_max / (0.925 + 0.15 R/B); with
    R = |v| / |omega| that is M = c s, c = mu_max W L/4 and
    s = B omega / (0.925 B |omega| + 0.15 |v_x| + B w_eps) (w_eps regularises the sign at
    standstill). "tanh": s = tanh(omega / w_eps), a plain smooth sign. The moment is not in
    the paper's model (MODEL.md §2-3, whose only yaw moment besides the friction is the
    side-slip torque tau_s); it is the observer's structured part of the omega row's
    disturbance (MODEL.md §4; docs/model.md §10, the truth plant's turning resistance;
    docs/synthesis.md §4, "a structured turning moment", tried and off by default)."""
    if g.turn_shape == "tanh":
        t = math.tanh(w / g.turn_w_eps)
        return t, (1.0 - t * t) / g.turn_w_eps
    B = veh.B
    a = g.turn_k_radius * abs(vx) + B * g.turn_w_eps
    den = 0.925 * B * abs(w) + a
    s = B * w / den
    ds = B * a / (den * den)
    return s, ds


@dataclass(frozen=True)
class ObserverGains:
    #: Paper's sliding gains of the state observer (used for all output channels).
    mu1: float = 3.5
    mu2: float = 5.5
    gamma: float = 2.3
    #: Design noise sigma per output channel (X, Y, theta, Omega_L, Omega_R): the normalisation
    #: of the sliding variable (the paper's "5 %" level on the circle).
    sigma_design: tuple[float, float, float, float, float] = (0.5, 0.5, 0.157, 1.0, 1.0)
    #: Dead zone of the sliding term, in design sigmas.
    dead_zone: float = 3.0
    #: Clamp on the sliding integral (anti-windup), in design sigmas x s.
    int_limit: float = 5.0
    #: Bound of the sliding term relative to the output error it acts on.
    bound: float = 1.0
    #: Euler steps per period (the measurement held); 1 with the implicit friction step.
    substeps: int = 1
    #: Divide the velocity rows' increments by 1 + h D (``lpv.friction_stiffness``).
    implicit_friction: bool = True
    #: Leak [1/s] of d_hat on the v_x, v_y, omega rows: d' = L_d (e + v) - leak d. The FTC
    #: sets it from the gain file (``GainSet.disturbance_leak``), which the H2 tables were
    #: designed with (docs/synthesis.md §4).
    d_leak: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: Hold the lateral disturbance d_y (the v_y row) until the residual tests arm (the
    #: vehicle tracks, ``FTC.armed``): with no leak, d_y would otherwise keep what the
    #: start-up transient put there (docs/synthesis.md §4, "lateral disturbance").
    hold_lateral_until_armed: bool = True
    #: The gain file's tables are re-interpolated in this many slices, one per scan
    #: (``firmware_model.gain_schedule``; 1: all of them every scan). The PLC program uses
    #: the same schedule: it saves 15 % of the S7-1200 scan (docs/firmware.md, "Budget").
    gain_slices: int = 5
    #: Start-up of the pose estimate (docs/ftc.md §2, "Start-up"): for the first
    #: ``startup_samples`` new GNSS position samples the pose rows (X, Y, theta) take,
    #: besides the H2 correction, the running mean's gain 1 / n of the n-th sample, so the
    #: estimate starts as the model-propagated mean of the samples instead of the first
    #: sample decaying at the H2 design's rate (0.0018 per scan on X^b: 5.5 s). 0: off.
    startup_samples: int = 100
    #: Turning resistance (docs/synthesis.md §4, "a structured turning moment"): the omega
    #: row's prediction gets -c_hat s(v_x, omega) / I, s the Kitano-Kuma/Wong shape of the
    #: turning-resistance coefficient against the turning radius (``turning_shape``), c_hat
    #: [N m] an estimated coefficient that starts at the paper model's 0 and moves what
    #: d_hat_omega holds along s into itself (a normalised gradient of rate ``turn_rate``
    #: [1/s]), projected onto [0, ``turn_max``]. The shape, the learning step and the
    #: transfer run in a slow block (``turning_moment``, the FTC's "TurningMoment" slot of
    #: ``reference.ftc.RATES``); the observer reads its held outputs every scan.
    #: ``turn_rate`` 0: the paper's observer.
    turn_rate: float = 0.5
    turn_max: float = 900.0
    #: The shape's regularisation [1/s]: s = B omega / (0.925 B |omega| + 0.15 |v_x| + B w_eps).
    turn_w_eps: float = 0.05
    #: The normalisation s0 of the gradient: the rate is turn_rate s^2 / (s^2 + s0^2).
    turn_s0: float = 0.1
    #: The shape's radius coefficient (Kitano-Kuma: 0.15 per B of turning radius).
    turn_k_radius: float = 0.15
    #: Shape: "kitano" (the radius-dependent fit Wong gives) or "tanh" (tanh(omega / w_eps)).
    turn_shape: str = "kitano"


class ObserverHierarchy:
    """State, disturbance and sensor-fault estimates; one ``update`` per controller period.

    ``gain(v_x, omega)`` returns the body-frame gains ``{"L_x": 6x5, "L_d": 6x5, "L_w": 2x5}``
    (the gain file's tables, interpolated); columns: output error (X^b, Y^b, theta, Omega_L,
    Omega_R).
    """

    def __init__(self, params: Params, gains: ObserverGains, gain):
        self.params = params
        self.veh = params.vehicle
        self.g = gains
        self.gain = gain
        self.T = params.timing.controller_period
        v = self.veh
        self.Cw = ((0.0, 0.0, 0.0, 1.0 / v.r, 0.0, -v.half_B / v.r),
                   (0.0, 0.0, 0.0, 1.0 / v.r, 0.0, v.half_B / v.r))
        self.reset()

    def reset(self) -> None:
        if hasattr(self.gain, "reset"):
            self.gain.reset()  # a sliced gain schedule starts again from the gains at rest
        self.x = np.zeros(6)
        self.d = np.zeros(6)
        self.f_p = np.zeros(3)
        self.f_w = np.zeros(2)
        self.s_int = np.zeros(5)
        self.e_y = np.zeros(5)
        self.started = False
        #: new GNSS position samples taken so far, counted to startup_samples + 1
        self.n_pose = 0
        #: the position part of the output error in the world frame (0 if not new)
        self.e_world = (0.0, 0.0)
        self.c_turn = 0.0
        #: the TurningMoment block's held outputs (``turning_moment``): -c_hat s / I
        #: [rad/s^2] and c_hat ds/domega / I [1/s], both at the estimate of its last run
        self.turn_m = 0.0
        self.turn_slope = 0.0

    # -- pieces --------------------------------------------------------------------------
    def predicted_pose(self) -> tuple[float, float, float]:
        """The pose one period ahead by the kinematics alone (the a-priori estimate the
        residual tests compare the new GNSS sample with)."""
        x = self.x
        T = self.T
        c, s = math.cos(x[2]), math.sin(x[2])
        return (x[0] + T * (x[3] * c - x[4] * s), x[1] + T * (x[3] * s + x[4] * c),
                x[2] + T * x[5])

    def output_error(self, y, valid) -> np.ndarray:
        """e_y = y - C x_hat - F f_hat with the position part in the body frame; channels that
        are not new (or replaced by their reconstruction) give 0."""
        x = self.x
        th = x[2]
        c, s = math.cos(th), math.sin(th)
        ex = y[0] - x[0] - self.f_p[0]
        ey = y[1] - x[1] - self.f_p[1]
        e = np.empty(5)
        e[0] = c * ex + s * ey
        e[1] = -s * ex + c * ey
        e[2] = wrap_angle(y[2] - th - self.f_p[2])
        self.e_world = (ex, ey) if valid[0] and valid[1] else (0.0, 0.0)
        for j in (0, 1):
            C = self.Cw[j]
            e[3 + j] = y[3 + j] - (C[3] * x[3] + C[5] * x[5]) - self.f_w[j]
        for i in range(5):
            if not valid[i]:
                e[i] = 0.0
        return e

    def sliding_term(self, e) -> np.ndarray:
        """The dead-zoned dual-power term on the normalised output error (one per period)."""
        g = self.g
        T = self.T
        sig = g.sigma_design
        v = np.zeros(5)
        for i in range(5):
            z = e[i] / sig[i]
            # integral sliding variable on the normalised, measurable output error; inside
            # the dead zone the integral leaks back to zero (time constant 1 s)
            if abs(z) > g.dead_zone:
                si = self.s_int[i] + T * (dual_power(z, 0.5) + dual_power(z, 1.5))
            else:
                si = self.s_int[i] * (1.0 - T)
            self.s_int[i] = min(g.int_limit, max(-g.int_limit, si))
            s = z + g.gamma * self.s_int[i]
            dz = max(abs(s) - g.dead_zone, 0.0)
            mag = sig[i] * (g.mu1 * math.sqrt(dz) + g.mu2 * dz * math.sqrt(dz))
            # bounded: at most bound x |e_i|, so the injection at most (1 + bound) times the
            # linear one; unbounded, the |s|^(3/2) term makes the explicit update diverge on a
            # single 5-sigma noise sample (MODEL.md §7)
            v[i] = math.copysign(min(mag, g.bound * abs(e[i])), s)
        return v

    def startup_gain(self, valid) -> float:
        """The running mean's gain 1 / n of the n-th new GNSS position sample during the
        first ``startup_samples`` (``ObserverGains.startup_samples``), 0 after and for a
        sample that is not new; the pose rows (X, Y and heading) take it."""
        if not (valid[0] and valid[1]):
            return 0.0
        if self.n_pose <= self.g.startup_samples:
            self.n_pose += 1
        return 1.0 / self.n_pose if self.n_pose <= self.g.startup_samples else 0.0

    def step(self, y, valid, u_eff, armed: bool = True) -> None:
        """One period: ``substeps`` Euler steps (default 1) of the continuous observer with the
        period's measurement held (zero-order hold) and last period's torques; while not
        ``armed`` (the FTC's residual tests, last period's) the lateral disturbance d_y keeps
        its value if ``ObserverGains.hold_lateral_until_armed``.

        At standstill the friction slope makes the observer's closed loop stiff (|lambda|max
        = 335 1/s for the H2 tables, so h |lambda| = 3.3 at h = 10 ms, beyond explicit Euler's
        limit of 2). With ``implicit_friction`` the velocity rows are updated as
        x+ = x + h (f + d + L (e + v)) / (1 + h D), D the friction part of the row's diagonal
        (a linearly implicit Euler step on that term alone), which is stable for any h on
        it; without it, five sub-steps of 2 ms were needed. The gains are interpolated and the
        sliding term computed once per period.
        """
        g = self.g
        n = g.substeps
        h = self.T / n
        veh = self.veh
        gains = self.gain(self.x[3], self.x[5])
        Lx, Ld, Lw = gains["L_x"], gains["L_d"], gains["L_w"]
        d_y = self.d[4]
        self.e_y = self.output_error(y, valid)
        v = self.sliding_term(self.e_y)
        e = self.e_y
        for k in range(n):
            if k:
                e = self.output_error(y, valid)
            ev = e + v
            dx = h * (Lx @ ev)
            x = self.x
            c, s_ = math.cos(x[2]), math.sin(x[2])
            f = nominal_rhs(veh, x, u_eff) + self.d
            turn = g.turn_rate > 0.0
            if turn:
                f[5] += self.turn_m  # the TurningMoment block's held -c_hat s / I
            inc = h * f
            inc[0] += c * dx[0] - s_ * dx[1]
            inc[1] += s_ * dx[0] + c * dx[1]
            inc[2:6] += dx[2:6]
            if k == 0 and g.startup_samples:
                a = self.startup_gain(valid)
                ex_w, ey_w = self.e_world
                inc[0] += a * ex_w
                inc[1] += a * ey_w
                inc[2] += a * e[2]
            if g.implicit_friction:
                D = list(friction_stiffness(veh, x[3], x[5]))
                if turn:
                    D[2] += self.turn_slope  # held c_hat ds/domega / I
                for r in range(3):
                    # inc / (1 + h D), written as the program forms it (inc - g inc)
                    g_r = h * D[r] / (1.0 + h * D[r])
                    inc[3 + r] -= g_r * inc[3 + r]
            self.x = x + inc
            dd = Ld @ ev
            for r in range(3):
                dd[3 + r] -= g.d_leak[r] * self.d[3 + r]
            self.d = self.d + h * dd
            self.f_w = self.f_w + h * (Lw @ ev)
        if g.hold_lateral_until_armed and not armed:
            self.d[4] = d_y
        self.x[2] = wrap_angle(self.x[2])

    def turning_moment(self, h: float) -> None:
        """The TurningMoment block, run every ``h`` [s] (its slot of ``reference.ftc.RATES``,
        before the observer's step; docs/firmware.md, "The turning moment's rate"): the shape
        s and its slope at the current estimate, the learning step of c_hat and its transfer
        out of d_hat_omega, and the held outputs the observer and the law read until its
        next run. c_hat takes what d_hat_omega holds along s, the residual moment
        -I d_hat_omega / s, at the normalised rate turn_rate s^2 / (s^2 + s0^2), one step of
        h; what c_hat now explains leaves d_hat_omega, so the prediction -c_hat s / I +
        d_hat_omega is unchanged by the transfer (as eta_hat's transfer in ``reference.ftc``
        leaves it; MODEL.md §5, docs/ftc.md §3)."""
        g = self.g
        I = self.veh.I
        s_t, ds_t = turning_shape(self.veh, g, self.x[3], self.x[5])
        dc = h * g.turn_rate * s_t * (-I * self.d[5]) / (s_t * s_t + g.turn_s0 * g.turn_s0)
        c = min(g.turn_max, max(0.0, self.c_turn + dc))
        self.d[5] += (c - self.c_turn) * s_t / I
        self.c_turn = c
        self.turn_m = -c * s_t / I
        self.turn_slope = c * ds_t / I

    def turning_accel(self) -> float:
        """-c_hat s / I [rad/s^2], the structured part of the omega row's disturbance as the
        TurningMoment block last published it (0 with ``turn_rate`` 0)."""
        return self.turn_m if self.g.turn_rate > 0.0 else 0.0

    def update(self, y, valid, u_eff) -> None:
        """One period; the first call starts the estimate at the first pose."""
        if not self.started:
            self.x = np.array([y[0], y[1], y[2], 0.0, 0.0, 0.0])
            self.started = True
            self.n_pose = 1
            self.e_y = np.zeros(5)
            return
        self.step(y, valid, u_eff)
