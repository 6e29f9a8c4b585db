"""The strongest classical peer: the same tracking law with an extended Kalman filter in place
of the observer hierarchy (the paper's Remark 1 contrasts its observers with a Kalman filter).

State x = [X, Y, theta, v_x, v_y, omega]; process model: the controller's nominal nonlinear
model (``firmware_model.lpv.nominal_rhs``, eta = 1, no slip) integrated over the period with
``substeps`` explicit Euler steps (the friction regularisation is stiff near standstill:
2 F0 / (eps M) = 294 1/s, so one Euler step of 10 ms would be unstable), and the covariance
propagated with (I + h A(rho))^n, A from ``lpv`` at the start of the period.
Measurements y = C x: the GNSS pose (angle innovation wrapped) and the wheel speeds
Omega = (v_x -+ (B/2) omega) / r, each used only when its channel is valid.

Covariances are design values, not tuned (the tuning procedure only sees fault-free E1, which
would drive R to zero): R is the noise the design must tolerate, the paper's "5 %" level on
the E1-E3 circle (sigma 0.5 m, 0.5 m, 0.157 rad, 1.0 rad/s, 1.0 rad/s); Q is a random-walk
acceleration of 0.5 m/s^2 longitudinal, 0.2 m/s^2 lateral and 1.0 rad/s^2 in yaw (of the
order of what a 40 % motor loss or the slip forces produce). The EKF has no disturbance or
efficiency estimate: d_hat = 0 and eta_hat = 1 go to the sliding-mode law, whose integral
sliding surface absorbs steady offsets.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from firmware_model.interface import Controller, Measurement, Reference, wrap_angle
from firmware_model.lpv import nominal_rhs, output_matrix, scheduling, state_matrix
from firmware_model.reference.tracking import TrackingGains, TrackingLaw

__all__ = ["EKFGains", "EKF"]


@dataclass(frozen=True)
class EKFGains(TrackingGains):
    #: Measurement noise sigmas: X, Y [m], theta [rad], Omega_L, Omega_R [rad/s].
    r_sigma: tuple[float, float, float, float, float] = (0.5, 0.5, 0.157, 1.0, 1.0)
    #: Process noise sigmas (random-walk accelerations): v_x, v_y [m/s^2], omega [rad/s^2].
    q_sigma: tuple[float, float, float] = (0.5, 0.2, 1.0)
    #: Euler sub-steps of the prediction.
    substeps: int = 5
    #: Initial covariance sigmas: pose [m, m, rad] and body velocities.
    p0_sigma: tuple[float, float, float, float, float, float] = (0.5, 0.5, 0.2, 0.2, 0.1, 0.2)
    #: The tracking law's torque filter and rate limit are off for the EKF peer: its gains
    #: (eps_s = 0.25, tuned without them) leave the filtered inner loop little phase margin
    #: (docs/ftc.md §5, "Smooth torque").
    torque_filter: float = 0.0
    torque_step: float = 0.0


@dataclass
class EKF(Controller):
    gains: EKFGains = field(default_factory=EKFGains)

    name = "ekf"

    def __post_init__(self):
        super().__post_init__()
        g = self.gains
        self.track = TrackingLaw(self.params, g)
        veh = self.params.vehicle
        self.C = output_matrix(veh)
        self.R = np.diag(np.square(g.r_sigma))
        T = self.period
        q = np.zeros(6)
        q[3], q[4], q[5] = np.square(g.q_sigma) * T
        self.Qd = np.diag(q)
        self.reset()

    def reset(self) -> None:
        self.track.reset()
        self.x = None
        self.P = np.diag(np.square(self.gains.p0_sigma))
        self.u = (0.0, 0.0)
        self.inputs.reset()

    # -- filter --------------------------------------------------------------------------
    def _predict(self) -> None:
        veh = self.params.vehicle
        n = self.gains.substeps
        h = self.period / n
        x = self.x
        step = np.eye(6) + h * state_matrix(veh, scheduling(x))
        Phi = step
        for _ in range(n - 1):
            Phi = step @ Phi
        for _ in range(n):
            x = x + h * nominal_rhs(veh, x, self.u)
        self.x = x
        self.P = Phi @ self.P @ Phi.T + self.Qd

    def _correct(self, values, new) -> None:
        y = np.array(values)
        rows = [i for i in range(5) if new[i]]
        if not rows:
            return
        C = self.C[rows]
        innov = y[rows] - C @ self.x
        if 2 in rows:
            j = rows.index(2)
            innov[j] = wrap_angle(innov[j])
        S = C @ self.P @ C.T + self.R[np.ix_(rows, rows)]
        K = np.linalg.solve(S, C @ self.P).T
        self.x = self.x + K @ innov
        IKC = np.eye(6) - K @ C
        self.P = IKC @ self.P @ IKC.T + K @ self.R[np.ix_(rows, rows)] @ K.T

    def step(self, meas: Measurement, ref: Reference) -> tuple[float, float]:
        values, new = self.inputs.update(meas)
        if self.x is None:
            if not all(new[:3]):
                return (0.0, 0.0)
            self.x = np.array([values[0], values[1], values[2], 0.0, 0.0, 0.0])
        else:
            self._predict()
        self._correct(values, new)
        if not np.all(np.isfinite(self.x)) or not np.all(np.isfinite(self.P)):
            # numerical breakdown: restart the filter at the next pose
            self.x = None
            self.P = np.diag(np.square(self.gains.p0_sigma))
            return (0.0, 0.0)
        self.x[2] = wrap_angle(float(self.x[2]))
        u = self.track.step(self.x, (0.0,) * 6, (1.0, 1.0), ref.x, ref.y)
        self.u = u
        return u

    def estimates(self):
        x = self.x if self.x is not None else np.zeros(6)
        return {"x_hat": x.copy(), "v_d": self.track.cmd[0], "omega_d": self.track.cmd[1]}

