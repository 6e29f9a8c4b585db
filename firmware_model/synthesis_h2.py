"""Noise-aware observer gains: the H2 (Kalman-dual) LMI per grid node (docs/synthesis.md).

Why a second formulation. The decay-rate LMIs of ``synthesis`` (P (A - L C) + (A - L C)^T P
<= -2 alpha P with a minimum-norm objective) fix how fast the observers converge but know
nothing of the sensor noise. With the paper's "5 %" noise (sigma 0.5 m on GNSS X and Y) those
gains pass the noise straight into the estimate (measured: 0.5 m RMS estimation error on E2).
The paper's own LMI (eq. 33-34) carries the term that fixes this: ``2 P A - 2 C^T W C + Q < 0``
with a weight Q. Read with Q as the intensity of the unknown inputs and a design noise R on
the outputs, it is the information form of the Kalman-Bucy Riccati inequality, and its
H2-optimal solution is the LMI

    minimise trace(Z)  subject to
    [ P A + A^T P - Y C - C^T Y^T    P G    Y     ]
    [ G^T P                          -I     0     ]  <=  0,     [ Z  I ]
    [ Y^T                            0     -R^-1  ]             [ I  P ]  >=  0,

with L = P^-1 Y, the steady-state Kalman gain of the node's linearisation. Its optimum is
P = S^-1 with S the stabilising solution of the filter Riccati equation
A S + S A^T - S C^T R^-1 C S + G G^T = 0, and L = S C^T R^-1. The tables take L from that
Riccati solution (``scipy.linalg.solve_continuous_are``), which is unique and reproducible to
~1e-12; the LMI is solved per node as the certificate (feasible, and its optimal trace equal to
trace(S)), and the report records the largest gap. Why not L = P^-1 Y from the solver: at and
near standstill the slip offset is barely observable, the LMI's optimum is flat, and the gain an
interior-point solver stops at moved by 3 % of the table's peak between two installations of
the same package ranges (docs/synthesis.md §6). It is solved per node of the (v_x, omega)
table for the augmented body-frame model z = [x (6); d on the dynamic rows (3); f_w (2)]:

    z' = [A_b(rho)  E_d  0] z + G w,      e_y = [C  0  F_w] z + v,
         [0         0    0]
         [0         0    0]

where A_b is the body-frame Jacobian (``lpv.body_state_matrix``), w the unknown inputs
(random-walk accelerations of the velocities, of the disturbance, of the slip/encoder offset)
and v the output noise. Row blocks of L are the paper's four observers' gains: L_x (state),
L_d (disturbance), L_w (wheel-speed fault); the position-sensor fault is isolated by the
residual tests instead (it is not observable as a state, MODEL.md §3).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from firmware_model import lpv
from firmware_model.params import Params, Vehicle
from firmware_model.synthesis import InfeasibleLMIError, interpolate_table

__all__ = ["H2Spec", "augmented_model", "h2_gain", "h2_tables", "in_friction_band",
           "kalman_gain"]

N_Z = 11  # x (6), d on rows 3, 4, 5 (3), f_w (2)


@dataclass(frozen=True)
class H2Spec:
    """Design intensities (each a decision, docs/synthesis.md)."""

    #: Output noise sigma the design tolerates: X, Y [m], theta [rad], Omega_L, Omega_R
    #: [rad/s] (the paper's "5 %" level on the E1-E3 circle).
    r_sigma: tuple[float, float, float, float, float] = (0.5, 0.5, 0.157, 1.0, 1.0)
    #: Unknown-input intensities [per sqrt(s)]: velocity rows v_x, v_y, omega (m/s^2, rad/s^2),
    #: disturbance random walk on v_x, v_y, omega rows, slip / encoder offset random walk.
    q_velocity: tuple[float, float, float] = (1.0, 0.3, 2.0)
    q_disturbance: tuple[float, float, float] = (0.3, 0.03, 0.3)
    #: Leak [1/s] of the disturbance states on the v_x, v_y, omega rows: d' = -leak d + w, a
    #: first-order Gauss-Markov model instead of a random walk (docs/synthesis.md §4). The
    #: observer integrates the same leak (``ObserverGains.d_leak``, read from the gain file).
    leak_disturbance: tuple[float, float, float] = (0.0, 0.0, 0.0)
    q_wheel: tuple[float, float] = (0.2, 0.2)
    #: A node where a track moves slower than this [m/s] (|v_x -+ omega B/2| < standstill_vx;
    #: on the grid: v_x = 0, omega = 0) takes the mean of the Kalman gains at
    #: v_x = +-standstill_vx. At rest the linearisation lies in the friction regularisation
    #: (stiffness F0 eps / (|v| + eps)^2, 100 F0 at rest), where the v_x gain from the wheel
    #: speeds drops from 0.71 to 0.034 within +-0.05 m/s; interpolated over the +-0.5 m/s
    #: cells that value would halve the gain at 0.25 m/s (docs/synthesis.md §4).
    #: 0.1 m/s is 10 eps_friction.
    standstill_vx: float = 0.1
    #: A small intensity on the kinematic rows keeps the LMI strictly feasible.
    q_kinematic: float = 1e-4

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def augmented_model(veh: Vehicle, v_x: float, omega: float, v_y: float = 0.0,
                    side_slip: bool = True,
                    leak: tuple[float, float, float] = (0.0, 0.0, 0.0)
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(A_z, C_z) of the augmented body-frame model at one scheduling point; ``leak`` [1/s]
    on the disturbance states (``H2Spec.leak_disturbance``)."""
    A = np.zeros((N_Z, N_Z))
    A[:6, :6] = lpv.body_state_matrix(veh, v_x, v_y, omega, side_slip=side_slip)
    for j, row in enumerate((3, 4, 5)):
        A[row, 6 + j] = 1.0
        A[6 + j, 6 + j] = -float(leak[j])
    C = np.zeros((5, N_Z))
    C[:, :6] = lpv.output_matrix(veh)
    C[3, 9] = 1.0
    C[4, 10] = 1.0
    return A, C


