"""Actuator efficiency observer (MODEL.md §5, paper eq. 49, read in practice).

The body accelerations (v_x', omega') from the fixed-time differentiator on the estimated
body velocities, minus the model's drift f_a(x_hat) and the disturbance estimate d_hat_a,
equal B_a diag(u) eta (B_a: the actuated rows of B(rho), ``sliding_mode``). With
B_u = B_a diag(u) and the regularised pseudo-inverse B_u^+ = (B_u^T B_u + eps_u I)^-1 B_u^T
(eps_u = 0.1), one period's efficiency reading is

    eta_meas = eta_hat + B_u^+ (r_a - B_u eta_hat),      r_a = acc - f_a(x_hat) - d_hat_a

Decision: the correction form (the pseudo-inverse acts on what eta_hat does not yet explain)
has the same fixed point eta_meas = eta as the printed B_u^+ r_a when B_u has full rank, but
no bias toward zero from eps_u: B_u^+ B_u = I - eps_u (B_u^T B_u + eps_u I)^-1 would pull the
healthy estimate about 2 % below 1 on the circle (|u| = 15 N m), which may be where the
paper's eta_hat = 0.93 with healthy motors comes from.

The update, per side i, on the low-passed innovation delta = LPF(eta_meas - eta_hat):

    eta_hat_i += h (k_lin delta_i + mu1 |delta_i|^(1/2) sgn + mu2 |delta_i|^(3/2) sgn)

projected onto [eta_min, 1], and held while |u_i| < u_hold (Assumption 4: B_u loses column rank
when a torque is near zero; the reading of that side is then meaningless). Paper gains
mu1 = 6.5, mu2 = 8.7; k_lin plays the role of the LMI gain W of MODEL.md §5.
"""

from __future__ import annotations

from dataclasses import dataclass

from firmware_model.params import Vehicle
from firmware_model.reference.differentiator import FixedTimeDifferentiator
from firmware_model.reference.sliding_mode import actuated_input_matrix, dual_power

__all__ = ["EfficiencyGains", "EfficiencyObserver"]


@dataclass(frozen=True)
class EfficiencyGains:
    mu1: float = 6.5          # paper
    mu2: float = 8.7          # paper
    k_lin: float = 0.5        # [1/s] linear gain (W)
    eps_u: float = 0.1        # paper's regularisation
    eta_min: float = 0.2
    u_hold: float = 2.0       # [N m] below this torque a side's estimate is held
    t_filter: float = 1.0     # [s] low-pass on the innovation
    #: Scale of the sliding terms: they act on delta / delta_scale (so mu's are per unit of
    #: a 10 % efficiency error) and are multiplied back.
    delta_scale: float = 0.1


class EfficiencyObserver:
    def __init__(self, veh: Vehicle, gains: EfficiencyGains, period: float):
        self.veh = veh
        self.g = gains
        self.T = period
        self.B = actuated_input_matrix(veh)
        self.diff = FixedTimeDifferentiator(period, channels=2)
        self.reset()

    def reset(self) -> None:
        self.eta = [1.0, 1.0]
        self.delta = [0.0, 0.0]
        self.transfer = (0.0, 0.0)
        self._first = True

    def residual_from_velocities(self, v_hat: float, w_hat: float, f_a) -> tuple[float, float]:
        """r_a from the fixed-time differentiator on (v_hat, omega_hat) (the paper's route).

        Its derivative increment is bounded by k3 h per period (``differentiator``), so with
        the paper's k3 = 12.5 it lags the 5-8 m/s^2 of a start at full torque by ~0.6 s; the
        controller therefore uses ``residual_from_observer`` by default.
        """
        if self._first:
            self.diff.reset((v_hat, w_hat))
            self._first = False
        _, acc = self.diff.update((v_hat, w_hat))
        return float(acc[0]) - f_a[0], float(acc[1]) - f_a[1]

    def residual_from_observer(self, d_a, u) -> tuple[float, float]:
        """r_a from the observer hierarchy's own acceleration estimate.

        The state observer predicts x' = f(x, eta_hat u) + d_hat, so its actuated-row
        acceleration minus the drift is r_a = B_u eta_hat + d_hat_a: no differentiation of
        noisy velocities, and d_hat_a is exactly the part eta_hat does not explain yet.
        """
        (b11, b12), (b21, b22) = self.B
        eL, eR = self.eta
        return (b11 * u[0] * eL + b12 * u[1] * eR + d_a[0],
                b21 * u[0] * eL + b22 * u[1] * eR + d_a[1])

    def step(self, r, u, hold=(False, False)) -> tuple[float, float]:
        """One period with the actuated-row acceleration residual r = (r_v, r_omega) against
        the drift, and the torques u applied over the last period. Returns eta_hat (L, R);
        ``self.transfer`` is B_u (eta_hat+ - eta_hat), the acceleration that the new eta_hat
        now explains (the caller removes it from d_hat). ``hold``: the sides whose estimate
        is held this period besides |u_i| < u_hold (the caller's judgement that the torque
        deficit is not evidence of an efficiency loss, docs/ftc.md §3)."""
        g = self.g
        (b11, b12), (b21, b22) = self.B
        # B_u = B_a diag(u)
        m11, m12, m21, m22 = b11 * u[0], b12 * u[1], b21 * u[0], b22 * u[1]
        eL, eR = self.eta
        res0 = r[0] - (m11 * eL + m12 * eR)
        res1 = r[1] - (m21 * eL + m22 * eR)
        # (B_u^T B_u + eps I)^-1 B_u^T res, 2x2 closed form
        a11 = m11 * m11 + m21 * m21 + g.eps_u
        a12 = m11 * m12 + m21 * m22
        a22 = m12 * m12 + m22 * m22 + g.eps_u
        bt0 = m11 * res0 + m21 * res1
        bt1 = m12 * res0 + m22 * res1
        det = a11 * a22 - a12 * a12  # >= eps_u^2 > 0
        c0 = (a22 * bt0 - a12 * bt1) / det
        c1 = (a11 * bt1 - a12 * bt0) / det
        a = self.T / (g.t_filter + self.T)
        s = g.delta_scale
        for i, c in enumerate((c0, c1)):
            if abs(u[i]) < g.u_hold or hold[i]:
                continue
            self.delta[i] += a * (c - self.delta[i])
            d = self.delta[i]
            z = d / s
            rate = g.k_lin * d + s * (g.mu1 * dual_power(z, 0.5) + g.mu2 * dual_power(z, 1.5))
            # the sliding rate is bounded so one period cannot step past the innovation
            rate = max(-abs(d) / self.T, min(abs(d) / self.T, rate))
            self.eta[i] = min(1.0, max(g.eta_min, self.eta[i] + self.T * rate))
        dL, dR = self.eta[0] - eL, self.eta[1] - eR
        self.transfer = (m11 * dL + m12 * dR, m21 * dL + m22 * dR)
        return self.eta[0], self.eta[1]
