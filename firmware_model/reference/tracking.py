"""The tracking law that the fault-tolerant controller and its EKF peer share.

Per period (MODEL.md §4-§5):

1. the fixed-time differentiator on the reference point (x_r, y_r) gives its velocity, hence
   the reference heading theta_r = atan2(y_r', x_r') and speed v_r; a second differentiator
   channel on the unwrapped theta_r gives omega_r (paper Fig. 4d-f: X, Y, theta channels),
   low-passed with ``omega_r_filter`` (its noise would reach the torque differentiated);
2. the kinematic outer law (Kanayama, ``kinematic.py``) turns the pose error seen from the
   estimated pose, with the estimated course angle theta + beta in place of the heading
   (side-slip compensation), into desired body velocities (v_d, omega_d);
3. a differentiator on (v_d, omega_d) gives x_d' for the nominal term;
4. the adaptive sliding-mode law (``sliding_mode.py``) on the estimated (v_x, omega) with the
   nominal drift, the disturbance estimate and the efficiency estimate gives the torques.

The estimator that supplies x_hat, d_hat and eta_hat is the caller's: the observer hierarchy
for ``ftc``, an extended Kalman filter for ``ekf``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from firmware_model.interface import wrap_angle
from firmware_model.lpv import nominal_rhs
from firmware_model.params import Params
from firmware_model.reference.differentiator import FixedTimeDifferentiator
from firmware_model.reference.kinematic import KanayamaGains, body_errors, kanayama
from firmware_model.reference.sliding_mode import SlidingModeGains, SlidingModeLaw

__all__ = ["TrackingGains", "TrackingLaw"]


@dataclass(frozen=True)
class TrackingGains:
    """Free gains of the tracking law (tuned on E1) and the paper's fixed ones."""

    k_x: float = 1.0
    k_y: float = 1.0
    k_theta: float = 2.0
    v_max: float = 2.0
    omega_max: float = 1.5
    k_c3: float = 0.5
    eps_s: float = 0.05
    beta_c: float = 3.2
    k_c1: float = 7.5
    k_c2: float = 9.8
    #: Time constant [s] of the first-order low-pass on omega_r (decision, docs/ftc.md §5):
    #: omega_r is the derivative of the reference heading, itself the angle of the reference
    #: point's derivative, so it carries the reference point's quantisation differentiated
    #: twice, and the command differentiator differentiates it a third time into the torque.
    omega_r_filter: float = 0.2
    #: The torque command's low-pass [s] and rate limit [N m per period] (decision,
    #: docs/ftc.md §5, "Smooth torque"; ``sliding_mode``). Not tuned: they are set by the
    #: torque-rate target (mean |delta tau| <= 2 N m, max <= 10 N m per scan) and the inner
    #: loop's phase margin. ``EKFGains`` turns them off (its retuning has not seen them).
    torque_filter: float = 0.03
    torque_step: float = 8.0
    #: The stall guard (decision, docs/ftc.md §5, "The stall guard"; ``sliding_mode``): below
    #: stall_ratio x v_d, with one side's |command| (low-passed over 0.2 s, ``FTCGains``: its
    #: arm_torque_filter) at stall_level x tau_max or above, the other side brakes by at most
    #: stall_brake [N m]. Not tuned: it acts only at the torque limit, which the tuning
    #: scenarios (E1, E2 on the design plant) do not reach in their steady window.
    stall_ratio: float = 0.8
    stall_brake: float = 5.0
    stall_level: float = 0.98

    #: Bounds of the tuning search. Decision (cascade rule): the kinematic loop acts on the
    #: *estimated* pose, so its bandwidth stays below the estimator's position bandwidth at the
    #: design noise (about 1 1/s for the H2 tables): k_x, k_y <= 1, k_theta <= 2. Tuned on
    #: noise-free E1 with the baselines' wider bounds, the procedure chose k_x = 9.9: 0.021 m
    #: on E1, but 0.17 m RMS on E2, where the gain turns the 4 cm estimation noise into
    #: 0.4 m/s of speed command. SMC and PID act on raw measurements and keep their bounds.
    TUNED = {"k_x": (0.05, 1.0), "k_y": (0.01, 1.0), "k_theta": (0.05, 2.0),
             "k_c3": (0.01, 10.0), "eps_s": (0.005, 1.0)}

    @property
    def kinematic(self) -> KanayamaGains:
        return KanayamaGains(self.k_x, self.k_y, self.k_theta, self.v_max, self.omega_max)

    @property
    def sliding(self) -> SlidingModeGains:
        return SlidingModeGains(beta_c=self.beta_c, k_c1=self.k_c1, k_c2=self.k_c2,
                                k_c3=self.k_c3, eps_s=self.eps_s,
                                torque_filter=self.torque_filter, torque_step=self.torque_step,
                                stall_ratio=self.stall_ratio, stall_brake=self.stall_brake,
                                stall_level=self.stall_level)