def _noise_matrices(spec: H2Spec) -> tuple[np.ndarray, np.ndarray]:
    g = np.zeros(N_Z)
    g[0:3] = spec.q_kinematic
    g[3:6] = spec.q_velocity
    g[6:9] = spec.q_disturbance
    g[9:11] = spec.q_wheel
    G = np.diag(g)
    R = np.diag(np.square(spec.r_sigma))
    return G, R


def h2_gain(A: np.ndarray, C: np.ndarray, G: np.ndarray, R: np.ndarray):
    """The H2-optimal observer gain of one LTI model by the LMI above; (L, P, status)."""
    import cvxpy as cp

    n, m = A.shape[0], C.shape[0]
    k = G.shape[1]
    P = cp.Variable((n, n), symmetric=True)
    Y = cp.Variable((n, m))
    Z = cp.Variable((n, n), symmetric=True)
    M11 = P @ A + A.T @ P - Y @ C - C.T @ Y.T
    M = cp.bmat([[M11, P @ G, Y],
                 [G.T @ P, -np.eye(k), np.zeros((k, m))],
                 [Y.T, np.zeros((m, k)), -np.linalg.inv(R)]])
    cons = [(M + M.T) / 2 << 0, cp.bmat([[Z, np.eye(n)], [np.eye(n), P]]) >> 0,
            P >> 1e-9 * np.eye(n)]
    prob = cp.Problem(cp.Minimize(cp.trace(Z)), cons)
    prob.solve(solver=cp.CLARABEL)
    if prob.status not in ("optimal", "optimal_inaccurate") or P.value is None:
        return None, None, prob.status
    return np.linalg.solve(P.value, Y.value), P.value, prob.status


def in_friction_band(veh: Vehicle, v_x: float, omega: float, speed: float) -> bool:
    """True where a track's speed |v_x -+ omega B/2| is below ``speed`` (H2Spec.standstill_vx)."""
    return min(abs(v_x - omega * veh.half_B), abs(v_x + omega * veh.half_B)) < speed


