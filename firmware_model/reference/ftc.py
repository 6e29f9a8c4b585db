"""The paper's global fixed-time fault-tolerant controller, composed (MODEL.md §4-§5).

One period, in this order (the PLC scan of the firmware model follows the same order):

1. read y = [X, Y, theta, Omega_L, Omega_R] (encoder pulses to rad/s) and the validity flags;
2. fault detection and isolation (``fdi``) on the output errors of the prediction:
   a pose channel whose residual jumps is isolated (the jump goes into f_p; the samples that
   confirm it are not used), a wheel channel whose residual jumps, or whose f_w leaves the
   plausible slip envelope, is replaced by its reconstruction from then on (paper §3.1);
3. the observer hierarchy (``observers``): state, disturbance, wheel-speed fault;
4. the actuator efficiency observer (``efficiency``);
5. the tracking law (``tracking``): fixed-time differentiator on the reference, kinematic outer
   law, adaptive sliding-mode inner law with d_hat and eta_hat.

Decision (efficiency vs disturbance): both d_hat and eta_hat can explain a torque deficit on
the actuated rows, so the printed r_a = acc - f_a - d_hat_a makes eta unidentifiable whenever
d_hat is the faster of the two. Here the disturbance observer reacts first (its gain is the
faster), the efficiency observer reads the u-proportional part of what d_hat_a holds
(r_a = B_u eta_hat + d_hat_a, ``efficiency.residual_from_observer``), and what the new
eta_hat explains is moved out of d_hat (d_hat_a -= B_u (eta_hat+ - eta_hat)): the predicted
acceleration is unchanged by the transfer, eta_hat converges to the motor's efficiency, and
d_hat keeps only what eta cannot explain.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from firmware_model.gain_schedule import RatedGainSchedule, SlicedGainSchedule
from firmware_model.gains import load_gains
from firmware_model.interface import CHANNELS, Controller, Measurement, Reference
from firmware_model.lpv import nominal_rhs
from firmware_model.reference.common import clip
from firmware_model.reference.efficiency import EfficiencyGains, EfficiencyObserver
from firmware_model.reference.fdi import ResidualTest, ResidualTestGains
from firmware_model.reference.observers import ObserverGains, ObserverHierarchy
from firmware_model.reference.tracking import TrackingGains, TrackingLaw

__all__ = ["FTCGains", "FTC", "RATES", "MODE_NORMAL", "MODE_DEGRADED", "MODE_STOP",
           "pose_observable"]

#: The controller's mode (``FTC.mode``, CTRL_STATUS FTC_MODE, the program's STATUS bits 7-8).
MODE_NORMAL, MODE_DEGRADED, MODE_STOP = 0, 1, 2


def pose_observable(faulty) -> bool:
    """Is the pose observable with the channels not isolated? Not when GNSS position (x or y)
    and the heading are both isolated, nor when both wheels are (docs/ftc.md §4)."""
    return not (((faulty[0] or faulty[1]) and faulty[2]) or (faulty[3] and faulty[4]))


#: The multi-rate schedule (docs/firmware.md, "The multi-rate program"): block -> (period in
#: controller periods, phase). Five slots of a 50 ms frame: the outer loop's stages one after
#: the other (reference point, its heading, the kinematic law, its command's derivative), the
#: efficiency observer beside the heading, the turning moment beside the command's
#: derivative (the scan with the most slack), the gain schedule last; the input latch, the fault
#: isolation, the observer, the controlled stop, the sliding-mode law and the arming run
#: every period. The PLC program (``programs.ftc``) declares the same rates on its blocks, so
#: this controller and the program mirror one another block for block, slot for slot.
RATES = {"RefDifferentiator": (5, 0), "RefHeading": (5, 1), "EfficiencyObserver": (5, 1),
         "KinematicLaw": (5, 2), "CommandDifferentiator": (5, 3), "TurningMoment": (5, 3),
         "GainSchedule": (5, 4)}


@dataclass(frozen=True)
class FTCGains(TrackingGains):
    #: Plausible slip envelope: a wheel channel whose f_w exceeds (slip_envelope +
    #: skid_envelope) x |Omega| + slip_margin + slip_torque x |u|_f is declared faulty.
    #: skid_envelope (issue 19): f_w also holds what the estimator's velocity error leaves
    #: after a skid; on truth E4 seed 1 it held 2.8 and 3.7 rad/s at 20 and 28 rad/s with
    #: healthy encoders (docs/ftc.md §4). A separate field because the tuned-gains file
    #: records slip_envelope = 0.08 with every tuned set.
    slip_envelope: float = 0.08
    skid_envelope: float = 0.12
    slip_margin: float = 0.5
    #: ... plus slip_torque [rad/s per N m] x the side's low-passed |torque command|: the
    #: slip grows with the traction force (docs/ftc.md §4, "what a flag needs").
    slip_torque: float = 0.2
    #: Residual test noise floors (the fault-free sensors: GNSS sigma, one encoder pulse per
    #: period / sqrt(12) plus slip) and margins per channel.
    fdi_floor: tuple[float, float, float, float, float] = (0.0125, 0.0125, 0.003, 0.15, 0.15)
    fdi_margin: tuple[float, float, float, float, float] = (0.25, 0.25, 0.05, 0.5, 0.5)
    k_sigma: float = 6.0
    n_confirm: int = 3
    #: The residual tests are armed once the vehicle tracks: the estimated position error has
    #: stayed below arm_error [m] with no motor at its torque limit for arm_time [s]. During
    #: a start-up transient (E4 starts 6.8 m off, at full torque) the observers lag the fast
    #: dynamics and the track slip is large, which the tests would read as sensor faults.
    arm_error: float = 0.5
    arm_time: float = 2.0
    #: "No motor at its torque limit" is judged on each |torque| low-passed with this time
    #: constant [s], so that a command that chatters (it does when the reference point
    #: arrives quantised, as over CAN: docs/firmware.md) but is not at its limit on average
    #: still lets the tests arm.
    arm_torque_filter: float = 0.2
    #: Time constant [s] of the residual baseline of the jump test (``fdi``).
    fdi_t_base: float = 0.05
    #: A wheel channel is not judged while its side's torque command |u|, low-passed as
    #: for the arming (arm_torque_filter), exceeds wheel_trust_torque [N m] (the applied
    #: torque eta |u| is at most that), and for
    #: wheel_hold_time [s] after: the track may slip or spin there, which its encoder reads
    #: correctly, and f_w takes seconds to follow the slip back (docs/ftc.md §4, "what a
    #: flag needs").
    wheel_trust_torque: float = 24.0
    wheel_hold_time: float = 3.0
    #: Stuck-encoder plausibility (torque against speed): a wheel reading unchanged for
    #: stuck_scans new samples while the side's low-passed applied torque has moved by more
    #: than stuck_torque [N m] since the reading froze.
    stuck_scans: int = 30
    stuck_torque: float = 8.0
    #: Controlled stop [s]: once the isolated channels leave the pose unobservable (GNSS
    #: position with the heading, or both wheels), the desired speed and yaw rate decay to 0
    #: with this time constant.
    stop_time: float = 1.0
    #: Feed the observer's turning moment (-c_hat s / I, ``observers.turning_shape``) forward
    #: into the sliding-mode law's disturbance on the omega row (docs/ftc.md §3).
    turn_feedforward: bool = True

    @property
    def sliding(self):
        """The law's gains, its |command| filter the arming's (``FTC._u_f``)."""
        return dataclasses.replace(super().sliding, stall_filter=self.arm_torque_filter)


@dataclass
class FTC(Controller):
    gains: FTCGains = field(default_factory=FTCGains)
    observer_gains: ObserverGains = field(default_factory=ObserverGains)
    efficiency_gains: EfficiencyGains = field(default_factory=EfficiencyGains)
    #: The observer gains: callable (v_x, omega) -> {"L_x", "L_d", "L_w", ...} body-frame
    #: matrices. Default: the committed gain file (``firmware_model.gains``), checked against
    #: the parameter set (a missing or stale file raises GainFileError naming the fix), in
    #: ``observer_gains.gain_slices`` slices (``firmware_model.gain_schedule``).
    gain_table: object = None
    #: The gain file's ``GainSet`` the defaults above are taken from when ``gain_table`` is
    #: None; None: the committed file (``benchmarks/sweep_h2`` passes re-solved tables).
    gainset: object = None
    #: Where the efficiency observer's acceleration comes from: "observer" (default) or
    #: "differentiator" (the paper's route; see efficiency.py).
    efficiency_source: str = "observer"
    #: The multi-rate schedule (``RATES``); ``{}`` runs every block on every period.
    rates: dict = field(default_factory=lambda: dict(RATES))

    name = "ftc"

    def __post_init__(self):
        super().__post_init__()
        if self.gain_table is None:
            gainset = self.gainset if self.gainset is not None else \
                load_gains(params=self.params)
            self.gains_hash = gainset.gains_hash
            k_eta = gainset.constants["K_eta"]
            # the efficiency observer's linear gain W is the synthesised K_eta (MODEL.md §5)
            self.efficiency_gains = dataclasses.replace(
                self.efficiency_gains, k_lin=float(min(k_eta[0][0], k_eta[1][1])))
            # the disturbance model the H2 tables were designed with
            self.observer_gains = dataclasses.replace(
                self.observer_gains, d_leak=gainset.disturbance_leak)
            # re-interpolated a slice per run, as the PLC program does (gain_schedule.py)
            self.gain_table = SlicedGainSchedule(gainset, self.observer_gains.gain_slices)
            if "GainSchedule" in self.rates:
                self.gain_table = RatedGainSchedule(self.gain_table,
                                                    *self.rates["GainSchedule"])
        else:
            self.gains_hash = "given"
        veh = self.params.vehicle
        T = self.period
        self.obs = ObserverHierarchy(self.params, self.observer_gains, self.gain_table)
        self.eff = EfficiencyObserver(veh, self.efficiency_gains,
                                      self._rate("EfficiencyObserver")[0] * T)
        self.track = TrackingLaw(self.params, self.gains,
                                 ref_period=self._rate("RefDifferentiator")[0],
                                 kin_period=self._rate("KinematicLaw")[0],
                                 heading_period=self._rate("RefHeading")[0],
                                 cmd_period=self._rate("CommandDifferentiator")[0])
        g = self.gains
        self.fdi = ResidualTest(g.fdi_floor, g.fdi_margin,
                                ResidualTestGains(g.k_sigma, g.n_confirm,
                                                  t_base=g.fdi_t_base), T)
        self.reset()

    def reset(self) -> None:
        self.obs.reset()
        self.eff.reset()
        self.track.reset()
        self.fdi.reset()
        self.u = (0.0, 0.0)
        self.eta = (1.0, 1.0)
        self.k = 0
        self.faulty = [False] * 5
        self.flag_times: dict[str, float] = {}
        self.inputs.reset()
        self.armed = False
        self._calm = 0.0
        self._wheel_hold = [0, 0]
        self._err = math.inf
        self._stuck_n = [0, 0]
        self._stuck_u0 = [0.0, 0.0]
        self._u_eff_f = [0.0, 0.0]
        self._y_prev = [None, None]
        #: MODE_NORMAL, MODE_DEGRADED (a channel isolated, the pose still observable) or
        #: MODE_STOP (the pose unobservable: controlled stop)
        self.mode = MODE_NORMAL
        self._stop_cmd = (0.0, 0.0)

    def _rate(self, block: str) -> tuple[int, int]:
        """(period, phase) of a block in the multi-rate schedule; (1, 0): every period."""
        return tuple(self.rates.get(block, (1, 0)))

    def _runs(self, block: str) -> bool:
        """Whether ``block`` runs on this period: scan number k - 1 (0 on the first) in its
        slot (``ir`` module docstring, "Rates")."""
        period, phase = self._rate(block)
        return (self.k - 1) % period == phase

    def _flag(self, i: int) -> None:
        if not self.faulty[i]:
            self.faulty[i] = True
            self.flag_times.setdefault(CHANNELS[i], round(self.k * self.period, 6))
            # the flags latch, so the mode is a function of them (and never goes back)
            self.mode = MODE_STOP if not pose_observable(self.faulty) else MODE_DEGRADED

    def step(self, meas: Measurement, ref: Reference) -> tuple[float, float]:
        self.k += 1
        if isinstance(self.gain_table, RatedGainSchedule):
            self.gain_table.tick = self.k - 1
        y, valid = self.inputs.update(meas)
        obs = self.obs
        lim = self.params.vehicle.tau_max
        u_eff = (self.eta[0] * clip(self.u[0], -lim, lim), self.eta[1] * clip(self.u[1], -lim, lim))
        if not obs.started:
            if not all(valid[:3]):
                return (0.0, 0.0)
            obs.update(y, valid, u_eff)
        else:
            self._isolate(y, valid)
            if obs.g.turn_rate > 0.0 and self._runs("TurningMoment"):
                # the turning moment's slow block, before the observer reads its outputs
                obs.turning_moment(self._rate("TurningMoment")[0] * self.period)
            try:
                obs.step(y, valid, u_eff, armed=self.armed)
            except (ArithmeticError, ValueError):
                obs.x[:] = math.nan  # handled below like any numerical breakdown
        if not (np.all(np.isfinite(obs.x)) and np.all(np.isfinite(obs.d))
                and np.all(np.isfinite(obs.f_w))):
            # numerical breakdown (never seen in E1-E4): restart the estimators at the next
            # pose and hold zero torque for this period
            obs.reset()
            self.eff.reset()
            self.u = (0.0, 0.0)
            return self.u
        x = obs.x
        if self._runs("EfficiencyObserver"):
            if self.efficiency_source == "observer":
                r = self.eff.residual_from_observer((obs.d[3], obs.d[5]), self.u)
            else:
                f = nominal_rhs(self.params.vehicle, x, (0.0, 0.0))
                r = self.eff.residual_from_velocities(x[3], x[5], (f[3], f[5]))
            self.eta = self.eff.step(r, self.u, self._eta_hold(x))
            # what eta_hat now explains leaves d_hat, so the prediction is not counted twice
            obs.d[3] -= self.eff.transfer[0]
            obs.d[5] -= self.eff.transfer[1]
        d_law = obs.d
        if self.gains.turn_feedforward and obs.g.turn_rate > 0.0:
            d_law = obs.d.copy()
            d_law[5] += obs.turning_accel()
        if self.mode == MODE_STOP:
            # the rated reference and kinematic stages do not run: their outputs are not
            # read in the stop (the program's blocks run on, unread; the flags are latched)
            u = self._stop(x, d_law)
        else:
            u = self.track.step(x, d_law, self.eta, ref.x, ref.y,
                                run_ref=self._runs("RefDifferentiator"),
                                run_kin=self._runs("KinematicLaw"),
                                run_heading=self._runs("RefHeading"),
                                run_cmd=self._runs("CommandDifferentiator"))
        self.u = u
        self._update_arming(x, ref, u)
        return u

    @property
    def _u_f(self) -> list[float]:
        """Each side's |torque command| low-passed with arm_torque_filter: the sliding-mode
        law's own (``SlidingModeLaw.tau_f``, updated by every law step), which its stall guard
        reads too; the program's Arming block keeps it as ``arm_torque_L/R``."""
        return self.track.law.tau_f

    def _stop(self, x, d) -> tuple[float, float]:
        """The controlled stop: the sliding-mode law on the last desired (v_d, omega_d),
        decaying to 0 with ``stop_time`` (docs/ftc.md §4, "unobservable pose")."""
        T = self.period
        law = self.track.law
        v_d, w_d = self.track.cmd
        k = T / (self.gains.stop_time + T)
        v_n, w_n = v_d - k * v_d, w_d - k * w_d
        self.track.cmd = (v_n, w_n)
        f = nominal_rhs(self.params.vehicle, x, (0.0, 0.0))
        return law.step((x[3], x[5]), (v_n, w_n), ((v_n - v_d) / T, (w_n - w_d) / T),
                        (f[3], f[5]), (d[3], d[5]), self.eta)

    def _update_arming(self, x, ref: Reference, u) -> None:
        g = self.gains
        lim = 0.98 * self.params.vehicle.tau_max
        self._err = math.hypot(x[0] - ref.x, x[1] - ref.y)
        calm = (self._err < g.arm_error
                and self._u_f[0] < lim and self._u_f[1] < lim)
        self._calm = self._calm + self.period if calm else 0.0
        if not self.armed and self._calm >= g.arm_time:
            self.armed = True

    def _isolate(self, y, valid) -> None:
        """FDI on the a-priori output errors (pose predicted one period ahead by the
        kinematics); edits valid (the reconstruction replaces the measurement) and f_p (jumps
        of the pose channels)."""
        obs = self.obs
        x = obs.x
        px, py, pth = obs.predicted_pose()
        raw = [y[0] - px - obs.f_p[0], y[1] - py - obs.f_p[1],
               math.remainder(y[2] - pth - obs.f_p[2], 2 * math.pi)]
        for j in (0, 1):
            C = obs.Cw[j]
            raw.append(y[3 + j] - (C[3] * x[3] + C[5] * x[5]) - obs.f_w[j])
        hold = [False, False, False] + self._wheels_held()
        fired = self.fdi.update(raw, valid, hold)
        stuck = self._stuck_test(y, valid)
        if not self.armed:
            return
        g = self.gains
        for i in range(5):
            pending = self.fdi.count[i] > 0
            if i < 3:
                if fired[i]:
                    obs.f_p[i] += self.fdi.jump[i]  # the jump is the fault: isolate it
                    self._flag(i)
                    # the other pose channels confirm at the same time or not at all
                elif pending:
                    valid[i] = False  # a suspicious sample is not used while it is tested
            else:
                j = i - 3
                w = abs(y[i])
                env = ((g.slip_envelope + g.skid_envelope) * w + g.slip_margin
                       + g.slip_torque * self._u_f[j])
                off = not hold[i] and abs(obs.f_w[j]) > env
                if fired[i] or off or stuck[j]:
                    self._flag(i)
                if self.faulty[i] or pending:
                    valid[i] = False  # replaced by its reconstruction C_w x_hat + f_w

    def _eta_hold(self, x) -> tuple[bool, bool]:
        """The sides whose efficiency estimate is held this period (docs/ftc.md §3, "what
        eta may explain"): every side while a command is at its limit (low-passed, as the
        arming judges it) or the vehicle is not tracking (the estimated position error above
        ``arm_error``), and a side whose torque brakes its wheel (u Omega_hat < 0: the inner
        track of a turn, where an unmodelled turning resistance reads as a weak motor)."""
        lim = 0.98 * self.params.vehicle.tau_max
        u = self.u
        if (self._u_f[0] >= lim or self._u_f[1] >= lim or self._err >= self.gains.arm_error
                or self._spinning(0) or self._spinning(1)):
            return (True, True)
        C = self.obs.Cw
        return tuple(u[j] * (C[j][3] * x[3] + C[j][5] * x[5]) < 0.0 for j in (0, 1))

    def _spinning(self, j: int) -> bool:
        """Is side j's estimated applied torque |eta_hat u|, low-passed, above
        ``wheel_trust_torque``? Its track may then slip or spin, and eta_hat is held
        (docs/ftc.md §3)."""
        return abs(self._u_eff_f[j]) > self.gains.wheel_trust_torque

    def _wheels_held(self) -> list[bool]:
        """Per side: do the actuators explain the wheel's residual? While the side's torque
        command, low-passed, exceeds ``wheel_trust_torque``, and for ``wheel_hold_time``
        after, the track may slip or spin (traction saturation): the encoder then reads the
        wheel correctly but says little about the ground speed (docs/ftc.md §4)."""
        g = self.gains
        out = []
        for j in (0, 1):
            # counted in scans, as the program counts them
            if self._u_f[j] > g.wheel_trust_torque:
                self._wheel_hold[j] = round(g.wheel_hold_time / self.period)
            else:
                self._wheel_hold[j] = max(0, self._wheel_hold[j] - 1)
            out.append(self._wheel_hold[j] > 0)
        return out

    def _stuck_test(self, y, valid) -> list[bool]:
        """Torque against speed (stuck encoder): a wheel reading that has not changed for
        ``stuck_scans`` new samples while the side's applied torque, low-passed, has moved
        by more than ``stuck_torque`` since it froze. A torque change of that size changes
        the track force by stuck_torque / r = 160 N, which no friction holds once the
        vehicle moves, and a healthy encoder's reading changes by one pulse (0.31 rad/s)
        within a few scans (docs/ftc.md §4)."""
        g = self.gains
        lim = self.params.vehicle.tau_max
        a = self.period / (g.arm_torque_filter + self.period)
        out = [False, False]
        for j in (0, 1):
            self._u_eff_f[j] += a * (self.eta[j] * clip(self.u[j], -lim, lim)
                                     - self._u_eff_f[j])
            if not valid[3 + j]:
                continue
            if self._y_prev[j] is not None and y[3 + j] == self._y_prev[j]:
                self._stuck_n[j] = min(self._stuck_n[j] + 1, g.stuck_scans)
            else:
                self._stuck_n[j] = 0
                self._stuck_u0[j] = self._u_eff_f[j]
            self._y_prev[j] = y[3 + j]
            out[j] = (self._stuck_n[j] >= g.stuck_scans
                      and abs(self._u_eff_f[j] - self._stuck_u0[j]) > g.stuck_torque)
        return out

    def estimates(self):
        obs = self.obs
        return {
            "x_hat": obs.x.copy(),
            "d_hat": obs.d.copy(),
            "f_p": obs.f_p.copy(),
            "f_w": obs.f_w.copy(),
            "eta_hat": np.array(self.eta),
            "flags": np.array(self.faulty, dtype=float),
            "mode": float(self.mode),
            "v_d": self.track.cmd[0],
            "omega_d": self.track.cmd[1],
            "ref_diff": np.array(self.track.ref_rates),
            "omega_r_hat": self.track.ref[4],
            "c_turn": obs.c_turn,
        }