class TrackingLaw:
    """The stages of the tracking law: the reference point's differentiation
    (``reference_point``), its heading's (``reference_heading``), the kinematic law
    (``kinematic``), the differentiator on its command (``command_rate``) and the
    sliding-mode law. ``ref_period``, ``heading_period``, ``kin_period`` and ``cmd_period``
    (controller periods, default 1) are the first four's rates in a multi-rate schedule
    (docs/firmware.md, "The multi-rate program"): each then steps with h = its period times
    T, and ``step`` runs it only when told (``run_ref``, ``run_heading``, ``run_kin``,
    ``run_cmd``); between its runs its outputs (``ref``, ``cmd``, ``dcmd``) hold, and before
    its first run they are zero, as the PLC program's held block outputs (``ir`` module
    docstring, "Rates"). With every rate 1 the stages run in that order every period."""

    def __init__(self, params: Params, gains: TrackingGains, ref_period: int = 1,
                 kin_period: int = 1, heading_period: int | None = None,
                 cmd_period: int | None = None):
        self.params = params
        self.g = gains
        T = params.timing.controller_period
        self.h_ref = ref_period * T
        self.h_head = (ref_period if heading_period is None else heading_period) * T
        self.h_kin = kin_period * T
        self.h_cmd = (kin_period if cmd_period is None else cmd_period) * T
        self.ref_diff = FixedTimeDifferentiator(self.h_ref, channels=2)
        self.head_diff = FixedTimeDifferentiator(self.h_head, channels=1)
        self.cmd_diff = FixedTimeDifferentiator(self.h_cmd, channels=2)
        self.law = SlidingModeLaw(params.vehicle, gains.sliding, T)
        self.reset()

    def reset(self) -> None:
        self.ref_diff.reset()
        self.head_diff.reset()
        self.cmd_diff.reset()
        self.law.reset()
        self._first = True        # the reference point differentiation's first run
        self._head_first = True   # the heading differentiation's first run
        self._cmd_first = True    # the command differentiator's first run
        self._theta_unwrapped = 0.0
        self._theta_prev = 0.0    # the point stage's last heading (its fallback)
        self._theta_last = 0.0    # the heading stage's last heading (its unwrapping)
        self._w_r = 0.0
        self.ref = (0.0, 0.0, 0.0, 0.0, 0.0)  # x_r, y_r, theta_r, v_r, omega_r
        self.ref_rates = (0.0, 0.0, 0.0, 0.0)  # differentiator: x_r, y_r estimates and rates
        self.cmd = (0.0, 0.0)
        self.dcmd = (0.0, 0.0)

    def reference(self, x_r: float, y_r: float) -> tuple[float, float, float, float, float]:
        """Differentiate the reference point: (x_r, y_r, theta_r, v_r, omega_r) (both
        stages)."""
        self.reference_point(x_r, y_r)
        self.reference_heading()
        return self.ref

    def reference_point(self, x_r: float, y_r: float) -> None:
        """The point's differentiators: theta_r and v_r into ``ref``."""
        if self._first:
            self.ref_diff.reset((x_r, y_r))
        f, df = self.ref_diff.update((x_r, y_r))
        dx, dy = float(df[0]), float(df[1])
        v_r = math.hypot(dx, dy)
        th = math.atan2(dy, dx) if v_r > 1e-3 else self._theta_prev
        self._theta_prev = th
        self._first = False
        self.ref = (x_r, y_r, th, v_r, self.ref[4])
        self.ref_rates = (float(f[0]), float(f[1]), dx, dy)

    def reference_heading(self) -> None:
        """omega_r into ``ref``: the differentiator on the unwrapped theta_r of ``ref``,
        low-passed with ``omega_r_filter``."""
        th = self.ref[2]
        # unwrap so the heading channel of the differentiator sees a continuous signal
        self._theta_unwrapped += wrap_angle(th - self._theta_last)
        self._theta_last = th
        if self._head_first:
            self.head_diff.reset((self._theta_unwrapped,))
        _, dth = self.head_diff.update((self._theta_unwrapped,))
        w_raw = float(dth[0])
        if self._head_first:
            self._w_r = w_raw
        else:
            h = self.h_head
            self._w_r += h / (self.g.omega_r_filter + h) * (w_raw - self._w_r)
        self._head_first = False
        self.ref = (*self.ref[:4], self._w_r)

    def step(self, x_hat, d_hat, eta_hat, x_r: float, y_r: float, run_ref: bool = True,
             run_kin: bool = True, run_heading: bool | None = None,
             run_cmd: bool | None = None) -> tuple[float, float]:
        """Torques from the estimated state (6), disturbance (6), efficiency (2), reference;
        ``run_*``: whether each stage runs on this period (class docstring; the heading
        stage with the point's by default, the command differentiator with the law's)."""
        if run_ref:
            self.reference_point(x_r, y_r)
        if run_ref if run_heading is None else run_heading:
            self.reference_heading()
        if run_kin:
            self.kinematic(x_hat, x_r, y_r)
        if run_kin if run_cmd is None else run_cmd:
            self.command_rate()
        f = nominal_rhs(self.params.vehicle, x_hat, (0.0, 0.0))
        v_d, w_d = self.cmd
        return self.law.step((x_hat[3], x_hat[5]), (v_d, w_d), self.dcmd,
                             (f[3], f[5]), (d_hat[3], d_hat[5]), eta_hat)

    def kinematic(self, x_hat, x_r: float, y_r: float) -> None:
        """The kinematic outer law: ``cmd`` = (v_d, omega_d) from the estimated pose and the
        last ``ref``."""
        _, _, th_r, v_r, w_r = self.ref
        # the course angle theta + beta, beta = atan(v_y / v_x): with side slip the vehicle
        # moves along its course, not its heading, and the kinematic law is a law for the
        # direction of motion (without this, Kanayama's equilibrium on the circle has
        # e_theta = beta = -0.036 rad and e_y = -(k_theta / k_y) e_theta = 6 cm)
        vx, vy = x_hat[3], x_hat[4]
        beta = math.atan(vy / vx) if vx > 0.1 else 0.0
        ex, ey, eth = body_errors(x_hat[0], x_hat[1], x_hat[2] + beta, x_r, y_r, th_r)
        self.cmd = kanayama(self.g.kinematic, ex, ey, eth, v_r, w_r)

    def command_rate(self) -> None:
        """The differentiator on the last ``cmd``: ``dcmd`` (x_d' of the nominal term)."""
        v_d, w_d = self.cmd
        if self._cmd_first:
            self.cmd_diff.reset((v_d, w_d))
            self._cmd_first = False
        _, dcmd = self.cmd_diff.update((v_d, w_d))
        self.dcmd = (float(dcmd[0]), float(dcmd[1]))