def kalman_gain(A: np.ndarray, C: np.ndarray, G: np.ndarray, R: np.ndarray):
    """The steady-state Kalman-Bucy gain L = S C^T R^-1 and the error covariance S (the
    stabilising solution of the filter Riccati equation); the H2 LMI's optimum, exactly."""
    import scipy.linalg as sla

    S = sla.solve_continuous_are(A.T, C.T, G @ G.T, R)
    S = 0.5 * (S + S.T)
    return S @ C.T @ np.linalg.inv(R), S


def h2_tables(params: Params, spec: H2Spec, vx_axis, w_axis, side_slip: bool = True,
              n_interior: int = 200):
    """Gain tables L_x (6x5), L_d (6x5, rows 3-5), L_w (2x5) over the grid, plus a report.

    Raises ``synthesis.InfeasibleLMIError`` naming the node and the solver status.
    """
    veh = params.vehicle
    G, R = _noise_matrices(spec)
    nv, nw = len(vx_axis), len(w_axis)
    L_x = np.zeros((nv, nw, 6, 5))
    L_d = np.zeros((nv, nw, 6, 5))
    L_w = np.zeros((nv, nw, 2, 5))
    decay = np.zeros((nv, nw))
    trace_gap = 0.0
    for i, vx in enumerate(vx_axis):
        for j, w in enumerate(w_axis):
            A, C = augmented_model(veh, float(vx), float(w), side_slip=side_slip,
                                   leak=spec.leak_disturbance)
            node = {"v_x": float(vx), "omega": float(w)}
            _, P, status = h2_gain(A, C, G, R)
            if P is None:
                raise InfeasibleLMIError("h2", node, status)
            try:
                L, S = kalman_gain(A, C, G, R)
                gap = abs(np.trace(np.linalg.inv(P)) - np.trace(S)) / np.trace(S)
                if in_friction_band(veh, float(vx), float(w), spec.standstill_vx):
                    L = 0.5 * sum(kalman_gain(*augmented_model(
                        veh, sgn * spec.standstill_vx, float(w), side_slip=side_slip,
                        leak=spec.leak_disturbance), G, R)[0] for sgn in (-1.0, 1.0))
            except (np.linalg.LinAlgError, ValueError) as exc:
                raise InfeasibleLMIError("h2", node, f"Riccati: {exc}") from None
            trace_gap = max(trace_gap, float(gap))
            L_x[i, j] = L[:6]
            L_d[i, j, 3:6] = L[6:9]
            L_w[i, j] = L[9:11]
            decay[i, j] = -float(np.max(np.linalg.eigvals(A - L @ C).real))
    # the interpolated gains between the nodes: closed-loop decay at random interior points

    rng = np.random.default_rng(20250707)
    interior = []
    for _ in range(n_interior):
        vx = float(rng.uniform(vx_axis[0], vx_axis[-1]))
        w = float(rng.uniform(w_axis[0], w_axis[-1]))
        A, C = augmented_model(veh, vx, w, side_slip=side_slip,
                               leak=spec.leak_disturbance)
        L = np.vstack([interpolate_table(L_x, vx_axis, w_axis, vx, w),
                       interpolate_table(L_d, vx_axis, w_axis, vx, w)[3:6],
                       interpolate_table(L_w, vx_axis, w_axis, vx, w)])
        interior.append(-float(np.max(np.linalg.eigvals(A - L @ C).real)))
    report = {
        "formulation": "h2 (Kalman-dual LMI per node)",
        "gain_from": "Riccati (scipy.linalg.solve_continuous_are), the LMI's optimum",
        "lmi_trace_gap_max": trace_gap,
        "min_decay_rate_per_s": float(decay.min()),
        "n_interior": n_interior,
        "min_decay_rate_interior_per_s": float(min(interior)),
        "decay_rate_per_s": decay.tolist(),
        "spec": spec.to_dict(),
        "trace_note": "decay: -max Re eig(A_z - L C_z) of the node's linearisation",
    }
    if not math.isfinite(report["min_decay_rate_per_s"]):
        raise InfeasibleLMIError("h2", None, "non-finite decay rate")
    return {"L_x": L_x, "L_d": L_d, "L_w": L_w}, report
