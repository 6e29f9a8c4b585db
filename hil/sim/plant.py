"""The simulated tracked vehicle: the truth model of MODEL.md §2 (docs/model.md, "The plant").

State ``x = [X, Y, theta, v_x, v_y, omega, phi_L, phi_R]``: the six rigid-body states of the
paper plus the two drive-wheel angles, which the encoders count. The plant integrates with
classical RK4 at a fixed step (1 ms default) while the torque is held over a controller period.

The right-hand side and the RK4 loop are written once over an arithmetic namespace
(``hil.sim.shapes``): Python floats for one scenario (numpy's per-call overhead would dominate a
few dozen operations; the closed loop must run at >= 50x real time), numpy arrays for a batch
(:class:`BatchedPlant`), the same bits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from firmware_model.params import DEFAULT, Params, Vehicle
from hil.sim.shapes import ARRAY, SCALAR, rk4, scalar_form

__all__ = ["Actuator", "TrackForces", "Plant", "BatchedPlant", "rhs", "track_forces",
           "slip_from_force", "drive_command"]

N_STATE = 8


@dataclass(frozen=True)
class TrackForces:
    """The named forces of MODEL.md §2 at one state, for tests and plots."""

    F_rLx: float
    F_rRx: float
    F_rLy: float
    F_rRy: float
    beta: float
    a_y: float
    D: float
    F_l: float
    tau_s: float
    tau_f: float


def track_forces(veh: Vehicle, vx: float, vy: float, w: float) -> TrackForces:
    """Friction and side-slip quantities of MODEL.md §2, written literally (the oracle for rhs).

    F_rLx = 1/2 gamma M g v_L/(|v_L|+eps), ..., beta = arctan(v_y/v_x) (0 when |v_x| < eps),
    a_y = v omega sin(beta), D = L a_y / (2 gamma g cos beta), F_l = 2 sgn(omega) gamma D M g / L,
    tau_s = F_l D, tau_f = (B/2)(F_rRx - F_rLx); D bounded to the contact length, |D| <= L/2
    (docs/model.md, "Side-slip bound"), which bounds |F_l| by the Coulomb force gamma M g.
    """
    eps = veh.eps_friction
    F0 = veh.rolling_force
    vL = vx - veh.half_B * w
    vR = vx + veh.half_B * w
    F_rLx = F0 * vL / (abs(vL) + eps)
    F_rRx = F0 * vR / (abs(vR) + eps)
    F_rLy = F0 * vy / (abs(vL) + eps)
    F_rRy = F0 * vy / (abs(vR) + eps)
    beta = math.atan(vy / vx) if abs(vx) >= eps else 0.0
    v = math.hypot(vx, vy)
    a_y = v * w * math.sin(beta)
    D = veh.L * a_y / (2.0 * veh.gamma_t * veh.g * math.cos(beta))
    D = max(-0.5 * veh.L, min(0.5 * veh.L, D))   # docs/model.md, "Side-slip bound"
    sgn_w = float(w > 0) - float(w < 0)  # float(): numpy bools do not subtract
    F_l = 2.0 * sgn_w * veh.gamma_t * D * veh.M * veh.g / veh.L
    tau_s = F_l * D
    tau_f = veh.half_B * (F_rRx - F_rLx)
    return TrackForces(F_rLx, F_rRx, F_rLy, F_rRy, beta, a_y, D, F_l, tau_s, tau_f)


def slip_from_force(veh: Vehicle, force, ops=SCALAR):
    """Track slip from traction force, linear slip stiffness: Theta = F / (k_s M g / 2).

    Clamped to +-slip_max. Positive slip (driving) makes the wheel turn faster than the track
    moves over the ground: v = r Omega (1 - Theta) (MODEL.md §2, "Track slip").
    """
    theta = force / (veh.k_slip * 0.5 * veh.M * veh.g)
    return ops.clip(theta, -veh.slip_max, veh.slip_max)


def _paper_rhs(veh: Vehicle, ops=SCALAR):
    """The right-hand side of MODEL.md §2 for one vehicle, over ``ops`` (floats or arrays,
    ``hil.sim.shapes``): ``f(X, Y, theta, v_x, v_y, omega, phi_L, phi_R, F_dx, tau_d, kL, kR)``.

    Algebraically equal to ``track_forces`` (tests compare them): with beta = arctan(v_y/v_x),
    cos beta = |v_x|/v and sin beta = sgn(v_x) v_y / v, so a_y = sgn(v_x) omega v_y,
    D = L omega v_y v / (2 gamma g v_x), F_l = |omega| M v v_y / v_x, tau_s = F_l D; below
    |v_x| < eps there is no side slip (F_l = tau_s = 0). kL, kR = 1 / (r (1 - Theta)) per side:
    wheel speed per track speed.
    """
    M = veh.M
    hB = veh.half_B
    eps = veh.eps_friction
    F0 = veh.rolling_force
    L_over = veh.L / (2.0 * veh.gamma_t * veh.g)
    half_L = 0.5 * veh.L
    F_c = veh.gamma_t * M * veh.g
    inv_M = 1.0 / M
    inv_I = 1.0 / veh.I
    cos, sin, sqrt, absf, where = ops.cos, ops.sin, ops.sqrt, ops.abs, ops.where

    def f(X, Y, th, vx, vy, w, pL, pR, F_dx, tau_d, kL, kR):
        c = cos(th)
        s = sin(th)
        vL = vx - hB * w
        vR = vx + hB * w
        gL = F0 / (absf(vL) + eps)
        gR = F0 / (absf(vR) + eps)
        big = (vx >= eps) | (vx <= -eps)
        vxs = where(big, vx, 1.0)           # both arms are evaluated in the array shape
        v = sqrt(vx * vx + vy * vy)
        F_l = where(big, absf(w) * M * v * vy / vxs, 0.0)
        D = L_over * w * vy * v / vxs
        out = (D > half_L) | (D < -half_L)  # the rotation centre at the track's end
        Dc = where(D > 0.0, half_L, -half_L)
        D = where(out, Dc, D)
        F_l = where(out & big, where((w > 0.0) == (Dc > 0.0), F_c, -F_c), F_l)
        tau_s = where(big, F_l * D, 0.0)
        dvx = inv_M * (F_dx - (gL * vL + gR * vR)) + vy * w
        dvy = inv_M * (F_l - (gL + gR) * vy) - vx * w
        dw = inv_I * (tau_d - hB * (gR * vR - gL * vL) - tau_s)
        return (vx * c - vy * s, vx * s + vy * c, w, dvx, dvy, dw, vL * kL, vR * kR)

    return f


#: the scalar form of ``_paper_rhs`` (its selections as conditional expressions)
_paper_rhs_scalar = scalar_form(_paper_rhs)


def rhs(veh: Vehicle, x, tau_L_eff: float, tau_R_eff: float) -> np.ndarray:
    """Time derivative of the 8-state at torques that already passed efficiency and limits."""
    return np.array(_paper_rhs_scalar(veh)(*[float(v) for v in x[:8]],
                                    *_drive_inputs(veh, tau_L_eff, tau_R_eff, SCALAR)[:4]))


def _drive_inputs(veh: Vehicle, tau_L_eff, tau_R_eff, ops):
    """(F_dx, tau_d, kL, kR, Theta_L, Theta_R) of the held torques (MODEL.md §2), either shape."""
    fpt = veh.force_per_torque
    F_dx = (tau_L_eff + tau_R_eff) * fpt
    tau_d = (tau_R_eff - tau_L_eff) * veh.yaw_per_torque
    thL = slip_from_force(veh, tau_L_eff * fpt, ops)
    thR = slip_from_force(veh, tau_R_eff * fpt, ops)
    r = veh.r
    return F_dx, tau_d, 1.0 / (r * (1.0 - thL)), 1.0 / (r * (1.0 - thR)), thL, thR


def drive_command(tau, lim: float, ops=SCALAR):
    """The drive's current limit on a torque command, either shape: a NaN command is zero
    torque, then the command is held within +-lim (MODEL.md §2; both plants use it)."""
    return ops.clip(ops.where(tau != tau, 0.0, tau), -lim, lim)


class Actuator:
    """Motor model: saturation at +-tau_max, then efficiency eta (MODEL.md §2)."""

    def __init__(self, veh: Vehicle):
        self.tau_max = veh.tau_max

    def apply(self, tau_L: float, tau_R: float, eta_L: float, eta_R: float) -> tuple[float, float]:
        lim = self.tau_max
        return (eta_L * drive_command(float(tau_L), lim), eta_R * drive_command(float(tau_R), lim))


class Plant:
    """Truth model integrated with RK4 at ``params.timing.plant_step``: one scenario (floats).

    ``advance(tau_L_eff, tau_R_eff, n)`` holds the (post-actuator) torques for n steps.
    :class:`BatchedPlant` is the same model over arrays (the same function, ``hil.sim.shapes``).
    """

    ops = SCALAR
    _model = staticmethod(_paper_rhs_scalar)

    def __init__(self, params: Params = DEFAULT, x0=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)):
        self.params = params
        veh = params.vehicle
        self.veh = veh
        self.h = params.timing.plant_step
        self._rhs = self._model(veh, self.ops)
        self._r = veh.r
        self.actuator = Actuator(veh)
        x0 = list(x0) + [0.0] * (N_STATE - len(x0))
        self.x = [float(v) for v in x0]
        self.t = 0.0
        self.slip = (0.0, 0.0)
        self.last_tau_eff = (0.0, 0.0)

    @property
    def state(self) -> np.ndarray:
        return np.array(self.x)

    def advance(self, tau_L_eff, tau_R_eff, n: int) -> None:
        F_dx, tau_d, kL, kR, thL, thR = _drive_inputs(self.veh, tau_L_eff, tau_R_eff, self.ops)
        self.slip = (thL, thR)
        self.last_tau_eff = (tau_L_eff, tau_R_eff)
        self.x = rk4(self._rhs, self.x, self.h, n, (F_dx, tau_d, kL, kR))
        self.t += n * self.h

    def step_command(self, tau_L: float, tau_R: float, eta_L: float, eta_R: float,
                     n: int) -> tuple[float, float]:
        """Pass a torque command through the actuator model and advance n steps."""
        eff = self.actuator.apply(tau_L, tau_R, eta_L, eta_R)
        self.advance(eff[0], eff[1], n)
        return eff

    def wheel_speeds(self) -> tuple[float, float]:
        """True drive-wheel speeds Omega = v_side / (r (1 - Theta)) at the current slip."""
        _, _, _, vx, _, w, _, _ = self.x
        hB = self.veh.half_B
        r = self._r
        return ((vx - hB * w) / (r * (1.0 - self.slip[0])),
                (vx + hB * w) / (r * (1.0 - self.slip[1])))


class BatchedPlant(Plant):
    """:class:`Plant` for B scenarios in lockstep: ``x0`` (B, 8), torques (B,); the same
    right-hand side and RK4 over arrays, bit-identical to B scalar plants (tests/test_batch.py)."""

    ops = ARRAY
    _model = staticmethod(_paper_rhs)

    def __init__(self, params: Params, x0: np.ndarray):
        super().__init__(params)
        self.x = [np.array(x0[:, i], dtype=np.float64) for i in range(N_STATE)]

    def step_command(self, tau_L, tau_R, eta_L, eta_R, n: int):
        """:meth:`Plant.step_command` over arrays (B,): NaN -> 0, within +-tau_max, times eta."""
        lim = self.veh.tau_max
        eff = (eta_L * drive_command(np.asarray(tau_L, dtype=float), lim, ARRAY),
               eta_R * drive_command(np.asarray(tau_R, dtype=float), lim, ARRAY))
        self.advance(eff[0], eff[1], n)
        return eff
