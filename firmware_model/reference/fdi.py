"""Fault detection and isolation: residual tests per sensor channel (docs/model.md, "FDI").

Each channel's residual r = y - C x_hat - F f_hat (the measurement against what the observers
predict, MODEL.md §4) is compared with an online estimate of its own noise level:

* sigma_hat: the channel's noise level, estimated from successive differences of its residual
  (for white noise E[(r_k - r_k-1)^2] = 2 sigma^2, while a step in the residual affects one
  difference only), exponentially weighted with time constant ``t_noise``, each difference
  clipped at ``clip`` x sqrt(2) sigma_hat, and floored at the fault-free sensor's noise
  ``sigma_floor`` (so quantisation and a perfect model do not make the test hair-trigger).
  During the first ``t_warmup`` seconds nothing is tested and the differences are not clipped,
  so the estimate settles at whatever noise the sensors really have (5 % or fault-free);
* a channel *alarms* when its *jump* j = r - b, the residual against its own slow baseline b
  (the residual low-passed with time constant ``t_base``, frozen while the channel is
  pending), satisfies |j| > k_sigma * sigma_hat + margin for ``n_confirm`` consecutive
  samples; the caller latches the flag and records the first time (``ftc.FTC``) — the operator
  acknowledges faults, as a PLC's diagnostic buffer does. Decision (docs/ftc.md §4, "what a
  flag needs"): a model error (turning resistance, traction saturation, an actuator loss
  that eta_hat has not yet identified) makes the a-priori residual *grow* at the rate of the
  estimate's velocity error, which the baseline follows; only a change faster than any
  torque can produce within ``n_confirm`` samples is evidence of a sensor fault;
* samples that are not new (GNSS dropout, a slower GNSS rate) are not tested; a channel in
  ``hold`` (the caller's judgement that the actuators explain its residual: a wheel at high
  torque) is not tested either; its baseline follows the residual and its noise estimate
  goes on (a larger sigma_hat only makes the test less sensitive).

Identifiable with this sensor set (MODEL.md §3, §7), and therefore the only things tested:
abrupt changes of a GNSS channel (steps, stuck values that disagree with the model-predicted
motion, spikes, noise bursts) and encoder faults that disagree with GNSS over time (a scale
error on one encoder, a bias beyond the plausible slip). Not identifiable, and not claimed: a
constant GNSS bias present from the start, a constant heading bias (against a constant side-slip
angle), an encoder bias within the slip envelope at constant speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["ResidualTestGains", "ResidualTest"]


@dataclass(frozen=True)
class ResidualTestGains:
    k_sigma: float = 6.0
    n_confirm: int = 3
    t_noise: float = 2.0
    t_warmup: float = 1.0
    clip: float = 3.0
    #: Time constant [s] of the residual baseline b (the jump test: j = r - b).
    t_base: float = 1.0


class ResidualTest:
    """Residual tests on n channels with per-channel noise floors and margins."""

    def __init__(self, sigma_floor, margin, gains: ResidualTestGains, period: float):
        self.floor = tuple(float(v) for v in sigma_floor)
        self.margin = tuple(float(v) for v in margin)
        self.g = gains
        self.period = period
        self.n = len(self.floor)
        self.reset()

    def reset(self) -> None:
        self.var = [f * f for f in self.floor]
        self.prev = [None] * self.n
        self.count = [0] * self.n
        self.base = [0.0] * self.n
        self.jump = [0.0] * self.n
        self.t = 0.0

    def sigma(self, i: int) -> float:
        return max(self.floor[i], math.sqrt(self.var[i]))

    def threshold(self, i: int) -> float:
        return self.g.k_sigma * self.sigma(i) + self.margin[i]

    def update(self, residual, new, hold=None) -> list[bool]:
        """Test one sample per channel; returns the channels that alarm *now* (confirmed).
        ``self.jump`` holds each tested channel's j = r - b of this sample. ``hold``: the
        channels the actuators explain this sample (not tested)."""
        g = self.g
        warm = self.t < g.t_warmup
        a = self.period / ((0.2 if warm else 1.0) * g.t_noise + self.period)
        a_b = self.period / (g.t_base + self.period)
        self.t += self.period
        fired = [False] * self.n
        for i in range(self.n):
            if not new[i]:
                continue
            r = residual[i]
            held = hold is not None and hold[i]
            if self.prev[i] is not None:
                d2 = 0.5 * (r - self.prev[i]) ** 2
                if not warm:
                    d2 = min(d2, g.clip * g.clip * self.var[i])
                self.var[i] += a * (d2 - self.var[i])
            self.prev[i] = r
            j = r - self.base[i]
            self.jump[i] = j
            if warm or held:
                self.base[i] += a_b * j
                self.count[i] = 0
                continue
            if abs(j) > self.threshold(i):
                self.count[i] += 1
                if self.count[i] >= g.n_confirm:
                    fired[i] = True
                    self.count[i] = 0
            else:
                self.count[i] = 0
                self.base[i] += a_b * j
        return fired
